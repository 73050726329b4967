"""Size-independent DCAG policy: features, ONNX = torch, any M, unheard neighbours, lost UAVs."""

import numpy as np
import pytest

from aoaswarm.core.angles import wrap_pi
from aoaswarm.learning.dataset import default_context
from aoaswarm.planners.base import SwarmView
from aoaswarm.planners.dcag import DCAGPlanner
from aoaswarm.planners.dcag.features import check_view, full_view
from aoaswarm.planners.dcag.setpolicy import (
    SetPolicy,
    SetPolicySpec,
    bundled_set_path,
    set_features,
)

CTX = default_context()
SPEC = SetPolicySpec.from_context(CTX)


def _swarm(rng, b, m):
    base = np.array([-9000.0, -6000.0])
    pos = base + rng.normal(0.0, 1500.0, (b, m, 2))
    head = rng.uniform(-np.pi, np.pi, (b, m))
    est = rng.normal(0.0, 300.0, (b, 2))
    return pos, head, est


def test_features_match_a_per_agent_loop():
    rng = np.random.default_rng(3)
    pos, head, est = _swarm(rng, 4, 4)
    lp, lh, le = check_view(*full_view(pos, head, est))
    own, nbr, mask = set_features(SPEC, lp, lh, le)
    for b in range(4):
        for a in range(4):
            pa, e = pos[b, a], est[b]
            bear = np.arctan2(*(e - pa)[::-1])
            ra = np.hypot(*(e - pa))
            rel = wrap_pi(head[b, a] - bear)
            prox = np.exp(-max(ra - 1000.0, 0.0) / 500.0)
            want = [ra / 20000, prox, np.cos(rel), np.sin(rel), rel / np.pi]
            np.testing.assert_allclose(own[b, a], want, atol=1e-12)
            for k, j in enumerate([j for j in range(4) if j != a]):
                pj = pos[b, j]
                rj = np.hypot(*(e - pj))
                phi = np.arctan2(*(e - pj)[::-1]) - bear
                d = np.hypot(*(pj - pa))
                want = [rj / 20000, np.cos(phi), np.sin(phi), np.cos(head[b, j] - bear)]
                want += [np.sin(head[b, j] - bear), np.exp(-max(d - 200.0, 0.0) / 500.0), d / 20000]
                np.testing.assert_allclose(nbr[b, a, k], want, atol=1e-12)
    assert np.all(mask == 1.0)


@pytest.fixture(scope="module")
def tiny_policy(tmp_path_factory):
    """A briefly trained model (2 epochs on a small mixed set) and its torch original."""
    pytest.importorskip("torch")
    from aoaswarm.learning.dataset import DatasetConfig, generate_dataset
    from aoaswarm.learning.settrain import build_set_metadata, save_set_policy, train_set_policy

    sets = [
        generate_dataset(DatasetConfig(n_uavs=m, n_samples=120, seed=m, spot_check=0), CTX)
        for m in (2, 3, 4)
    ]
    spec = SetPolicySpec.from_context(CTX, encoder=(16, 16), head=(16,))
    model, _ = train_set_policy(spec, sets, epochs=2, progress=False)
    path = save_set_policy(
        tmp_path_factory.mktemp("set") / "s.onnx", spec, model, build_set_metadata(spec, sets)
    )
    return SetPolicy.load(path), model


def test_onnx_graph_equals_the_torch_model_with_masks(tiny_policy):
    import torch

    pol, model = tiny_policy
    rng = np.random.default_rng(0)
    for m in (2, 5, 9):
        pos, head, est = _swarm(rng, 6, m)
        own, nbr, mask = set_features(
            pol.spec, *check_view(*full_view(pos, head, est)), dtype=np.float32
        )
        own, nbr, mask = (
            own.reshape(6 * m, -1),
            nbr.reshape(6 * m, m - 1, -1),
            mask.reshape(6 * m, -1),
        )
        mask[::2, 0] = 0.0
        mask[1::7] = 0.0  # agents that hear nobody
        with torch.no_grad():
            ref = model(*(torch.from_numpy(x) for x in (own, nbr, mask))).numpy()
        np.testing.assert_allclose(pol.logits(own, nbr, mask), ref, atol=2e-5)


def test_an_unheard_neighbour_is_the_same_as_a_smaller_swarm_and_order_does_not_matter(tiny_policy):
    pol, _ = tiny_policy
    rng = np.random.default_rng(1)
    pos, head, est = _swarm(rng, 5, 5)
    heard = np.ones((5, 5, 5), dtype=bool)
    heard[:, :, 2] = False  # nobody hears UAV 3
    u = pol.decide(*full_view(pos, head, est), heard=heard)
    keep = [0, 1, 3, 4]
    u4 = pol.decide(*full_view(pos[:, keep], head[:, keep], est))
    np.testing.assert_array_equal(u[:, keep], u4)
    perm = [3, 0, 4, 1]
    u_perm = pol.decide(*full_view(pos[:, perm], head[:, perm], est))
    np.testing.assert_array_equal(u_perm, u4[:, [2, 0, 3, 1]])
    assert np.all(np.abs(wrap_pi(u - head)) <= SPEC.u_max + 1e-9)


def test_planner_flies_the_remaining_swarm_from_view_active(tiny_policy):
    pol, _ = tiny_policy
    rng = np.random.default_rng(2)
    pos, head, est = _swarm(rng, 3, 4)
    active = np.ones((3, 4), dtype=bool)
    active[:, 1] = False
    pl = DCAGPlanner(pol, safety=False)
    pl.reset(batch=3, n_uavs=4, context=CTX)
    view = SwarmView(
        pos, head, est, np.zeros((3, 2, 2)), 0, *full_view(pos, head, est), active=active
    )
    u = pl.plan(view, CTX, np.random.default_rng(0))
    assert np.all(u[:, 1] == head[:, 1])  # the lost UAV keeps its heading
    keep = [0, 2, 3]
    np.testing.assert_array_equal(
        u[:, keep], pol.decide(*full_view(pos[:, keep], head[:, keep], est))
    )


def test_crto_plans_only_the_active_uavs():
    from aoaswarm.planners.crto import CRTOPlanner, optimize_headings

    rng = np.random.default_rng(5)
    pos, head, est = _swarm(rng, 4, 3)
    active = np.ones((4, 3), dtype=bool)
    active[:2, 2] = False  # runs 0, 1 lost UAV 3; runs 2, 3 fly all
    pl = CRTOPlanner(solver="exhaustive")
    pl.reset(batch=4, n_uavs=3, context=CTX)
    view = SwarmView(pos, head, est, np.zeros((4, 2, 2)), 0, active=active)
    u = pl.plan(view, CTX, np.random.default_rng(0))
    sub = optimize_headings(pos[:2, :2], head[:2, :2], est[:2], CTX, solver="exhaustive")
    full = optimize_headings(pos[2:], head[2:], est[2:], CTX, solver="exhaustive")
    np.testing.assert_allclose(u[:2, :2], sub.headings)
    np.testing.assert_allclose(u[:2, 2], head[:2, 2])
    np.testing.assert_allclose(u[2:], full.headings)
    assert not np.allclose(full.headings[:, 2], head[2:, 2])  # a flying UAV 3 turns


@pytest.mark.skipif(bundled_set_path() is None, reason="no bundled size-independent model")
def test_bundled_set_model_flies_any_size_in_2_to_12():
    rng = np.random.default_rng(7)
    for m in (2, 4, 7, 12):
        pl = DCAGPlanner()
        pl.reset(batch=2, n_uavs=m, context=CTX)
        assert isinstance(pl.policy, SetPolicy)  # the default at every M
        pos, head, est = _swarm(rng, 2, m)
        view = SwarmView(pos, head, est, np.zeros((2, 2, 2)), 0, *full_view(pos, head, est))
        u = pl.plan(view, CTX, np.random.default_rng(0))
        assert u.shape == (2, m) and np.all(np.isfinite(u))
