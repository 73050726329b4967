"""aoaswarm.env is aoaswarm.sim: same headings, same paths, estimates and rewards; baselines
in the env reproduce their run_simulation RMSE; the reward's information shares."""

from __future__ import annotations

import numpy as np
import pytest

import aoaswarm.env as ae
from aoaswarm.env.core import agent_information, information_shares, log_gain
from aoaswarm.sim import preset, run_simulation


def _replay(sc, res, action="heading"):
    """Fly ``res``'s headings through a SwarmBatch of the same runs; per-step records."""
    env = ae.SwarmBatch(sc, runs=res.runs, action=action)
    env.reset(seed=res.seed)
    K = res.steps
    pos = [env.loop_step.state.positions.copy()]
    est = [env.loop_step.view.estimate.copy()]
    rew, info = [], []
    for t in range(K):
        _, r, done, inf = env.step(res.headings[:, t + 1])
        pos.append(env.loop_step.state.positions.copy())
        est.append(env.loop_step.view.estimate.copy())
        rew.append(r)
        info.append(inf)
    assert done
    return env, np.stack(pos, 1), np.stack(est, 1), np.stack(rew, 1), info


@pytest.mark.parametrize(
    "name, planner, options",
    [
        ("paper-3uav", "crto", {}),
        ("paper-3uav-wind", "straight", {}),
        ("paper-2uav", "dcag", {}),
    ],
)
def test_same_headings_give_bit_identical_paths_estimates_and_rewards(name, planner, options):
    sc = preset(name).with_updates(runs=3, steps=25, seed=4)
    res = run_simulation(sc, planner, planner_options=options)
    env, pos, est, rew, info = _replay(sc, res)
    np.testing.assert_array_equal(pos, res.positions)
    np.testing.assert_array_equal(est, res.estimates[..., :2])
    np.testing.assert_array_equal(env.result.estimates, res.estimates)
    np.testing.assert_array_equal(env.result.crlb_trace, res.crlb_trace)
    # team reward = the log-CRLB drop of the simulator's bound minus the true-path penalty
    gain = np.log(res.crlb_trace[:, :-1]) - np.log(res.crlb_trace[:, 1:])
    v = res.violations
    pen = v.range_true.sum(-1) + v.pair.sum(-1)  # each pair's violation, halved to 2 UAVs
    np.testing.assert_allclose(rew.sum(-1), gain - pen / 100.0, rtol=1e-12, atol=1e-15)
    assert np.all(gain > 0)  # information only grows on this approach
    # each agent's part: its share of the gain, the shares a partition of 1
    share = np.stack([i["share"] for i in info], 1)
    np.testing.assert_allclose(share.sum(-1), 1.0, rtol=1e-12)
    assert np.all(share > 0)


def test_crto_in_discrete_mode_flies_the_same_grid():
    """CRTO picks candidates of the grid, so the nearest-candidate action is its heading."""
    sc = preset("paper-3uav").with_updates(runs=2, steps=15, seed=9)
    res = run_simulation(sc, "crto")
    ep = ae.run_episode(ae.SwarmBatch(sc, runs=2, action="discrete"), ae.baseline("crto"), 9)
    np.testing.assert_array_equal(ep.result.positions, res.positions)


@pytest.mark.parametrize("name", ["straight", "crto", "dcag"])
def test_baselines_reproduce_their_run_simulation_rmse(name):
    sc = preset("paper-3uav" if name != "dcag" else "paper-2uav").with_updates(
        runs=4, steps=40, seed=21
    )
    res = run_simulation(sc, name)
    ep = ae.run_episode(ae.SwarmBatch(sc, runs=4, action="heading"), ae.baseline(name), seed=21)
    np.testing.assert_array_equal(ep.result.rmse, res.rmse)
    np.testing.assert_array_equal(ep.result.positions, res.positions)
    # and it is a real localization: the error fell
    assert res.rmse[-1] < 0.5 * res.rmse[0]


def test_shares_are_the_first_order_drop_of_the_trace():
    """tr(B J_i B) = -d/de tr((J + e J_i)^-1) at e = 0 (central differences)."""
    rng = np.random.default_rng(3)
    sc = preset("paper-3uav")
    ctx = sc.planning_context()
    pos = rng.uniform(-9000, 9000, (4, 3, 2))
    emitter = rng.uniform(-500, 500, (4, 2))
    J_i = agent_information(pos, emitter, ctx.noise, 50, True)
    J_acc = J_i.sum(1) + np.eye(2) * 1e-6
    w = information_shares(J_i, J_acc)
    h = 1e-4
    d = np.empty((4, 3))
    for i in range(3):
        plus = np.trace(np.linalg.inv(J_acc + h * J_i[:, i]), axis1=-2, axis2=-1)
        minus = np.trace(np.linalg.inv(J_acc - h * J_i[:, i]), axis1=-2, axis2=-1)
        d[:, i] = -(plus - minus) / (2 * h)
    np.testing.assert_allclose(w, d / d.sum(1, keepdims=True), rtol=1e-6)
    # a 4x4 (constant-velocity) J: the position block of the inverse is used
    J4 = np.zeros((4, 4, 4))
    J4[:, :2, :2] = J_acc
    J4[:, 2:, 2:] = np.eye(2) * 3.0
    J4[:, :2, 2:] = J4[:, 2:, :2] = 1e-4 * np.eye(2)
    assert np.all(np.linalg.eigvalsh(J4) > 0)
    w4 = information_shares(J_i, J4)
    B = np.linalg.inv(J4)[:, :2, :2]
    g = np.trace(B[:, None] @ J_i @ B[:, None], axis1=-2, axis2=-1)
    np.testing.assert_allclose(w4, g / g.sum(1, keepdims=True), rtol=1e-12)


def test_log_gain_and_penalty_edges():
    np.testing.assert_array_equal(
        log_gain([np.inf, 4.0, 2.0], [1.0, np.inf, 1.0]), [0, 0, np.log(2)]
    )
    env = ae.SwarmBatch(preset("paper-2uav"), steps=1, safety_weight=0.0)
    env.reset(seed=0)
    _, r, _, info = env.step(np.array([[15, 15]]))
    np.testing.assert_allclose(r.sum(), info["gain"][0], rtol=1e-12)


def test_batch_mode_equals_single_runs():
    """Run b of a batch is the one-run episode with run index b."""
    sc = preset("paper-2uav").with_updates(steps=12)
    batch = ae.run_episode(ae.SwarmBatch(sc, runs=[0, 1, 2]), ae.baseline("straight"), seed=8)
    for b in range(3):
        one = ae.run_episode(ae.SwarmBatch(sc, runs=[b]), ae.baseline("straight"), seed=8)
        np.testing.assert_array_equal(one.rewards[0], batch.rewards[b])
        np.testing.assert_array_equal(one.result.positions[0], batch.result.positions[b])
