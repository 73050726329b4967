"""Engine: exact kinematics, turn limit and constraints at every step, truth never leaks."""

import numpy as np
import pytest

from aoaswarm.core.angles import wrap_pi
from aoaswarm.dynamics import DrydenWind
from aoaswarm.dynamics.constraints import pair_violation
from aoaswarm.planners.base import Planner
from aoaswarm.planners.straight import StraightLinePlanner
from aoaswarm.sim import MotionState, motion_step, run_simulation, simulate_runs


def test_motion_step_is_exact_and_pure():
    rng = np.random.default_rng(0)
    p = rng.normal(0, 1000, (4, 3, 2))
    u0 = rng.uniform(-np.pi, np.pi, (4, 3))
    e = np.array([[1.0, 2.0, 3.0, -4.0]] * 4)
    st = MotionState(p.copy(), u0.copy(), e.copy())
    u1 = u0 + 0.1
    nxt = motion_step(st, u1, speed=100.0, dt=2.0)
    np.testing.assert_array_equal(st.positions, p)  # inputs untouched
    np.testing.assert_array_equal(st.emitter, e)
    np.testing.assert_allclose(nxt.positions[..., 0], p[..., 0] + 200.0 * np.cos(u1), rtol=1e-15)
    np.testing.assert_allclose(nxt.positions[..., 1], p[..., 1] + 200.0 * np.sin(u1), rtol=1e-15)
    np.testing.assert_allclose(nxt.emitter, [[7.0, -6.0, 3.0, -4.0]] * 4)
    np.testing.assert_array_equal(nxt.headings, u1)


def test_motion_step_wind_is_eq44():
    wind = DrydenWind(mean=20.0, gain=10.0, direction=np.pi / 4, scale_length=533.0, airspeed=100.0)
    st = MotionState(np.zeros((1, 2, 2)), np.zeros((1, 2)), np.zeros((1, 4)))
    w0 = np.array([[0.5, -1.0]])
    s1 = motion_step(st, np.zeros((1, 2)), speed=100.0, dt=1.0, wind=wind, normals=w0)
    q = (20.0 + 10.0 * w0[0]) / np.sqrt(2.0)  # gust(0) = w(0)
    np.testing.assert_allclose(s1.positions[0, :, 0], 100.0 + q)
    np.testing.assert_allclose(s1.positions[0, :, 1], q)
    w1 = np.array([[2.0, 0.0]])
    s2 = motion_step(s1, np.zeros((1, 2)), speed=100.0, dt=1.0, wind=wind, normals=w1)
    a = np.exp(-100.0 / 533.0)
    np.testing.assert_allclose(s2.gust, a * w0 + np.sqrt(1 - a * a) * w1)
    np.testing.assert_allclose(
        s2.positions[0, :, 0] - s1.positions[0, :, 0],
        100.0 + (20.0 + 10.0 * s2.gust[0]) / np.sqrt(2),
    )
    with pytest.raises(ValueError, match="rng"):
        motion_step(st, np.zeros((1, 2)), speed=1.0, dt=1.0, wind=wind)


def _check_constraints_every_step(res):
    sc = res.scenario
    c = sc.constraint_set()
    u = res.headings
    turn = np.abs(wrap_pi(np.diff(u, axis=1)))
    assert np.all(turn <= c.u_max + 1e-12), "turn limit (eq. 39) broken"
    # recorded violations are the true ones of the reached positions
    nxt = res.positions[:, 1:]
    np.testing.assert_allclose(res.violations.pair, pair_violation(nxt, c), atol=1e-9)
    r_true = np.hypot(*(nxt - res.emitter[:, 1:, None]).transpose(3, 0, 1, 2))
    v_true = np.maximum(c.r_low - r_true, 0) + np.maximum(r_true - c.r_high, 0)
    np.testing.assert_allclose(res.violations.range_true, v_true, atol=1e-9)
    r_est = np.hypot(*(nxt - res.estimates[:, :-1, None, :2]).transpose(3, 0, 1, 2))
    v_est = np.maximum(c.r_low - r_est, 0) + np.maximum(r_est - c.r_high, 0)
    np.testing.assert_allclose(res.violations.range, v_est, atol=1e-9)


def test_straight_line_respects_constraints_or_takes_least_violation(small3):
    res = run_simulation(small3.with_updates(steps=40, runs=4, **{"swarm.n_headings": 7}))
    _check_constraints_every_step(res)
    # least violation: redo each decision by brute force over the same candidate set
    sc = res.scenario
    c = sc.constraint_set()
    step = sc.swarm.speed * sc.swarm.dt
    offs = np.linspace(-c.u_max, c.u_max, 7)
    for b in range(res.runs):
        for t in range(res.steps):
            pos, u, est = res.positions[b, t], res.headings[b, t], res.estimates[b, t, :2]
            chosen = []
            for i in range(sc.n_uavs):
                beta = np.arctan2(*(est - pos[i])[::-1])
                direct = u[i] + np.clip(wrap_pi(beta - u[i]), -c.u_max, c.u_max)
                cands = np.concatenate([[direct], u[i] + offs])
                nxt = pos[i] + step * np.stack([np.cos(cands), np.sin(cands)], -1)
                r = np.hypot(*(nxt - est).T)
                v = np.maximum(c.r_low - r, 0) + np.maximum(r - c.r_high, 0)
                for q in chosen:
                    dd = np.hypot(*(nxt - q).T)
                    v = v + np.maximum(c.c_low - dd, 0) + np.maximum(dd - c.c_high, 0)
                got = res.positions[b, t + 1, i]
                v_got = v[np.argmin(np.hypot(*(nxt - got).T))]
                assert v_got <= v.min() + 1e-6
                chosen.append(got)


class _WildPlanner(Planner):
    """Asks for a 90 degree turn every step (beyond the 15 degree limit)."""

    name = "wild"

    def plan(self, view, context, rng):
        return view.headings + np.pi / 2


def test_excess_turns_are_clipped_and_reported(small2):
    res = run_simulation(small2.with_updates(steps=5), planner=_WildPlanner())
    u_max = np.deg2rad(15.0)
    np.testing.assert_allclose(np.diff(np.unwrap(res.headings, axis=1), axis=1), u_max)
    np.testing.assert_allclose(res.violations.turn, np.pi / 2 - u_max)
    assert res.planner == "wild" and res.scenario.planner.name == "wild"


class _BadShapePlanner(Planner):
    name = "bad"

    def plan(self, view, context, rng):
        return np.zeros(3)


def test_planner_output_is_checked(small2):
    with pytest.raises(ValueError, match="planner 'bad' returned headings of shape"):
        run_simulation(small2, planner=_BadShapePlanner())


class _SpyPlanner(StraightLinePlanner):
    def __init__(self):
        super().__init__()
        self.views = []

    def plan(self, view, context, rng):
        self.views.append(view)
        return super().plan(view, context, rng)


TRUTH = (1234.5, -678.25)


@pytest.mark.parametrize("upd", [{}, {"comms.loss_prob": 0.2, "estimator.distributed": True}])
def test_truth_never_reaches_planner_or_estimator(monkeypatch, small3, upd):
    from aoaswarm.sim import estimation

    calls = []
    orig_start, orig_update = estimation.LoopEstimator.start, estimation.LoopEstimator.update

    def spy(orig):
        def f(self, *args):
            calls.append(args)
            return orig(self, *args)

        return f

    monkeypatch.setattr(estimation.LoopEstimator, "start", spy(orig_start))
    monkeypatch.setattr(estimation.LoopEstimator, "update", spy(orig_update))
    sc = small3.with_updates({"emitter.position": list(TRUTH), **upd})
    spy_planner = _SpyPlanner()
    res = run_simulation(sc, planner=spy_planner)
    assert len(spy_planner.views) == sc.steps and len(calls) == sc.steps + 1
    arrays = [a for args in calls for a in args if isinstance(a, np.ndarray)]
    for v in spy_planner.views:
        arrays += [
            getattr(v, f)
            for f in (
                "positions",
                "headings",
                "estimate",
                "info",
                "local_positions",
                "local_headings",
                "local_estimates",
            )
        ]
    for a in arrays:
        assert not np.any(np.isin(a, TRUTH)), "the emitter truth entered a view or an update"
    # the views hold the estimator's output, which is not the truth
    np.testing.assert_array_equal(spy_planner.views[3].estimate, res.estimates[:, 3, :2])


def test_static_and_cv_emitters(small2):
    res = run_simulation(small2.with_updates(steps=6))
    np.testing.assert_array_equal(res.emitter, 0.0)
    cv = small2.with_updates({"emitter.motion": "cv", "emitter.velocity": [10.0, -5.0], "steps": 6})
    res = run_simulation(cv)
    k = np.arange(7)
    np.testing.assert_allclose(res.emitter[0], np.stack([10.0 * k, -5.0 * k], -1))
    assert res.estimates.shape[-1] == 4  # cv filter state
    assert np.all(np.isfinite(res.crlb_trace[:, 2:]))


def test_simulate_runs_validates_indices(small2):
    with pytest.raises(ValueError, match="`runs` must hold at least one"):
        simulate_runs(small2, [])
    with pytest.raises(ValueError, match="non-negative"):
        simulate_runs(small2, [-1])
