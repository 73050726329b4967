r"""DCAG: distributed collaborative autonomous generation of headings (paper sec. V).

Every UAV agent ``a`` runs its own trained network (trained by :mod:`aoaswarm.learning`, run
by :mod:`.policy`) on what it knows locally, received over the comms model
(:class:`~aoaswarm.planners.base.SwarmView`): ``local_positions[:, a]``,
``local_headings[:, a]`` and its own estimate ``local_estimates[:, a]``. Agents and Monte Carlo
runs are evaluated together as one batch, but agent ``a``'s decision is a function of its own
view only (the networks are block-diagonal, the features and the safety filter are per agent);
no agent reads another agent's private state. When the view carries no local fields (a
simulator without a comms model), every agent is given the full, shared view.

**Safety filter** (per agent, local): :mod:`.filter`. With ``safety`` (default) the
headings then go through the priority protocol of :mod:`.protocol` (after either
implementation of the one-step filter): the agents decide in index order, each keeping a
fallback (orbit in calm air, outbound in wind) that is safe against its own estimate widened
by the covariance margin, against the fallbacks the higher-priority agents chose this step
and against the lower-priority agents' continuations; it derives why the fallbacks then stay
jointly safe, and what it costs in messages. Lost UAVs are out of the checks. Decisions
where some agent has no safe candidate are flagged in :attr:`DCAGPlanner.last_unsafe`.

**Implementations.** :func:`~.filter.safety_filter` (numpy) is the reference; by default
(``impl="numba"``) the planner runs the features, the decoding and this filter as compiled
kernels (:mod:`._kernels`, with :func:`~.filter.safety_params`), which take the same decisions
3-4x faster for one run and ~1.5x batched. The networks run on the compiled forward pass
(:mod:`.forward`, onnxruntime's bits) for small batches and on onnxruntime for large ones.
The protocol in calm air is compiled too (:mod:`._protocol_kernel`, the same decisions as the
numpy :func:`~.protocol.priority_filter`); in wind it runs on numpy. In calm air without a
lost UAV, a fixed-size policy's whole decision (features, networks, decoding and filter,
protocol) is one compiled call (:mod:`._fused`: the same bits as the calls one by one).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ...core._validate import positive_int
from ...core.fisher import CRITERIA
from ...errors import InputError
from .. import safety as _safety
from ..base import Planner, PlanningContext, SwarmView, parse_flag
from ..crto.base import OBJECTIVES
from .auto import AutoTraining, auto_policy
from .envelope import Envelope, wanted_label_safety
from .features import check_view, full_view
from .filter import _cis, safety_filter, safety_params
from .policy import BUNDLED, DCAGPolicy, bundled_policy, check_impl
from .protocol import PROTOCOLS, priority_filter
from .protocol import _constants as _protocol_constants
from .setpolicy import SetPolicy, bundled_set_path, load_policy


def _choice(name: str, value, valid) -> str:
    v = str(value).strip().lower()
    if v not in valid:
        raise InputError(f"`{name}` must be one of {', '.join(valid)}, got {value!r}")
    return v


def _int(name: str, value) -> int:
    if isinstance(value, str) and value.strip().isdigit():
        value = int(value)
    return positive_int(name, value)


class DCAGPlanner(Planner):
    """Distributed learned planner (``centralized = False``: no central decision delay).

    Parameters
    ----------
    model : path, DCAGPolicy, SetPolicy, "improved", "paper", "set", "auto" or None
        The exported policy. ``"improved"`` loads the bundled per-M model for the swarm size
        at :meth:`reset`, ``"paper"`` the bundled paper-mode one (bundled: M = 2 and 3),
        ``"set"`` the bundled size-independent model (:mod:`.setpolicy`, any M in 2..12);
        ``None`` (default): the size-independent model at every M (it follows the safe
        CRTO's labels more closely than the per-M nets, 0.93 vs 1.15 deg at M = 2 and 1.43
        vs 2.49 deg at M = 3, and flies closer to CRTO over 200 steps: BENCHMARKS.md,
        "size-independent DCAG"); the per-M model if no size-independent one is installed.
        ``"auto"``: a bundled model if its envelope is the scenario's, else one trained for
        the scenario's envelope and cached (:mod:`.auto`; the first run trains, later runs
        reuse it). A path may hold either kind of model.
    safety : bool
        Apply :func:`safety_filter` and then the protocol of :mod:`.protocol` (default
        true); false: the network's headings unfiltered (the negative control).
    protocol : {"priority", "independent"}
        :func:`~.protocol.priority_filter`'s protocol: ``"independent"`` (every agent checks
        the others' continuations only) is unsound, kept as a negative control.
    threads : int
        onnxruntime threads.
    check : bool
        Refuse a model made for another envelope (:mod:`.envelope`: every quantity its CRTO
        labels depend on; default true).
    criterion, objective, variance_term, label_safety
        The CRTO decision the policy should imitate (part of the envelope; defaults: the
        CRTO planner's ``trace``, ``instantaneous``, ``true``; ``label_safety`` None: the safe
        CRTO's labels, :data:`~.envelope.SAFE_LABELS`, or ``"none"`` for a paper-mode model,
        whose full-circle labels have no fallback; a model labelled by the one-step CRTO
        flies only with ``label_safety=none``).
    cache_dir : path, optional
        ``model=auto`` cache folder (default :func:`.auto.cache_dir`).
    auto_samples, auto_epochs, auto_seed : int
        Sizes of a ``model=auto`` training (:class:`.auto.AutoTraining`).
    progress : bool
        Progress bar and time estimate of a ``model=auto`` training on stderr (default true).
    regroup : bool
        After a UAV is lost, each agent keeps its phase slot on the standoff orbit
        (:func:`regroup_local`, :mod:`aoaswarm.planners.regroup`; default true); false: the
        policy's headings (the negative control). No effect without a loss.
    impl : {"numba", "numpy"}
        The features, decoding and safety filter as compiled kernels
        (:mod:`aoaswarm.planners.dcag._kernels`, default) or as the numpy reference
        (:func:`~aoaswarm.planners.dcag.features.encode_checked`,
        :func:`~aoaswarm.planners.dcag.features.decode`, :func:`safety_filter`).

    Options also accept their string forms (``"false"``, ``"2"``), as given by
    ``aoaswarm simulate --planner-option KEY=VALUE``.
    """

    name = "dcag"
    centralized = False

    def __init__(
        self,
        model=None,
        *,
        safety: bool = True,
        protocol: str = "priority",
        threads: int = 1,
        check: bool = True,
        impl: str = "numba",
        criterion: str = "trace",
        objective: str = "instantaneous",
        variance_term=True,
        label_safety: str | None = None,
        cache_dir=None,
        auto_samples=20000,
        auto_epochs=30,
        auto_seed=0,
        progress=True,
        regroup=True,
    ):
        self._kind = "improved"
        self.auto = isinstance(model, str) and model.strip().lower() == "auto"
        self._default = model is None
        if self.auto or model is None:
            model = None
        elif isinstance(model, str) and model in (*BUNDLED, "set"):
            self._kind, model = model, None
        elif isinstance(model, str | Path):
            model = load_policy(model, threads=threads)
        elif not isinstance(model, DCAGPolicy | SetPolicy):
            raise InputError(
                f"`model` must be a path, a DCAGPolicy, a SetPolicy or None, got "
                f"{type(model).__name__}"
            )
        self._given = model
        self._policy = model
        self.safety = parse_flag("safety", safety)
        self.protocol = _choice("protocol", protocol, PROTOCOLS)
        if isinstance(threads, str) and threads.strip().isdigit():
            threads = int(threads)
        self.threads = positive_int("threads", threads)
        self.check = parse_flag("check", check)
        self.impl = check_impl(str(impl).strip().lower())
        self.criterion = _choice("criterion", criterion, CRITERIA)
        self.objective = _choice("objective", objective, OBJECTIVES)
        self.variance_term = parse_flag("variance_term", variance_term)
        self.label_safety = None if label_safety is None else str(label_safety)
        self.cache_dir = cache_dir
        self.training = AutoTraining(
            samples=_int("auto_samples", auto_samples),
            epochs=_int("auto_epochs", auto_epochs),
            seed=int(auto_seed) if str(auto_seed).strip().isdigit() else auto_seed,
        )
        self.progress = parse_flag("progress", progress)
        self.regroup = parse_flag("regroup", regroup)
        #: where the flown policy came from with model=auto ("bundled", "cache", "trained")
        self.origin: str | None = None
        self._checked: tuple | None = None
        self._sprm = None
        self._wind = _safety.WindPredictor()
        self._commit: np.ndarray | None = None  # (B, M) each agent's own orbit direction
        #: (B,) bool of the last decision: some agent had no candidate with a safe fallback
        self.last_unsafe: np.ndarray | None = None
        self._set_fallback = None
        self._fused = None  # ._fused.FusedStep of the last (B, M)

    def __repr__(self) -> str:
        src = self._policy.source if self._policy is not None else f"bundled {self._kind}"
        return f"DCAGPlanner(model={src!r}, safety={self.safety}, impl={self.impl!r})"

    @property
    def policy(self):
        return self._policy

    def wanted_envelope(self, n_uavs: int, context: PlanningContext) -> Envelope:
        """The envelope the scenario asks for (its context and this planner's options)."""
        return Envelope.from_context(
            n_uavs,
            context,
            criterion=self.criterion,
            objective=self.objective,
            variance_term=self.variance_term,
            safety=self._label_safety(),
        )

    def _label_safety(self) -> str:
        """``label_safety`` asked for; default: the safe CRTO's labels, the paper's one-step
        labels for the paper mode (:func:`~.envelope.wanted_label_safety`)."""
        if self.label_safety is not None:
            return self.label_safety
        spec = getattr(self._policy, "spec", None)
        mode = "paper" if self._kind == "paper" else getattr(spec, "mode", None)
        return wanted_label_safety(mode)

    def _ensure(self, n_uavs: int, context: PlanningContext):
        key = (n_uavs, id(context))
        if self._checked == key:
            return self._policy
        wanted = self.wanted_envelope(n_uavs, context)
        if self.auto:
            if self._policy is None or self._policy.mismatch(wanted):
                self._policy, self.origin = auto_policy(
                    wanted,
                    context,
                    training=self.training,
                    folder=self.cache_dir,
                    threads=self.threads,
                    progress=self.progress,
                )
        elif self._given is None:
            if self._policy is None or self._policy.n_uavs not in (None, n_uavs):
                self._policy = self._bundled(n_uavs)
        if self._policy.n_uavs not in (None, n_uavs):
            raise InputError(
                f"DCAG model {self._policy.source} is for {self._policy.n_uavs} UAVs, "
                f"the swarm has {n_uavs} (n_uavs: model {self._policy.n_uavs}, scenario "
                f"{n_uavs}; model=auto trains one for it)"
            )
        if self.check:
            diff = self._policy.mismatch(wanted)
            if diff:
                raise InputError(
                    f"DCAG model {self._policy.source} does not match the scenario: "
                    + "; ".join(diff)
                    + " (model=auto trains one for it)"
                )
        self._sprm = safety_params(context)
        self._checked = key
        return self._policy

    def _bundled(self, n_uavs: int):
        if self._kind == "set" or (self._default and bundled_set_path() is not None):
            p = bundled_set_path()
            if p is None:
                raise InputError("no bundled size-independent DCAG model in this installation")
            return SetPolicy.load(p, threads=self.threads)
        return bundled_policy(n_uavs, kind=self._kind, threads=self.threads)

    def reset(self, *, batch: int, n_uavs: int, context: PlanningContext) -> None:
        self._checked = None
        self._wind.reset(context, batch, n_uavs)
        self._commit = self.last_unsafe = None
        policy = self._ensure(n_uavs, context)
        if self.impl == "numba":  # load the kernels here, not in the first (timed) step
            policy.warm_up(self._sprm if self.safety else None)
            if self.safety:
                from . import _protocol_kernel

                _protocol_kernel.warm_up()

    def plan(self, view: SwarmView, context: PlanningContext, rng: np.random.Generator):
        """Next headings ``(B, M)``; agent ``a`` uses ``view.local_*[:, a]`` only."""
        policy = self._ensure(view.n_uavs, context)
        lp, lh, le = check_view(*local_view(view))  # validated once for the whole step
        step = self._fused_step(policy, view, context) if self.impl == "numba" else None
        if step is not None:  # features, networks, filter and protocol in one call (._fused)
            if self._commit is not None and self._commit.shape != step.shape:
                self._commit = None
            u, unsafe, direction = step(lp, lh, le, view.info, self._commit, view.active)
            if self.safety:
                self.last_unsafe, self._commit = unsafe, direction
            return u
        active = None if view.active is None else np.asarray(view.active, dtype=bool)
        if isinstance(policy, SetPolicy):
            # agent a pools the UAVs it hears: the active ones other than itself
            heard = None if active is None else np.broadcast_to(active[:, None, :], lp.shape[:3])
            if self.impl == "numba":
                u = policy.decide_fast(lp, lh, le, heard, self._sprm if self.safety else None)
            else:
                u = policy.decide_checked(lp, lh, le, heard)
                if self.safety:
                    u = safety_filter(u, lp, lh, le, context)
        elif self.impl == "numba":
            u = policy.decide_fast(lp, lh, le, self._sprm if self.safety else None)
        else:
            eu = _cis(lh)  # e^{i u_j} in every agent's own view: features and filter
            u = policy.decide_checked(lp, lh, le, cis_lh=eu, impl="numpy")
            if self.safety:
                u = safety_filter(u, lp, lh, le, context, cis_headings=eu)
        if active is not None and not active.all() and not isinstance(policy, SetPolicy):
            u = self._fly_remaining(u, lp, lh, le, active, context)
        if self.regroup and active is not None and not active.all():
            u = regroup_local(u, lp, lh, le, active, context)
        if self.safety:
            u = self._fallback(u, lp, lh, le, view, context)
        if active is not None:  # a lost UAV keeps its last heading (the engine freezes it)
            u = np.where(active, u, view.headings)
        return u

    def _fused_step(self, policy, view, context):
        """The :class:`._fused.FusedStep` of this decision, or ``None`` where the one-call
        path does not apply: onnxruntime for this batch, wind (the outbound fallback), a
        lost UAV (the size-independent model's masks and the regroup layer)."""
        B = view.positions.shape[0]
        key = (B, view.n_uavs, id(policy), getattr(policy, "forward", None), id(context))
        if self._fused is None or self._fused[0] != key:
            self._fused = (key, self._new_fused(policy, B, view.n_uavs, context))
        step = self._fused[1]
        if step is None or (view.active is not None and not view.active.all()):
            return None
        return step

    def _new_fused(self, policy, B, M, context):
        wind = getattr(context, "wind", None) is not None
        if self.safety and wind and context.wind_prediction != "none":
            return None
        safety = self._sprm if self.safety else None
        if isinstance(policy, SetPolicy):
            cf = policy.compiled_for(B * M, M - 1)
            if cf is None:
                return None
            from ._kernels import decide_params

            dprm = decide_params("classes", policy.spec.turn_offsets, policy.spec.u_max, safety)
        else:
            cf = policy.compiled_for(B * M)
            if cf is None:
                return None
            dprm = policy._decide_params(safety)
        from ._fused import FusedStep

        grid = pprm = None
        if self.safety:
            grid, pprm = _protocol_constants(context)
        return FusedStep(policy, cf, B, M, dprm, grid, pprm, self.protocol == "priority")

    def _fallback(self, u, lp, lh, le, view, context):
        """The priority protocol; each agent remembers its own committed orbit direction."""
        B, M = u.shape
        # the diagonals (each agent's own position and heading) as strided views
        own_p = lp.reshape(B, M * M, 2)[:, :: M + 1]
        own_u = lh.reshape(B, M * M)[:, :: M + 1]
        fc = self._wind(own_p, own_u, view.step, context)  # None in calm air: the orbit
        if self._commit is not None and self._commit.shape != (B, M):
            self._commit = None
        out, self.last_unsafe, self._commit = priority_filter(
            u,
            own_p,
            own_u,
            le,
            context,
            info=view.info,
            forecast=fc,
            committed=self._commit,
            active=view.active,
            protocol=self.protocol,
            impl=self.impl,
        )
        return out

    def _fly_remaining(self, u, lp, lh, le, active, context):
        """Runs that lost a UAV: a fixed-size network cannot leave it out, so the bundled
        size-independent model flies them (the default and ``model=auto``); with a model
        given explicitly they keep its decisions (the lost UAV seen frozen)."""
        if not (self._default or self.auto) or bundled_set_path() is None:
            return u
        if self._set_fallback is None:
            self._set_fallback = SetPolicy.load(bundled_set_path(), threads=self.threads)
        runs = np.flatnonzero(~active.all(axis=1))
        sub = (lp[runs], lh[runs], le[runs])
        heard = np.broadcast_to(active[runs, None, :], sub[0].shape[:3])
        if self.impl == "numba":
            v = self._set_fallback.decide_fast(*sub, heard, self._sprm if self.safety else None)
        else:
            v = self._set_fallback.decide_checked(*sub, heard)
            if self.safety:
                v = safety_filter(v, *sub, context)
        u = u.copy()
        u[runs] = v
        return u


def regroup_local(u, lp, lh, le, active, context):
    r"""Phase keeping after a loss (:mod:`aoaswarm.planners.regroup`), agent by agent.

    Agent ``a`` works out the slots from what it hears: the positions ``lp[:, a]`` and
    current headings ``lh[:, a]`` of the active UAVs (its own exact) and its own estimate
    ``le[:, a]``; the others' phase rates are those of their current headings. If it is a
    yielding UAV and its heading ``u[:, a]`` breaks its bound, it takes the candidate nearest
    ``u[:, a]`` that meets it (:func:`~aoaswarm.planners.regroup.choose_nearest`); the
    priority protocol then checks it like any other proposal.
    """
    from ...dynamics.kinematics import candidate_headings
    from .. import regroup as rg

    B, M = u.shape
    n = context.n_headings
    flat = B * M
    pos = lp.reshape(flat, M, 2)
    est = le.reshape(flat, -1)[:, :2]
    act = np.repeat(active, M, axis=0)
    roles = rg.context_roles(pos, lh.reshape(flat, M), est, act, context)
    own = np.tile(np.arange(M), B)
    rows = np.arange(flat)
    cand = candidate_headings(
        lh.reshape(flat, M)[rows, own], u_max=context.constraints.u_max, n_headings=n
    )
    heads = np.concatenate([u.reshape(flat)[:, None], cand], axis=1)  # (flat, n + 1)
    hh = np.repeat(lh.reshape(flat, 1, M), n + 1, axis=1)
    hh[rows, :, own] = heads
    x = rg.excess(pos, hh, est, roles, context)[rows, :, own]
    new = rg.choose_nearest(u.reshape(flat), cand, x)
    keep = ~roles.yielding[rows, own]
    return np.where(keep, u.reshape(flat), new).reshape(B, M)


def local_view(view: SwarmView):
    """The view's local fields, or the full shared view when the simulator gives none."""
    if view.local_positions is not None:
        if view.local_headings is None or view.local_estimates is None:
            raise InputError("a SwarmView with `local_positions` needs local headings/estimates")
        return view.local_positions, view.local_headings, view.local_estimates
    return full_view(view.positions, view.headings, view.estimate)
