"""Feature encoding, decoding and targets of the DCAG networks."""

import numpy as np
import pytest
from _learning_ref import encode_loop

from aoaswarm.core.angles import wrap_pi
from aoaswarm.learning.base import PolicySpec
from aoaswarm.planners.dcag.features import agent_order, decode, encode, full_view, targets


def _view(rng, b, m):
    lp = rng.normal(0.0, 5000.0, (b, m, m, 2))
    lh = rng.uniform(-4.0, 4.0, (b, m, m))
    le = rng.normal(0.0, 500.0, (b, m, 2))
    return lp, lh, le


@pytest.mark.parametrize("mode", ["improved", "paper"])
@pytest.mark.parametrize("m", [2, 3, 5])
def test_encode_matches_loop_reference(mode, m):
    rng = np.random.default_rng(m)
    spec = PolicySpec(n_uavs=m, mode=mode, head="classes" if mode == "improved" else "dual")
    lp, lh, le = _view(rng, 6, m)
    f = encode(spec, lp, lh, le)
    assert f.shape == (6, m, spec.n_features)
    np.testing.assert_allclose(f, encode_loop(spec, lp, lh, le), rtol=0, atol=1e-12)


def test_paper_features_are_r_and_phi_in_both_ranges_self_first():
    spec = PolicySpec(n_uavs=2, mode="paper", head="dual")
    pos = np.array([[[0.0, -4000.0], [3000.0, 0.0]]])  # bearings of the origin: +90, 180 deg
    f = encode(spec, *full_view(pos, np.zeros((1, 2)), np.zeros((1, 2))))
    np.testing.assert_allclose(f[0, 0], [0.2, np.pi / 2, np.pi / 2, 0.15, np.pi, np.pi])
    np.testing.assert_allclose(f[0, 1], [0.15, np.pi, np.pi, 0.2, np.pi / 2, np.pi / 2])


def test_improved_features_are_rotation_and_translation_invariant():
    rng = np.random.default_rng(1)
    spec = PolicySpec(n_uavs=3)
    lp, lh, le = _view(rng, 5, 3)
    a = 0.7
    rot = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    shift = np.array([1234.0, -567.0])
    f0 = encode(spec, lp, lh, le)
    f1 = encode(spec, lp @ rot.T + shift, lh + a, le @ rot.T + shift)
    np.testing.assert_allclose(f1, f0, atol=1e-9)
    # the paper mode is not: its bearings are absolute
    ps = PolicySpec(n_uavs=3, mode="paper", head="dual")
    assert not np.allclose(encode(ps, lp @ rot.T, lh + a, le @ rot.T), encode(ps, lp, lh, le))


def test_agent_order_self_first_then_index_order():
    np.testing.assert_array_equal(agent_order(3), [[0, 1, 2], [1, 0, 2], [2, 0, 1]])


def test_class_targets_decode_back_to_the_labels():
    spec = PolicySpec(n_uavs=2)
    rng = np.random.default_rng(2)
    cur = rng.uniform(-np.pi, np.pi, (50, 2))
    k = rng.integers(0, spec.n_headings, (50, 2))
    labels = wrap_pi(cur + spec.turn_offsets[k])
    t = targets(spec, labels, cur)
    np.testing.assert_array_equal(t, k)
    logits = np.eye(spec.n_headings)[t]
    np.testing.assert_allclose(wrap_pi(decode(spec, logits, cur) - labels), 0.0, atol=1e-12)


def test_sincos_decode_clips_to_the_turn_limit():
    spec = PolicySpec(n_uavs=2, head="sincos")
    cur = np.zeros((1, 2))
    out = np.array([[[np.sin(1.0), np.cos(1.0)], [np.sin(0.1), np.cos(0.1)]]])
    np.testing.assert_allclose(decode(spec, out, cur), [[spec.u_max, 0.1]], atol=1e-12)


def test_dual_decode_is_the_circular_mean_turned_toward_at_the_limit():
    spec = PolicySpec(n_uavs=2, mode="paper", head="dual", u_max=np.pi)
    cur = np.zeros((1, 2))
    # both outputs read as angles: -3.0 and 3.13 average across pi, 0.3 and 2pi + 0.1 to 0.2
    out = np.array([[[-3.0, 3.13], [0.3, 2 * np.pi + 0.1]]])
    want = [wrap_pi(0.5 * (3.13 + 2 * np.pi - 3.0)), 0.2]
    np.testing.assert_allclose(decode(spec, out, cur), [want], atol=1e-12)
    limited = PolicySpec(n_uavs=2, mode="paper", head="dual")
    np.testing.assert_allclose(decode(limited, out, cur), [[-limited.u_max, 0.2]], atol=1e-12)


def test_bad_view_shapes_are_value_errors():
    spec = PolicySpec(n_uavs=2)
    lp, lh, le = _view(np.random.default_rng(0), 2, 2)
    with pytest.raises(ValueError, match="local_positions"):
        encode(spec, lp[..., 0], lh, le)
    with pytest.raises(ValueError, match="local_headings"):
        encode(spec, lp, lh[:, 0], le)
    with pytest.raises(ValueError, match="policy is for 3"):
        encode(PolicySpec(n_uavs=3), lp, lh, le)


def test_spec_validation_names_the_field():
    with pytest.raises(ValueError, match="head"):
        PolicySpec(n_uavs=2, mode="paper", head="classes")
    with pytest.raises(ValueError, match="n_uavs"):
        PolicySpec(n_uavs=1)
    with pytest.raises(ValueError, match="mode"):
        PolicySpec(n_uavs=2, mode="fancy")
    assert PolicySpec.from_dict(PolicySpec(n_uavs=4).to_dict()) == PolicySpec(n_uavs=4)
