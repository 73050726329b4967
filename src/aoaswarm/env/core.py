r"""The closed loop of :mod:`aoaswarm.sim` as a batched multi-agent environment.

:class:`SwarmBatch` steps ``B`` Monte Carlo runs of one scenario together through
:func:`aoaswarm.sim.engine.loop_steps` -- the simulator's own loop, not a second one -- with
one agent per UAV. It is the documented **batch mode**: observations, actions and rewards
are arrays with a leading batch axis. :class:`~aoaswarm.env.parallel.SwarmParallelEnv` is its
one-run PettingZoo face, :class:`~aoaswarm.env.gym.SwarmGymEnv` the centralized Gymnasium one.

**Observation** of agent ``a`` (what DCAG sees, :mod:`aoaswarm.planners.dcag`: the comms
model's ``local_positions[a]``, ``local_headings[a]``, ``local_estimates[a]``; plus the
covariance of its own estimate), in its own frame -- origin at its position, x axis along its
heading -- so the features do not change when the whole scene is rotated or shifted
(:math:`R_h` = ``constraints.r_high``, :math:`\psi = u_a`)::

    r_a / R_h, cos(phi_a - psi), sin(phi_a - psi)          own range, bearing to its estimate
    for each other UAV j (order a+1, a+2, ... cyclic):
        R(-psi) (p_j - p_a) / R_h (2 values),               where it is
        cos(u_j - psi), sin(u_j - psi)                      and where it heads
    log1p(s_1 / 100 m), log1p(s_2 / 100 m), rho            its estimate's covariance in its
                                                           frame: std devs, correlation
    t / K                                                  time

``4 M + 3`` values (float32, clipped to +-1e6; NaN, which a finite loop never gives, -> 0).

**Action** (``action=``): ``"discrete"`` (default) -- index ``k`` of the candidate turns
``linspace(-u_max, u_max, n_headings)`` (the CRTO / DCAG grid, ``candidate_headings``);
``"turn"`` -- a continuous turn in ``[-u_max, u_max]`` [rad]; ``"heading"`` -- the next
absolute heading [rad] (what the simulator's planners return; the loop clips it to the turn
limit). The baselines (:mod:`aoaswarm.env.policies`) give exactly their planner's headings in
``"heading"`` mode.

**Reward** of agent ``i`` for the move ``t -> t+1``:

.. math::
    r_i = w_i \, G - \lambda \, s_i, \qquad
    G = \ln \mathrm{tr}\, J_{acc}(t)^{-1} - \ln \mathrm{tr}\, J_{acc}(t+1)^{-1}, \qquad
    w_i = \frac{\mathrm{tr}(B J_i B)}{\sum_j \mathrm{tr}(B J_j B)}

:math:`G` is the team's information gain: the drop of the log CRLB trace along the true paths
(``SimulationResult.crlb_trace``, the simulator's ``TruthBound``), so an episode's summed
reward telescopes to :math:`\ln(\mathrm{tr}_0 / \mathrm{tr}_K)` minus the penalties.
:math:`w_i` is agent ``i``'s first-order share of it: :math:`J_i` is the Fisher information of
its ``N`` bearings at ``t+1`` (DESIGN section 4), :math:`B` the position block of
:math:`J_{acc}(t+1)^{-1}`, and :math:`-\mathrm{tr}(B J_i B)` the derivative of the trace
along :math:`J_i`; the shares sum to 1. The **safety penalty** (:math:`\lambda` =
``safety_weight``, default 1 per 100 m): :math:`s_i` = [the true range's violation of
``[r_low, r_high]`` + half of each violation of ``[c_low, c_high]`` by a pair containing
``i``] / 100 m, at the true positions of ``t+1`` (the simulator's ``Violations.range_true``
and ``pair``).

**Episodes** end after ``K = scenario.steps`` decisions: every agent is *terminated* then
(the mission is over; ``t / K`` is observed), never truncated.

**Seeds.** ``reset(seed=s)`` runs the simulator's runs ``runs`` (default ``0..B-1``) of seed
``s``: episode ``b`` is run ``b`` of ``run_simulation(scenario, seed=s)``. Without a seed the
first episode uses ``scenario.seed`` and each later one the next draw of a generator seeded
from the last given seed.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..core import fisher
from ..core.angles import wrap_pi
from ..dynamics.constraints import pair_violation, range_violation
from ..dynamics.kinematics import candidate_headings
from ..planners.base import SwarmView
from ..sim import Scenario, load_scenario, preset
from ..sim.engine import LoopStep, loop_steps
from ..sim.results import SimulationResult

ACTIONS = ("discrete", "turn", "heading")
#: metres of violation that cost one unit of reward (times ``safety_weight``)
PENALTY_SCALE_M = 100.0
#: covariance features: log1p(std / COV_SCALE_M)
COV_SCALE_M = 100.0
#: every observation value is clipped to [-OBS_BOUND, OBS_BOUND] (the spaces' bounds)
OBS_BOUND = 1e6


def as_scenario(scenario) -> Scenario:
    """A Scenario, a preset name or a TOML path (default: the ``paper-3uav`` preset)."""
    if scenario is None:
        return preset("paper-3uav")
    if isinstance(scenario, Scenario):
        return scenario
    if isinstance(scenario, str | Path):
        text = str(scenario)
        return load_scenario(text) if text.endswith(".toml") else preset(text)
    raise ValueError(f"`scenario` must be a Scenario, preset name or TOML path, got {scenario!r}")


def agent_names(n_uavs: int) -> list[str]:
    """``uav_1 .. uav_M`` (1-based, as users number the UAVs)."""
    return [f"uav_{i + 1}" for i in range(n_uavs)]


def obs_size(n_uavs: int) -> int:
    return 4 * n_uavs + 3


def _rot(v, c, s):
    """Rotate ``(..., 2)`` vectors by ``-psi`` given ``cos psi``, ``sin psi`` ``(...)``."""
    x, y = v[..., 0], v[..., 1]
    return np.stack([c * x + s * y, -s * x + c * y], axis=-1)


def observe(step: LoopStep, r_high: float, steps: int) -> np.ndarray:
    """Observations ``(B, M, 4M+3)`` of every agent (module docstring), float32."""
    v = step.view
    lp, lh, le = v.local_positions, v.local_headings, v.local_estimates
    B, M = lh.shape[:2]
    own_p = lp[:, np.arange(M), np.arange(M)]  # (B, M, 2)
    psi = lh[:, np.arange(M), np.arange(M)]  # (B, M)
    c, s = np.cos(psi), np.sin(psi)
    d = le - own_p
    r = np.hypot(d[..., 0], d[..., 1])
    phi = np.arctan2(d[..., 1], d[..., 0])
    parts = [r[..., None] / r_high, np.cos(phi - psi)[..., None], np.sin(phi - psi)[..., None]]
    order = (np.arange(M)[:, None] + np.arange(1, M)[None, :]) % M  # (M, M-1) others of a
    if M > 1:
        a_idx = np.arange(M)[:, None]
        rel = lp[:, a_idx, order] - own_p[:, :, None]  # (B, M, M-1, 2)
        rel = _rot(rel, c[..., None], s[..., None]) / r_high
        dh = lh[:, a_idx, order] - psi[..., None]
        others = np.concatenate([rel, np.cos(dh)[..., None], np.sin(dh)[..., None]], axis=-1)
        parts.append(others.reshape(B, M, 4 * (M - 1)))
    # own covariance in the agent's frame: R P R^T with R the rotation by -psi
    P = step.covariances
    Rm = np.stack([np.stack([c, s], -1), np.stack([-s, c], -1)], -2)  # (B, M, 2, 2)
    Pr = Rm @ P @ np.swapaxes(Rm, -1, -2)
    with np.errstate(invalid="ignore", over="ignore"):
        sx, sy = np.sqrt(np.maximum(Pr[..., 0, 0], 0)), np.sqrt(np.maximum(Pr[..., 1, 1], 0))
        rho = np.where(sx * sy > 0, Pr[..., 0, 1] / (sx * sy), 0.0)
    parts += [
        np.log1p(sx / COV_SCALE_M)[..., None],
        np.log1p(sy / COV_SCALE_M)[..., None],
        np.clip(rho, -1.0, 1.0)[..., None],
        np.full((B, M, 1), step.t / steps),
    ]
    out = np.concatenate(parts, axis=-1)
    out = np.nan_to_num(out, nan=0.0, posinf=OBS_BOUND, neginf=-OBS_BOUND)
    return np.clip(out, -OBS_BOUND, OBS_BOUND).astype(np.float32)


def agent_information(positions, emitter, noise, samples: int, variance_term: bool):
    """Per-UAV Fisher information ``(B, M, 2, 2)`` of ``samples`` bearings (DESIGN 4)."""
    _, _, cc, dd, cos2, sin2 = fisher.coefficients(
        positions, emitter, noise, samples=samples, variance_term=variance_term
    )
    J = np.empty((*cc.shape, 2, 2))
    J[..., 0, 0] = 0.5 * (cc + dd * cos2)
    J[..., 1, 1] = 0.5 * (cc - dd * cos2)
    J[..., 0, 1] = J[..., 1, 0] = 0.5 * dd * sin2
    return J


def information_shares(J_agents, J_acc) -> np.ndarray:
    r"""Shares :math:`w_i = \mathrm{tr}(B J_i B) / \sum_j \mathrm{tr}(B J_j B)` ``(B, M)``.

    ``B`` is the position block of ``J_acc^{-1}`` (``J_acc`` ``(B, n, n)``, n = 2 or 4).
    Runs with a singular ``J_acc`` or no information split equally.
    """
    Bn, M = J_agents.shape[:2]
    w = np.full((Bn, M), 1.0 / M)
    ok = np.isfinite(J_acc).all(axis=(-1, -2)) & (np.linalg.det(J_acc) > 0)
    if ok.any():
        Binv = np.linalg.inv(J_acc[ok])[:, :2, :2]
        BJB = Binv[:, None] @ J_agents[ok] @ Binv[:, None]
        g = BJB[..., 0, 0] + BJB[..., 1, 1]
        tot = g.sum(axis=-1, keepdims=True)
        good = np.isfinite(tot[:, 0]) & (tot[:, 0] > 0)
        sub = w[ok]
        sub[good] = g[good] / tot[good]
        w[ok] = sub
    return w


def agent_penalty(positions, emitter, constraints) -> np.ndarray:
    """Per-UAV violation [m] ``(B, M)``: own range + half of each pair it is part of."""
    M = positions.shape[-2]
    rv = range_violation(positions, emitter, constraints)
    pv = pair_violation(positions, constraints)  # (B, M(M-1)/2), pairs (0,1), (0,2), ...
    i, j = np.triu_indices(M, 1)
    out = np.asarray(rv, dtype=np.float64).copy()
    np.add.at(out, (slice(None), i), 0.5 * pv)
    np.add.at(out, (slice(None), j), 0.5 * pv)
    return out


def log_gain(tr_before, tr_after) -> np.ndarray:
    """:math:`\\ln tr_t - \\ln tr_{t+1}` per run; 0 where either is not finite and positive."""
    a, b = np.asarray(tr_before, float), np.asarray(tr_after, float)
    ok = np.isfinite(a) & np.isfinite(b) & (a > 0) & (b > 0)
    out = np.zeros(np.broadcast_shapes(a.shape, b.shape))
    out[ok] = np.log(a[ok]) - np.log(b[ok])
    return out


class SwarmBatch:
    """``B`` runs of the closed loop, one agent per UAV (the batch mode; module docstring).

    Parameters
    ----------
    scenario : Scenario, preset name or TOML path, optional
        Default ``paper-3uav``.
    runs : int or sequence of int
        Number of runs (indices ``0..B-1``) or explicit run indices (repeats allowed: the
        same index is the same noise, e.g. common random numbers for policy search).
    steps : int, optional
        Episode length K (default ``scenario.steps``).
    action : {"discrete", "turn", "heading"}
    safety_weight : float
        :math:`\\lambda` of the safety penalty (per 100 m of violation).
    """

    def __init__(
        self,
        scenario=None,
        *,
        runs=1,
        steps: int | None = None,
        action: str = "discrete",
        safety_weight: float = 1.0,
    ):
        sc = as_scenario(scenario)
        if steps is not None:
            sc = sc.with_updates(steps=int(steps))
        if action not in ACTIONS:
            raise ValueError(f"`action` must be one of {', '.join(ACTIONS)}, got {action!r}")
        weight = float(safety_weight)
        if not np.isfinite(weight) or weight < 0:
            raise ValueError(f"`safety_weight` must be finite and >= 0, got {safety_weight!r}")
        if isinstance(runs, int | np.integer):
            if runs < 1:
                raise ValueError(f"`runs` must be >= 1, got {runs}")
            idx = np.arange(int(runs))
        else:
            idx = np.asarray(runs, dtype=np.int64).reshape(-1)
            if idx.size == 0 or np.any(idx < 0):
                raise ValueError("`runs` must hold at least one non-negative run index")
        self.scenario, self.run_index, self.action, self.safety_weight = sc, idx, action, weight
        self.context = sc.planning_context()
        self.batch, self.n_uavs, self.steps = idx.size, sc.n_uavs, sc.steps
        self.agents = agent_names(self.n_uavs)
        n = self.context.n_headings
        self.turns = np.linspace(-sc.swarm.u_max, sc.swarm.u_max, n) if n > 1 else np.zeros(1)
        self._loop = None
        self._step: LoopStep | None = None
        self.result: SimulationResult | None = None
        self._next_seed: np.random.Generator | None = None
        self.seed: int | None = None

    # -- episode -----------------------------------------------------------------------
    def reset(self, seed: int | None = None):
        """Start an episode; returns the observations ``(B, M, 4M+3)``."""
        if seed is not None:
            seed = int(seed)
            if seed < 0:
                raise ValueError(f"`seed` must be >= 0, got {seed}")
            self._next_seed = np.random.default_rng(seed)
        elif self._next_seed is None:
            seed = self.scenario.seed
            self._next_seed = np.random.default_rng(seed)
        else:
            seed = int(self._next_seed.integers(10**12))  # Scenario.seed is bounded by 1e12
        if self._loop is not None:
            self._loop.close()
        self.seed, self.result = seed, None
        self._loop = loop_steps(self.scenario, self.run_index, seed=seed)
        self._step = next(self._loop)
        return observe(self._step, self.context.constraints.r_high, self.steps)

    @property
    def t(self) -> int:
        return -1 if self._step is None else self._step.t

    @property
    def done(self) -> bool:
        return self.result is not None

    @property
    def view(self) -> SwarmView:
        """What a planner of :mod:`aoaswarm.sim` would get for the current decision."""
        if self._step is None or self.done:
            raise RuntimeError("no decision pending: call reset() first")
        return self._step.view

    @property
    def loop_step(self) -> LoopStep:
        if self._step is None:
            raise RuntimeError("call reset() first")
        return self._step

    def headings(self, actions) -> np.ndarray:
        """Next headings ``(B, M)`` from actions ``(B, M)`` (or ``(B, M, 1)``) of the mode."""
        a = np.asarray(actions)
        if a.ndim == 3 and a.shape[-1] == 1:
            a = a[..., 0]
        if a.shape != (self.batch, self.n_uavs):
            raise ValueError(
                f"`actions` must have shape {(self.batch, self.n_uavs)}, got {np.shape(actions)}"
            )
        head = self._step.state.headings
        if self.action == "discrete":
            k = a.astype(np.int64)
            if np.any(k != a) or np.any((k < 0) | (k >= self.turns.size)):
                raise ValueError(f"discrete actions must be integers in [0, {self.turns.size})")
            u_max = self.scenario.swarm.u_max
            cand = candidate_headings(head, u_max=u_max, n_headings=self.turns.size)
            return np.take_along_axis(cand, k[..., None], axis=-1)[..., 0]
        a = a.astype(np.float64)
        if not np.all(np.isfinite(a)):
            raise ValueError("`actions` must be finite")
        if self.action == "turn":
            u_max = self.scenario.swarm.u_max
            return np.asarray(wrap_pi(head + np.clip(a, -u_max, u_max)))
        return a

    def step(self, actions):
        """Apply the actions; returns ``(observations, rewards (B, M), done, info)``.

        After the last decision the observations are those of ``t = K`` and ``info`` holds
        ``"result"`` (the :class:`~aoaswarm.sim.results.SimulationResult`).
        """
        if self._step is None or self.done:
            raise RuntimeError("the episode is over: call reset()")
        before = self._step
        after = self._loop.send(self.headings(actions))
        if after.t == self.steps:  # the loop's last yield: finish it for the result
            try:
                self._loop.send(None)
            except StopIteration as stop:
                self.result = stop.value
            self._loop = None
        self._step = after
        rewards, info = self._rewards(before, after)
        if self.done:
            info["result"] = self.result
        obs = observe(after, self.context.constraints.r_high, self.steps)
        return obs, rewards, self.done, info

    def _rewards(self, before: LoopStep, after: LoopStep):
        sc, ctx = self.scenario, self.context
        st = after.state
        emitter = st.emitter[:, :2]
        gain = log_gain(before.crlb_trace, after.crlb_trace)
        J_i = agent_information(
            st.positions, emitter, ctx.noise, sc.noise.samples, sc.noise.variance_term
        )
        w = information_shares(J_i, after.information)
        viol = agent_penalty(st.positions, emitter, ctx.constraints)
        penalty = self.safety_weight * viol / PENALTY_SCALE_M
        rewards = w * gain[:, None] - penalty
        return rewards, {"gain": gain, "share": w, "violation_m": viol}
