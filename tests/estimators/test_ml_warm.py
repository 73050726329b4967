"""ML as the closed loop uses it: warm start == cold solve, kinks of the variance model,
exact row independence of the compressed and cache-blocked solver."""

import importlib

import numpy as np
import pytest
from scipy.optimize import minimize

import aoaswarm as aw
from aoaswarm.estimators import measure, ml

NOISE = aw.RangeDependentNoise()
N = 50
PAPER = np.array([[-9600.0, -5000.0], [-10000.0, -5000.0], [-10000.0, -5400.0]])


def _fisher_distance(x, ref, cov):
    d = x - ref
    return np.sqrt(np.einsum("...i,...ij,...j->...", d, np.linalg.inv(cov), d))


def _paper_history(B, K, seed):
    """The paper's three UAVs flying north at 100 m/s for K steps: (B, 3K, 2) sensors."""
    s = PAPER[None] + np.arange(K)[:, None, None] * np.array([0.0, 100.0])
    s = np.broadcast_to(s.reshape(1, 3 * K, 2), (B, 3 * K, 2))
    return s, measure(s, np.zeros(2), NOISE, samples=N, rng=np.random.default_rng(seed))


def test_warm_start_equals_cold_solve():
    """The loop's solve (previous estimate, tol 1e-3 sd) and a cold solve (default start)
    both end within 2 tol of the optimum in the Fisher metric (the Newton decrement is that
    distance to first order); the warm start needs fewer iterations."""
    B, K, tol = 30, 40, 1e-3
    s, m = _paper_history(B, K, seed=1)
    kw = {"noise": NOISE, "samples": N, "model": "full"}
    prev = ml(s[:, :-3], m.mean[:, :-3], scatter=m.scatter[:, :-3], tol=1e-9, **kw)
    warm = ml(s, m.mean, scatter=m.scatter, x0=prev.x, tol=tol, max_iter=20, **kw)
    cold = ml(s, m.mean, scatter=m.scatter, tol=tol, **kw)
    ref = ml(s, m.mean, scatter=m.scatter, x0=prev.x, tol=1e-10, max_iter=200, **kw)
    assert np.all(ref.success) and np.all(warm.success) and np.all(cold.success)
    assert np.all(_fisher_distance(warm.x, ref.x, ref.cov) <= 2 * tol)
    assert np.all(_fisher_distance(cold.x, ref.x, ref.cov) <= 2 * tol)
    assert warm.n_iter.mean() < cold.n_iter.mean()


def _kink_problem():
    """Three UAVs circling the emitter at r0 = 1 km (+-1 m): the optimum often lies where
    one sensor's range crosses r0, a kink of sigma^2(r) at which the gradient jumps and the
    Newton decrement never vanishes (the former solver ran into its iteration limit there,
    5 of these 40 rows)."""
    B, K = 40, 50
    rng = np.random.default_rng(4)
    ang = np.arange(K)[:, None] * 0.1 + np.array([0.0, 2.1, 4.2])
    rad = 1000.0 + rng.uniform(-1.0, 1.0, size=(B, K, 3))
    s = (rad[..., None] * np.stack([np.cos(ang), np.sin(ang)], -1)).reshape(B, 3 * K, 2)
    return s, measure(s, np.zeros(2), NOISE, samples=N, rng=rng)


def test_kink_of_the_variance_model_converges_to_the_minimum():
    from aoaswarm.estimators.ml import _Problem

    s, m = _kink_problem()
    res = ml(s, m.mean, noise=NOISE, samples=N, model="full", scatter=m.scatter, x0=[0.5, 0.5])
    assert np.all(res.success) and res.n_iter.max() <= 60
    slow = np.argsort(res.n_iter)[-5:]  # the kink rows
    assert res.n_iter[slow].min() > 5
    for b in slow:  # a derivative-free reference minimum, 0.05 sd (measured <= 0.01)
        prob = _Problem(s[b : b + 1], m.mean[b : b + 1], NOISE, N, "full", m.scatter[b : b + 1])

        def f(v, prob=prob):
            return float(prob.cost(v[None], None)[0])

        nm = minimize(f, res.x[b], method="Nelder-Mead", options={"xatol": 1e-7, "fatol": 1e-12})
        assert f(res.x[b]) - nm.fun < 1e-3  # the objective is O(N M) = 7500 here
        assert _fisher_distance(res.x[b], nm.x, res.cov[b]) < 0.05


@pytest.mark.parametrize("model", ["bearing", "full"])
def test_rows_are_independent_of_the_batch_and_the_blocks(monkeypatch, model):
    """Each row's iterates depend on that row alone: a batch that converges row by row
    (compressed) and is evaluated in cache blocks gives bit-identical rows."""
    mod = importlib.import_module("aoaswarm.estimators.ml")  # the module, not the function
    B, K = 64, 200  # 64 x 600 bearings: more than one block of mod._BLOCK elements
    s, m = _paper_history(B, K, seed=2)
    x0 = np.random.default_rng(3).normal(size=(B, 2)) * 200.0  # different iteration counts
    kw = {"noise": NOISE, "samples": N, "model": model, "scatter": m.scatter}
    res = ml(s, m.mean, x0=x0, **kw)
    assert B * 3 * K > mod._BLOCK and len(np.unique(res.n_iter)) > 1
    for b in (0, 17, 63):
        one = ml(
            s[b], m.mean[b], x0=x0[b], noise=NOISE, samples=N, model=model, scatter=m.scatter[b]
        )
        np.testing.assert_array_equal(res.x[b], one.x)
        np.testing.assert_array_equal(res.cov[b], one.cov)
        assert res.n_iter[b] == one.n_iter
    monkeypatch.setattr(mod, "_BLOCK", 1 << 40)  # one block: the same numbers
    whole = ml(s, m.mean, x0=x0, **kw)
    np.testing.assert_array_equal(whole.x, res.x)
    np.testing.assert_array_equal(whole.cov, res.cov)
