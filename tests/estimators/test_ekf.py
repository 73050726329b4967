"""EKF / PLKF: NEES consistency, batched == looped, masks, estimate on a sensor, Joseph
form, motion models, initialization."""

import numpy as np
import pytest
from scipy import stats

import aoaswarm as aw
from aoaswarm.estimators import (
    EKF,
    FLAG_NOT_PD,
    FLAG_ON_SENSOR,
    PLKF,
    FilterState,
    initial_estimate,
    measure,
    nees,
)

NOISE = aw.RangeDependentNoise()
N = 50
ANG0 = np.array([0.0, 2.1, 4.2])


def _sensors(k, center=(0.0, 0.0), radius=4000.0):
    a = ANG0 + 0.02 * k
    return np.asarray(center) + radius * np.stack([np.cos(a), np.sin(a)], -1)


def _anees_interval(n, runs, level=0.95):
    """Two-sided interval of the run-averaged NEES of a consistent filter: chi2(n runs)/runs."""
    a = (1 - level) / 2
    return stats.chi2.ppf(a, n * runs) / runs, stats.chi2.ppf(1 - a, n * runs) / runs


def _run_static(filt, noise_filter, runs, steps, seed, prior_std=200.0):
    rng = np.random.default_rng(seed)
    xt = np.array([300.0, -200.0])
    P0 = np.diag([prior_std**2, prior_std**2])
    st = filt.initialize(xt + rng.multivariate_normal([0, 0], P0, size=runs), P0)
    out = []
    for k in range(steps):
        S = _sensors(k)
        z = measure(np.broadcast_to(S, (runs, 3, 2)), xt, NOISE, samples=N, rng=rng).mean
        st = filt.update(filt.predict(st, 1.0), S, z, noise_filter, samples=N)
        out.append(nees(st, xt).mean())
    return np.array(out), st, xt


@pytest.mark.slow
def test_ekf_static_nees_is_consistent():
    """500 runs x 200 steps, exact prior draw (200 m at 4 km range; a 500 m prior makes the
    first linearizations overconfident, ANEES ~2.3 for some 50 steps, as is well known for
    the bearing-only EKF). After a 10-step transient the time average of
    the run-averaged NEES must lie in the two-sided 95 % interval of chi2(2*500)/500. Each
    step's ANEES has that distribution if the filter is consistent; a time average of such
    (positively correlated) variables has no larger spread, so the interval is conservative.
    Also >= 80 % of the individual steps inside it (correlated steps: a loose check).
    Negative control: a filter that assumes half the true variance is rejected."""
    runs, steps, skip = 500, 200, 10
    lo, hi = _anees_interval(2, runs)
    ne, st, _ = _run_static(EKF(), NOISE, runs, steps, seed=1)
    assert np.all(np.isfinite(st.x)) and np.all(np.isfinite(st.P))
    assert lo <= ne[skip:].mean() <= hi, (ne[skip:].mean(), lo, hi)
    assert np.mean((ne[skip:] >= lo) & (ne[skip:] <= hi)) >= 0.8
    overconfident = aw.RangeDependentNoise(a=0.005)
    ne_bad, _, _ = _run_static(EKF(), overconfident, runs, 60, seed=1)
    assert ne_bad[skip:].mean() > hi


@pytest.mark.slow
def test_ekf_cv_nees_is_consistent():
    """Constant-velocity emitter (5, -3) m/s with white-noise acceleration q = 0.01 m^2/s^3 in
    truth and filter; 500 runs x 200 steps; same criterion as the static case, n = 4."""
    runs, steps, skip, q = 500, 200, 10, 0.01
    rng = np.random.default_rng(2)
    f = EKF("cv", process_noise=q)
    P0 = np.diag([200.0**2, 200.0**2, 5.0**2, 5.0**2])
    truth = np.tile([0.0, 0.0, 5.0, -3.0], (runs, 1))
    st = f.initialize(truth + rng.multivariate_normal(np.zeros(4), P0, size=runs), P0)
    Q = np.zeros((4, 4))
    Q[:2, :2] = np.eye(2) / 3 * q
    Q[2:, 2:] = np.eye(2) * q
    Q[:2, 2:] = Q[2:, :2] = np.eye(2) / 2 * q
    F = np.eye(4)
    F[0, 2] = F[1, 3] = 1.0
    ne = []
    for k in range(steps):
        truth = truth @ F.T + rng.multivariate_normal(np.zeros(4), Q, size=runs)
        S = _sensors(k, radius=5000.0)
        z = measure(np.broadcast_to(S, (runs, 3, 2)), truth[:, :2], NOISE, samples=N, rng=rng).mean
        st = f.update(f.predict(st, 1.0), S, z, NOISE, samples=N)
        ne.append(nees(st, truth).mean())
    ne = np.array(ne)
    lo, hi = _anees_interval(4, runs)
    assert lo <= ne[skip:].mean() <= hi, (ne[skip:].mean(), lo, hi)
    assert np.mean((ne[skip:] >= lo) & (ne[skip:] <= hi)) >= 0.8


@pytest.mark.parametrize("cls", [EKF, PLKF])
@pytest.mark.parametrize("motion", ["static", "cv"])
def test_batched_equals_looped(cls, motion):
    rng = np.random.default_rng(3)
    f = cls(motion, process_noise=0.1)
    n, B = f.dim, 5
    x0 = rng.normal(size=(B, n)) * np.r_[500.0, 500.0, 3.0, 3.0][:n]
    P0 = np.diag(np.r_[4e5, 3e5, 25.0, 25.0][:n])
    S = rng.uniform(-6000, 6000, size=(B, 4, 2))
    z = rng.uniform(-np.pi, np.pi, size=(B, 4))
    mask = rng.random((B, 4)) > 0.3
    z[~mask] = np.nan  # lost bearings may be NaN
    st = f.update(f.predict(f.initialize(x0, P0), 1.0), S, z, NOISE, samples=N, mask=mask)
    for b in range(B):
        one = f.update(
            f.predict(f.initialize(x0[b], P0), 1.0), S[b], z[b], NOISE, samples=N, mask=mask[b]
        )
        np.testing.assert_allclose(st.x[b], one.x[0], rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(st.P[b], one.P[0], rtol=1e-12, atol=1e-9)


def test_masked_bearings_are_skipped():
    f = EKF()
    st = f.initialize([[100.0, 200.0]], np.eye(2) * 1e5)
    S = np.array([[-3000.0, 0.0], [0.0, -3000.0]])
    out = f.update(st, S, [[np.nan, 1.0]], NOISE, samples=N, mask=[[False, False]])
    np.testing.assert_array_equal(out.x, st.x)
    np.testing.assert_array_equal(out.P, st.P)
    # one of two masked: equals an update with that sensor alone
    a = f.update(st, S, [[0.1, 1.0]], NOISE, samples=N, mask=[[False, True]])
    b = f.update(st, S[1:], [[1.0]], NOISE, samples=N)
    np.testing.assert_allclose(a.x, b.x)
    with pytest.raises(ValueError, match="bearings"):
        f.update(st, S, [[np.nan, 1.0]], NOISE, samples=N)


@pytest.mark.parametrize("cls", [EKF, PLKF])
def test_estimate_on_a_sensor_is_flagged_not_nan(cls):
    f = cls()
    S = np.array([[0.0, 0.0], [-3000.0, 100.0], [2500.0, -2000.0]])
    st = f.initialize([[0.0, 0.0], [500.0, 600.0]], np.eye(2) * 1e6)  # run 0 sits on sensor 0
    z = aw.angles.bearing(S, [400.0, 700.0])
    out = f.update(st, S, z, NOISE, samples=N)
    assert np.all(np.isfinite(out.x)) and np.all(np.isfinite(out.P))
    assert np.all(np.linalg.eigvalsh(out.P) > 0)
    if cls is EKF:
        assert out.flags[0] & FLAG_ON_SENSOR and out.flags[1] == 0
        # the other two sensors still updated run 0
        assert not np.allclose(out.x[0], st.x[0])
    # flags accumulate over updates and survive predict
    assert np.array_equal(f.predict(out, 1.0).flags, out.flags)


def test_joseph_form_keeps_covariance_spd():
    """Large prior (10 km), very precise bearings (1e-4 rad): P spans 11 orders of magnitude
    over 100 steps of 3 updates and stays symmetric positive definite, never flagged."""
    f = EKF()
    rng = np.random.default_rng(4)
    xt = np.array([300.0, -200.0])
    st = f.initialize(xt + rng.normal(size=(50, 2)) * 1e3, np.eye(2) * 1e8)
    precise = aw.ConstantNoise(1e-4)
    for k in range(100):
        S = _sensors(k)
        st = f.update(st, S, aw.angles.bearing(S, xt), precise, samples=N)
        np.testing.assert_array_equal(st.P, np.swapaxes(st.P, -1, -2))
        assert np.all(np.linalg.eigvalsh(st.P) > 0)
    assert np.all(st.flags == 0)
    assert np.max(np.linalg.eigvalsh(st.P)) < 1e-3


def test_loss_of_positive_definiteness_is_flagged():
    """Beyond float64 (1e10 m^2 prior, 1e-7 rad bearings) rounding can break P; that is
    reported in ``flags``, not hidden."""
    f = EKF()
    rng = np.random.default_rng(4)
    st = f.initialize(rng.normal(size=(50, 2)) * 1e4, np.eye(2) * 1e10)
    for k in range(100):
        S = _sensors(k)
        st = f.update(
            st, S, aw.angles.bearing(S, [300.0, -200.0]), aw.ConstantNoise(1e-7), samples=N
        )
    bad = np.linalg.eigvalsh(st.P)[:, 0] <= 0
    assert np.all(np.isfinite(st.x)) and np.all(np.isfinite(st.P))
    assert np.all(st.flags[bad] & FLAG_NOT_PD)


def test_iterated_ekf_reaches_the_map_point():
    """With constant R the IEKF update is Gauss-Newton on the MAP cost
    (x - x-)^T P^-1 (x - x-) + (z - phi(x))^2 / R; after enough iterations its gradient
    vanishes, while the one-step EKF's does not (large innovation)."""
    noise = aw.ConstantNoise(0.01)
    s = np.array([[-3000.0, 0.0]])
    xp, P = np.array([0.0, 0.0]), np.diag([1e6, 4e6])
    z = 0.5  # 28 degrees off the prior mean's bearing

    def grad(x):
        d = x - s[0]
        r2 = d @ d
        H = np.array([-d[1], d[0]]) / r2
        e = aw.angles.angle_diff(z, np.arctan2(d[1], d[0]))
        return 2 * np.linalg.solve(P, x - xp) - 2 * e * H / (0.01**2)

    one = EKF().update(EKF().initialize(xp, P), s, [z], noise).x[0]
    it = EKF(iterations=30).update(EKF().initialize(xp, P), s, [z], noise).x[0]
    g0 = np.linalg.norm(grad(xp))
    assert np.linalg.norm(grad(it)) < 1e-6 * g0
    assert np.linalg.norm(grad(one)) > 1e-2 * g0
    with pytest.raises(ValueError, match="iterations"):
        EKF(iterations=0)


def test_predict_models():
    f = EKF("cv", process_noise=0.5)
    st = f.initialize([1.0, 2.0, 3.0, 4.0], np.eye(4))
    p = f.predict(st, 2.0)
    np.testing.assert_allclose(p.x, [[7.0, 10.0, 3.0, 4.0]])
    Fm = np.array([[1, 0, 2, 0], [0, 1, 0, 2], [0, 0, 1, 0], [0, 0, 0, 1.0]])
    q = 0.5
    Q = np.array([[8 / 3, 0, 2, 0], [0, 8 / 3, 0, 2], [2, 0, 2, 0], [0, 2, 0, 2]]) * q
    np.testing.assert_allclose(p.P[0], Fm @ Fm.T + Q)
    s = EKF(process_noise=3.0)
    ps = s.predict(s.initialize([0.0, 0.0], np.eye(2)), 2.0)
    np.testing.assert_allclose(ps.P[0], 7.0 * np.eye(2))
    np.testing.assert_array_equal(
        EKF().predict(s.initialize([0.0, 0.0], np.eye(2)), 5.0).P[0], np.eye(2)
    )


def test_plkf_and_ekf_both_converge():
    """Both filters reach a few metres; their RMSEs are compared in the benchmark."""
    for f in (EKF(), PLKF()):
        _, st, xt = _run_static(f, NOISE, 200, 100, seed=5)
        rmse = np.sqrt(np.mean(np.sum((st.x - xt) ** 2, -1)))
        assert rmse < 20.0, (type(f).__name__, rmse)


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda: EKF("ca"), "motion"),
        (lambda: EKF(process_noise=-1.0), "process_noise"),
        (lambda: EKF().initialize([0.0, 0.0, 0.0], np.eye(2)), "x0"),
        (lambda: EKF().initialize([0.0, 0.0], -np.eye(2)), "positive definite"),
        (lambda: EKF().initialize([0.0, 0.0], [[1.0, 2.0], [0.0, 1.0]]), "symmetric"),
        (lambda: EKF().initialize([0.0, np.nan], np.eye(2)), "x0"),
        (lambda: EKF().initialize(np.zeros((3, 2)), np.tile(np.eye(2), (2, 1, 1))), "batch"),
        (lambda: EKF().predict(EKF().initialize([0.0, 0.0], np.eye(2)), -1.0), "dt"),
        (lambda: EKF("cv").predict(EKF().initialize([0.0, 0.0], np.eye(2)), 1.0), "state"),
        (lambda: EKF().update("s", np.zeros((1, 2)), [0.0], NOISE), "state"),
    ],
)
def test_bad_config_raises(call, match):
    with pytest.raises(ValueError, match=match):
        call()


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"sensors": np.zeros((2, 2, 2))}, "sensors"),
        ({"bearings": [[0.1, 0.2]]}, "bearings"),
        ({"mask": np.ones((1, 3))}, "mask"),
        ({"mask": np.ones((1, 2), bool)}, "mask"),
        ({"noise": 0.1}, "noise"),
        ({"samples": 0}, "samples"),
    ],
)
def test_bad_update_input_raises(kwargs, match):
    f = EKF()
    args = {
        "sensors": np.array([[1.0, 2.0], [3.0, 4.0], [-5.0, 6.0]]),
        "bearings": [[0.1, 0.2, 0.3]],
        "noise": NOISE,
    }
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        f.update(
            f.initialize([[0.0, 0.0]], np.eye(2)),
            args.pop("sensors"),
            args.pop("bearings"),
            args.pop("noise"),
            **args,
        )


def test_plain_filter_state_is_accepted():
    f = EKF()
    st = FilterState(x=np.zeros((2, 2)), P=np.tile(np.eye(2) * 1e4, (2, 1, 1)))
    out = f.update(st, np.array([[-3000.0, 0.0]]), [0.01], NOISE, samples=N)
    assert out.flags.shape == (2,)


# ----------------------------------------------------------------------- initial_estimate
PAPER = np.array([[-9600.0, -5000.0], [-10000.0, -5000.0], [-10000.0, -5400.0]])


@pytest.mark.parametrize("use_scatter", [False, True])
def test_initial_estimate_paper_first_step(use_scatter):
    """Near-collinear first geometry: always finite SPD; the prior covers the truth in
    >= 95 % of 1000 runs (NEES below the chi2_2 99 % point), and with the scatter (full
    model: the variance gives the range) it is much tighter."""
    T = 1000
    m = measure(
        np.broadcast_to(PAPER, (T, 3, 2)),
        [0.0, 0.0],
        NOISE,
        samples=N,
        rng=np.random.default_rng(6),
    )
    x0, P0 = initial_estimate(
        PAPER, m.mean, NOISE, samples=N, scatter=m.scatter if use_scatter else None
    )
    assert x0.shape == (T, 2) and P0.shape == (T, 2, 2)
    assert np.all(np.isfinite(x0)) and np.all(np.isfinite(P0))
    np.testing.assert_array_equal(P0, np.swapaxes(P0, -1, -2))
    assert np.all(np.linalg.eigvalsh(P0) > 0)
    e = x0
    ne = np.einsum("bi,bi->b", e, np.linalg.solve(P0, e[..., None])[..., 0])
    assert np.mean(ne <= stats.chi2.ppf(0.99, 2)) >= 0.95
    if use_scatter:
        assert np.sqrt(np.mean(np.sum(e**2, -1))) < 1500.0


def test_initial_estimate_degenerate_and_cv():
    x = np.array([1000.0, 2000.0])
    for s in (np.array([[-5000.0, -4000.0], [-2000.0, -1000.0]]), np.array([[-5000.0, 0.0]])):
        x0, P0 = initial_estimate(s, aw.angles.bearing(s, x), NOISE, samples=N)
        assert np.all(np.isfinite(x0)) and np.all(np.linalg.eigvalsh(P0) > 0)
        # the last resort lies on the bearing ray, in front of the sensors
        d = x0 - s.mean(0)
        assert d @ (x - s.mean(0)) > 0
    x0, P0 = initial_estimate(
        PAPER, aw.angles.bearing(PAPER, [0.0, 0.0]), NOISE, samples=N, velocity_std=10.0
    )
    assert x0.shape == (4,) and P0.shape == (4, 4)
    np.testing.assert_array_equal(x0[2:], 0.0)
    np.testing.assert_allclose(np.diag(P0)[2:], 100.0)
    st = EKF("cv").initialize(x0, P0)  # usable as is
    assert st.x.shape == (1, 4)


def test_initial_estimate_closed_loop_start():
    """From the first step's bearings straight into the EKF for 30 steps: no NaN, converging."""
    rng = np.random.default_rng(7)
    B = 200
    S = np.broadcast_to(PAPER, (B, 3, 2)).copy()
    m = measure(S, [0.0, 0.0], NOISE, samples=N, rng=rng)
    x0, P0 = initial_estimate(S, m.mean, NOISE, samples=N, scatter=m.scatter)
    f = EKF()
    st = f.initialize(x0, P0)
    heads = np.array([np.pi / 2, 3 * np.pi / 4, -np.pi / 4])
    for _ in range(30):
        S = S + 100.0 * np.stack([np.cos(heads), np.sin(heads)], -1)
        z = measure(S, [0.0, 0.0], NOISE, samples=N, rng=rng).mean
        st = f.update(f.predict(st, 1.0), S, z, NOISE, samples=N)
    assert np.all(np.isfinite(st.x)) and np.all(np.isfinite(st.P))
    rmse = np.sqrt(np.mean(np.sum(st.x**2, -1)))
    assert rmse < np.sqrt(np.mean(np.sum(x0**2, -1)))


def test_initial_estimate_bad_input():
    with pytest.raises(ValueError, match="inflate"):
        initial_estimate(PAPER, [0.1, 0.2, 0.3], NOISE, samples=N, inflate=0.0)
    with pytest.raises(ValueError, match="bearings"):
        initial_estimate(PAPER, [0.1, np.nan, 0.3], NOISE, samples=N)
