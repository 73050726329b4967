"""Comms model (latency, loss, range limit) and the delay of central decisions."""

import numpy as np
import pytest

from aoaswarm.planners.base import Planner
from aoaswarm.sim import run_simulation
from aoaswarm.sim.comms import CommsModel, CommsState, Message


def _msg(pos, head, ok, t):
    return Message(pos, head, np.zeros(head.shape), ok, t)


def test_latency_delivers_l_steps_late_and_loss_keeps_the_last():
    B, M = 1, 3
    model = CommsModel(latency_steps=2, leader=0)
    p0 = np.zeros((B, M, 2))
    st = CommsState(model, p0, np.zeros((B, M)))
    ok_all = np.ones((B, M, M), bool)
    for t in range(1, 6):
        pos = np.full((B, M, 2), float(t))
        ok = ok_all.copy()
        if t == 3:
            ok[0, 0, 1] = False  # UAV 1 misses UAV 2's message sent at t = 3
        arrived = st.exchange(_msg(pos, np.zeros((B, M)), ok, t), pos, np.zeros((B, M)))
        assert (arrived is None) == (t <= 2)
        known = st.positions[0, 0, :, 0]  # what UAV 1 believes
        assert known[0] == t  # itself: exact and current
        expected_other = max(t - 2, 0)
        assert known[2] == expected_other
        # the lost message (sent at 3, due at 5) leaves the value sent at 2
        assert known[1] == (2 if t == 5 else expected_other)


def test_range_limit_and_loss_rate():
    model = CommsModel(loss_prob=0.25, range_limit=1000.0, leader=0)
    B, M = 4000, 3
    pos = np.zeros((B, M, 2))
    pos[:, 2, 0] = 5000.0  # UAV 3 out of range of both others
    z = np.random.default_rng(3).standard_normal((B, model.n_draws(M)))
    ok, cmd = model.delivered(pos, z)
    assert np.all(ok[:, [0, 1], 2] == False) and np.all(ok[:, 2, [0, 1]] == False)  # noqa: E712
    assert np.all(ok[:, np.arange(M), np.arange(M)])
    # loss frequency of the in-range link: binomial(4000, 0.25), sd = sqrt(p(1-p)/n) = 0.0068
    lost = 1.0 - ok[:, 0, 1].mean()
    assert abs(lost - 0.25) < 4.5 * np.sqrt(0.25 * 0.75 / B)
    assert np.all(~cmd[:, 2]) and np.all(cmd[:, 0])  # leader always has its own command


@pytest.mark.parametrize("distributed", [False, True])
def test_lost_bearings_are_missing_from_the_update(monkeypatch, small3, distributed):
    from aoaswarm.sim import estimation

    masks = []
    orig = estimation.LoopEstimator.update

    def spy(self, sensors, bearings, mask=None, scatter=None):
        masks.append(np.ones(bearings.shape, bool) if mask is None else mask.copy())
        return orig(self, sensors, bearings, mask, scatter)

    monkeypatch.setattr(estimation.LoopEstimator, "update", spy)
    sc = small3.with_updates(
        {"runs": 40, "steps": 20, "comms.loss_prob": 0.3, "comms.latency_steps": 2}
    ).with_updates({"estimator.distributed": distributed})
    run_simulation(sc)
    m = np.stack(masks)  # (steps, nodes, M)
    assert m.shape == (20, 40 * (3 if distributed else 1), 3)
    # latency 2: at t = 1 and 2 nothing from the others has arrived (only the step-0
    # exchange, already used to start); afterwards each link is lost with p = 0.3
    own = np.tile(np.eye(3, dtype=bool), (40, 1)) if distributed else np.eye(3, dtype=bool)[0]
    np.testing.assert_array_equal(m[:2], np.broadcast_to(own, m[:2].shape))
    assert np.all(m[:, own] if distributed else m[..., 0])  # own bearing always used
    others = m[2:][:, ~own] if distributed else m[2:, :, 1:]
    n = others.size  # binomial: sd of the loss rate sqrt(p (1 - p) / n)
    assert abs((1.0 - others.mean()) - 0.3) < 4.5 * np.sqrt(0.21 / n)


class _Central(Planner):
    """Central planner that commands +/- u_max alternately; delay given in seconds."""

    name = "central"
    centralized = True

    def __init__(self, delay):
        self.delay = delay
        self.k = 0

    def plan(self, view, context, rng):
        self.k += 1
        sign = 1.0 if self.k % 2 else -1.0
        return view.headings + sign * context.constraints.u_max

    def decision_delay(self, context):
        return self.delay(self.k) if callable(self.delay) else self.delay


def test_central_decision_applied_d_steps_later(small2):
    sc = small2.with_updates(steps=10, runs=2, **{"swarm.dt": 1.0})
    u_max = np.deg2rad(15.0)
    now = run_simulation(sc, planner=_Central(0.0))
    dturn = np.diff(now.headings[0, :, 0])
    np.testing.assert_allclose(dturn, u_max * np.array([1, -1] * 5))
    late = run_simulation(sc, planner=_Central(2.5))  # d = ceil(2.5 / 1) = 3 steps
    dturn = np.diff(late.headings[0, :, 0])
    # no command for 3 steps: straight on; then decision t is applied at t + 3, each a
    # turn toward the command from the current heading, at most u_max
    np.testing.assert_allclose(dturn[:3], 0.0, atol=1e-12)
    cmd = np.pi / 2 + u_max * np.array([1, -1] * 5)  # commands relative to the headings then
    assert np.all(np.abs(dturn) <= u_max + 1e-12)
    assert dturn[3] == pytest.approx(u_max)  # decision 0 (+u_max from heading pi/2)
    assert late.headings[0, 4, 0] == pytest.approx(cmd[0])
    assert not np.allclose(now.positions, late.positions)


def test_measured_variable_delay(small2):
    # a delay that changes per decision (e.g. measured compute time) is read every step
    sc = small2.with_updates(steps=8, runs=1)
    res = run_simulation(sc, planner=_Central(lambda k: 0.0 if k > 4 else 10.0))
    dturn = np.diff(res.headings[0, :, 0])
    np.testing.assert_allclose(dturn[:4], 0.0, atol=1e-12)  # decisions 1-4 are 10 steps late
    assert np.any(np.abs(dturn[4:]) > 0)  # decision 5 onward applies at once


class _Slow(_Central):
    measured_delay = True

    def plan(self, view, context, rng):
        import time

        time.sleep(0.25)
        return super().plan(view, context, rng)


def test_measured_compute_time_delays_the_decision(small2):
    # 0.25 s of compute per decision with T = 0.1 s: d = ceil(0.25.. / 0.1) >= 3 steps
    sc = small2.with_updates(steps=6, runs=1, **{"swarm.dt": 0.1})
    res = run_simulation(sc, planner=_Slow(0.0))
    dturn = np.diff(res.headings[0, :, 0])
    np.testing.assert_allclose(dturn[:3], 0.0, atol=1e-12)
    assert res.decision_time_s >= 0.25
