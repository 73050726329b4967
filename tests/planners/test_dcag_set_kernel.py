"""Compiled size-independent decision (planners.dcag._set_kernel + _kernels.decide) == numpy."""

from __future__ import annotations

import numpy as np
import pytest

from aoaswarm.learning.dataset import default_context
from aoaswarm.planners.dcag import safety_filter
from aoaswarm.planners.dcag._set_kernel import set_features_into
from aoaswarm.planners.dcag.features import check_view, full_view
from aoaswarm.planners.dcag.filter import safety_params
from aoaswarm.planners.dcag.setpolicy import (
    N_NEIGHBOUR,
    N_OWN,
    SetPolicy,
    bundled_set_path,
    set_features,
)

CTX = default_context()
pytestmark = pytest.mark.skipif(bundled_set_path() is None, reason="no bundled set model")


def _views(rng, b, m):
    """Noisy local views around a paper-like swarm, some runs close to R_l and c_l."""
    pos = rng.uniform(-3000.0, 3000.0, (b, m, 2)) + np.array([-4000.0, 0.0])
    pos[: b // 4] *= 0.3
    head = rng.uniform(-np.pi, np.pi, (b, m))
    est = rng.normal(0.0, 300.0, (b, 2))
    lp, lh, le = (np.array(a) for a in full_view(pos, head, est))
    eye = np.eye(m, dtype=bool)[None, :, :, None]
    lp = lp + np.where(eye, 0.0, rng.normal(0.0, 50.0, lp.shape))
    lh = lh + np.where(eye[..., 0], 0.0, rng.normal(0.0, 0.05, lh.shape))
    le = le + rng.normal(0.0, 100.0, le.shape)
    heard = rng.random((b, m, m)) > 0.2
    return check_view(lp, lh, le), heard


@pytest.mark.parametrize("m", [2, 3, 5, 8])
def test_compiled_set_features_equal_numpy(m):
    pol = SetPolicy.load(bundled_set_path())
    (lp, lh, le), heard = _views(np.random.default_rng(m), 2000, m)
    ref = set_features(pol.spec, lp, lh, le, heard, dtype=np.float32)
    out = (
        np.empty((2000, m, N_OWN), np.float32),
        np.empty((2000, m, m - 1, N_NEIGHBOUR), np.float32),
        np.empty((2000, m, m - 1), np.float32),
    )
    set_features_into(lp, lh, le, heard, True, pol._kprm, *out)
    for r, o in zip(ref, out, strict=True):
        ulps = np.abs(o.view(np.int32).astype(np.int64) - r.view(np.int32).astype(np.int64))
        assert ulps.max() <= 1  # 1-2 ulp float64 differences crossing a float32 rounding
        assert np.mean(ulps > 0) < 1e-4


@pytest.mark.parametrize("m", [2, 3, 5, 8])
def test_compiled_set_decisions_equal_numpy_batched_and_looped(m):
    pol = SetPolicy.load(bundled_set_path())
    (lp, lh, le), heard = _views(np.random.default_rng(10 + m), 400, m)
    sprm = safety_params(CTX)
    for h in (None, heard):
        ref = safety_filter(pol.decide_checked(lp, lh, le, h), lp, lh, le, CTX)
        fast = pol.decide_fast(lp, lh, le, h, sprm)
        np.testing.assert_array_equal(fast, ref)
        bare = pol.decide_fast(lp, lh, le, h, None)
        np.testing.assert_array_equal(bare, pol.decide_checked(lp, lh, le, h))
        assert np.mean(np.abs(bare - fast) > 1e-9) > 0.01  # the filter acted on some agents
        for b in range(0, 400, 37):
            one = pol.decide_fast(lp[b : b + 1], lh[b : b + 1], le[b : b + 1],
                                  None if h is None else h[b : b + 1], sprm)  # fmt: skip
            np.testing.assert_array_equal(one[0], fast[b])
