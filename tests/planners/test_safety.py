"""The planners' safety layer (planners.safety): fallback geometry, tables, safe choices.

Each formula is checked against a brute-force rollout of the fallback it describes; the
closed loops measure the true paths (at the steps and along the segments between them).
"""

from __future__ import annotations

import numpy as np
import pytest

from aoaswarm.dynamics.constraints import Constraints
from aoaswarm.dynamics.wind import DrydenWind, dryden_sequence
from aoaswarm.planners import safety as S
from aoaswarm.planners.base import PlanningContext, SwarmView
from aoaswarm.planners.crto import CRTOPlanner, optimize_headings

C = Constraints()
V, T = 100.0, 1.0
N = 31
OFF = np.linspace(-C.u_max, C.u_max, N)


def _states(rng, B, M, spread=3000.0):
    pos = rng.uniform(-spread, spread, (B, M, 2))
    head = rng.uniform(-np.pi, np.pi, (B, M))
    return pos, head, head[..., None] + OFF


def _outside(rng, B, M, spread, gap):
    """Positions ``(B, M, 2)`` uniform in a square pushed ``gap`` outward, and headings."""
    pos = rng.uniform(-spread, spread, (B, M, 2))
    pos += gap * pos / np.hypot(*np.moveaxis(pos, -1, 0))[..., None]
    return pos, rng.uniform(-np.pi, np.pi, (B, M))


def _path_minima(path, est):
    """Least range along the segments ``(B, M, n)`` and least pair distance ``(B, P, n, n)``."""
    rmin = S.segment_distance(path[..., :-1, :], path[..., 1:, :], est[:, None, None, None]).min(-1)
    M = path.shape[1]
    I, K = np.triu_indices(M, 1)
    a = path[:, I, :, None] - path[:, K, None, :]
    dmin = S.segment_distance(a[..., :-1, :], a[..., 1:, :]).min(-1)
    return rmin, dmin, I, K


def test_turn_radius_and_period_of_the_paper():
    assert S.turn_radius(V, T, np.deg2rad(15)) == pytest.approx(383.065, abs=1e-3)
    assert S.orbit_steps(np.deg2rad(15)) == 24
    assert S.outbound_steps(np.deg2rad(15)) == 13


def test_orbit_vertices_lie_on_the_closed_form_circle_and_repeat():
    rng = np.random.default_rng(1)
    B, M = 40, 3
    pos, _, cand = _states(rng, B, M)
    est = np.zeros((B, 2))
    fb = S.fallbacks(pos, cand, OFF, est, speed=V, dt=T, constraints=C)
    H = S.orbit_steps(C.u_max)
    path, _ = S.rollout(
        pos,
        cand,
        OFF,
        np.zeros((B, M, 2)),
        speed=V,
        dt=T,
        u_max=C.u_max,
        steps=2 * H,
        mode="orbit",
    )
    r = np.hypot(*np.moveaxis(path - fb.centre[..., None, :], -1, 0))
    np.testing.assert_allclose(r, fb.rho, atol=1e-8)  # p(k), p(k+1), ... all on the circle
    np.testing.assert_allclose(path[..., 1 + H, :], path[..., 1, :], atol=1e-8)  # period H
    # vertex 0 at the phase of the docstring
    p1 = fb.centre + fb.rho * np.stack([np.cos(fb.phase), np.sin(fb.phase)], -1)
    np.testing.assert_allclose(p1, path[..., 1, :], atol=1e-8)


@pytest.mark.parametrize("seed", [2, 3])
def test_orbit_tables_bound_the_brute_force_orbit_tightly(seed):
    """Closed-form range / pair bounds vs three periods of the rolled-out orbit."""
    rng = np.random.default_rng(seed)
    B, M = 60, 3
    pos, _, cand = _states(rng, B, M)
    est = rng.uniform(-500, 500, (B, 2))
    # thresholds far beyond any distance: the violation is then (threshold - lower bound)
    big = Constraints(r_low=1e6, r_high=2e6, c_low=1e6, c_high=2e6)
    fb = S.fallbacks(pos, cand, OFF, est, speed=V, dt=T, constraints=big)
    path, _ = S.rollout(
        pos,
        cand,
        OFF,
        np.broadcast_to(est[:, None], (B, M, 2)),
        speed=V,
        dt=T,
        u_max=C.u_max,
        steps=3 * S.orbit_steps(C.u_max),
        mode="orbit",
    )
    rmin, dmin, I, K = _path_minima(path, est)
    r_lb = 1e6 - fb.unary
    d_lb = 1e6 - S.pair_table(fb, I, fb, K, big)
    sag = 2.0 * fb.rho * (1.0 - np.cos(0.5 * C.u_max))  # 2 x the chord sag of the circle
    assert np.all(r_lb <= rmin + 1e-6) and np.all(rmin - r_lb <= sag)
    assert np.all(d_lb <= dmin + 1e-6) and np.all(dmin - d_lb <= 2 * sag)


def test_outbound_tables_are_sound_against_a_long_rollout():
    """Outbound in a mean wind, no margins: safe in the table -> safe for 200 rolled-out steps."""
    rng = np.random.default_rng(4)
    B, M = 40, 3
    pos, _, cand = _states(rng, B, M)
    ang = rng.uniform(-np.pi, np.pi, (B, M))
    pos = rng.uniform(1000.0, 2500.0, (B, M, 1)) * np.stack([np.cos(ang), np.sin(ang)], -1)
    est = np.zeros((B, 2))
    drift = np.broadcast_to(np.array([14.1, 14.1]), (B, M, 2))
    fc = S.WindForecast(drift, 0.0, 0.8, 6, np.zeros((B, M)))
    c = Constraints(c_high=1e9, r_high=1e9)
    fb = S.fallbacks(pos, cand, OFF, est, speed=V, dt=T, constraints=c, forecast=fc)
    I, K = np.triu_indices(M, 1)
    pair = S.pair_table(fb, I, fb, K, c)
    path, _ = S.rollout(
        pos,
        cand,
        OFF,
        np.zeros((B, M, 2)),
        speed=V,
        dt=T,
        u_max=C.u_max,
        steps=200,
        mode="outbound",
        drift=drift,
        grid_step=OFF[1] - OFF[0],
    )
    rmin, dmin, _, _ = _path_minima(path, est)
    safe = fb.unary == 0
    assert safe.mean() > 0.3 and np.all(rmin[safe] >= c.r_low - 1e-6)
    psafe = pair == 0
    assert psafe.mean() > 0.3 and np.all(dmin[psafe] >= c.c_low - 1e-6)
    # and not vacuous: most table-unsafe fallbacks do violate on the long rollout
    assert np.mean(rmin[~safe] < c.r_low + 1e-6) > 0.9


def test_outbound_pair_table_numba_equals_the_numpy_reference():
    """The compiled pair table (planners._safety_kernel) against the numpy formulas, with a
    gust margin, a comms limit that binds and two different UAV sets (DCAG's use)."""
    rng = np.random.default_rng(16)
    B, M = 12, 4
    pos, _, cand = _states(rng, B, M, spread=800.0)
    est = rng.normal(0, 300, (B, 2))
    drift = rng.normal(0, 15, (B, M, 2))
    fc = S.WindForecast(drift, 9.0, 0.8, 6, rng.uniform(0, 3, (B, M)))
    c = Constraints(c_high=3000.0)
    fb = S.fallbacks(pos, cand, OFF, est, speed=V, dt=T, constraints=c, forecast=fc)
    for ia, ib in ((np.array([0, 0, 1]), np.array([1, 2, 3])), (np.array([2]), np.array([0]))):
        ref = S.pair_table(fb, ia, fb, ib, c, impl="numpy")
        got = S.pair_table(fb, ia, fb, ib, c, impl="numba")
        assert (ref > 0).mean() > 0.1 and (ref == 0).mean() > 0.1  # both sides exercised
        np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-9)
    sub = fb.take(np.arange(3))
    np.testing.assert_allclose(
        S.pair_table(sub, [1], fb.take(np.arange(3, 6)), [2], c),
        S.pair_table(sub, [1], fb.take(np.arange(3, 6)), [2], c, impl="numpy"),
        rtol=1e-12,
        atol=1e-9,
    )
    with pytest.raises(ValueError, match="impl"):
        S.pair_table(fb, [0], fb, [1], c, impl="fortran")


def test_gust_variance_of_a_sum_matches_dryden_monte_carlo():
    wind = DrydenWind()
    a = wind.coefficient(T)
    seq = dryden_sequence(wind, 12, 20000, dt=T, rng=np.random.default_rng(5))
    for n in (1, 3, 6, 12):
        s = seq[:n].sum(axis=0)
        want = S.gust_variance_steps(a, n)
        # sample variance of 20000 normals: relative sd sqrt(2/20000) = 1 %; 5 sd
        assert s.var() == pytest.approx(want, rel=0.05)
    assert S.gust_variance_steps(a, 1) == pytest.approx(1.0)


def test_estimate_margin_is_k_sigma_along_the_line_of_sight_capped():
    P = np.array([[[400.0**2, 0.0], [0.0, 10.0**2]]])
    los = np.array([[[1.0, 0.0], [0.0, 2.0], [1.0, 1.0]]])
    m = S.estimate_margin(P, los, k=3.0, cap=1e9)
    np.testing.assert_allclose(m[0], [1200.0, 30.0, 3 * np.sqrt((400**2 + 10**2) / 2)])
    assert S.estimate_margin(P, los)[0, 0] == S.MARGIN_CAP_M
    assert S.estimate_margin(np.full((1, 2, 2), np.nan), los)[0, 1] == S.MARGIN_CAP_M


def test_near_margin_is_the_root_of_its_equation():
    ks = np.array([0.0, 1.0, 30.0, 900.0, 5e3, 1e6, np.inf])
    r = np.array([1500.0, 1500.0, 1800.0, 1800.0, 9000.0, 9000.0, 9000.0])
    m = S.near_margin(ks / 3.0, r, k=3.0)
    fin = np.isfinite(ks)
    # m = k sigma (1 - m / r): the sigma of a point m nearer, scaled linearly with range
    np.testing.assert_allclose(m[fin], ks[fin] * (1.0 - m[fin] / r[fin]), rtol=1e-12, atol=1e-9)
    assert np.all(m[fin] < r[fin]) and m[-1] == r[-1]
    assert m[1] == pytest.approx(1.0, rel=1e-3)  # k sigma << r: the k-sigma margin
    assert np.all(np.diff(m[1:4]) > 0)


def test_near_side_sigma_shrinks_at_least_linearly_with_range():
    """The law behind near_margin: along the line of sight from the swarm, the CRLB standard
    deviation at a point m nearer is at most sigma(x_hat) (1 - m / r), for random approach
    paths (2-5 UAVs of width b, 1-80 steps of history, ML on mean bearings: no variance
    term), wherever r - m >= 2 b. The squared law of a fixed far baseline does not hold."""
    from aoaswarm.core import fisher
    from aoaswarm.core.noise import RangeDependentNoise

    noise = RangeDependentNoise()
    rng = np.random.default_rng(3)
    worst = {1: 0.0, 2: 0.0}
    for _ in range(80):
        M, b = rng.integers(2, 6), rng.uniform(200.0, 800.0)
        off = rng.uniform(-b / 2, b / 2, (M, 2))
        r0, steps = rng.uniform(1500.0, 12000.0), rng.integers(1, 80)
        a = rng.uniform(-np.pi, np.pi)
        d, nrm = np.array([np.cos(a), np.sin(a)]), np.array([-np.sin(a), np.cos(a)])
        j = np.arange(steps)[:, None]
        track = (r0 + V * T * j) * d + rng.uniform(-0.3, 0.3) * V * T * j * nrm
        sens = (track[:, None] + off[None]).reshape(-1, 2)
        cur = track[0] + off.mean(0)
        r = np.hypot(*cur)
        ell = -cur / r  # from the swarm toward the estimate (the origin)

        def sig(x, sens=sens, ell=ell):
            P = np.linalg.inv(fisher.fim(sens, x, noise, samples=20, variance_term=False))
            return np.sqrt(ell @ P @ ell)

        s0 = sig(np.zeros(2))
        for m in np.linspace(0.05, 0.95, 7) * r:
            if r - m >= 2 * b:
                for p in worst:
                    worst[p] = max(worst[p], sig(-m * ell) / (s0 * (1 - m / r) ** p))
    assert worst[1] <= 1.0, worst  # measured 0.96
    assert worst[2] > 1.2, worst  # measured 1.8: a long approach history is the baseline


def test_range_margins_uncapped_toward_r_low_and_capped_toward_r_high():
    """The orbit's range table: R_l + near_margin(sigma, |c - x|) - rmin, dc + rho +
    min(3 sigma, cap) - R_h (module docstring), for a covariance far above the cap."""
    rng = np.random.default_rng(12)
    B, M = 20, 2
    pos, head = _outside(rng, B, M, 3000.0, 1500.0)
    cand = head[..., None] + OFF
    est = np.zeros((B, 2))
    cov = np.broadcast_to(np.diag([500.0**2, 200.0**2]), (B, 2, 2))
    fb = S.fallbacks(pos, cand, OFF, est, speed=V, dt=T, constraints=C, cov=cov)
    rel = fb.centre
    dc = np.hypot(rel[..., 0], rel[..., 1])
    sig = np.sqrt((500.0 * rel[..., 0] / dc) ** 2 + (200.0 * rel[..., 1] / dc) ** 2)
    low = S.near_margin(sig, np.hypot(pos[..., 0], pos[..., 1])[..., None])  # the sensors' range
    assert low.max() > S.MARGIN_CAP_M  # the cap would bind here
    rho = fb.rho
    rmin = np.maximum(dc - rho, rho * np.cos(0.5 * C.u_max) - dc)
    want = np.maximum(C.r_low + low - rmin, 0.0) + np.maximum(
        dc + rho + np.minimum(3 * sig, S.MARGIN_CAP_M) - C.r_high, 0.0
    )
    np.testing.assert_allclose(fb.unary, want, rtol=1e-12, atol=1e-9)
    # an uninformative estimate: the margin is nearly the UAV's own range, the same for all
    # its candidates, so the least violation still ranks them by their orbit's range
    huge = np.broadcast_to(np.eye(2) * 1e14, (B, 2, 2))
    fh = S.fallbacks(pos, cand, OFF, est, speed=V, dt=T, constraints=C, cov=huge)
    np.testing.assert_array_equal(np.argmin(fh.unary, -1), np.argmax(rmin, -1))
    # no usable covariance: the cap on both sides
    fn = S.fallbacks(
        pos, cand, OFF, est, speed=V, dt=T, constraints=C, cov=np.full((B, 2, 2), np.nan)
    )
    want = np.maximum(C.r_low + S.MARGIN_CAP_M - rmin, 0.0)
    np.testing.assert_allclose(fn.unary, want, rtol=1e-12, atol=1e-9)


def test_outbound_turn_is_the_rollouts_next_step():
    rng = np.random.default_rng(13)
    pos, _, cand = _states(rng, 5, 3)
    est = np.broadcast_to(rng.normal(0, 100, (5, 1, 2)), (5, 3, 2))
    step = 2 * C.u_max / (N - 1)
    path, _ = S.rollout(
        pos, cand, OFF, est, speed=V, dt=T, u_max=C.u_max, steps=2, mode="outbound", grid_step=step
    )
    turn = S.outbound_turn(path[..., 1, :], cand, est[..., None, :], C.u_max, step)
    nxt = path[..., 1, :] + V * T * np.stack([np.cos(cand + turn), np.sin(cand + turn)], -1)
    np.testing.assert_allclose(nxt, path[..., 2, :], atol=1e-9)
    k = turn / step
    np.testing.assert_allclose(k, np.round(k), atol=1e-9)  # on the candidate grid


def _ctx(**kw):
    from aoaswarm.core.noise import RangeDependentNoise

    return PlanningContext(speed=V, dt=T, constraints=C, noise=RangeDependentNoise(), **kw)


@pytest.mark.parametrize("solver", ["exhaustive", "fast", "evolutionary"])
def test_safe_crto_never_chooses_a_violating_fallback(solver):
    """Property: whenever a solver reports a feasible joint choice, the brute-force orbit of
    every chosen heading keeps the range and every pair keeps c_low (random states)."""
    rng = np.random.default_rng(6)
    B, M = 30, 3
    pos, head = _outside(rng, B, M, 2500.0, 1200.0)
    est = rng.normal(0, 50, (B, 2))
    sol = optimize_headings(
        pos,
        head,
        est,
        _ctx(),
        solver=solver,
        safety=True,
        rng=np.random.default_rng(7),
        n_headings=N,
    )
    off = np.take(OFF, sol.index)
    path, _ = S.rollout(
        pos,
        sol.headings[..., None],
        off[..., None],
        np.broadcast_to(est[:, None], (B, M, 2)),
        speed=V,
        dt=T,
        u_max=C.u_max,
        steps=S.orbit_steps(C.u_max),
        mode="orbit",
    )
    rmin, dmin, _, _ = _path_minima(path, est)
    ok = sol.feasible
    assert 0.2 < ok.mean() < 1.0  # the states include unsafe ones, and safe ones are found
    assert np.all(rmin[ok] >= C.r_low - 1e-6)
    assert np.all(dmin[ok] >= C.c_low - 1e-6)


def test_safety_off_is_the_old_one_step_problem():
    rng = np.random.default_rng(8)
    pos = rng.uniform(-3000, 3000, (10, 3, 2))
    head = rng.uniform(-np.pi, np.pi, (10, 3))
    a = optimize_headings(pos, head, np.zeros((10, 2)), _ctx(), solver="exhaustive")
    b = optimize_headings(
        pos, head, np.zeros((10, 2)), _ctx(), solver="exhaustive", safety=False, cov=None
    )
    np.testing.assert_array_equal(a.index, b.index)
    pl = CRTOPlanner(safety="off")
    assert pl.safety is False and CRTOPlanner().safety is True
    with pytest.raises(ValueError, match="safety"):
        CRTOPlanner(safety="maybe")


def test_drift_tracker_recovers_the_mean_wind():
    wind = DrydenWind()
    rng = np.random.default_rng(9)
    B, M, K = 200, 2, 60
    tr = S.DriftTracker(wind, T, V)
    pos = np.zeros((B, M, 2))
    gust = wind.initial(rng.standard_normal((B, M)))
    for k in range(K):
        u = rng.uniform(-np.pi, np.pi, (B, M))
        pos = pos + V * T * np.stack([np.cos(u), np.sin(u)], -1) + wind.displacement(gust, T)
        gust = wind.step(gust, rng.standard_normal((B, M)), T)
        fc = tr.update(pos, u, k)
    want = 20.0 * T * np.array([np.cos(np.pi / 4), np.sin(np.pi / 4)])
    err = fc.drift - want  # along the wind only
    along = err @ np.array([np.cos(np.pi / 4), np.sin(np.pi / 4)])
    # the reported spread is the sd of the estimate: 400 samples, sd within 15 %
    assert along.std() == pytest.approx(fc.drift_sigma.mean(), rel=0.15)
    assert abs(along.mean()) < 4 * fc.drift_sigma.mean() / np.sqrt(B * M)


def test_straight_safe_plan_reports_and_never_raises_on_an_unsafe_start():
    from aoaswarm.planners.straight import StraightLinePlanner

    pl = StraightLinePlanner()
    ctx = _ctx()
    pl.reset(batch=1, n_uavs=1, context=ctx)
    view = SwarmView(
        positions=np.array([[[-1200.0, 0.0]]]),
        headings=np.zeros((1, 1)),
        estimate=np.zeros((1, 2)),
        info=np.eye(2)[None] * 1e-2,
    )
    u = pl.plan(view, ctx)
    assert np.all(np.isfinite(u)) and pl.last_unsafe.tolist() == [True]


def test_crto_keeps_the_committed_continuation_whatever_the_solver_finds():
    """A solver that searches badly (a GA of 2 x 1 generation) misses safe joint choices; with
    ``continuation`` the result is never lexicographically worse than the continuation, so
    it is safe wherever the continuation is. States: 3 UAVs 1.4-1.9 km from the estimate,
    close together; continuation: the best of the 2^M all-extreme-turn joint choices."""
    import itertools

    from aoaswarm.planners.crto.base import build_problem, lex_argmin

    rng = np.random.default_rng(14)
    B, M = 40, 3
    a = rng.uniform(-np.pi, np.pi, (B, 1)) + rng.uniform(-0.25, 0.25, (B, M))
    pos = rng.uniform(1400, 1900, (B, M))[..., None] * np.stack([np.cos(a), np.sin(a)], -1)
    head = rng.uniform(-np.pi, np.pi, (B, M))
    est = np.zeros((B, 2))
    ctx = _ctx()
    prob = build_problem(
        pos,
        head,
        est,
        speed=V,
        dt=T,
        constraints=C,
        noise=ctx.noise,
        samples=ctx.samples,
        n_headings=N,
        criterion="trace",
        safety=True,
    )
    combos = np.array(list(itertools.product([0, N - 1], repeat=M)))
    cont = combos[lex_argmin(*prob.evaluate(np.broadcast_to(combos, (B, *combos.shape))))]
    kw = dict(solver="evolutionary", safety=True, n_headings=N)
    kw["options"] = {"population": 2, "generations": 1}
    weak = optimize_headings(pos, head, est, ctx, rng=np.random.default_rng(1), **kw)
    sol = optimize_headings(
        pos, head, est, ctx, rng=np.random.default_rng(1), continuation=cont, **kw
    )
    vc, fc = prob.evaluate(cont)
    cont_safe = prob.max_term(cont) <= S.SLACK_M
    assert (cont_safe & ~weak.feasible).sum() >= 2  # the weak search misses safe choices
    assert np.all(sol.feasible[cont_safe])
    v, f = prob.evaluate(sol.index)
    assert not np.any((vc < v) | ((vc == v) & (fc < f)))
    ref = optimize_headings(pos, head, est, ctx, solver="exhaustive", safety=True, n_headings=N)
    assert np.all(sol.feasible <= ref.feasible)  # never safe where exhaustive finds nothing
    with pytest.raises(ValueError, match="continuation"):
        optimize_headings(pos, head, est, ctx, safety=True, continuation=cont[:, :2])


@pytest.mark.parametrize("wind", [False, True])
def test_crto_planner_continuation_is_the_committed_fallback(wind):
    """Calm: the extreme candidate in the committed orbit's direction; wind: the outbound
    fallback's next turn from the current state."""
    from aoaswarm.planners.crto.base import candidate_headings

    rng = np.random.default_rng(15)
    B, M = 6, 3
    pos, head = _outside(rng, B, M, 3000.0, 1500.0)
    est = rng.normal(0, 30, (B, 2))
    ctx = _ctx()
    pl = CRTOPlanner(solver="exhaustive", n_headings=N)
    pl.reset(batch=B, n_uavs=M, context=ctx)
    assert pl.continuation(pos, head, est, ctx, calm=True) is None  # nothing committed yet
    view = SwarmView(positions=pos, headings=head, estimate=est, info=np.eye(2)[None] * 1e-2)
    u = pl.plan(view, ctx, np.random.default_rng(0))
    sol = pl.solve(pos, head, est, ctx)
    e = np.broadcast_to(est[:, None], (B, M, 2))
    s = S.fallback_directions(pos, u[..., None], np.take(OFF, sol.index)[..., None], e, C.u_max)
    nxt = pos + V * T * np.stack([np.cos(u), np.sin(u)], -1)
    got = pl.continuation(nxt, u, est, ctx, calm=not wind)
    cand = candidate_headings(u, u_max=C.u_max, n_headings=N)
    h = np.take_along_axis(cand, got[..., None], -1)[..., 0]
    if wind:
        want = u + S.outbound_turn(nxt, u, e, C.u_max, 2 * C.u_max / (N - 1))
    else:
        want = u + s[..., 0] * C.u_max
    np.testing.assert_allclose(np.cos(h - want), 1.0, atol=1e-12)
