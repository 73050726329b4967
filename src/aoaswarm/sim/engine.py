r"""Closed-loop Monte Carlo engine (DESIGN section 7): measure -> share -> estimate -> plan -> move.

All ``B`` runs advance together along a batch axis. At each time ``t = 0..K``:

1. **measure**: ``N`` bearings per UAV from the true emitter (paper eqs. 1-2), reduced to
   their mean and, where the estimator uses it (``LoopEstimator.uses_scatter``), their
   scatter :math:`S = \sigma^2 (\sum_k z_k^2 - N\bar z^2)` (as
   :func:`aoaswarm.estimators.measure` does, from the same normals);
2. **share**: the comms model (:mod:`aoaswarm.sim.comms`) decides what each UAV receives;
3. **estimate**: the fusion node's estimator (or each UAV's, ``estimator.distributed``) is
   started (``t = 0``) or predicted over ``T`` and updated;
4. **plan** (``t < K``): the planner gets a :class:`~aoaswarm.planners.base.SwarmView` -- never
   the emitter truth -- and returns the next headings;
5. **move**: the pure :func:`motion_step`, eq. 38 plus the wind displacement of eq. 44.

Constraints (39)-(43) are recorded for every decision, against the estimate the decision used
and against the truth. A requested turn beyond ``u_max`` is clipped (and recorded).

**Central decisions.** For a planner with ``centralized = True`` the decision computed from
the view at ``t`` is applied at ``t + d``, ``d = ceil(decision_delay(context) / T)``
(``decision_delay`` is asked after every decision, so it may report measured compute time;
a planner with ``measured_delay = True`` also gets the measured wall time of that decision,
per swarm, added).
Until then each UAV keeps flying toward its last received command, turning at most
``u_max`` per step (before the first command: straight on). A delayed command is clipped to
the turn limit, and a turn violation recorded, at the step it is applied, against the
heading then (it was planned for that state, :mod:`aoaswarm.planners.pending`): ``turn[:,
t]`` is then the excess of the commands applied at ``t``. A command lost by the comms
model leaves the UAV on its previous command. The transport time of commands is part of
``decision_delay``; the scenario's comms latency delays the *information* (views, bearings).

**Randomness.** Run ``b`` draws from its own stream ``SeedSequence(seed).spawn(runs)[b]``
(built directly as ``SeedSequence(seed, spawn_key=(b,))``): at every time one vector of
standard normals, laid out as ``[bearing samples (M*N) | wind (M) | comms (M*M + M)]``
(absent parts omitted). Vectors of several consecutive times are drawn in one call, which
gives the same numbers. Run ``b`` therefore produces identical results whatever the batch or
chunk it runs in (:func:`simulate_runs` takes explicit run indices, :func:`merge_results`
joins the parts). A planner that draws from its ``rng`` must set ``per_run_rng = True``; it is
then called per run with the run's own second stream ``spawn_key=(b, 0)``.

**Stepping.** The loop is a generator (``_Loop.steps``) yielding a :class:`LoopStep` at
every time and receiving the next headings; :func:`simulate_runs` drives it with the planner,
:func:`loop_steps` hands it to the caller (``aoaswarm.env``), so both run the same code.

**Start.** At ``t = 0`` the swarm makes one synchronized exchange: every estimator starts from
all the first bearings and every UAV knows the start configuration (ours).
"""

from __future__ import annotations

import signal
import sys
import time
from collections.abc import Generator, Sequence
from typing import NamedTuple

import numpy as np

from ..core import fisher
from ..core.angles import wrap_pi
from ..dynamics.constraints import pair_violation
from ..dynamics.kinematics import clip_turn
from ..errors import InputError
from ..planners.base import Planner, SwarmView
from .bound import TruthBound
from .comms import CommandLink, CommsModel, CommsState, Message
from .estimation import LoopEstimator
from .faults import FaultState
from .motion import MotionState, motion_step
from .results import SimulationResult, Violations, check_memory, information_of
from .scenario import Scenario
from .streams import RunStreams, planner_rngs


class SimulationInterrupted(KeyboardInterrupt):
    """Ctrl-C during :func:`run_simulation`; ``.result`` holds the finished steps."""

    def __init__(self, result: SimulationResult, path=None):
        super().__init__("simulation interrupted")
        self.result = result
        self.path = path


# -- planners --------------------------------------------------------------------------
def resolve_planner(planner, scenario: Scenario, options: dict | None = None):
    """Planner instance and the scenario recording it (name and options)."""
    from ..planners.registry import make_planner

    if isinstance(planner, Planner):
        if options:
            raise InputError("`planner_options` apply to a planner given by name, not an instance")
        return planner, scenario.with_updates({"planner.name": planner.name, "planner.options": {}})
    if planner is None:
        name, opts = scenario.planner.name, dict(scenario.planner.options)
    elif isinstance(planner, str):
        name = planner
        opts = dict(scenario.planner.options) if name == scenario.planner.name else {}
    else:
        raise InputError(f"`planner` must be a name or a Planner, got {type(planner).__name__}")
    opts.update(options or {})
    inst = make_planner(name, **opts)
    return inst, scenario.with_updates({"planner.name": name, "planner.options": opts})


def _view_slice(view: SwarmView, b: int) -> SwarmView:
    def sl(a):
        return None if a is None else a[b : b + 1]

    return SwarmView(
        positions=sl(view.positions),
        headings=sl(view.headings),
        estimate=sl(view.estimate),
        info=sl(view.info),
        step=view.step,
        local_positions=sl(view.local_positions),
        local_headings=sl(view.local_headings),
        local_estimates=sl(view.local_estimates),
        active=sl(view.active),
    )


# -- the loop --------------------------------------------------------------------------
def simulate_runs(
    scenario: Scenario,
    runs: Sequence[int] | np.ndarray,
    *,
    planner=None,
    planner_options: dict | None = None,
    seed: int | None = None,
    progress: bool = False,
) -> SimulationResult:
    """Simulate the runs with the given global indices (any subset of ``range(scenario.runs)``).

    Results of run ``b`` are identical whatever other runs share the call; join the results of
    disjoint subsets with :func:`~aoaswarm.sim.results.merge_results`. A KeyboardInterrupt
    returns the finished steps with ``interrupted=True`` (re-raised if none finished).
    """
    run_idx = np.asarray(runs, dtype=np.int64).reshape(-1)
    if run_idx.size == 0:
        raise InputError("`runs` must hold at least one run index")
    if np.any(run_idx < 0):
        raise InputError("`runs` must be non-negative run indices")
    seed = scenario.seed if seed is None else int(seed)
    if seed != scenario.seed:
        scenario = scenario.with_updates(seed=seed)
    check_memory(scenario, run_idx.size)  # a run that cannot fit says so before it starts
    pl, scenario = resolve_planner(planner, scenario, planner_options)
    return _Loop(scenario, pl, run_idx, seed).run(progress)


def simulate_chunk(spec: dict) -> SimulationResult:
    """One chunk of runs from a picklable ``spec`` (for :func:`aoaswarm.parallel.run_chunks`).

    ``spec``: ``{"scenario": Scenario or its JSON, "runs": [indices], "planner": name or None,
    "planner_options": dict or None}``. Equal to ``simulate_runs`` on the same arguments.
    """
    from .scenario import scenario_from_json

    sc = spec["scenario"]
    if isinstance(sc, str):
        sc = scenario_from_json(sc)
    return simulate_runs(
        sc,
        spec["runs"],
        planner=spec.get("planner"),
        planner_options=spec.get("planner_options"),
    )


class LoopStep(NamedTuple):
    """One time ``t`` of the loop as :func:`loop_steps` yields it (after measure/estimate)."""

    t: int
    view: SwarmView  # what a planner gets for the decision at t
    state: MotionState  # the truth at t (positions, headings, emitter): never for planners
    estimates: np.ndarray  # (B, M, dim) each UAV's emitter estimate (the shared one if central)
    covariances: np.ndarray  # (B, M, 2, 2) its position covariance (the fusion node's if central)
    crlb_trace: np.ndarray  # (B,) tr J_acc(t)^-1 along the true paths (TruthBound)
    information: np.ndarray  # (B, n, n) that J_acc(t), n = 2 (static) or 4 (cv emitter)


class _External(Planner):
    """Stand-in planner of :func:`loop_steps`: the headings come from the caller."""

    name = "external"

    def plan(self, view, context, rng):  # pragma: no cover - never called
        raise RuntimeError("loop_steps: headings are sent into the generator")


def loop_steps(
    scenario: Scenario, runs: Sequence[int] | np.ndarray, *, seed: int | None = None
) -> Generator[LoopStep, np.ndarray | None, SimulationResult]:
    """The closed loop of :func:`simulate_runs`, stepped by the caller (e.g. an RL environment).

    Yields a :class:`LoopStep` at every ``t = 0..K``; send the next headings ``(B, M)`` for
    ``t < K`` (clipped to the turn limit and applied at once, as for a distributed planner);
    the generator returns the :class:`SimulationResult` (planner ``"external"``). Same
    scenario, runs and seed with the headings a planner chose give bit-identical paths and
    estimates to :func:`simulate_runs` with that planner (decision delays aside: a central
    planner's delayed commands are not modelled here).
    """
    run_idx = np.asarray(runs, dtype=np.int64).reshape(-1)
    if run_idx.size == 0 or np.any(run_idx < 0):
        raise ValueError("`runs` must hold at least one non-negative run index")
    seed = scenario.seed if seed is None else int(seed)
    if seed != scenario.seed:
        scenario = scenario.with_updates(seed=seed)
    return _Loop(scenario, _External(), run_idx, seed).steps(False)


class _Shared(NamedTuple):
    """One step's exchange: the estimators' inputs and the planner's views."""

    sensors: np.ndarray  # (n, M, 2), n = B or B*M estimation nodes
    bearings: np.ndarray  # (n, M)
    mask: np.ndarray | None  # (n, M) received bearings; None = all
    view_positions: np.ndarray  # (B, M, 2) the leader's knowledge
    view_headings: np.ndarray  # (B, M)
    local_positions: np.ndarray  # (B, M, M, 2)
    local_headings: np.ndarray  # (B, M, M)
    delivered: np.ndarray | None  # (B, M, M) broadcast delivery (None: perfect comms)
    command: np.ndarray | None  # (B, M) command delivery (None: all)
    scatter: np.ndarray | None = None  # (n, M) scatter of the samples; None = not used


class _Loop:
    #: "compiled": the bit-identical kernels of ``sim._normals`` and ``sim._sample_stats``;
    #: "numpy": their numpy references (tests compare the two)
    impl = "compiled"

    def __init__(self, sc: Scenario, planner: Planner, runs: np.ndarray, seed: int):
        self.sc, self.planner, self.runs, self.seed = sc, planner, runs, seed
        self.B, self.M, self.K = runs.size, sc.n_uavs, sc.steps
        self.ctx = sc.planning_context()
        self.noise = self.ctx.noise
        self.N = sc.noise.samples
        self.wind = sc.wind_model()
        cm = sc.comms
        rng_lim = sc.constraints.c_high if cm.range_limited else np.inf
        self.comms = CommsModel(cm.latency_steps, cm.loss_prob, rng_lim, cm.leader)
        self.distributed = sc.estimator.distributed
        self._unsafe: np.ndarray | None = None  # set by _plan for each decision
        self.n_wind = self.M if self.wind is not None else 0
        self.n_draw = self.M * self.N + self.n_wind + self.comms.n_draws(self.M)

    # one time step's measurement: mean bearings (B, M) and, if wanted, the scatter (B, M)
    def _measure(self, pos, emitter, z, scatter: bool):
        d = emitter[:, None, :2] - pos
        r2 = d[..., 0] ** 2 + d[..., 1] ** 2
        phi = np.arctan2(d[..., 1], d[..., 0])
        var = self.noise.variance(np.sqrt(r2))
        zbar, sumsq = _sample_sums(z, self.B, self.M, self.N, scatter, self.impl)
        mean = np.asarray(wrap_pi(phi + np.sqrt(var) * zbar))
        if not scatter:
            return mean, None
        # S = sigma^2 (sum z^2 - N zbar^2), sigma^2 chi^2_{N-1} (estimators.measure)
        chi2 = np.maximum(sumsq - self.N * zbar * zbar, 0.0)
        return mean, var * chi2

    def _truth_info(self, pos, emitter):
        C, X, Y = fisher.information_sums(
            pos,
            emitter[:, :2],
            self.noise,
            samples=self.N,
            variance_term=self.sc.noise.variance_term,
            check=False,
        )
        return fisher.fim_from_sums(C, X, Y)

    def _share(self, t, pos, head, mean, scatter, z, cstate) -> _Shared:
        """What the estimators and the planner receive at time ``t`` (comms model)."""
        B, M, lead = self.B, self.M, self.comms.leader
        if cstate is None:  # perfect comms: everybody has everything, now
            s_est, z_est, q_est = pos, mean, scatter
            if self.distributed:
                s_est = np.broadcast_to(pos[:, None], (B, M, M, 2)).reshape(B * M, M, 2)
                z_est = np.broadcast_to(mean[:, None], (B, M, M)).reshape(B * M, M)
                if scatter is not None:
                    q_est = np.broadcast_to(scatter[:, None], (B, M, M)).reshape(B * M, M)
            local = np.broadcast_to(pos[:, None], (B, M, M, 2))
            local_h = np.broadcast_to(head[:, None], (B, M, M))
            return _Shared(s_est, z_est, None, pos, head, local, local_h, None, None, q_est)
        eye = np.eye(M, dtype=bool)
        zc = z[:, M * self.N + self.n_wind :] if self.comms.loss_prob else None
        ok, cmd_ok = self.comms.delivered(pos, zc, impl=self.impl)
        if self.flt.cfg.affects_comms:  # lost UAVs send nothing; blackouts (sim.faults)
            ok, cmd_ok = self.flt.deliveries(t, ok, cmd_ok, lead)
        arrived = cstate.exchange(Message(pos, head, mean, ok, t, scatter), pos, head)
        if t == 0:  # the synchronized start exchange
            got, a_pos, a_z, a_q = np.ones((B, M, M), bool), pos, mean, scatter
        elif arrived is None or arrived.step == 0:  # nothing new (step 0's bearings are used)
            got, a_pos, a_z, a_q = np.broadcast_to(eye, (B, M, M)), pos, mean, scatter
        else:
            got, a_pos, a_z = arrived.delivered, arrived.positions, arrived.bearings
            a_q = arrived.scatter
        # receiver a's bearing set: its own (current) and the others' that arrived
        if self.distributed or t == 0 or self.impl == "numpy":
            s_all = np.where(eye[None, :, :, None], pos[:, None], a_pos[:, None])
            z_all = np.where(eye[None], mean[:, None], a_z[:, None])
            q_all = None if scatter is None else np.where(eye[None], scatter[:, None], a_q[:, None])
        if self.distributed:
            s_est, z_est = s_all.reshape(B * M, M, 2), z_all.reshape(B * M, M)
            m_est = got.reshape(B * M, M)
            q_est = None if q_all is None else q_all.reshape(B * M, M)
        elif t == 0 or self.impl == "numpy":
            s_est, z_est, m_est = s_all[:, lead], z_all[:, lead], got[:, lead]
            q_est = None if q_all is None else q_all[:, lead]
        else:  # the fusion node's row alone: the same values as s_all[:, lead], ... (t > 0,
            # where the estimators only select and add them; t = 0 keeps the strided views
            # the start's transcendental functions have always seen)
            own = eye[lead]
            s_est = np.where(own[None, :, None], pos, a_pos)
            z_est, m_est = np.where(own[None], mean, a_z), got[:, lead]
            q_est = None if scatter is None else np.where(own[None], scatter, a_q)
        return _Shared(
            s_est,
            z_est,
            None if m_est.all() else m_est,
            cstate.positions[:, lead],
            cstate.headings[:, lead],
            cstate.positions,
            cstate.headings,
            ok,
            cmd_ok,
            q_est,
        )

    def _plan(self, view: SwarmView) -> np.ndarray:
        """The planner's headings for one view (per run with per-run generators if asked)."""
        pl, ctx = self.planner, self.ctx
        self._unsafe = None  # (B,) bool: the safe planners' ``last_unsafe`` report, if any
        if pl.per_run_rng:
            parts, flags = [], []
            for b, rng in enumerate(self._plan_rngs):
                parts.append(np.asarray(pl.plan(_view_slice(view, b), ctx, rng)))
                flags.append(getattr(pl, "last_unsafe", None))
            if any(f is not None for f in flags):
                self._unsafe = np.array([f is not None and bool(np.any(f)) for f in flags])
            return np.concatenate(parts)
        u = np.asarray(pl.plan(view, ctx, self._plan_rngs[0]), dtype=np.float64)
        flag = getattr(pl, "last_unsafe", None)
        if flag is not None:
            self._unsafe = np.asarray(flag, dtype=bool).reshape(self.B)
        return u

    def run(self, progress: bool) -> SimulationResult:
        """Drive :meth:`steps` with the planner (wall time of each decision recorded)."""
        self._plan_rngs = planner_rngs(
            self.seed, self.runs if self.planner.per_run_rng else self.runs[:1]
        )
        loop = self.steps(progress)
        try:
            step = next(loop)
            while True:
                try:
                    u = None if step.t == self.K else self._plan(step.view)
                except KeyboardInterrupt as exc:
                    loop.throw(exc)  # returns the finished steps (StopIteration) or re-raises
                    raise
                step = loop.send(u)
        except StopIteration as stop:
            return stop.value

    def steps(self, progress: bool) -> Generator[LoopStep, np.ndarray | None, SimulationResult]:
        """The loop as a generator: yields a :class:`LoopStep` at every ``t = 0..K``.

        Send the headings ``(B, M)`` for ``t < K`` (anything, e.g. None, at ``t = K``); the
        generator returns the :class:`SimulationResult`. A KeyboardInterrupt thrown in
        returns the finished steps (``interrupted=True``).
        """
        sc, B, M, K = self.sc, self.B, self.M, self.K
        ctx, pl = self.ctx, self.planner
        c = ctx.constraints
        lead = self.comms.leader
        cv_truth = sc.emitter.motion == "cv"
        est = LoopEstimator(sc)
        dim = est.dim
        n_pair = M * (M - 1) // 2

        pos0 = np.broadcast_to(sc.swarm.positions, (B, M, 2)).copy()
        head0 = np.broadcast_to(sc.swarm.headings, (B, M)).copy()
        emit0 = np.zeros((B, 4))
        emit0[:, :2] = sc.emitter.position
        if cv_truth:
            emit0[:, 2:] = sc.emitter.velocity
        state = MotionState(pos0, head0, emit0)

        out_pos = np.empty((B, K + 1, M, 2))
        out_head = np.empty((B, K + 1, M))
        out_est = np.empty((B, K + 1, dim))
        out_cov = np.empty((B, K + 1, 2, 2))
        out_emit = np.empty((B, K + 1, 2))
        out_ctr = np.empty((B, K + 1))
        out_local = np.empty((B, K + 1, M, dim)) if self.distributed else None
        out_nis = np.empty((B, K + 1, M))  # bearing NIS (estimators.consistency)
        v_turn = np.zeros((B, K, M))
        v_range = np.zeros((B, K, M))
        v_true = np.zeros((B, K, M))
        v_pair = np.zeros((B, K, n_pair))
        v_unsafe = np.zeros((B, K), dtype=bool)
        reports_unsafe = False
        wall = np.zeros(K)

        bound = TruthBound(sc, B)
        streams = RunStreams(self.seed, self.runs, self.n_draw, K + 1, impl=self.impl)
        self.flt = flt = FaultState(sc.faults, B, M)
        perfect = self.comms.perfect and not sc.faults.affects_comms
        cstate = None if perfect else CommsState(self.comms, pos0, head0, impl=self.impl)
        pl.reset(batch=B, n_uavs=M, context=ctx)
        commands = CommandLink(head0, sc.swarm.dt, c.u_max)

        bar = None
        if progress:
            from .._progress import progress_bar as tqdm  # live on a terminal, slow in a log

            bar = tqdm(total=K + 1, desc=f"simulate {pl.name}", unit="step", file=sys.stderr)
        done = -1
        interrupted = False
        try:
            for t in range(K + 1):
                z = streams.next()
                pos, head, emitter = state.positions, state.headings, state.emitter
                mean, scatter = self._measure(pos, emitter, z, est.uses_scatter)
                mean, scatter = flt.bearings(t, mean, scatter)  # faulty sensors (sim.faults)

                # -- share ------------------------------------------------------------
                sh = self._share(t, pos, head, mean, scatter, z, cstate)

                # -- estimate ---------------------------------------------------------
                mask = flt.measuring(t, sh.mask, sh.bearings.shape[0])  # lost UAVs
                args = (sh.sensors, sh.bearings, mask, sh.scatter)
                x, P = est.start(*args) if t == 0 else est.update(*args)
                if self.distributed:
                    x_loc = x.reshape(B, M, dim)
                    P_loc = P.reshape(B, M, dim, dim)
                    x_lead, P_lead = x_loc[:, lead], P_loc[:, lead]
                else:
                    x_lead, P_lead = x, P
                    if cstate is None:
                        x_loc = np.broadcast_to(x[:, None], (B, M, dim))
                    else:
                        x_loc = cstate.share_estimate(x, sh.delivered)

                # -- record time t ----------------------------------------------------
                out_pos[:, t], out_head[:, t], out_emit[:, t] = pos, head, emitter[:, :2]
                out_est[:, t], out_cov[:, t] = x_lead, P_lead[:, :2, :2]
                if out_local is not None:
                    out_local[:, t] = x_loc
                out_ctr[:, t] = bound.add(self._truth_info(pos, emitter))
                out_nis[:, t] = est.nis.reshape(B, M, M)[:, lead] if self.distributed else est.nis
                done = t
                if bar is not None:
                    bar.update(1)
                # -- plan -------------------------------------------------------------
                view = SwarmView(
                    positions=sh.view_positions,
                    headings=sh.view_headings,
                    estimate=x_lead[:, :2],
                    info=information_of(P_lead[:, :2, :2]),
                    step=t,
                    local_positions=sh.local_positions,
                    local_headings=sh.local_headings,
                    local_estimates=x_loc[..., :2],
                    active=flt.active(t),
                )
                P_own = P_loc[..., :2, :2] if self.distributed else P_lead[:, None, :2, :2]
                t0 = time.perf_counter()
                P_own = np.broadcast_to(P_own, (B, M, 2, 2))
                u_plan = yield LoopStep(t, view, state, x_loc, P_own, out_ctr[:, t], bound.J)
                if t == K:
                    break
                wall[t] = time.perf_counter() - t0
                if self._unsafe is not None:  # the safe planners' report (planners.safety)
                    reports_unsafe = True
                    v_unsafe[:, t] = self._unsafe
                u_plan = np.asarray(u_plan, dtype=np.float64)
                if u_plan.shape != (B, M) or not np.all(np.isfinite(u_plan)):
                    raise ValueError(
                        f"planner {pl.name!r} returned headings of shape {u_plan.shape} "
                        f"(finite: {bool(np.all(np.isfinite(u_plan)))}); expected finite {(B, M)}"
                    )
                turn = np.abs(wrap_pi(u_plan - head))
                excess = np.maximum(turn - c.u_max, 0.0)
                excess[excess < 1e-12] = 0.0
                v_turn[:, t] = excess
                u_req = np.where(excess > 0, clip_turn(head, u_plan, u_max=c.u_max), u_plan)

                # -- actuate ----------------------------------------------------------
                if pl.centralized:
                    delay = float(pl.decision_delay(ctx))
                    if getattr(pl, "measured_delay", False):
                        delay += wall[t] / B
                    ok_cmd = np.ones((B, M), bool) if sh.command is None else sh.command
                    if commands.delay_steps(delay) > 0:
                        # a delayed request is relative to the heading it arrives at: the
                        # link clips and records it then (sim.comms.CommandLink), not here
                        u_next = commands.step(t, delay, u_plan, ok_cmd, head)
                        v_turn[:, t] = commands.excess
                    else:
                        u_next = commands.step(t, delay, u_req, ok_cmd, head)
                    est_used = np.broadcast_to(x_lead[:, None, :2], (B, M, 2))
                else:
                    u_next = u_req
                    est_used = x_loc[..., :2]

                # -- move -------------------------------------------------------------
                wz = z[:, M * self.N : M * self.N + self.n_wind] if self.wind is not None else None
                before = state
                state = motion_step(
                    state, u_next, speed=ctx.speed, dt=ctx.dt, wind=self.wind, normals=wz
                )
                state = flt.freeze(t, before, state)  # a lost UAV stays where it was lost
                nxt = state.positions
                v_range[:, t] = _range_violation(nxt, est_used, c)
                v_true[:, t] = _range_violation(
                    nxt, np.broadcast_to(state.emitter[:, None, :2], (B, M, 2)), c
                )
                v_pair[:, t] = pair_violation(nxt, c)
        except KeyboardInterrupt:
            interrupted = True
            if done < 0:
                raise
        finally:
            if bar is not None:
                bar.close()

        n = done + 1
        return SimulationResult(
            scenario=sc,
            planner=pl.name,
            seed=self.seed,
            run_index=self.runs.copy(),
            positions=out_pos[:, :n],
            headings=out_head[:, :n],
            estimates=out_est[:, :n],
            position_cov=out_cov[:, :n],
            emitter=out_emit[:, :n],
            crlb_trace=out_ctr[:, :n],
            violations=Violations(
                turn=v_turn[:, : n - 1],
                range=v_range[:, : n - 1],
                range_true=v_true[:, : n - 1],
                pair=v_pair[:, : n - 1],
                unsafe=v_unsafe[:, : n - 1] if reports_unsafe else None,
            ),
            decision_wall_s=wall[: n - 1],
            interrupted=interrupted,
            local_estimates=None if out_local is None else out_local[:, :n],
            active=None if not sc.faults.lost else np.repeat(sc.faults.active(n, M)[None], B, 0),
            nis=out_nis[:, :n],
        )


def _sample_sums(z, B, M, N, sumsq: bool, impl: str):
    """Mean ``(B, M)`` of each UAV's ``N`` normals and (if ``sumsq``) their sum of squares:
    :func:`aoaswarm.sim._sample_stats.sample_sums` (bit for bit) or numpy (``impl="numpy"``,
    the reference; ``N > MAX_SAMPLES``)."""
    from ._sample_stats import MAX_SAMPLES, sample_sums

    if impl == "numpy" or N > MAX_SAMPLES:
        zs = z[:, : M * N].reshape(B, M, N)
        return zs.mean(axis=-1), ((zs * zs).sum(axis=-1) if sumsq else None)
    mean, sq = np.empty((B, M)), np.empty((B, M))
    sample_sums(z, M, N, mean, sq)
    return mean, (sq if sumsq else None)


def _range_violation(positions, estimate, c) -> np.ndarray:
    """Per-UAV range violation ``(B, M)`` against per-UAV estimates ``(B, M, 2)``."""
    d = positions - estimate
    r = np.sqrt(d[..., 0] ** 2 + d[..., 1] ** 2)
    return np.maximum(c.r_low - r, 0.0) + np.maximum(r - c.r_high, 0.0)


def run_simulation(
    scenario: Scenario,
    planner=None,
    *,
    runs: int | None = None,
    steps: int | None = None,
    seed: int | None = None,
    progress: bool = False,
    planner_options: dict | None = None,
    results_path=None,
) -> SimulationResult:
    """Run the scenario's Monte Carlo simulation (all runs batched).

    Parameters
    ----------
    scenario : Scenario
    planner : None, str or Planner
        None: the scenario's ``planner``; a registry name (``"straight"``, ``"crto"``,
        ``"dcag"``); or an instance.
    runs, steps, seed : int, optional
        Override the scenario's values.
    progress : bool
        tqdm bar on stderr.
    planner_options : dict, optional
        Keyword options for a planner given by name (merged over the scenario's).
    results_path : path, optional
        Write the NetCDF results there (also after Ctrl-C, with the finished steps).

    Raises
    ------
    SimulationInterrupted
        (a KeyboardInterrupt) after Ctrl-C; ``.result`` holds the finished steps, already
        written to ``results_path``.
    """
    updates = {k: v for k, v in (("runs", runs), ("steps", steps), ("seed", seed)) if v is not None}
    sc = scenario.with_updates(**updates) if updates else scenario
    # a second Ctrl-C while the partial results are written must not lose them
    res = simulate_runs(
        sc, np.arange(sc.runs), planner=planner, planner_options=planner_options, progress=progress
    )
    if res.interrupted:
        previous = signal.getsignal(signal.SIGINT)
        try:
            signal.signal(signal.SIGINT, signal.SIG_IGN)
        except ValueError:  # not the main thread
            previous = None
        try:
            if results_path is not None:
                res.save(results_path)
        finally:
            if previous is not None:
                signal.signal(signal.SIGINT, previous)
        raise SimulationInterrupted(res, results_path)
    if results_path is not None:
        res.save(results_path)
    return res
