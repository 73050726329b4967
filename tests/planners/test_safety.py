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


def _ctx(**kw):
    from aoaswarm.core.noise import RangeDependentNoise

    return PlanningContext(speed=V, dt=T, constraints=C, noise=RangeDependentNoise(), **kw)


@pytest.mark.parametrize("solver", ["exhaustive", "fast", "evolutionary"])
def test_safe_crto_never_chooses_a_violating_fallback(solver):
    """Property: whenever a solver reports a feasible joint choice, the brute-force orbit of
    every chosen heading keeps the range and every pair keeps c_low (random states)."""
    rng = np.random.default_rng(6)
    B, M = 30, 3
    pos = rng.uniform(-2500, 2500, (B, M, 2))
    pos += 1200.0 * pos / np.hypot(*np.moveaxis(pos, -1, 0))[..., None]
    head = rng.uniform(-np.pi, np.pi, (B, M))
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
