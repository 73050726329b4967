"""aoaswarm.env: the PettingZoo and Gymnasium API checks, seeding, episode ends, bad input."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("pettingzoo")
pytest.importorskip("gymnasium")

from gymnasium.utils.env_checker import check_env
from pettingzoo.test import parallel_api_test

import aoaswarm.env as ae
from aoaswarm.sim import preset


@pytest.mark.parametrize("action", ["discrete", "turn", "heading"])
def test_pettingzoo_parallel_api(action):
    env = ae.parallel_env("paper-2uav", steps=12, action=action)
    parallel_api_test(env, num_cycles=30)


@pytest.mark.parametrize("action", ["discrete", "turn"])
def test_gymnasium_check_env(action):
    env = ae.gym_env("paper-3uav", steps=6, action=action)
    check_env(env, skip_render_check=True)


def _play(env, seed, n):
    """Observations and rewards of ``n`` steps with actions from a generator seeded ``seed``."""
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    out_obs, out_rew = [np.stack([obs[a] for a in env.possible_agents])], []
    for _ in range(n):
        act = {a: int(rng.integers(env.action_space(a).n)) for a in env.agents}
        obs, rew, *_ = env.step(act)
        out_obs.append(np.stack([obs[a] for a in env.possible_agents]))
        out_rew.append([rew[a] for a in env.possible_agents])
    return np.array(out_obs), np.array(out_rew)


def test_same_seed_same_episode_other_seed_another():
    a, b = ae.parallel_env("paper-3uav", steps=10), ae.parallel_env("paper-3uav", steps=10)
    o1, r1 = _play(a, 5, 10)
    o2, r2 = _play(b, 5, 10)
    np.testing.assert_array_equal(o1, o2)
    np.testing.assert_array_equal(r1, r2)
    o3, _ = _play(a, 6, 10)
    assert not np.array_equal(o1, o3)
    # the episode of seed s is run 0 of run_simulation(seed=s): same start, same noise
    assert a.core.seed == 6


def test_reset_without_seed_continues_deterministically():
    a, b = ae.SwarmBatch("paper-2uav", steps=3), ae.SwarmBatch("paper-2uav", steps=3)
    seeds_a, seeds_b = [], []
    for env, seeds in ((a, seeds_a), (b, seeds_b)):
        env.reset(seed=11)
        for _ in range(3):
            env.reset()
            seeds.append(env.seed)
    assert seeds_a == seeds_b and len(set(seeds_a)) == 3
    c = ae.SwarmBatch("paper-2uav", steps=3)
    c.reset()
    assert c.seed == preset("paper-2uav").seed


def test_episode_ends_with_termination_at_k():
    env = ae.parallel_env("paper-2uav", steps=4)
    env.reset(seed=1)
    for k in range(4):
        _, rew, term, trunc, info = env.step({a: 15 for a in env.agents})
        assert all(v == (k == 3) for v in term.values()) and not any(trunc.values())
        assert set(rew) == set(env.possible_agents)
    assert env.agents == []
    res = info["uav_1"]["result"]
    assert res.positions.shape == (1, 5, 2, 2) and res.planner == "external"
    with pytest.raises(RuntimeError, match="reset"):
        env.step({"uav_1": 0, "uav_2": 0})


def test_observation_is_invariant_to_moving_and_rotating_the_scene():
    """Agent-frame features: the same scene shifted and rotated observes the same."""
    sc = preset("paper-2uav")
    ang, shift = 0.7, np.array([1234.0, -567.0])
    Rm = np.array([[np.cos(ang), -np.sin(ang)], [np.sin(ang), np.cos(ang)]])
    moved = sc.with_updates(
        {
            "swarm.start": [list(Rm @ np.array(p) + shift) for p in sc.swarm.start],
            "swarm.headings_deg": [90.0 + np.rad2deg(ang)],
            "emitter.position": list(shift),
        }
    )
    o1 = ae.SwarmBatch(sc, steps=2).reset(seed=3)
    o2 = ae.SwarmBatch(moved, steps=2).reset(seed=3)
    # the bearing noise is the same draw; the estimate rotates with the scene up to rounding
    np.testing.assert_allclose(o1, o2, rtol=1e-4, atol=1e-4)


def test_bad_input_names_the_argument():
    with pytest.raises(ValueError, match="action"):
        ae.SwarmBatch("paper-2uav", action="left")
    with pytest.raises(ValueError, match="safety_weight"):
        ae.SwarmBatch("paper-2uav", safety_weight=-1)
    with pytest.raises(ValueError, match="scenario"):
        ae.SwarmBatch(3.5)
    env = ae.SwarmBatch("paper-2uav", steps=2)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="discrete actions"):
        env.step(np.array([[31, 0]]))
    with pytest.raises(ValueError, match="shape"):
        env.step(np.array([0, 0]))
    penv = ae.parallel_env("paper-2uav", steps=2)
    penv.reset(seed=0)
    with pytest.raises(ValueError, match="uav_2"):
        penv.step({"uav_1": 0})
