"""Property test: any finite input gives finite estimates (covariances finite or inf), no
NaN and no RuntimeWarning (pytest turns aoaswarm RuntimeWarnings into errors)."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

import aoaswarm as aw
from aoaswarm.estimators import EKF, PLKF, bc_ple, initial_estimate, ml, ple, wiv

NOISE = aw.RangeDependentNoise()
coords = st.floats(-2e4, 2e4, allow_nan=False, width=64)
angles = st.floats(-10.0, 10.0, allow_nan=False, width=64)


@st.composite
def problems(draw):
    m = draw(st.integers(1, 6))
    s = draw(arrays(np.float64, (m, 2), elements=coords))
    if draw(st.booleans()):  # duplicated / coincident sensors
        s[-1] = s[0]
    z = draw(arrays(np.float64, (m,), elements=angles))
    sc = draw(arrays(np.float64, (m,), elements=st.floats(0.0, 50.0, width=64)))
    return s, z, sc


def _check(res):
    assert np.all(np.isfinite(res.x))
    assert not np.any(np.isnan(res.cov))
    assert res.status.shape == res.x.shape[:-1]


@settings(max_examples=50, deadline=None)
@given(problems())
def test_batch_estimators_never_nan(p):
    s, z, sc = p
    _check(ple(s, z))
    _check(ple(s, z, noise=NOISE, samples=50))
    _check(bc_ple(s, z, noise=NOISE, samples=50))
    if s.shape[0] >= 3:
        _check(bc_ple(s, z))
    _check(wiv(s, z, noise=NOISE, samples=50))
    _check(ml(s, z, noise=NOISE, samples=50, max_iter=30))
    _check(ml(s, z, noise=NOISE, samples=50, model="full", scatter=sc, max_iter=30))


@settings(max_examples=50, deadline=None)
@given(problems(), arrays(np.float64, (2,), elements=coords))
def test_filters_and_initialization_never_nan(p, x0):
    s, z, sc = p
    xi, Pi = initial_estimate(s, z, NOISE, samples=50, scatter=sc)
    assert np.all(np.isfinite(xi)) and np.all(np.isfinite(Pi))
    assert np.all(np.linalg.eigvalsh(Pi) > 0)
    for f in (EKF(), PLKF()):
        st_ = f.update(f.initialize(x0, np.eye(2) * 1e6), s, z, NOISE, samples=50)
        st_ = f.update(f.initialize(s[0], np.eye(2) * 1e6), s, z, NOISE, samples=50)
        assert np.all(np.isfinite(st_.x)) and np.all(np.isfinite(st_.P))
