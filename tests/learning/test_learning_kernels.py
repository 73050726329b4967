"""The compiled DCAG kernels agree with the numpy reference (features, decisions, filter)."""

import math
import threading
from dataclasses import replace

import numpy as np
import pytest

from aoaswarm.core.angles import wrap_2pi, wrap_pi
from aoaswarm.learning.base import MLPWeights, PolicySpec
from aoaswarm.learning.dataset import default_context
from aoaswarm.learning.export import build_metadata, save_policy
from aoaswarm.planners.base import SwarmView
from aoaswarm.planners.dcag import DCAGPlanner, safety_filter, safety_params
from aoaswarm.planners.dcag import _kernels as K
from aoaswarm.planners.dcag.features import check_view, encode_checked, full_view
from aoaswarm.planners.dcag.policy import DCAGPolicy, bundled_policy

CTX = default_context()
#: a comms band that binds (the default c_high is far beyond the formations below)
CTX_BAND = replace(CTX, constraints=replace(CTX.constraints, c_high=6000.0))
HEADS = (("improved", "classes"), ("improved", "sincos"), ("paper", "dual"))


def _views(rng, b, m, kind):
    """Per-agent-different local views: ``wide`` spread-out swarms, ``tight`` formations
    near R_l (the safety filter acts), ``big`` headings far outside (-pi, pi]."""
    if kind == "tight":
        pos = rng.uniform(900.0, 1400.0, (b, 1, 1)) * np.array([1.0, 0.0])
        pos = pos + rng.normal(0.0, 200.0, (b, m, 2))
        est, jitter, est_jitter = np.zeros((b, 2)), 30.0, 50.0
    else:
        pos = rng.uniform(-9000.0, 9000.0, (b, m, 2))
        est, jitter, est_jitter = rng.normal(0.0, 300.0, (b, 2)), 300.0, 200.0
    head = rng.uniform(-np.pi, np.pi, (b, m))
    if kind == "big":
        head = head + rng.choice([0.0, 2e5, -1e6, 1e7], (b, m))
    lp, lh, le = (np.array(a) for a in full_view(pos, head, est))
    eye = np.eye(m, dtype=bool)[None, :, :, None]
    lp = lp + np.where(eye, 0.0, rng.normal(0.0, jitter, lp.shape))
    lh = lh + np.where(eye[..., 0], 0.0, rng.normal(0.0, 0.2, lh.shape))
    le = le + rng.normal(0.0, est_jitter, le.shape)
    return check_view(lp, lh, le)


@pytest.fixture(scope="module")
def policies(tmp_path_factory):
    """Untrained nets of every mode/head for M = 2..8, and the bundled M = 2, 3 models."""
    tmp = tmp_path_factory.mktemp("kernels")
    out = {}
    for m in range(2, 9):
        pols = []
        for mode, head in HEADS:
            spec = PolicySpec.from_context(m, CTX, mode=mode, head=head)
            w = MLPWeights.init(spec, np.random.default_rng(m))
            path = save_policy(tmp / f"m{m}_{head}.onnx", w, spec, build_metadata(spec))
            pols.append(DCAGPolicy.load(path))
        if m <= 3:
            pols += [bundled_policy(m), bundled_policy(m, kind="paper")]
        out[m] = pols
    return out


def _kernel_features(pol, lp, lh, le):
    f, cs = (np.array(a) for a in pol._scratch(lp.shape[0]))
    if pol.spec.mode == "improved":
        K.encode_improved(lp, lh, le, pol._prm, f, cs)
    else:
        K.encode_paper(lp, le, pol._prm, f)
    return f


@pytest.mark.parametrize("m", range(2, 9))
def test_features_equal_the_reference(policies, m):
    rng = np.random.default_rng(100 + m)
    n = same = 0
    for pol in policies[m]:
        for b in (1, 7, 300):
            for kind in ("wide", "tight", "big"):
                lp, lh, le = _views(rng, b, m, kind)
                want = encode_checked(pol.spec, lp, lh, le, dtype=np.float32)
                got = _kernel_features(pol, lp, lh, le)
                assert got.dtype == np.float32 and got.shape == want.shape
                # float64 values within 1-2 ulp: the float32 features at most 1 ulp apart ...
                np.testing.assert_array_max_ulp(got, want, maxulp=1)
                n, same = n + got.size, same + int(np.sum(got == want))
    assert same >= n - max(1, n // 10**5)  # ... and almost always equal (here: all)


@pytest.mark.parametrize("m", range(2, 9))
def test_decisions_equal_the_reference(policies, m):
    """Thousands of decisions per M: every head, with and without the filter, B = 1/7/300."""
    rng = np.random.default_rng(200 + m)
    acted = 0
    for pol in policies[m]:
        for b in (1, 7, 300):
            for kind, ctx in (("wide", CTX), ("tight", CTX_BAND), ("big", CTX_BAND)):
                lp, lh, le = _views(rng, b, m, kind)
                info = np.zeros((b, 2, 2))
                view = SwarmView(lp[:, 0], lh[:, 0, 0], le[:, 0], info, 0, lp, lh, le)
                for safety in (False, True):
                    got, want = (
                        _planner(pol, ctx, safety, impl).plan(view, ctx, None)
                        for impl in ("numba", "numpy")
                    )
                    if pol.spec.head == "classes":
                        np.testing.assert_array_equal(got, want)
                    else:  # math.atan2 vs numpy's arctan2: 1 ulp, then 1 ulp of u(k) + turn
                        cur = np.abs(lh.reshape(b, m * m)[:, :: m + 1])
                        tol = 1e-12 + 2.0 * np.spacing(cur)
                        assert np.all(np.abs(wrap_pi(got - want)) <= tol)
                    if safety:
                        acted += int(np.sum(want != pol.decide(lp, lh, le, impl="numpy")))
    assert acted > 100  # the filter changed many decisions


def _planner(pol, ctx, safety, impl):
    pl = DCAGPlanner(pol, safety=safety, check=False, impl=impl)
    pl.reset(batch=1, n_uavs=pol.n_uavs, context=ctx)
    return pl


def test_filter_in_the_kernel_equals_safety_filter_on_the_same_proposals():
    """The kernel filters exactly the proposals the reference filter is given."""
    from _learning_ref import safety_loop

    rng = np.random.default_rng(4)
    for m in (2, 3, 5, 8):
        pol = DCAGPolicy.load(_untrained(m, rng))
        lp, lh, le = _views(rng, 200, m, "tight")
        u = pol.decide(lp, lh, le, impl="numpy")
        got = pol.decide_fast(lp, lh, le, safety_params(CTX_BAND))
        want = safety_filter(u, lp, lh, le, CTX_BAND)
        np.testing.assert_array_equal(got, want)
        k = slice(0, 25)  # the loop reference is slow
        loop = safety_loop(u[k], lp[k], lh[k], le[k], CTX_BAND)
        np.testing.assert_allclose(got[k], loop, atol=1e-12)
        assert np.mean(got != u) > 0.1


def _untrained(m, rng, tmp=None):
    import tempfile
    from pathlib import Path

    spec = PolicySpec.from_context(m, CTX)
    w = MLPWeights.init(spec, rng)
    d = Path(tempfile.mkdtemp()) if tmp is None else tmp
    return save_policy(d / f"m{m}.onnx", w, spec, build_metadata(spec))


@pytest.mark.parametrize("kind", ["improved", "paper"])
def test_nan_inf_and_an_estimate_on_a_uav_give_what_the_reference_gives(kind):
    rng = np.random.default_rng(5)
    for m in (2, 3):
        fast, ref = (DCAGPlanner(kind, impl=impl) for impl in ("numba", "numpy"))
        for pl in (fast, ref):
            pl.reset(batch=1, n_uavs=m, context=CTX)
        for field in range(3):
            for value in (np.nan, np.inf, -np.inf):
                pos = rng.uniform(-5000.0, 5000.0, (4, m, 2))
                head, est = rng.uniform(-3, 3, (4, m)), rng.normal(0, 100, (4, 2))
                lp, lh, le = (np.array(a) for a in full_view(pos, head, est))
                [lp, lh, le][field][1, 0] = value
                lp[2, 0, 0] = le[2, 0]  # agent 0's estimate exactly on itself
                v = SwarmView(pos, lh[:, 0, 0], le[:, 0], np.zeros((4, 2, 2)), 0, lp, lh, le)
                with np.errstate(all="ignore"):
                    got, want = fast.plan(v, CTX, None), ref.plan(v, CTX, None)
                np.testing.assert_array_equal(got, want)


def test_scratch_buffers_are_per_thread():
    rng = np.random.default_rng(6)
    pol = bundled_policy(3)
    views = [_views(rng, b, 3, "tight") for b in (5, 40, 5, 40, 17)]
    want = [pol.decide_fast(*v, safety_params(CTX_BAND)) for v in views]
    got = {}

    def work(i):
        for _ in range(30):
            got[i] = [pol.decide_fast(*v, safety_params(CTX_BAND)) for v in views]

    threads = [threading.Thread(target=work, args=(i,)) for i in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for i in range(3):
        for g, w in zip(got[i], want, strict=True):
            np.testing.assert_array_equal(g, w)


def test_impl_option():
    assert DCAGPlanner(impl=" NumPy ").impl == "numpy" and DCAGPlanner().impl == "numba"
    with pytest.raises(ValueError, match="impl"):
        DCAGPlanner(impl="fortran")
    with pytest.raises(ValueError, match="impl"):
        bundled_policy(2).decide(*_views(np.random.default_rng(0), 1, 2, "wide"), impl="c")


# -- the scalar math ---------------------------------------------------------------------
def _ulps(got, want):
    got, want = np.asarray(got), np.asarray(want)
    return np.abs(got - want) / np.spacing(np.maximum(np.abs(want), 1e-300))


def test_sincos_atan2_exp_norm_within_a_few_ulp_of_libm():
    rng = np.random.default_rng(7)
    x = np.concatenate([rng.uniform(-4, 4, 500), rng.uniform(-4e5, 4e5, 200), [0.0, -0.0]])
    x = np.concatenate([x, np.pi * np.arange(-8, 9) / 4, [1e6, -3e7, 1e300]])
    sc = np.array([K.sincos(v) for v in x])
    assert _ulps(sc[:, 0], np.sin(x)).max() <= 1 and _ulps(sc[:, 1], np.cos(x)).max() <= 1
    for v in (np.inf, -np.inf, np.nan):
        assert all(math.isnan(t) for t in K.sincos(v))
    c, s = np.empty(x.size), np.empty(x.size)
    K.cis_into(x, c, s)
    np.testing.assert_array_equal(c, sc[:, 1])
    np.testing.assert_array_equal(s, sc[:, 0])

    y, z = rng.normal(size=(2, 600)) * rng.choice([1e-3, 1.0, 1e4], (2, 600))
    at = np.array([K.atan2(a, b) for a, b in zip(y, z, strict=True)])
    assert _ulps(at, [math.atan2(a, b) for a, b in zip(y, z, strict=True)]).max() <= 2
    for a, b in [(0.0, -1.0), (-0.0, -1.0), (1.0, 0.0), (0.0, 0.0), (np.inf, 1.0), (1.0, -np.inf)]:
        assert K.atan2(a, b) == math.atan2(a, b)
    assert math.isnan(K.atan2(np.nan, 1.0))

    e = -np.concatenate([rng.uniform(0, 50, 500), [0.0, 1e-300, 700.0, 707.9]])
    assert _ulps([K.exp_neg(v) for v in e], np.exp(e)).max() <= 2
    assert K.exp_neg(-708.5) == 0.0 and K.exp_neg(-np.inf) == 0.0
    assert math.isnan(K.exp_neg(np.nan))

    pts = [(3.0, 4.0), (1e-200, 1e-200), (1e200, -1e200), (0.0, 0.0), (-2.5, 1e-3)]
    for a, b in pts + list(zip(y, z, strict=True)):
        assert _ulps(K.norm(a, b), math.hypot(a, b)) <= 1


def test_wraps_are_the_reference_bit_for_bit():
    rng = np.random.default_rng(8)
    x = np.concatenate([rng.uniform(-20, 20, 400), rng.uniform(-1e7, 1e7, 100)])
    x = np.concatenate([x, [0.0, -0.0, -1e-300, -1e-17, 1e-17, np.pi, -np.pi, 2 * np.pi]])
    x = np.concatenate([x, [-2 * np.pi, 3 * np.pi, -3 * np.pi, np.nextafter(np.pi, 4)]])
    np.testing.assert_array_equal([K.wrap_pi(v) for v in x], wrap_pi(x))
    np.testing.assert_array_equal([K.wrap_2pi(v) for v in x], wrap_2pi(x))
    assert math.isnan(K.wrap_pi(np.nan)) and math.isnan(K.wrap_2pi(np.inf))
