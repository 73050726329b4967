"""EKF / PLKF log-scatter pseudo-measurement: moments, Jacobian, one update by hand, masks,
batched == looped, and NEES consistency where the variance carries the range."""

import numpy as np
import pytest
from scipy import stats

import aoaswarm as aw
from aoaswarm.estimators import EKF, PLKF, measure, nees
from aoaswarm.estimators.ekf import _log_chi2_moments

NOISE = aw.RangeDependentNoise()
N = 50


def test_log_chi2_moments_match_monte_carlo():
    """E log chi2_k and Var log chi2_k against 400000 draws: standard error of the mean
    sqrt(Var / T) ~ 3e-4 for k = 49, of the variance ~ Var sqrt(2 / T) (near-Gaussian);
    tolerance 4 standard errors."""
    k, T = N - 1, 400_000
    y = np.log(np.random.default_rng(0).chisquare(k, T))
    mean, var = _log_chi2_moments(k)
    assert abs(y.mean() - mean) <= 4 * np.sqrt(var / T)
    assert abs(y.var() - var) <= 4 * var * np.sqrt(2 / T) * 1.2  # 1.2: excess kurtosis margin
    assert var == pytest.approx(2 / k, rel=0.05)  # ~ 2/(N-1): 10 % range per sample set


def test_scatter_jacobian_matches_finite_differences():
    f = EKF()
    x = np.array([[3000.0, -2000.0], [800.0, 300.0]]).T  # (n, B); run 1 inside r0: H = 0
    s = np.array([[-6000.0, 1000.0], [0.0, 0.0]])
    log_s = np.log([0.5, 0.01])
    c, r_log = _log_chi2_moments(N - 1)
    h0, h1, _, R, ok = f._linearize_scatter(x, s, log_s, NOISE, c, r_log)
    eps = 1e-3
    for k, h in enumerate((h0, h1)):
        d = np.zeros_like(x)
        d[k] = eps
        fd = -(
            f._linearize_scatter(x + d, s, log_s, NOISE, c, r_log)[2]
            - f._linearize_scatter(x - d, s, log_s, NOISE, c, r_log)[2]
        ) / (2 * eps)  # nu = log S - h(x): dh/dx = -dnu/dx
        np.testing.assert_allclose(h, fd, rtol=1e-6, atol=1e-12)
    assert h0[1] == 0.0 and h1[1] == 0.0 and np.all(ok)
    np.testing.assert_allclose(R, r_log)


def test_one_scatter_update_by_hand():
    """A bearing update followed by the scalar log-scatter update, written out."""
    f = EKF()
    x0, P0 = np.array([4000.0, 1000.0]), np.diag([4e6, 1e6])
    s = np.array([[-5000.0, -2000.0]])
    z, S = np.array([[0.3]]), np.array([[0.2]])
    st = f.update(f.initialize(x0, P0), s, z, NOISE, samples=N)
    out = f.update(f.initialize(x0, P0), s, z, NOISE, samples=N, scatter=S)
    x, P = st.x[0], st.P[0]
    d = x - s[0]
    r = np.hypot(*d)
    c, R = _log_chi2_moments(N - 1)
    H = 2.0 / r * d / r  # d log(beta r^2) / dx
    nu = np.log(S[0, 0]) - (np.log(NOISE.variance(r)) + c)
    K = P @ H / (H @ P @ H + R)
    np.testing.assert_allclose(out.x[0], x + K * nu, rtol=1e-12)
    IKH = np.eye(2) - np.outer(K, H)
    np.testing.assert_allclose(out.P[0], IKH @ P @ IKH.T + R * np.outer(K, K), rtol=1e-10)


@pytest.mark.parametrize("cls", [EKF, PLKF])
def test_scatter_batched_equals_looped_and_masks(cls):
    rng = np.random.default_rng(3)
    f, B = cls(), 5
    x0 = rng.normal(size=(B, 2)) * 500.0
    P0 = np.diag([4e5, 3e5])
    S = rng.uniform(-6000, 6000, size=(B, 4, 2))
    z = rng.uniform(-np.pi, np.pi, size=(B, 4))
    q = rng.uniform(0.01, 1.0, size=(B, 4))
    mask = rng.random((B, 4)) > 0.3
    z[~mask], q[~mask] = np.nan, np.nan  # lost bearings (and scatters) may be NaN
    st = f.update(f.initialize(x0, P0), S, z, NOISE, samples=N, mask=mask, scatter=q)
    for b in range(B):
        one = f.update(
            f.initialize(x0[b], P0), S[b], z[b], NOISE, samples=N, mask=mask[b], scatter=q[b]
        )
        np.testing.assert_array_equal(st.x[b], one.x[0])
        np.testing.assert_array_equal(st.P[b], one.P[0])
        # masked sensors contribute neither bearing nor scatter
        k = mask[b]
        sub = f.update(f.initialize(x0[b], P0), S[b, k], z[b, k], NOISE, samples=N, scatter=q[b, k])
        np.testing.assert_allclose(one.x[0], sub.x[0], rtol=1e-12)
    with pytest.raises(ValueError, match="scatter"):
        f.update(f.initialize(x0, P0), S, z, NOISE, samples=N, mask=mask, scatter=-q)
    with pytest.raises(ValueError, match="samples"):
        f.update(f.initialize(x0, P0), S, z, NOISE, samples=1, mask=mask, scatter=q)


def _run_far(scatter: bool, runs: int, steps: int, seed: int, noise_filter=NOISE):
    """Three sensors on an 8 km arc 320 m apart, turning slowly: the bearing lines are
    nearly parallel and the range is poorly observed by bearings; exact prior draw of 500 m
    (with 1500 m the first bearing linearizations make any EKF overconfident, with or
    without the scatter: ANEES 19 without, 6.5 with it over 1000 runs)."""
    rng = np.random.default_rng(seed)
    xt = np.array([0.0, 0.0])
    P0 = np.diag([500.0**2, 500.0**2])
    f = EKF()
    st = f.initialize(xt + rng.multivariate_normal([0, 0], P0, size=runs), P0)
    out = []
    for k in range(steps):
        a = np.array([0.0, 0.04, 0.08]) + 0.004 * k
        S = 8000.0 * np.stack([np.cos(a), np.sin(a)], -1)
        m = measure(np.broadcast_to(S, (runs, 3, 2)), xt, NOISE, samples=N, rng=rng)
        q = m.scatter if scatter else None
        st = f.update(st, S, m.mean, noise_filter, samples=N, scatter=q)
        out.append(nees(st, xt).mean())
    return np.array(out), st, xt


def test_scatter_ekf_nees_is_consistent():
    """300 runs x 60 steps in a range-dominated geometry (the variance term is ~ the bearing
    information along the line of sight). After a 5-step transient the time average of the
    run-averaged NEES must lie in the two-sided 95 % interval chi2(2*300)/300 (the average
    of correlated chi2/300 variables has no larger spread, so the interval is conservative).
    The scatter makes the filter much tighter than the bearings alone (final mean squared
    error measured 16x smaller over seeds 1-3; asserted 4x), and a filter that assumes
    half the true variance is rejected."""
    runs, steps, skip = 300, 60, 5
    lo = stats.chi2.ppf(0.025, 2 * runs) / runs
    hi = stats.chi2.ppf(0.975, 2 * runs) / runs
    ne, st, xt = _run_far(True, runs, steps, seed=1)
    assert lo <= ne[skip:].mean() <= hi, (ne[skip:].mean(), lo, hi)
    _, st0, _ = _run_far(False, runs, steps, seed=1)
    mse = np.mean(np.sum((st.x - xt) ** 2, -1))
    mse0 = np.mean(np.sum((st0.x - xt) ** 2, -1))
    assert mse < 0.25 * mse0, (mse, mse0)
    ne_bad, _, _ = _run_far(True, runs, 30, seed=1, noise_filter=aw.RangeDependentNoise(a=0.005))
    assert ne_bad[skip:].mean() > hi
