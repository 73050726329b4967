"""CRTO fast solver against exact references (issue 15), and its compiled parts.

- M = 2..4: the exhaustive solver; M = 5..8: the exact branch and bound of
  ``planners.crto.bnb`` (itself checked against the exhaustive solver on M = 2..5).
- Both problems: the planner's default (safety on: the calm-air fallback tables) and the
  paper's one-step constraints (safety off).
- Order: violation first (violations within a relative 1e-9 tie: the same sum in another
  order), then the criterion within 0.1 %.
- States: ``bench_states`` (paper-like, 5-15 km, the benchmark's) and, for M <= 5, also the
  harder ``random_states`` of test_crto (1-4 km, clustered: collisions bind).
"""

from __future__ import annotations

import numpy as np
import pytest
from test_crto import random_states  # same directory (pytest rootdir import)

from aoaswarm.core.noise import ConstantNoise, RangeDependentNoise
from aoaswarm.planners import safety as S
from aoaswarm.planners.crto import bnb
from aoaswarm.planners.crto import fast as F
from aoaswarm.planners.crto.base import build_problem
from aoaswarm.planners.crto.bench import bench_context, bench_states
from aoaswarm.planners.crto.exhaustive import solve_exhaustive
from aoaswarm.planners.crto.planner import optimize_headings

CTX = bench_context(31)
FIELDS = ("candidates", "c", "x", "y", "prior", "unary", "pair")


def problem(
    pos, head, est, *, safety, cov=None, criterion="trace", builder=build_problem, forecast=None
):
    return builder(
        pos,
        head,
        est,
        speed=CTX.speed,
        dt=CTX.dt,
        constraints=CTX.constraints,
        noise=CTX.noise,
        samples=CTX.samples,
        n_headings=CTX.n_headings,
        criterion=criterion,
        safety=safety,
        cov=cov,
        forecast=forecast,
    )


def no_worse(prob, ix, ref, rtol=1e-3):
    """Per state: violation not above the reference's, and on a tie criterion within rtol."""
    v, f = prob.evaluate(ix)
    vr, fr = prob.evaluate(ref)
    tie = (v <= vr * (1 + 1e-9)) & (vr <= v * (1 + 1e-9))
    return (v < vr) & ~tie | tie & (f <= fr * (1 + rtol))


def states(M, B, seed, hard=False):
    rng = np.random.default_rng([seed, M])
    return (random_states if hard else bench_states)(rng, B, M)


# -- compiled tables == the numpy reference (safety.py) ------------------------------
@pytest.mark.parametrize("M", [1, 2, 5, 8])
@pytest.mark.parametrize("safety", [False, True])
def test_compiled_tables_equal_the_numpy_reference(M, safety):
    rng = np.random.default_rng([3, M])
    B = 40
    pos, head, est = bench_states(rng, B, M)
    pos[: B // 2] = pos[: B // 2, :1] + rng.normal(0.0, 250.0, (B // 2, M, 2))  # pairs bind
    cov = np.eye(2) * rng.uniform(10.0, 1e6, (B, 1, 1))
    cov[0] = np.nan  # no usable covariance: the margin cap
    ref = problem(pos, head, est, safety=safety, cov=cov if safety else None)
    new = problem(
        pos, head, est, safety=safety, cov=cov if safety else None, builder=F.build_problem
    )
    for f in FIELDS:
        np.testing.assert_allclose(
            getattr(new, f), getattr(ref, f), rtol=1e-12, atol=1e-9, err_msg=f
        )
    assert np.array_equal(new.pair_active, ref.pair_active)
    assert ref.pair_active.any() or M == 1  # the pair tables are exercised


class _SquareLawNoise(RangeDependentNoise):
    """A subclass: no closed form in the compiled kernels (the numpy terms are used)."""


@pytest.mark.parametrize("noise", [RangeDependentNoise(), ConstantNoise(), _SquareLawNoise()])
@pytest.mark.parametrize("variance_term", [True, False])
def test_compiled_information_terms_equal_the_numpy_ones(noise, variance_term):
    # the same bits: both noise models with a closed form, both sides of r0, a prior, and a
    # candidate exactly on the estimate (no information); a subclass takes the numpy terms
    rng = np.random.default_rng(11)
    B, M = 12, 4
    pos, head, est = bench_states(rng, B, M)
    pos[:4] = est[:4, None] + rng.normal(0.0, 300.0, (4, M, 2))  # within r0 of the estimate
    head[0, 0] = 0.0
    est[0] = pos[0, 0] + np.array([CTX.speed * CTX.dt, 0.0])  # candidate 15 lands on it
    prior = rng.normal(0.0, 1e-4, (B, 2, 2))
    kw = dict(
        speed=CTX.speed, dt=CTX.dt, constraints=CTX.constraints, noise=noise, samples=7,
        n_headings=31, criterion="trace", prior_info=prior, variance_term=variance_term,
    )  # fmt: skip
    ref, new = build_problem(pos, head, est, **kw), F.build_problem(pos, head, est, **kw)
    assert ref.c[0, 0, 15] == 0.0
    for f in ("c", "x", "y", "prior"):
        np.testing.assert_array_equal(getattr(new, f), getattr(ref, f), err_msg=f)


@pytest.mark.parametrize("M", [1, 2, 5, 8])
def test_compiled_wind_tables_equal_the_numpy_reference(M):
    # outbound (wind) fallbacks: paths, range table, pair tables and pair_active against
    # base.build_problem -> safety.fallback_tables (numpy); clustered, far, near-estimate
    # states, with and without a covariance (one NaN: the margin cap), known mean wind
    from aoaswarm.dynamics.wind import DrydenWind

    rng = np.random.default_rng([5, M])
    B = 16
    pos, head, est = bench_states(rng, B, M)
    pos[:8] = pos[:8, :1] + rng.normal(0.0, 300.0, (8, M, 2))  # pairs bind
    pos[8:11] = est[8:11, None] + rng.normal(0.0, 900.0, (3, M, 2))  # R_l binds
    wind = S.known_forecast(DrydenWind(), CTX.dt, (B, M))
    for cov in (None, np.eye(2) * rng.uniform(10.0, 1e6, (B, 1, 1))):
        if cov is not None:
            cov[0] = np.nan
        kw = dict(safety=True, cov=cov)
        ref = problem(pos, head, est, forecast=wind, **kw)
        new = problem(pos, head, est, forecast=wind, builder=F.build_problem, **kw)
        for f in FIELDS:
            np.testing.assert_allclose(
                getattr(new, f), getattr(ref, f), rtol=1e-12, atol=1e-9, err_msg=f
            )
        assert np.array_equal(new.pair_active, ref.pair_active)
        assert (ref.unary > 0).any() and (ref.pair_active.any() or M == 1)


def test_planner_wind_path_equals_the_numpy_path():
    from aoaswarm.dynamics.wind import DrydenWind

    rng = np.random.default_rng(9)
    B, M = 20, 5
    pos, head, est = bench_states(rng, B, M)
    pos[:10] = pos[:10, :1] + rng.normal(0.0, 300.0, (10, M, 2))
    wind = S.known_forecast(DrydenWind(), CTX.dt, (B, M))
    a = optimize_headings(pos, head, est, CTX, safety=True, forecast=wind)
    b = optimize_headings(
        pos, head, est, CTX, safety=True, forecast=wind, options={"kernel": "numpy"}
    )
    prob = problem(pos, head, est, safety=True, forecast=wind)
    assert no_worse(prob, a.index, b.index, rtol=1e-12).all()
    np.testing.assert_allclose(a.violation, prob.evaluate(a.index)[0], rtol=1e-12)
    np.testing.assert_array_equal(a.feasible, prob.max_term(a.index) <= S.SLACK_M)


def test_compiled_orbit_tables_equal_safety_fallback_tables():
    # the compiled copy against safety.py directly (not through build_problem)
    rng = np.random.default_rng(7)
    B, M = 30, 6
    pos, head, est = bench_states(rng, B, M)
    pos = pos[:, :1] + rng.normal(0.0, 300.0, (B, M, 2))
    cov = np.eye(2) * 400.0
    ref = problem(pos, head, est, safety=True, cov=np.broadcast_to(cov, (B, 2, 2)))
    lim = S.with_slack(CTX.constraints)
    offsets = np.linspace(-lim.u_max, lim.u_max, CTX.n_headings)
    tab = S.fallback_tables(
        pos, ref.candidates, offsets, est, speed=CTX.speed, dt=CTX.dt, constraints=lim,
        cov=np.broadcast_to(cov, (B, 2, 2)),
    )  # fmt: skip
    new = problem(
        pos, head, est, safety=True, cov=np.broadcast_to(cov, (B, 2, 2)), builder=F.build_problem
    )
    np.testing.assert_allclose(new.unary, tab.unary, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(new.pair[:, tab.I, tab.K], tab.pair, rtol=1e-12, atol=1e-9)
    assert (tab.pair > 0).any()


def test_compiled_evaluate_equals_the_problem_methods():
    pos, head, est = states(8, 50, 4)
    prob = problem(pos, head, est, safety=True)
    rng = np.random.default_rng(1)
    ix = rng.integers(0, 31, (50, 8))
    v, f, worst = F.evaluate(prob, ix)
    v0, f0 = prob.evaluate(ix)
    np.testing.assert_allclose(v, v0, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(f, f0, rtol=1e-12)
    np.testing.assert_allclose(worst, prob.max_term(ix), rtol=1e-12)


def test_compiled_search_no_worse_than_the_numpy_path():
    for M, safety in ((3, False), (8, False), (3, True), (8, True)):
        pos, head, est = states(M, 60, 5, hard=True)
        prob = problem(pos, head, est, safety=safety)
        a, _ = F.solve_fast(prob)
        b, _ = F.solve_fast(prob, kernel="numpy", rescue_starts=0)
        assert no_worse(prob, a, b, rtol=1e-12).all(), (M, safety)
        assert np.mean(np.all(a == b, axis=-1)) >= 0.9, (M, safety)


def test_planner_fast_path_equals_the_numpy_path():
    pos, head, est = states(5, 30, 6)
    for safety in (False, True):
        a = optimize_headings(pos, head, est, CTX, solver="fast", safety=safety)
        b = optimize_headings(
            pos, head, est, CTX, solver="fast", safety=safety, options={"kernel": "numpy"}
        )
        prob = problem(pos, head, est, safety=safety)
        assert no_worse(prob, a.index, b.index, rtol=1e-12).all()
        np.testing.assert_allclose(a.value, prob.evaluate(a.index)[1], rtol=1e-12)
        np.testing.assert_allclose(a.violation, prob.evaluate(a.index)[0], rtol=1e-12)


# -- the branch and bound -----------------------------------------------------------
@pytest.mark.parametrize("criterion", ["trace", "det", "max_eig"])
def test_bnb_gradient_matches_finite_differences(criterion):
    rng = np.random.default_rng(2)
    code = bnb.CRITERIA[criterion]
    for _ in range(20):
        C = rng.uniform(1.0, 5.0)
        X, Y = rng.uniform(-0.4, 0.4, 2) * C
        g = np.empty(3)
        bnb._grad(C, X, Y, code, g)
        h = 1e-6
        for q in range(3):
            e = np.zeros(3)
            e[q] = h
            fp = bnb.criterion(*(np.array([C, X, Y]) + e), code)
            fm = bnb.criterion(*(np.array([C, X, Y]) - e), code)
            assert g[q] == pytest.approx((fp - fm) / (2 * h), rel=1e-5, abs=1e-9)


@pytest.mark.parametrize("criterion", ["trace", "det", "max_eig"])
def test_bnb_tangent_bound_holds_at_every_candidate_choice(criterion):
    # f(S) >= f(S0) + g (S - S0) for random joint choices (the convexity the cuts rely on)
    pos, head, est = states(4, 5, 8)
    prob = problem(pos, head, est, safety=False, criterion=criterion)
    rng = np.random.default_rng(3)
    code = bnb.CRITERIA[criterion]
    for b in range(5):
        c, x, y, prior = (np.ascontiguousarray(t[b]) for t in (prob.c, prob.x, prob.y, prob.prior))
        S0, f0 = bnb._relaxation(c, x, y, prior, np.ones(c.shape, dtype=bool), code, 100)
        h, off = bnb._tangent(S0, c, x, y, prior, code)
        ix = rng.integers(0, 31, (2000, 4))
        _, f = prob.evaluate(np.broadcast_to(ix, (5, 2000, 4)))
        lin = off + h[np.arange(4), ix].sum(axis=-1)
        assert np.all(f[b] >= lin * (1 - 1e-12))
        assert np.min(f[b]) <= f0 * 1.5  # the relaxation's optimum is near the discrete one


@pytest.mark.slow
@pytest.mark.parametrize("M", [2, 3, 4])
def test_bnb_equals_exhaustive(M):
    for hard in (False, True):
        pos, head, est = states(M, 40, 9, hard=hard)
        for safety in (False, True):
            prob = problem(pos, head, est, safety=safety)
            ex, _ = solve_exhaustive(prob)
            bb, _, exact = bnb.solve_branch_and_bound(prob)
            assert exact.all()
            # never worse than the enumeration (better only on rounding ties of the violation,
            # where the exhaustive solver's exact float order picks the larger criterion)
            assert no_worse(prob, bb, ex, rtol=1e-9).all(), (hard, safety)
            v, f = prob.evaluate(bb)
            ve, fe = prob.evaluate(ex)
            tie = np.abs(v - ve) <= 1e-9 * ve
            assert np.all(np.isclose(f, fe, rtol=1e-9) | tie & (f < fe)), (hard, safety)


# -- the gap tests ------------------------------------------------------------------
def _gap_check(M, safety, n_bench, n_hard, min_share):
    worse = total = 0
    for hard, B in ((False, n_bench), (True, n_hard)):
        if B == 0:
            continue
        pos, head, est = states(M, B, 10, hard=hard)
        prob = problem(pos, head, est, safety=safety)
        if M <= 4:
            ref, _ = solve_exhaustive(prob)
            ok = np.ones(B, dtype=bool)
        else:
            ref, _, ok = bnb.solve_branch_and_bound(prob, node_limit=3_000_000)
            assert ok.mean() >= 0.97, f"branch and bound exact on only {ok.mean():.1%}"
        fa, _ = F.solve_fast(prob)
        good = no_worse(prob, fa, ref)
        worse += int((~good & ok).sum())
        total += int(ok.sum())
    assert total >= 200
    print(f"M={M} safety={safety}: fast worse than the reference in {worse}/{total}")
    assert worse <= (1.0 - min_share) * total, f"fast worse than the reference in {worse}/{total}"
    return worse, total


@pytest.mark.slow
@pytest.mark.parametrize("M", [2, 3, 4, 5])
@pytest.mark.parametrize("safety", [False, True])
def test_fast_equals_exact_optimum_small_swarms(M, safety):
    # 200 states per M and problem: fast reaches the optimum on every one
    _gap_check(M, safety, n_bench=100, n_hard=100, min_share=1.0)


@pytest.mark.slow
@pytest.mark.parametrize("M", [6, 7, 8])
def test_fast_no_worse_than_branch_and_bound_one_step(M):
    _gap_check(M, False, n_bench=210, n_hard=0, min_share=1.0)


@pytest.mark.slow
@pytest.mark.parametrize("M", [6, 7, 8])
def test_fast_no_worse_than_branch_and_bound_safe(M):
    # measured: 0 of 208-209 states per M here; on the infeasible states of 300 further
    # bench states per M (seed 11: 65 / 81 / 86 for M = 6 / 7 / 8) fast misses the least
    # violation in 0 / 4 / 0 (a joint move of three UAVs around a binding pair), so the bar
    # is 99 %, not 100 % (BENCHMARKS.md "crto")
    _gap_check(M, True, n_bench=210, n_hard=0, min_share=0.99)
