"""PLE / BC-PLE / WIV: exactness, bias as theory says, bias reduction, degenerate inputs."""

import numpy as np
import pytest

import aoaswarm as aw
from aoaswarm.estimators import bc_ple, measure, ple, wiv

NOISE = aw.RangeDependentNoise()
N = 50
#: 20 observers on a 4 km line (e.g. one UAV's track, stacked), emitter broadside
LINE = np.stack([np.linspace(-2000.0, 2000.0, 20), np.zeros(20)], axis=-1)


def _random_geometry(rng, m):
    s = rng.uniform(-8000, 8000, size=(m, 2))
    x = rng.uniform(-3000, 3000, size=2)
    return s, x


@pytest.mark.parametrize("m", [2, 3, 7, 60])
def test_noise_free_bearings_give_the_emitter(m):
    rng = np.random.default_rng(m)
    for _ in range(5):
        s, x = _random_geometry(rng, m)
        z = aw.angles.bearing(s, x)
        np.testing.assert_allclose(ple(s, z).x, x, atol=1e-6)
        np.testing.assert_allclose(wiv(s, z, noise=NOISE, samples=N).x, x, atol=1e-6)
        if m >= 3:  # without a noise model the variance estimate is 0 for exact bearings
            np.testing.assert_allclose(bc_ple(s, z).x, x, atol=1e-6)


def _theory_bias(s, x, var):
    """Second-order PLE bias (unit weights), written out independently of the library:
    Q^-1 [-sum r s2 v + sum r s2 (a v^T + v a^T) Q^-1 a]."""
    d = x - s
    r = np.linalg.norm(d, axis=-1)
    v = d / r[:, None]
    a = np.stack([v[:, 1], -v[:, 0]], axis=-1)
    Qi = np.linalg.inv(a.T @ a)
    g = -(r * var) @ v
    for i in range(len(r)):
        g = g + r[i] * var[i] * (np.outer(a[i], v[i]) + np.outer(v[i], a[i])) @ Qi @ a[i]
    return Qi @ g


def _mc_errors(estimator, s, x, noise, T, seed):
    m = measure(
        np.broadcast_to(s, (T, *s.shape)), x, noise, samples=N, rng=np.random.default_rng(seed)
    )
    return estimator(m.mean) - x


@pytest.mark.slow
def test_ple_bias_direction_magnitude_and_growth_with_distance():
    """Dogancay: the PLE bias points from the emitter towards the observers and grows with
    the distance to their centroid. T = 4000 runs per distance; the Monte Carlo bias has
    standard error sd/sqrt(T) per axis and must match the second-order theory within
    4 se + 10 % (the neglected terms are O(sigma^4))."""
    noise = aw.ConstantNoise(0.1)
    T = 4000
    norms, ses = [], []
    for D in (3000.0, 6000.0, 9000.0, 12000.0):
        x = np.array([500.0, D])
        e = _mc_errors(lambda z: ple(LINE, z).x, LINE, x, noise, T, seed=int(D))
        b, se = e.mean(0), e.std(0) / np.sqrt(T)
        var = noise.variance(np.linalg.norm(x - LINE, axis=-1)) / N
        bt = _theory_bias(LINE, x, var)
        towards = LINE.mean(0) - x
        assert np.linalg.norm(b) > 5 * np.linalg.norm(se)  # present
        assert b @ towards / (np.linalg.norm(b) * np.linalg.norm(towards)) > 0.99  # direction
        assert np.all(np.abs(b - bt) <= 4 * se + 0.1 * np.abs(bt))  # magnitude
        norms.append(np.linalg.norm(b))
        ses.append(np.linalg.norm(se))
    # strictly growing, each step by more than 4 combined standard errors
    assert all(
        n2 - n1 > 4 * np.hypot(s1, s2)
        for n1, n2, s1, s2 in zip(norms, norms[1:], ses, ses[1:], strict=False)
    )


@pytest.mark.slow
@pytest.mark.parametrize(
    "noise, D", [(aw.ConstantNoise(0.1), 9000.0), (aw.RangeDependentNoise(), 6000.0)]
)
def test_bc_ple_and_wiv_remove_most_of_the_bias(noise, D):
    """Same runs (same seed) for all three; BC-PLE and WIV biases must be below a quarter of
    the PLE bias, which is itself > 10 standard errors (T = 4000)."""
    T = 4000
    x = np.array([500.0, D])
    b = {}
    for name, est in {
        "ple": lambda z: ple(LINE, z).x,
        "bc_ple": lambda z: bc_ple(LINE, z, noise=noise, samples=N).x,
        "bc_ple_no_model": lambda z: bc_ple(LINE, z).x,
        "wiv": lambda z: wiv(LINE, z, noise=noise, samples=N).x,
    }.items():
        e = _mc_errors(est, LINE, x, noise, T, seed=99)
        b[name] = (np.linalg.norm(e.mean(0)), np.linalg.norm(e.std(0)) / np.sqrt(T))
    assert b["ple"][0] > 10 * b["ple"][1]
    for name in ("bc_ple", "bc_ple_no_model", "wiv"):
        assert b[name][0] < 0.25 * b["ple"][0], (name, b)


def test_ple_covariance_matches_monte_carlo():
    """First-order sandwich covariance vs the sample covariance of T = 3000 runs at moderate
    noise: the trace's relative standard error is <= sqrt(2/T) = 2.6 %; allow 4 se + 3 %."""
    T = 3000
    s = np.array([[-4000.0, -3000.0], [3000.0, -4000.0], [500.0, 4500.0], [-3000, 2500]])
    x = np.array([200.0, 300.0])
    m = measure(np.broadcast_to(s, (T, 4, 2)), x, NOISE, samples=N, rng=np.random.default_rng(8))
    res = ple(s, m.mean, noise=NOISE, samples=N)
    e = res.x - x
    emp = np.trace(np.cov(e.T))
    rep = np.trace(res.cov, axis1=-2, axis2=-1).mean()
    assert abs(emp / rep - 1) < 4 * np.sqrt(2 / T) + 0.03


def test_batched_equals_looped():
    rng = np.random.default_rng(4)
    s = rng.uniform(-6000, 6000, size=(2, 3, 5, 2))
    x = np.array([100.0, -50.0])
    z = measure(s, x, NOISE, samples=N, rng=rng).mean
    for f in (
        lambda s_, z_: ple(s_, z_, noise=NOISE, samples=N),
        lambda s_, z_: bc_ple(s_, z_, noise=NOISE, samples=N),
        lambda s_, z_: bc_ple(s_, z_),
        lambda s_, z_: wiv(s_, z_, noise=NOISE, samples=N),
    ):
        batch = f(s, z)
        assert batch.x.shape == (2, 3, 2) and batch.cov.shape == (2, 3, 2, 2)
        assert batch.status.shape == batch.success.shape == batch.n_iter.shape == (2, 3)
        for i in range(2):
            for j in range(3):
                one = f(s[i, j], z[i, j])
                np.testing.assert_allclose(batch.x[i, j], one.x, rtol=1e-12, atol=1e-9)
                np.testing.assert_allclose(batch.cov[i, j], one.cov, rtol=1e-10)
                assert batch.status[i, j] == one.status


def test_shared_sensors_broadcast_over_bearing_batch():
    rng = np.random.default_rng(5)
    s = rng.uniform(-6000, 6000, size=(4, 2))
    z = measure(np.broadcast_to(s, (6, 4, 2)), [0.0, 0.0], NOISE, samples=N, rng=rng).mean
    res = ple(s, z)
    assert res.x.shape == (6, 2)
    np.testing.assert_allclose(res.x[2], ple(s, z[2]).x)


@pytest.mark.parametrize("est", ["ple", "bc_ple", "wiv"])
def test_degenerate_inputs_are_flagged_not_nan(est):
    f = {
        "ple": lambda s, z, **k: ple(s, z, noise=NOISE, samples=N, **k),
        "bc_ple": lambda s, z, **k: bc_ple(s, z, noise=NOISE, samples=N, **k),
        "wiv": lambda s, z, **k: wiv(s, z, noise=NOISE, samples=N),
    }[est]
    x = np.array([1000.0, 2000.0])
    single = np.array([[-5000.0, 0.0]])
    collinear = np.array([[-5000.0, -4000.0], [-2000.0, -1000.0], [4000.0, 5000.0]])  # y = x+1000
    good = np.array([[-4000.0, -3000.0], [3000.0, -4000.0], [500.0, 4500.0]])
    for s in (single, collinear):
        res = f(s, aw.angles.bearing(s, x))
        assert res.status == 2 and not res.success
        assert np.all(np.isfinite(res.x))
        assert np.all(np.isinf(res.cov))
        assert "degenerate" in res.message
    # mixed batch: only the degenerate element is flagged
    s = np.stack([good, collinear])
    res = f(s, aw.angles.bearing(s, x))
    np.testing.assert_array_equal(res.status, [0, 2])
    # (bc_ple subtracts the bias that noisy bearings would have: a few metres here)
    np.testing.assert_allclose(res.x[0], x, atol=5.0 if est == "bc_ple" else 1e-6)
    assert np.all(np.isfinite(res.x))
    if est != "wiv":
        res = f(good, aw.angles.bearing(good, x), weights=np.zeros(3))
        assert res.status == 2 and np.all(np.isfinite(res.x))


def test_ple_without_noise_model_covariance():
    s = np.array([[-4000.0, -3000.0], [3000.0, -4000.0]])
    res = ple(s, aw.angles.bearing(s, [0.0, 0.0]))
    assert res.success and np.all(np.isinf(res.cov))  # M = 2: no residual degrees of freedom


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda: ple(LINE, np.full(20, np.nan)), "bearings"),
        (lambda: ple(LINE, np.zeros(19)), "bearings"),
        (lambda: ple(LINE, np.zeros(20), weights=-np.ones(20)), "weights"),
        (lambda: ple(LINE, np.zeros(20), weights=np.ones(3)), "weights"),
        (lambda: ple(np.zeros((0, 2)), np.zeros(0)), "at least one sensor"),
        (lambda: ple(LINE, np.zeros(20), noise="x"), "noise"),
        (lambda: bc_ple(LINE[:2], np.zeros(2)), "noise"),
        (lambda: bc_ple(LINE, np.zeros(20), iterations=0), "iterations"),
        (lambda: wiv(LINE, np.zeros(20), noise=NOISE, iterations=0), "iterations"),
        (lambda: wiv(LINE, np.zeros(20), noise=NOISE, samples=0), "samples"),
    ],
)
def test_bad_input_raises(call, match):
    with pytest.raises(ValueError, match=match):
        call()
