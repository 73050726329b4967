"""Gymnasium single-agent face of the loop: one central agent decides the joint action.

Observation: every UAV's observation (:mod:`aoaswarm.env.core`) concatenated, ``M (4M+3)``
float32 values; action: ``MultiDiscrete([n_headings] * M)`` or a float64 Box ``(M,)`` of
turns / headings; reward: the team reward (sum of the agents' rewards); ``terminated`` after
K decisions, never truncated. ``info`` holds ``"gain"``, ``"share"`` ``(M,)``,
``"violation_m"`` ``(M,)`` and, at the end, ``"result"``.
"""

from __future__ import annotations

from typing import ClassVar

import gymnasium
import numpy as np
from gymnasium import spaces

from .core import OBS_BOUND, SwarmBatch, obs_size


class SwarmGymEnv(gymnasium.Env):
    """Centralized (joint action) Gymnasium environment; options as :class:`SwarmBatch`."""

    metadata: ClassVar[dict] = {"render_modes": []}

    def __init__(self, scenario=None, *, run: int = 0, **options):
        self.core = SwarmBatch(scenario, runs=[int(run)], **options)
        M = self.core.n_uavs
        self.observation_space = spaces.Box(-OBS_BOUND, OBS_BOUND, (M * obs_size(M),), np.float32)
        if self.core.action == "discrete":
            self.action_space = spaces.MultiDiscrete([self.core.turns.size] * M)
        else:
            lim = self.core.scenario.swarm.u_max if self.core.action == "turn" else np.pi
            self.action_space = spaces.Box(-lim, lim, shape=(M,), dtype=np.float64)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        if seed is not None:
            self.action_space.seed(int(seed))
        obs = self.core.reset(seed)
        return obs[0].reshape(-1), {}

    def step(self, action):
        obs, rew, done, info = self.core.step(np.asarray(action)[None])
        out = {k: v[0] for k, v in info.items() if k != "result"}
        if "result" in info:
            out["result"] = info["result"]
        return obs[0].reshape(-1), float(rew[0].sum()), bool(done), False, out
