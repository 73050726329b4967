r"""CRTO: centralized real-time heading optimization (paper section IV, DESIGN section 6).

Each decision is :func:`~.optimize.optimize_headings` (:mod:`.optimize`: the candidate set,
the criterion of the CRLB and the constraints as feasibility, paper eqs. 37-43).
Central processing delays the decision by compute time plus comms latency
(:meth:`CRTOPlanner.decision_delay`), the mechanism the paper blames for CRTO's accuracy loss.

The planner adds what spans decisions: the committed fallbacks, the pending commands of a delayed
decision (:mod:`aoaswarm.planners.pending`) and the swarm left after a loss (:mod:`.active`).
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from ...core import fisher
from ...core._validate import positive_scalar
from ...core.angles import wrap_pi
from ...errors import InputError
from .. import pending as _pending
from .. import safety as _safety
from ..base import Planner, PlanningContext, SwarmView, parse_flag
from .base import OBJECTIVES, SOLVERS, HeadingSolution
from .exhaustive import MAX_JOINT, check_joint
from .optimize import _SOLVER_OPTIONS, _choice, _int, _solver_options, optimize_headings

_PLANNER_OPTIONS = (
    "objective",
    "criterion",
    "solver",
    "n_headings",
    "compute_delay_s",
    "comms_latency_s",
    "max_joint",
    "variance_term",
    "safety",
    "regroup",
    "delay_aware",
)


class CRTOPlanner(Planner):
    """Centralized real-time optimization planner (paper section IV).

    Parameters
    ----------
    objective : {"instantaneous", "accumulated"}
        Accumulated uses ``view.info`` as :math:`J_{acc}(k)` (runs whose information is not
        finite, from a singular estimator covariance, plan instantaneously).
    criterion : {"trace", "det", "max_eig"}
    solver : {"exhaustive", "evolutionary", "fast"}
    n_headings : int, optional
        Candidates per UAV (default ``context.n_headings``).
    compute_delay_s : float or "measured"
        Central compute time [s] charged to each decision; ``"measured"`` times one
        single-swarm decision of this solver on this machine (cached per ``M``).
    comms_latency_s : float
        Latency [s] of gathering the measurements and distributing the headings.
    max_joint : int
        Exhaustive solver's limit on :math:`n^M`.
    variance_term : bool
        Include the range-dependent variance information.
    safety : bool
        Choose only joint headings that keep a safe fallback for every UAV and pair
        (:mod:`aoaswarm.planners.safety`; default True). ``False`` is the one-step
        feasibility of the paper (the negative control). Decisions where no joint choice is
        safe are flagged in :attr:`last_unsafe` (and in the simulation result).
    regroup : bool
        After a UAV is lost, hold the remaining swarm to phase keeping on the standoff
        orbit (:mod:`aoaswarm.planners.regroup`; default True). ``False`` flies the
        remaining swarm one step at a time (the negative control). No effect without a loss.
    delay_aware : bool
        With a decision delay of ``d > 0`` steps, plan from the state the decision will act
        on: the view rolled through this planner's own pending decisions with the command
        link's rule (:mod:`aoaswarm.planners.pending`: the prediction, the gust margin over
        the delay, recursive feasibility with delay, the limits), the pending steps checked
        as committed (default True). ``False`` plans from the view's state as if the
        decision applied at once (the negative control; the paper's delayed CRTO).
    **solver_options
        Passed to the solver (see :func:`optimize_headings`).

    Every option also accepts its string form (``"31"``, ``"2.5"``, ``"false"``), as given by
    ``aoaswarm simulate --planner-option KEY=VALUE``.
    """

    name = "crto"
    centralized = True

    def __init__(
        self,
        *,
        objective: str = "instantaneous",
        criterion: str = "trace",
        solver: str = "fast",
        n_headings=None,
        compute_delay_s=0.0,
        comms_latency_s=0.0,
        max_joint=MAX_JOINT,
        variance_term=True,
        safety=True,
        regroup=True,
        delay_aware=True,
        **solver_options,
    ):
        self.objective = _choice("objective", objective, OBJECTIVES)
        self.criterion = _choice("criterion", criterion, fisher.CRITERIA)
        self.solver = _choice("solver", solver, SOLVERS)
        self.n_headings = None if n_headings is None else _int("n_headings", n_headings)
        if isinstance(compute_delay_s, str) and compute_delay_s.strip() == "measured":
            self.compute_delay_s: float | str = "measured"
        else:
            self.compute_delay_s = positive_scalar(
                "compute_delay_s", compute_delay_s, allow_zero=True
            )
        self.comms_latency_s = positive_scalar("comms_latency_s", comms_latency_s, allow_zero=True)
        self.max_joint = _int("max_joint", max_joint)
        self.variance_term = parse_flag("variance_term", variance_term)
        self.safety = parse_flag("safety", safety)
        self.regroup = parse_flag("regroup", regroup)
        self.delay_aware = parse_flag("delay_aware", delay_aware)
        self._pending = _pending.PendingCommands()
        self._wind = _safety.WindPredictor()
        self._dir: np.ndarray | None = None  # (B, M) orbit direction of the committed fallbacks
        #: (B,) bool of the last decision: no joint choice had a safe fallback
        self.last_unsafe: np.ndarray | None = None
        for key in solver_options:
            if key not in _SOLVER_OPTIONS[self.solver]:
                raise InputError(
                    f"unknown CRTO option {key!r}; valid: {', '.join(_PLANNER_OPTIONS)}, and for "
                    f"solver {self.solver!r}: {', '.join(_SOLVER_OPTIONS[self.solver]) or 'none'}"
                )
        self.solver_options = _solver_options(self.solver, solver_options)
        # the GA draws random numbers: the simulator then calls it once per run with that
        # run's generator, so results do not depend on batching (planners.base)
        self.per_run_rng = self.solver == "evolutionary" or bool(
            self.solver_options.get("random_starts", 0)
        )
        self._n_uavs: int | None = None
        self._measured: dict[tuple, float] = {}
        self._wall_s = 0.0
        self._states = 0
        self._calls = 0

    def __repr__(self) -> str:
        return (
            f"CRTOPlanner(objective={self.objective!r}, criterion={self.criterion!r}, "
            f"solver={self.solver!r}, n_headings={self.n_headings}, "
            f"compute_delay_s={self.compute_delay_s!r}, comms_latency_s={self.comms_latency_s})"
        )

    # -- Planner interface -------------------------------------------------------------

    def reset(self, *, batch: int, n_uavs: int, context: PlanningContext) -> None:
        self._n_uavs = int(n_uavs)
        self._wall_s, self._states, self._calls = 0.0, 0, 0
        self._wind.reset(context, batch, n_uavs)
        self._dir = None
        self._pending.reset(batch, n_uavs)
        if self.delay_aware:
            _pending.check_known_delay(self)
        self.last_unsafe = None
        if self.solver == "exhaustive":
            n = self.n_headings or context.n_headings
            check_joint(n, n_uavs, self.max_joint)

    def solve(
        self,
        positions,
        headings,
        estimate,
        context: PlanningContext,
        *,
        info=None,
        rng: np.random.Generator | None = None,
        cov=None,
        forecast=None,
        continuation=None,
    ) -> HeadingSolution:
        """:func:`optimize_headings` with this planner's settings."""
        return optimize_headings(
            positions,
            headings,
            estimate,
            context,
            objective=self.objective,
            prior_info=info if self.objective == "accumulated" else None,
            criterion=self.criterion,
            solver=self.solver,
            n_headings=self.n_headings,
            rng=rng,
            max_joint=self.max_joint,
            variance_term=self.variance_term,
            options=self.solver_options,
            safety=self.safety,
            cov=cov,
            forecast=forecast,
            continuation=continuation,
        )

    def continuation(self, positions, headings, estimate, context, *, calm: bool, rows=None):
        r"""Candidate index ``(B, M)`` of each UAV's committed fallback one step on, or None.

        Calm air: the orbit of direction :math:`s_i` committed at the previous decision
        continues with the extreme candidate :math:`u_i + s_i u_{max}` (index ``n - 1`` or
        0), whose orbit is the same circle (:mod:`aoaswarm.planners.safety`). Wind: the
        outbound fallback's next turn from the current state, toward the outward radial
        from the estimate, rounded to the grid (the first step of the candidate's own
        outbound rollout, so the same path). ``rows``: the batch rows of a per-run call
        (:meth:`PendingCommands.rows <aoaswarm.planners.pending.PendingCommands.rows>`).
        """
        n = self.n_headings or context.n_headings
        u = np.asarray(headings, dtype=np.float64)
        if calm:
            s = self._dir if self._dir is None or rows is None else self._dir[rows]
            if s is None or s.shape != u.shape or np.isnan(s).any():
                return None
            return np.where(s > 0, n - 1, 0).astype(np.int64)
        if n < 2:
            return None
        um, grid = context.constraints.u_max, 2.0 * context.constraints.u_max / (n - 1)
        e = np.asarray(estimate, dtype=np.float64)[..., None, :2]
        turn = _safety.outbound_turn(positions, u, e, um, grid)
        return np.clip(np.round((turn + um) / grid), 0, n - 1).astype(np.int64)

    def _grid_index(self, headings, chosen, context) -> np.ndarray:
        """Candidate index ``(B, M)`` of each chosen heading (a lost UAV's, unchanged: the
        middle one) on the grid ``headings + linspace(-u_max, u_max, n)``."""
        n = self.n_headings or context.n_headings
        if n < 2:
            return np.zeros(np.shape(chosen), dtype=np.int64)
        um = context.constraints.u_max
        off = wrap_pi(np.asarray(chosen, dtype=np.float64) - np.asarray(headings))
        return np.clip(np.round((off + um) * (n - 1) / (2.0 * um)), 0, n - 1).astype(np.int64)

    def _commit(self, positions, headings, index, estimate, context, rows=None) -> None:
        """Remember the orbit direction of each chosen candidate's fallback (calm air)."""
        n = self.n_headings or context.n_headings
        um = context.constraints.u_max
        off = np.linspace(-um, um, n)[np.asarray(index)] if n > 1 else np.zeros(np.shape(index))
        p = np.asarray(positions, dtype=np.float64)
        e = np.broadcast_to(np.asarray(estimate, dtype=np.float64)[..., None, :2], p.shape)
        s = _safety.fallback_directions(p, np.asarray(headings)[..., None], off[..., None], e, um)
        full = (self._pending.batch, s.shape[1])
        if rows is None or s.shape[0] == full[0] or full[0] == 0:
            self._dir = s[..., 0]
            return
        if self._dir is None or self._dir.shape != full:  # per-run calls: one row at a time
            self._dir = np.full(full, np.nan)
        self._dir[rows] = s[..., 0]

    def plan(self, view: SwarmView, context: PlanningContext, rng: np.random.Generator):
        """Next headings ``(B, M)`` for every run (see :func:`optimize_headings`)."""
        t0 = time.perf_counter()
        self._n_uavs = view.n_uavs  # (a measured delay is timed for this swarm size)
        rows = self._pending.rows(view.batch, view.step, view.n_uavs)
        d = self._delay_steps(context)
        info = view.info
        if self.objective == "accumulated" and info is not None:
            # a singular estimator covariance gives infinite information: no prior to use
            info = np.asarray(info, dtype=np.float64)
            bad = ~np.all(np.isfinite(info), axis=(-2, -1))
            if bad.any():
                info = np.where(bad[..., None, None], 0.0, info)
        cov = forecast = cont = path = None
        if self.safety or d:
            forecast = self._wind(view.positions, view.headings, view.step, context)
        if d:  # plan from the state at t + d, through the pending decisions (planners.pending)
            path, heads = self._pending.predict(
                rows,
                view.positions,
                view.headings,
                view.step,
                d,
                speed=context.speed,
                dt=context.dt,
                u_max=context.constraints.u_max,
                drift=None if forecast is None else forecast.drift,
                moving=view.active,
            )
            view = dataclasses.replace(view, positions=path[..., -1, :], headings=heads[..., -1])
            forecast = _pending.delayed_forecast(forecast, d)
        if self.safety:
            cov = _safety.covariance_from_info(view.info)
            cont = self.continuation(
                view.positions,
                view.headings,
                view.estimate,
                context,
                calm=forecast is None,
                rows=rows,
            )
        else:
            forecast = None
        if view.active is not None and not np.all(view.active):  # fly the remaining swarm
            from .active import plan_active, regroup_solution, sub_forecast

            def solve(p, h, e, runs, keep):
                sub = dict(
                    info=None if info is None else info[runs],
                    cov=None if cov is None else cov[runs],
                    forecast=sub_forecast(forecast, runs, keep),
                )
                sol = self.solve(
                    p,
                    h,
                    e,
                    context,
                    rng=rng,
                    continuation=None if cont is None else cont[np.ix_(runs, keep)],
                    **sub,
                )
                if self.regroup:  # phase keeping on the standoff orbit (planners.regroup)
                    sol = regroup_solution(self, sol, p, h, e, context, **sub)
                return sol

            u, states, feasible = plan_active(view, view.active, solve)
            if self.safety and forecast is None:  # commit the chosen fallbacks (lost: unused)
                est = np.asarray(view.estimate)[..., :2]
                self._commit(
                    view.positions,
                    u,
                    self._grid_index(view.headings, u, context),
                    est,
                    context,
                    rows,
                )
        else:
            sol = self.solve(
                view.positions,
                view.headings,
                view.estimate,
                context,
                info=info,
                rng=rng,
                cov=cov,
                forecast=forecast,
                continuation=cont,
            )
            u, states = sol.headings, int(np.prod(sol.value.shape, dtype=np.int64))
            feasible = sol.feasible.reshape(-1)
            if self.safety and forecast is None:
                est = np.asarray(view.estimate)[..., :2]
                self._commit(view.positions, u, sol.index, est, context, rows)
        if d:
            self._pending.push(rows, view.step, d, u)
            if self.safety:  # the pending steps are committed: report them if unsafe
                g = None if forecast is None else forecast.margin(np.arange(1, d + 1) - d)
                worst = _pending.committed_violation(
                    path, view.estimate, context.constraints, cov=cov, margins=g, active=view.active
                )
                feasible = feasible & (worst <= 0.0)
        self.last_unsafe = ~feasible if self.safety else None
        self._wall_s += time.perf_counter() - t0
        self._states += states
        self._calls += 1
        self._n_uavs = view.n_uavs
        return u

    def decision_delay(self, context: PlanningContext) -> float:
        """Compute time + comms latency [s] of one decision."""
        return self.compute_time_s(context) + self.comms_latency_s

    def _delay_steps(self, context: PlanningContext) -> int:
        """Steps ``d`` a decision waits before it is applied (0 without ``delay_aware``)."""
        if not self.delay_aware:
            return 0
        return _pending.delay_steps(self.decision_delay(context), context.dt)

    # -- timing ------------------------------------------------------------------------

    @property
    def decision_time_s(self) -> float:
        """Mean wall time [s] per swarm decision so far (batch wall time / states); NaN if none."""
        return self._wall_s / self._states if self._states else float("nan")

    def compute_time_s(self, context: PlanningContext, *, n_uavs: int | None = None) -> float:
        """Compute delay [s]: the configured value, or a measured single-swarm decision."""
        if self.compute_delay_s != "measured":
            return float(self.compute_delay_s)
        M = n_uavs or self._n_uavs
        if M is None:
            raise ValueError("compute_delay_s='measured' needs the number of UAVs: call reset()")
        key = (M, self.n_headings or context.n_headings, context)
        if key not in self._measured:
            self._measured[key] = self._measure(context, M)
        return self._measured[key]

    def _measure(self, context: PlanningContext, M: int, repeats: int = 5) -> float:
        """Median wall time of one decision for a paper-like swarm of ``M`` UAVs."""
        k = np.arange(M)
        pos = np.stack([-10000.0 + 400.0 * (k % 3), -5000.0 - 400.0 * (k // 3)], axis=-1)
        head = np.full(M, np.pi / 2)
        est = np.zeros(2)
        info = np.eye(2) * 1e-6
        rng = np.random.default_rng(0)
        times = []
        for _ in range(repeats + 1):
            t0 = time.perf_counter()
            self.solve(pos[None], head[None], est[None], context, info=info[None], rng=rng)
            times.append(time.perf_counter() - t0)
        return float(np.median(times[1:]))
