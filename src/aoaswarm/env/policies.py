r"""Policies for :class:`~aoaswarm.env.core.SwarmBatch`: the baselines and a small learned one.

One interface: ``policy.reset(batch)`` after ``batch.reset(...)``, then
``actions = policy.act(observations, batch)`` with observations ``(B, M, 4M+3)`` and actions
``(B, M)`` in the batch's action mode. :func:`run_episode` plays one episode.

- :class:`PlannerPolicy` (``baseline("straight" | "crto" | "dcag", **options)``): the
  simulator's planner on the same :class:`~aoaswarm.planners.base.SwarmView` the simulator
  would give it (``batch.view``), with the same per-run generators; in ``"heading"`` mode the
  episode is then bit-identical to ``run_simulation`` with that planner (decision delays of
  central planners aside: the environment applies every action at once).
- :class:`LinearTurnPolicy`: :math:`\text{turn} = u_{max} \tanh(w^T o + b)`, one weight
  vector shared by every agent (its observation is in its own frame).
"""

from __future__ import annotations

import dataclasses
from abc import ABC, abstractmethod
from typing import NamedTuple

import numpy as np

from ..core.angles import wrap_pi
from ..dynamics.kinematics import candidate_headings
from ..planners.base import Planner, SwarmView
from ..planners.registry import make_planner
from ..sim.results import SimulationResult
from ..sim.streams import planner_rngs
from .core import SwarmBatch, obs_size

BASELINES = ("straight", "crto", "dcag")


class Policy(ABC):
    """Maps observations ``(B, M, d)`` to actions ``(B, M)`` of the batch's action mode."""

    name = "policy"

    def reset(self, batch: SwarmBatch) -> None:  # noqa: B027
        """Called after ``batch.reset`` (the episode's seed and runs are known then)."""

    @abstractmethod
    def act(self, observations: np.ndarray, batch: SwarmBatch) -> np.ndarray: ...


def headings_to_actions(headings, batch: SwarmBatch) -> np.ndarray:
    """Actions of the batch's mode that fly ``headings`` ``(B, M)`` (nearest candidate)."""
    u = np.asarray(headings, dtype=np.float64)
    if batch.action == "heading":
        return u
    head = batch.loop_step.state.headings
    if batch.action == "turn":
        u_max = batch.scenario.swarm.u_max
        return np.clip(np.asarray(wrap_pi(u - head)), -u_max, u_max)
    cand = candidate_headings(head, u_max=batch.scenario.swarm.u_max, n_headings=batch.turns.size)
    return np.argmin(np.abs(wrap_pi(cand - u[..., None])), axis=-1)


def turns_to_actions(turns, batch: SwarmBatch) -> np.ndarray:
    """Actions of the batch's mode for turns ``(B, M)`` in ``[-u_max, u_max]``."""
    u_max = batch.scenario.swarm.u_max
    t = np.clip(np.asarray(turns, dtype=np.float64), -u_max, u_max)
    if batch.action == "turn":
        return t
    if batch.action == "heading":
        return np.asarray(wrap_pi(batch.loop_step.state.headings + t))
    n = batch.turns.size
    if n == 1:
        return np.zeros(t.shape, dtype=np.int64)
    return np.rint((t + u_max) / (2 * u_max) * (n - 1)).astype(np.int64)


def _slice_view(view: SwarmView, b: int) -> SwarmView:
    """Run ``b`` of a view as a batch of one (every array field sliced)."""
    out = {}
    for f in dataclasses.fields(view):
        v = getattr(view, f.name)
        out[f.name] = v[b : b + 1] if isinstance(v, np.ndarray) and v.ndim >= 1 else v
    return SwarmView(**out)


class PlannerPolicy(Policy):
    """A planner of :mod:`aoaswarm.planners` (by name or instance) as a policy."""

    def __init__(self, planner, **options):
        self._make = (lambda: planner) if isinstance(planner, Planner) else None
        if self._make is None:
            make_planner(planner, **options)  # validate now
            self._make = lambda: make_planner(planner, **options)
        self.planner: Planner = self._make()
        self.name = self.planner.name
        self._rngs: list[np.random.Generator] = []

    def reset(self, batch: SwarmBatch) -> None:
        self.planner = self._make()
        self.planner.reset(batch=batch.batch, n_uavs=batch.n_uavs, context=batch.context)
        runs = batch.run_index if self.planner.per_run_rng else batch.run_index[:1]
        self._rngs = planner_rngs(batch.seed, runs)

    def act(self, observations, batch: SwarmBatch) -> np.ndarray:
        view, ctx, pl = batch.view, batch.context, self.planner
        if pl.per_run_rng:
            u = np.concatenate(
                [
                    np.asarray(pl.plan(_slice_view(view, b), ctx, rng))
                    for b, rng in enumerate(self._rngs)
                ]
            )
        else:
            u = np.asarray(pl.plan(view, ctx, self._rngs[0]), dtype=np.float64)
        return headings_to_actions(u, batch)


def baseline(name: str, **options) -> PlannerPolicy:
    """The ``straight``, ``crto`` or ``dcag`` planner as a policy."""
    if name not in BASELINES:
        raise ValueError(f"unknown baseline {name!r}; valid: {', '.join(BASELINES)}")
    return PlannerPolicy(name, **options)


class LinearTurnPolicy(Policy):
    r"""Turn :math:`u_{max} \tanh(w^T o + b)` per agent; ``params`` = ``[w, b]``.

    ``params`` has shape ``(4M+4,)`` (one policy) or ``(B, 4M+4)`` (one per run, e.g. a
    whole population evaluated in one batch).
    """

    name = "linear"

    def __init__(self, params):
        self.params = np.asarray(params, dtype=np.float64)
        if self.params.ndim not in (1, 2):
            raise ValueError(f"`params` must be 1-D or 2-D, got shape {self.params.shape}")

    @staticmethod
    def size(n_uavs: int) -> int:
        return obs_size(n_uavs) + 1

    def act(self, observations, batch: SwarmBatch) -> np.ndarray:
        o = np.asarray(observations, dtype=np.float64)
        if self.params.shape[-1] != o.shape[-1] + 1:
            raise ValueError(
                f"`params` has {self.params.shape[-1]} values; expected {o.shape[-1] + 1}"
            )
        p = self.params if self.params.ndim == 1 else self.params[:, None, :]
        z = (o * p[..., :-1]).sum(axis=-1) + p[..., -1]
        return turns_to_actions(batch.scenario.swarm.u_max * np.tanh(z), batch)


class Episode(NamedTuple):
    """One played episode: rewards ``(B, K, M)``, returns ``(B,)`` (team) and the result."""

    rewards: np.ndarray
    returns: np.ndarray
    result: SimulationResult


def run_episode(batch: SwarmBatch, policy: Policy, seed: int | None = None) -> Episode:
    """Reset ``batch`` with ``seed``, play ``policy`` to the end."""
    obs = batch.reset(seed)
    policy.reset(batch)
    rewards = np.empty((batch.batch, batch.steps, batch.n_uavs))
    for k in range(batch.steps):
        obs, rewards[:, k], done, info = batch.step(policy.act(obs, batch))
    assert done
    return Episode(rewards, rewards.sum(axis=(1, 2)), info["result"])
