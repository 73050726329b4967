"""PettingZoo ``ParallelEnv`` of the closed loop: one agent per UAV, one run per episode.

Observations, actions, rewards and episode ends are those of :mod:`aoaswarm.env.core`
(:class:`~aoaswarm.env.core.SwarmBatch` with one run). ``infos[agent]`` holds the step's
team gain ``"gain"``, the agent's share ``"share"`` and its violation ``"violation_m"``;
after the last step also ``"result"`` (the :class:`~aoaswarm.sim.results.SimulationResult`).
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from .core import OBS_BOUND, SwarmBatch, obs_size


def agent_action_space(core: SwarmBatch) -> spaces.Space:
    """Discrete(n_headings), or a float64 Box of the turn / heading [rad]."""
    if core.action == "discrete":
        return spaces.Discrete(core.turns.size)
    lim = core.scenario.swarm.u_max if core.action == "turn" else np.pi
    return spaces.Box(-lim, lim, shape=(1,), dtype=np.float64)


def agent_observation_space(core: SwarmBatch) -> spaces.Box:
    return spaces.Box(-OBS_BOUND, OBS_BOUND, shape=(obs_size(core.n_uavs),), dtype=np.float32)


class SwarmParallelEnv(ParallelEnv):
    """The AOA swarm-localization loop as a PettingZoo parallel environment.

    Parameters
    ----------
    scenario : Scenario, preset name or TOML path, optional
        Default ``paper-3uav``.
    **options
        ``steps``, ``action`` (``"discrete"``, ``"turn"``, ``"heading"``), ``safety_weight``
        and ``run`` (the simulator's run index of the episodes, default 0); see
        :class:`~aoaswarm.env.core.SwarmBatch`.
    """

    metadata: ClassVar[dict] = {
        "name": "aoaswarm_v0",
        "render_modes": [],
        "is_parallelizable": True,
    }

    def __init__(self, scenario=None, *, run: int = 0, **options):
        self.core = SwarmBatch(scenario, runs=[int(run)], **options)
        self.possible_agents = list(self.core.agents)
        self.agents: list[str] = []
        self.render_mode = None
        self._obs_spaces = {a: agent_observation_space(self.core) for a in self.possible_agents}
        self._act_spaces = {a: agent_action_space(self.core) for a in self.possible_agents}
        self._obs: np.ndarray | None = None

    def observation_space(self, agent):
        return self._obs_spaces[agent]

    def action_space(self, agent):
        return self._act_spaces[agent]

    def _obs_dict(self):
        return {a: self._obs[0, i] for i, a in enumerate(self.possible_agents)}

    def reset(self, seed=None, options=None):
        self._obs = self.core.reset(seed)
        if seed is not None:
            for i, a in enumerate(self.possible_agents):
                self._act_spaces[a].seed(int(seed) + i)
        self.agents = list(self.possible_agents)
        return self._obs_dict(), {a: {} for a in self.agents}

    def step(self, actions):
        if not self.agents:
            raise RuntimeError("the episode is over: call reset()")
        missing = [a for a in self.agents if a not in actions]
        if missing:
            raise ValueError(f"`actions` lacks agents {missing}")
        arr = np.array([np.asarray(actions[a]).reshape(-1)[0] for a in self.possible_agents])
        self._obs, rew, done, info = self.core.step(arr[None])
        obs = self._obs_dict()
        rewards = {a: float(rew[0, i]) for i, a in enumerate(self.agents)}
        infos = {
            a: {
                "gain": float(info["gain"][0]),
                "share": float(info["share"][0, i]),
                "violation_m": float(info["violation_m"][0, i]),
            }
            for i, a in enumerate(self.agents)
        }
        if done:
            for a in self.agents:
                infos[a]["result"] = info["result"]
        terminations = {a: bool(done) for a in self.agents}
        truncations = {a: False for a in self.agents}
        if done:
            self.agents = []
        return obs, rewards, terminations, truncations, infos

    def state(self) -> np.ndarray:
        """Global state: every agent's observation, concatenated."""
        if self._obs is None:
            raise RuntimeError("call reset() first")
        return self._obs[0].reshape(-1).copy()

    def render(self):
        return None

    def close(self):
        pass
