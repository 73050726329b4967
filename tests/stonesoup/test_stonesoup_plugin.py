"""aoaswarm.stonesoup.RangeDependentBearing: analytic Jacobian == finite differences, the
range-dependent covariance. (Stone Soup's EKF with it == ours on a 200-step track:
tests/estimators/test_stonesoup_ekf.py.)"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("stonesoup")

from stonesoup.types.angle import Bearing
from stonesoup.types.array import StateVector
from stonesoup.types.state import State

import aoaswarm as aw
from aoaswarm.stonesoup import RangeDependentBearing

NOISE = aw.RangeDependentNoise()
N = 50


def _model(sensor, ndim=2, mapping=(0, 1), **kw):
    return RangeDependentBearing(
        ndim_state=ndim,
        mapping=mapping,
        translation_offset=StateVector(sensor),
        noise=NOISE,
        samples=N,
        **kw,
    )


@pytest.mark.parametrize(
    "x, sensor, ndim, mapping",
    [
        ([5300.0, 6200.0], [1000.0, 2500.0], 2, (0, 1)),
        ([300.0, 1.0, -200.0, -2.0], [-4000.0, 1500.0], 4, (0, 2)),  # Stone Soup's CV order
        ([-9600.0, -5000.0], [0.0, 0.0], 2, (0, 1)),
        ([12.0, -7.5], [10.0, -11.0], 2, (0, 1)),  # 3.8 m away: large derivatives
    ],
)
def test_jacobian_equals_finite_differences(x, sensor, ndim, mapping):
    model = _model(sensor, ndim, mapping, rotation_offset=StateVector([0.0, 0.0, 0.4]))
    x = np.asarray(x, dtype=np.float64)
    H = model.jacobian(State(StateVector(x)))
    assert H.shape == (1, ndim)
    r = np.hypot(*(x[list(mapping)] - sensor))
    fd = np.zeros(ndim)
    for k in range(ndim):
        h = 1e-5 * max(r, 1.0)  # truncation ~ h^2 / r^3, rounding ~ 1e-16 / h: both << 1e-7 |H|
        e = np.zeros(ndim)
        e[k] = h
        up = float(np.ravel(model.function(State(StateVector(x + e))))[0])
        dn = float(np.ravel(model.function(State(StateVector(x - e))))[0])
        fd[k] = (Bearing(up - dn)) / (2 * h)
    np.testing.assert_allclose(H[0], fd, rtol=0, atol=1e-7 * np.abs(H).max())
    # analytic: 1/r along the perpendicular of the line of sight, 0 on velocities
    assert np.isclose(np.linalg.norm(H), 1.0 / r, rtol=1e-12)


def test_covariance_is_range_dependent_and_needs_the_state():
    model = _model([0.0, 0.0])
    for r in (500.0, 1000.0, 4000.0):
        R = model.covar(noise_state=State(StateVector([0.0, r])))
        assert R.shape == (1, 1) and R[0, 0] == pytest.approx(NOISE.variance(r) / N, rel=1e-15)
    with pytest.raises(ValueError, match="noise_state"):
        model.covar()
    with pytest.raises(ValueError, match="rotation_offset"):
        _model([0.0, 0.0], rotation_offset=StateVector([0.1, 0.0, 0.0]))
    with pytest.raises(ValueError, match="samples"):
        RangeDependentBearing(ndim_state=2, mapping=(0, 1), samples=0)
