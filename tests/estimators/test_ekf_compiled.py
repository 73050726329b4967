"""The EKF's compiled scalar updates (``estimators._ekf_kernel``) equal the numpy reference
bit for bit: states, covariances, NIS and flags, on seeded random inputs."""

import numpy as np
import pytest

from aoaswarm.core.noise import ConstantNoise, RangeDependentNoise
from aoaswarm.estimators import EKF, PLKF

NOISE = RangeDependentNoise(a=0.01, snr0=10.0, r0=1000.0)


def _case(rng, B, M, motion, far):
    n = 2 if motion == "static" else 4
    s = rng.normal(0.0, 3000.0 if far else 800.0, (B, M, 2))
    x = rng.normal(0.0, 2000.0, (B, n))
    A = rng.normal(0.0, 300.0, (B, n, n))
    P = A @ np.swapaxes(A, 1, 2) + 10.0 * np.eye(n)
    z = rng.uniform(-np.pi, np.pi, (B, M))
    q = rng.uniform(1e-6, 1e-2, (B, M))
    return s, x, P, z, q


def _equal(a, b):
    assert np.array_equal(a.x, b.x)
    assert np.array_equal(a.P, b.P)
    assert np.array_equal(a.nis, b.nis, equal_nan=True)
    assert np.array_equal(a.flags, b.flags)


@pytest.mark.parametrize("motion", ["static", "cv"])
@pytest.mark.parametrize("B", [1, 7, 1000])
@pytest.mark.parametrize("far", [True, False])
def test_compiled_update_equals_numpy(motion, B, far):
    rng = np.random.default_rng([B, far, len(motion)])
    M = 3
    s, x, P, z, q = _case(rng, B, M, motion, far)
    mask = rng.random((B, M)) > 0.2
    z = np.where(mask, z, np.nan)  # NaN is allowed where masked
    q[rng.random((B, M)) < 0.1] = 0.0  # zero scatter: skipped
    # estimates on a sensor (FLAG_ON_SENSOR) and within r0 of one (the noise floor)
    x[: B // 3, :2] = s[: B // 3, 0]
    x[B // 3 : B // 2, :2] = s[B // 3 : B // 2, 1] + 300.0
    x_in, P_in = x.copy(), P.copy()
    for kw in ({}, {"mask": mask}, {"mask": mask, "scatter": q}, {"scatter": q}):
        if "mask" not in kw:
            z_k = np.where(np.isnan(z), 0.3, z)
        else:
            z_k = z
        out = []
        for impl in ("numpy", "compiled"):
            f = EKF(motion, process_noise=0.5, impl=impl)
            st = f.predict(f.initialize(x, P), 1.0)
            out.append(f.update(st, s, z_k, NOISE, samples=50, **kw))
        _equal(*out)
        assert np.array_equal(x, x_in) and np.array_equal(P, P_in)  # inputs untouched
    if B >= 7 and motion == "static":  # (cv: the prediction moves off the sensor)
        assert np.any(out[1].flags & 1)  # the on-sensor branch ran


def test_compiled_update_broadcast_sensors_and_sequence():
    """Sensors (M, 2) shared by every run, 50 updates in a row from a wide prior."""
    s = np.array([(-9600.0, -5000.0), (-10000.0, -5000.0), (-10000.0, -5400.0)])
    phi = np.arctan2(-s[:, 1], -s[:, 0])
    states = []
    for impl in ("numpy", "compiled"):
        g = np.random.default_rng(5)
        f = EKF(impl=impl)
        st = f.initialize(np.array([-2000.0, 1500.0]), np.eye(2) * 4e6)
        for _ in range(50):
            z = phi + g.normal(0.0, 0.004, 3)
            st = f.update(st, s, z, NOISE, samples=50, scatter=g.uniform(1e-5, 1e-3, 3))
        states.append(st)
    _equal(*states)


def test_other_filters_and_noise_take_the_numpy_path(monkeypatch):
    """The kernels apply to the one-linearization EKF with the paper's noise only."""
    from aoaswarm.estimators import _ekf_kernel

    def boom(*a, **k):
        raise AssertionError("compiled kernel used")

    monkeypatch.setattr(_ekf_kernel, "bearing_post", boom)
    s = np.array([(-9600.0, -5000.0), (-10000.0, -5000.0)])
    z = np.array([0.5, 0.52])
    for f, noise in (
        (EKF(impl="numpy"), NOISE),
        (EKF(iterations=2), NOISE),
        (PLKF(), NOISE),
        (EKF(), ConstantNoise(sigma=0.01)),
    ):
        st = f.initialize(np.zeros(2), np.eye(2) * 1e6)
        f.update(st, s, z, noise, samples=50)
    with pytest.raises(AssertionError, match="compiled"):
        EKF().update(EKF().initialize(np.zeros(2), np.eye(2) * 1e6), s, z, NOISE, samples=50)


def test_impl_is_checked():
    with pytest.raises(ValueError, match="impl"):
        EKF(impl="fast")


def test_update_input_checks_only_look_at_masked_in_entries():
    f = EKF()
    st = f.initialize(np.zeros(2), np.eye(2) * 1e6)
    s = np.array([(-9600.0, -5000.0), (-10000.0, -5000.0)])
    m = np.array([[True, False]])
    ok = f.update(st, s, [[0.5, np.nan]], NOISE, samples=50, mask=m, scatter=[[1e-3, -1.0]])
    assert np.all(np.isfinite(ok.x))
    with pytest.raises(ValueError, match="bearings"):
        f.update(st, s, [[np.nan, 0.5]], NOISE, samples=50, mask=m)
    for bad in (-1e-3, np.nan, np.inf):
        with pytest.raises(ValueError, match="scatter"):
            f.update(st, s, [[0.5, 0.5]], NOISE, samples=50, mask=m, scatter=[[bad, 1e-3]])
