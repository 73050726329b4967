"""Maximum likelihood: efficiency against the two CRLBs, exact Fisher information of the
"full" model, convergence safeguards, batched == looped, degenerate inputs."""

import numpy as np
import pytest

import aoaswarm as aw
from aoaswarm.estimators import measure, ml
from aoaswarm.estimators.bench import (
    BEARING_GEOMETRIES,
    EFFICIENCY_GEOMETRIES,
    PAPER_START,
)
from aoaswarm.estimators.ml import _Problem

NOISE = aw.RangeDependentNoise()
N = 50
X = np.array([0.0, 0.0])


PAPER = PAPER_START
GEOMETRIES = EFFICIENCY_GEOMETRIES
BEARING_CASES = list(BEARING_GEOMETRIES)
FULL_CASES = list(EFFICIENCY_GEOMETRIES)


def _efficiency(err, crlb):
    """RMSE / sqrt(tr CRLB) and its standard error under efficiency.

    If the estimator is efficient and Gaussian, |e|^2 has mean tr C and variance 2 tr(C^2),
    so rho = mean|e|^2 / tr C has standard error sqrt(2 tr(C^2) / T) / tr C, and
    eta = sqrt(rho) half of that (delta method).
    """
    T = err.shape[0]
    rho = np.mean(np.sum(err**2, -1)) / np.trace(crlb)
    se_rho = np.sqrt(2 * np.trace(crlb @ crlb) / T) / np.trace(crlb)
    return np.sqrt(rho), se_rho / 2


def _trials(sensors, T, seed, samples=N):
    s = np.broadcast_to(sensors, (T, *sensors.shape))
    return measure(s, X, NOISE, samples=samples, rng=np.random.default_rng(seed))


@pytest.mark.slow
@pytest.mark.parametrize("name", BEARING_CASES)
def test_ml_bearing_reaches_crlb_without_variance_term(name):
    """T = 4000 runs; |eta - 1| <= 4 standard errors (2.9 % at worst)."""
    s = GEOMETRIES[name]
    m = _trials(s, 4000, seed=1)
    res = ml(s, m.mean, noise=NOISE, samples=N)
    assert res.success.all()
    crlb = aw.fisher.crlb(s, X, NOISE, samples=N, variance_term=False)
    eta, se = _efficiency(res.x - X, crlb)
    assert abs(eta - 1) <= 4 * se, (name, eta, se)


@pytest.mark.slow
@pytest.mark.parametrize("name", FULL_CASES)
def test_ml_full_reaches_crlb_with_variance_term(name):
    """T = 4000 runs; |eta - 1| <= 4 standard errors. Where the bearings barely fix the range
    (paper's first step, narrow aperture) the full model beats the bearing-only bound by
    a large factor: it really uses the range-dependent variance."""
    s = GEOMETRIES[name]
    m = _trials(s, 4000, seed=2)
    res = ml(s, m.mean, noise=NOISE, samples=N, model="full", scatter=m.scatter)
    assert res.success.all()
    crlb = aw.fisher.crlb(s, X, NOISE, samples=N, variance_term=True)
    eta, se = _efficiency(res.x - X, crlb)
    assert abs(eta - 1) <= 4 * se, (name, eta, se)
    if name in ("paper-first-step", "narrow-5-steps"):
        rmse = np.sqrt(np.mean(np.sum((res.x - X) ** 2, -1)))
        bound0 = np.sqrt(aw.fisher.trace_crlb(s, X, NOISE, samples=N, variance_term=False))
        assert rmse < 0.5 * bound0


def _score_at_truth(s, m, samples):
    prob = _Problem(
        np.broadcast_to(s, (m.mean.shape[0], *s.shape)), m.mean, NOISE, samples, "full", m.scatter
    )
    _, (gx, gy), _, _ = prob.linearize(np.broadcast_to(X, (m.mean.shape[0], 2)))
    return np.stack([gx, gy], -1)  # = -grad log-likelihood... sign irrelevant for E[g g^T]


@pytest.mark.slow
def test_full_model_fisher_information_is_n_times_h():
    """Exact FIM of the "full" model, by the covariance of its score at the truth.

    Mean part: N g u u^T + h v v^T (the variance of the mean, sigma^2/N, depends on range);
    scatter part: (N-1)/2 (sigma2'/sigma2)^2 = (N-1) h. Total N g u u^T + N h v v^T, which is
    fisher.fim(samples=N, variance_term=True) exactly. With N = 2 the alternative
    "N g + (N-1) h" halves the variance information and must be rejected. T = 40000;
    tolerance 4 standard errors of each element of the mean of g g^T (from its sample std).
    """
    T, n = 40000, 2
    s = PAPER  # range-dominated geometry: the variance term matters
    m = _trials(s, T, seed=3, samples=n)
    g = _score_at_truth(s, m, n)
    gg = g[:, :, None] * g[:, None, :]
    J_hat, se = gg.mean(0), gg.std(0) / np.sqrt(T)
    J = aw.fisher.fim(s, X, NOISE, samples=n, variance_term=True)
    assert np.all(np.abs(J_hat - J) <= 4 * se)
    J_alt = (
        J
        - aw.fisher.fim(s, X, NOISE, samples=1, variance_term=True)
        + aw.fisher.fim(s, X, NOISE, samples=1, variance_term=False)
    )  # N g u u^T + (N - 1) h v v^T
    assert np.any(np.abs(J_hat - J_alt) > 10 * se)


@pytest.mark.parametrize("model", ["bearing", "full"])
def test_gradient_matches_finite_differences(model):
    rng = np.random.default_rng(5)
    s = GEOMETRIES["fan-10-steps"]
    m = _trials(s, 3, seed=6)
    prob = _Problem(np.broadcast_to(s, (3, *s.shape)), m.mean, NOISE, N, model, m.scatter)
    x = rng.normal(size=(3, 2)) * 300.0
    cost, (gx, gy), _, w = prob.linearize(x)
    h = 1e-3
    for k, g in enumerate((gx, gy)):
        dx = np.zeros_like(x)
        dx[:, k] = h
        fd = (prob.cost(x + dx, w) - prob.cost(x - dx, w)) / (2 * h)
        # bearing model: cost = sum w e^2, whose gradient is -2 g; full: cost = NLL, grad -g
        scale = 2.0 if model == "bearing" else 1.0
        np.testing.assert_allclose(-scale * g, fd, rtol=1e-5, atol=1e-9 * np.abs(cost).max())


@pytest.mark.parametrize("model", ["bearing", "full"])
def test_reported_covariance_is_inverse_fim_at_estimate(model):
    s = GEOMETRIES["triangle"]
    m = _trials(s, 5, seed=7)
    res = ml(s, m.mean, noise=NOISE, samples=N, model=model, scatter=m.scatter)
    for i in range(5):
        C = aw.fisher.crlb(s, res.x[i], NOISE, samples=N, variance_term=model == "full")
        np.testing.assert_allclose(res.cov[i], C, rtol=1e-9)


def test_exact_statistics_give_the_emitter():
    s = GEOMETRIES["fan-10-steps"]
    z = aw.angles.bearing(s, X)
    res = ml(s, z, noise=NOISE, samples=N)
    np.testing.assert_allclose(res.x, X, atol=1e-4)
    # full model: the stationary point sits where sigma^2(r) = scatter / N
    sc = N * NOISE.variance(np.linalg.norm(s - X, axis=-1))
    res = ml(s, z, noise=NOISE, samples=N, model="full", scatter=sc)
    assert res.success
    np.testing.assert_allclose(res.x, X, atol=1e-3)


@pytest.mark.parametrize("model", ["bearing", "full"])
def test_poor_starts_do_not_diverge(model):
    """Bearing model: any start converges to the same solution. Full model: starts within
    2 km do (farther ones may stop in the spurious far minima documented in ``ml``); every
    start, including exactly on a sensor, gives finite output."""
    s = GEOMETRIES["triangle"]
    m = _trials(s, 1, seed=8)
    kw = {"noise": NOISE, "samples": N, "model": model, "scatter": m.scatter[0]}
    ref = ml(s, m.mean[0], **kw)
    assert ref.success
    a = np.linspace(0, 2 * np.pi, 12, endpoint=False)
    far = np.stack([np.cos(a), np.sin(a)], -1) * (15000.0 if model == "bearing" else 2000.0)
    res = ml(
        np.broadcast_to(s, (12, 3, 2)),
        np.broadcast_to(m.mean[0], (12, 3)),
        x0=far,
        **{**kw, "scatter": np.broadcast_to(m.scatter[0], (12, 3))},
    )
    assert res.success.all()
    np.testing.assert_allclose(res.x, np.broadcast_to(ref.x, (12, 2)), atol=1e-2)
    for x0 in (s[0], s[1] + 1e-9, [3e5, 3e5], [-2e6, 1e6]):
        res = ml(s, m.mean[0], x0=x0, **kw)
        assert np.all(np.isfinite(res.x)) and np.all(np.isfinite(res.cov))
        assert res.status in (0, 1)
    res = ml(s, m.mean[0], x0=s[1] + 1e-9, **kw)  # on a sensor: moved off, then converges
    assert res.success
    np.testing.assert_allclose(res.x, ref.x, atol=1e-2)


def test_iteration_limit_is_reported():
    s = GEOMETRIES["triangle"]
    m = _trials(s, 1, seed=9)
    res = ml(s, m.mean, noise=NOISE, samples=N, x0=[20000.0, 20000.0], max_iter=2)
    assert res.status[0] == 1 and not res.success[0]
    assert "iteration limit" in res.message
    assert np.all(np.isfinite(res.x))


@pytest.mark.parametrize("model", ["bearing", "full"])
def test_batched_equals_looped(model):
    s = np.stack([GEOMETRIES["triangle"], GEOMETRIES["triangle"][::-1] * 1.3])
    s = np.broadcast_to(s, (2, 2, 3, 2))
    m = measure(s, X, NOISE, samples=N, rng=np.random.default_rng(10))
    res = ml(s, m.mean, noise=NOISE, samples=N, model=model, scatter=m.scatter)
    assert res.x.shape == (2, 2, 2) and res.status.shape == (2, 2)
    for i in range(2):
        for j in range(2):
            one = ml(
                s[i, j], m.mean[i, j], noise=NOISE, samples=N, model=model, scatter=m.scatter[i, j]
            )
            np.testing.assert_allclose(res.x[i, j], one.x, rtol=1e-10, atol=1e-8)
            assert res.n_iter[i, j] == one.n_iter


@pytest.mark.parametrize("model", ["bearing", "full"])
def test_mask_equals_dropping_the_bearings(model):
    s = GEOMETRIES["fan-10-steps"]
    B = 4
    m = measure(
        np.broadcast_to(s, (B, *s.shape)), X, NOISE, samples=N, rng=np.random.default_rng(13)
    )
    mask = np.random.default_rng(14).random((B, s.shape[0])) > 0.4
    z = np.where(mask, m.mean, np.nan)  # lost bearings may be NaN
    sc = np.where(mask, m.scatter, np.nan)
    res = ml(s, z, noise=NOISE, samples=N, model=model, scatter=sc, mask=mask)
    for b in range(B):
        k = mask[b]
        one = ml(s[k], m.mean[b, k], noise=NOISE, samples=N, model=model, scatter=m.scatter[b, k])
        np.testing.assert_allclose(res.x[b], one.x, rtol=1e-9, atol=1e-6)
        np.testing.assert_allclose(res.cov[b], one.cov, rtol=1e-6)
    with pytest.raises(ValueError, match="mask"):
        ml(s, m.mean, noise=NOISE, samples=N, mask=np.ones((B, 3), bool))
    with pytest.raises(ValueError, match="bearings"):
        ml(s, z, noise=NOISE, samples=N)  # NaN without a mask


def test_degenerate_geometry_is_flagged():
    x = np.array([1000.0, 2000.0])
    collinear = np.array([[-5000.0, -4000.0], [-2000.0, -1000.0], [4000.0, 5000.0]])
    single = np.array([[-5000.0, 0.0]])
    for s in (collinear, single):
        res = ml(s, aw.angles.bearing(s, x), noise=NOISE, samples=N)
        assert res.status == 2 and not res.success
        assert np.all(np.isfinite(res.x)) and np.all(np.isinf(res.cov))
    # a single sensor is *not* degenerate for the full model: the variance gives the range
    m = measure(single, x, NOISE, samples=N, rng=np.random.default_rng(12))
    res = ml(single, m.mean, noise=NOISE, samples=N, model="full", scatter=m.scatter)
    assert np.all(np.isfinite(res.x)) and np.all(np.isfinite(res.cov))


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"model": "both"}, "model"),
        ({"model": "full"}, "scatter"),
        ({"model": "full", "scatter": -np.ones(3)}, "scatter"),
        ({"x0": [1.0, 2.0, 3.0]}, "x0"),
        ({"x0": [np.nan, 0.0]}, "x0"),
        ({"tol": -1.0}, "tol"),
        ({"max_iter": 0}, "max_iter"),
        ({"samples": 0}, "samples"),
        ({"bearings": [0.1, np.nan, 0.3]}, "bearings"),
        ({"noise": None}, "noise"),
    ],
)
def test_bad_input_raises(kwargs, match):
    args = {"bearings": [0.1, 0.2, 0.3], "noise": NOISE}
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        ml(GEOMETRIES["triangle"], args.pop("bearings"), **args)
