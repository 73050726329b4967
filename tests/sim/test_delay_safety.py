"""Delay-aware central planning (issue 12, the delayed CRTO; planners.pending).

Unit tests: the planner's prediction of the state a delayed decision acts on is the
engine's state (calm air: exact), the command link clips and records a delayed command at
application time, the gust margin over the delay holds its quantile, the committed-step
check matches a brute-force sampling of the segments.

Closed loop (slow), CRTO fast, measured with :func:`aoaswarm.sim.evaluate_safety` (true
paths, steps and segments, DESIGN section 12):

- calm air, M = 2 and 3 (presets), ``compute_delay_s`` = 1, 2, 5 with the presets' estimator
  and 2 s also with the paper's localization (ML on mean bearings): **zero** violating runs at
  the issue's 200 runs x 200 steps (before the fix: 200/200 runs at every delay, BENCHMARKS
  per-M closed loop); no command clipped on arrival;
- negative controls: the same cases with ``delay_aware=False``, 8 runs each: most runs violate;
- paper-3uav-wind, 2 s (``WIND_RUNS`` x 200 steps, seed 1599): at most 0.1 % of run-steps
  below R_l or c_l and no pair below c_l / 2; measured 100 runs: 0.055 % (11 run-steps
  below R_l in 3 runs, worst range 982 m, closest pair 213 m; the undelayed CRTO at 200 runs:
  0.035 %, 938 m); the file at 200 runs passed (132 s wall at load ~11); with
  ``delay_aware=False``: 22.1 % of run-steps, 100/100 runs, a pair at 7 m, a range of 259 m;
- ``compute_delay_s="measured"`` (d = 1 here), 20 runs: 0 violating runs.

Cost at load ~11 beside a benchmark (2-core VM, 2026-12-17 20:55 UTC): the calm cases
13-33 s wall each at 200 runs, the negative controls 2-6 s, the wind case 132 s at 200 runs
(hence 100 here).
"""

from __future__ import annotations

import numpy as np
import pytest

from aoaswarm.core.angles import wrap_pi
from aoaswarm.dynamics.constraints import Constraints
from aoaswarm.errors import InputError
from aoaswarm.planners import pending
from aoaswarm.planners.base import Planner
from aoaswarm.planners.crto.planner import CRTOPlanner
from aoaswarm.planners.wind_forecast import gust_variance_steps, known_forecast
from aoaswarm.sim import preset, run_simulation
from aoaswarm.sim.comms import CommandLink


def _spy(monkeypatch):
    """Record every prediction: (step, rows, path, headings)."""
    calls = []
    orig = pending.PendingCommands.predict

    def spy(self, rows, positions, headings, step, d, **kw):
        path, heads = orig(self, rows, positions, headings, step, d, **kw)
        calls.append((step, rows, path.copy(), heads.copy()))
        return path, heads

    monkeypatch.setattr(pending.PendingCommands, "predict", spy)
    return calls


@pytest.mark.parametrize(
    ("name", "delay", "options"),
    [
        ("paper-3uav", 1.0, {}),
        ("paper-3uav", 2.0, {}),
        ("paper-3uav", 5.0, {}),
        ("paper-2uav", 2.0, {"solver": "exhaustive"}),
        # per-run calls (the solver draws random numbers): batch-1 views in run order
        ("paper-2uav", 2.0, {"random_starts": 1}),
    ],
)
def test_predicted_state_is_the_engine_state(monkeypatch, name, delay, options):
    calls = _spy(monkeypatch)
    sc = preset(name).with_updates({"runs": 3, "steps": 40, "seed": 5})
    res = run_simulation(sc, planner=CRTOPlanner(compute_delay_s=delay, **options))
    d = int(np.ceil(delay / sc.swarm.dt - 1e-9))
    per_run = options.get("random_starts", 0) > 0
    assert len(calls) == sc.steps * (sc.runs if per_run else 1)
    checked = 0
    for step, rows, path, heads in calls:
        assert path.shape[-2] == d + 1
        for j in range(min(d, sc.steps - step) + 1):  # index 0 is the view itself
            np.testing.assert_allclose(path[:, :, j], res.positions[rows, step + j], atol=1e-9)
            np.testing.assert_allclose(heads[:, :, j], res.headings[rows, step + j], atol=1e-9)
            checked += 1
    assert checked > sc.steps
    # each decision is flown as planned: no command is clipped when it arrives
    assert not np.any(res.violations.turn)


def test_delay_model_off_plans_from_the_view(monkeypatch):
    calls = _spy(monkeypatch)
    sc = preset("paper-2uav").with_updates({"runs": 2, "steps": 10, "seed": 5})
    run_simulation(sc, planner=CRTOPlanner(compute_delay_s=2.0, delay_aware=False))
    run_simulation(sc, planner=CRTOPlanner(compute_delay_s=0.0))
    assert calls == []  # no prediction without a delay model or without a delay


class _Ahead(Planner):
    """Central planner that always asks for a turn of 2 u_max from the view's heading."""

    name = "ahead"
    centralized = True

    def __init__(self, delay):
        self.delay = delay

    def plan(self, view, context, rng):
        return view.headings + 2.0 * context.constraints.u_max

    def decision_delay(self, context):
        return self.delay


def _turns(res):
    return np.asarray(wrap_pi(np.diff(res.headings[0, :, 0])))


def test_delayed_command_is_clipped_and_recorded_at_application(small2):
    sc = small2.with_updates(steps=8, runs=2, **{"swarm.dt": 1.0})
    um = sc.planning_context().constraints.u_max
    now = run_simulation(sc, planner=_Ahead(0.0))
    # d = 0: clipped at once against the heading the request was made from, and recorded
    np.testing.assert_allclose(_turns(now), um)
    np.testing.assert_allclose(now.violations.turn, um)
    late = run_simulation(sc, planner=_Ahead(1.0))  # d = 1
    dturn = _turns(late)
    assert dturn[0] == pytest.approx(0.0, abs=1e-12)  # no command yet: straight on
    # decision t (from heading u(t)) arrives at t + 1 where the UAV already turned by
    # u_max: 2 u_max from u(t) is u_max from u(t+1), flown unclipped, no violation
    np.testing.assert_allclose(dturn[1:], um)
    assert late.violations.turn[:, 0].max() == 0.0
    np.testing.assert_allclose(late.violations.turn[:, 1], um)  # the first: from straight
    assert not np.any(late.violations.turn[:, 2:])


def test_command_link_excess_is_against_the_heading_at_application():
    link = CommandLink(np.zeros((1, 1)), dt=1.0, u_max=0.1)
    ok = np.ones((1, 1), bool)
    h = np.zeros((1, 1))
    u0 = link.step(0, 2.0, np.full((1, 1), 0.25), ok, h)  # d = 2
    assert u0[0, 0] == 0.0 and link.excess[0, 0] == 0.0
    u1 = link.step(1, 2.0, np.full((1, 1), 0.05), ok, u0)
    assert u1[0, 0] == 0.0 and link.excess[0, 0] == 0.0
    u2 = link.step(2, 2.0, np.full((1, 1), 0.0), ~ok, u1)  # decision 0 arrives; 2 is lost
    assert u2[0, 0] == pytest.approx(0.1) and link.excess[0, 0] == pytest.approx(0.15)
    u3 = link.step(3, 2.0, np.full((1, 1), 0.0), ok, u2)  # decision 1: 0.05 from 0.1
    assert u3[0, 0] == pytest.approx(0.05) and link.excess[0, 0] == 0.0
    lost = link.step(4, 2.0, np.full((1, 1), 0.0), ok, u3)  # decision 2 lost: keep 1
    assert lost[0, 0] == pytest.approx(0.05) and link.excess[0, 0] == 0.0


def test_gust_margin_over_the_delay_holds_its_quantile():
    """m_d(n) against a seeded Monte Carlo of the Dryden gust sum G_{n+d} (20000 paths):
    the one-sided exceedance is GUST_QUANTILE's 1 %, sd sqrt(0.01 * 0.99 / 20000) = 0.07 %,
    for every point up to the capped horizon n + d <= n_c + d."""
    sc = preset("paper-3uav-wind")
    wind, dt = sc.wind_model(), sc.swarm.dt
    fc = known_forecast(wind, dt, (1, 1))
    d = 3
    dfc = pending.delayed_forecast(fc, d)
    a, kt, nc = fc.coefficient, fc.gust_sigma, fc.corr_steps
    n = np.arange(1, nc + 1)
    m = dfc.margin(n)[0, 0]
    z = 2.3263478740408408
    np.testing.assert_allclose(m, z * kt * np.sqrt(gust_variance_steps(a, n + d)), rtol=1e-12)
    np.testing.assert_allclose(dfc.margin(n - d)[0, 0], fc.margin(n)[0, 0], rtol=1e-12)
    assert dfc.margin([nc + 10])[0, 0, 0] == pytest.approx(m[-1])  # capped at n_c + d
    rng = np.random.default_rng(0)
    w = rng.standard_normal((20000, nc + d))
    g = np.empty_like(w)
    g[:, 0] = w[:, 0]
    for k in range(1, nc + d):
        g[:, k] = a * g[:, k - 1] + np.sqrt(1 - a * a) * w[:, k]
    G = kt * np.cumsum(g, axis=1)[:, n + d - 1]  # (paths, n)
    exceed = (G > m).mean(axis=0)
    assert np.all(np.abs(exceed - 0.01) < 4 * np.sqrt(0.01 * 0.99 / 20000)), exceed
    assert dfc.rows(slice(0, 1)).margin(n)[0, 0] == pytest.approx(m)


def test_committed_violation_matches_sampled_segments():
    c = Constraints(u_max=np.deg2rad(15), r_low=1000.0, r_high=20000.0, c_low=200.0, c_high=5e3)
    rng = np.random.default_rng(3)
    B, M, S = 64, 3, 4
    start = rng.uniform(-1800, 1800, (B, M, 1, 2))
    steps = rng.normal(0, 100, (B, M, S - 1, 2))
    path = np.concatenate([start, start + np.cumsum(steps, axis=2)], axis=2)
    est = np.zeros((B, 2))
    worst = pending.committed_violation(path, est, c)
    s = np.linspace(0, 1, 2001)[:, None]
    for b in range(B):
        ref = 0.0
        for j in range(S - 1):
            pts = path[b, :, j][:, None] * (1 - s) + path[b, :, j + 1][:, None] * s  # (M, K, 2)
            r = np.hypot(pts[..., 0], pts[..., 1])
            ref = max(ref, (c.r_low - r).max())
            for i in range(M):
                for k in range(i + 1, M):
                    dd = np.hypot(*(pts[i] - pts[k]).T)
                    ref = max(ref, (c.c_low - dd).max(), (dd - c.c_high).max())
        assert worst[b] == pytest.approx(max(ref, 0.0), abs=0.1)
    assert (worst > 0).any() and (worst == 0).any()
    none = pending.committed_violation(path, est, c, active=np.zeros((B, M), bool))
    assert not none.any()


def test_a_delay_known_only_after_the_decision_is_refused():
    class Timed(CRTOPlanner):
        measured_delay = True

    sc = preset("paper-2uav").with_updates({"runs": 1, "steps": 3})
    with pytest.raises(InputError, match="delay_aware"):
        run_simulation(sc, planner=Timed(compute_delay_s=1.0))
    run_simulation(sc, planner=Timed(compute_delay_s=1.0, delay_aware=False))


# -- closed loop ------------------------------------------------------------------------
#: the paper's localization (ML on the mean bearings; experiments.figures_base)
PAPER = {"estimator.kind": "ml", "estimator.scatter": False}
STEPS = 200  # the swarm reaches R_l at step ~90-110 from the presets' start
CALM_RUNS = 200
NEG_RUNS = 8
WIND_RUNS = 100  # (200 runs: 132 s wall at load ~11, module docstring)

CALM = [(m, delay, "preset") for m in (2, 3) for delay in (1.0, 2.0, 5.0)]
CALM += [(m, 2.0, "paper") for m in (2, 3)]


def _scenario(m, *, runs, seed, localization="preset", wind=False):
    name = "paper-3uav-wind" if wind else ("paper-2uav" if m == 2 else "paper-3uav")
    upd = {"runs": runs, "steps": STEPS, "seed": seed}
    return preset(name).with_updates({**upd, **(PAPER if localization == "paper" else {})})


@pytest.mark.slow
@pytest.mark.parametrize(("m", "delay", "localization"), CALM, ids=lambda v: str(v))
def test_delayed_crto_keeps_the_constraints_in_calm_air(m, delay, localization):
    sc = _scenario(m, runs=CALM_RUNS, seed=1500 + m, localization=localization)
    res = run_simulation(sc, planner=CRTOPlanner(solver="fast", compute_delay_s=delay))
    sf = res.safety
    assert sf.violating_runs == 0, sf.line()
    assert sf.min_pair_distance_m.min() >= sc.constraints.c_low - 1.0
    assert sf.min_range_m.min() >= sc.constraints.r_low - 1.0
    assert not np.any(res.violations.turn)  # flown as planned


@pytest.mark.slow
@pytest.mark.parametrize(("m", "delay", "localization"), CALM, ids=lambda v: str(v))
def test_negative_control_without_the_delay_model_violates(m, delay, localization):
    sc = _scenario(m, runs=NEG_RUNS, seed=1500 + m, localization=localization)
    res = run_simulation(
        sc, planner=CRTOPlanner(solver="fast", compute_delay_s=delay, delay_aware=False)
    )
    sf = res.safety
    assert sf.violating_runs >= NEG_RUNS // 2, sf.line()


@pytest.mark.slow
def test_delayed_crto_in_wind_keeps_the_constraints_almost_always():
    sc = _scenario(3, runs=WIND_RUNS, seed=1599, wind=True)
    res = run_simulation(sc, planner=CRTOPlanner(solver="fast", compute_delay_s=2.0))
    sf = res.safety
    low = sf.step_flags("collision") | sf.step_flags("range_low")
    assert low.mean() <= 1e-3, sf.line()
    assert sf.min_pair_distance_m.min() >= sc.constraints.c_low / 2, sf.line()


@pytest.mark.slow
def test_measured_delay_is_flown_safely():
    sc = _scenario(3, runs=20, seed=1600)
    res = run_simulation(sc, planner=CRTOPlanner(solver="fast", compute_delay_s="measured"))
    assert res.safety.violating_runs == 0, res.safety.line()
