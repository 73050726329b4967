r"""Offline DCAG training set: random swarm-emitter configurations labelled by CRTO (sec. V-A).

Each configuration is an emitter-centred snapshot (the paper's view: the estimate *is* the
emitter, at the origin) of ``M`` UAV positions and current headings drawn over the envelope
:math:`R_l \le r_i \le R_h`, all bearings, all headings, pairwise :math:`\|p_i - p_j\| \ge c_l`
(and :math:`\le c_h`). Half of the configurations (``cluster_fraction``) are *spread* (each
UAV at its own range and bearing), the rest *clustered* (a formation of log-uniform size
between :math:`2c_l` and ``cluster_radius`` around one point, like the paper's start). The
label is the CRTO-optimal joint heading :math:`u^*(k+1)` (instantaneous
:math:`\operatorname{tr} J^{-1}(k+1)`, candidate grid of the context).

Determinism: configurations are made in chunks of ``chunk_size``; chunk ``c`` draws from its
own generator ``SeedSequence(seed).spawn(...)[c]`` (:func:`chunk_rng`), so chunks can be made
in any order or in parallel (:func:`generate_chunk`, :func:`assemble_chunks`) and give the
same dataset as :func:`generate_dataset`.

Rows (one per configuration and UAV, config-major) carry the paper's Table 1 columns ``r``,
``phi_pi``, ``phi_2pi``, ``Phi_pi``, ``Phi_2pi`` and extras (``x``, ``y``, current heading in
both ranges, the label's turn, the CRTO value and feasibility).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace

import numpy as np

from ..core._validate import positive_int, positive_scalar
from ..core.angles import wrap_pi
from ..dynamics.constraints import Constraints, pair_distances
from ..errors import InputError
from ..planners.base import PlanningContext
from ..planners.dcag.envelope import NO_LABEL_SAFETY, SAFE_LABELS
from .heading_dataset import (  # noqa: F401  (re-exported: the dataset API)
    PARQUET_KEY,
    HeadingDataset,
    context_from_dict,
    context_to_dict,
    default_context,
)

RANGE_LAWS = ("log", "uniform")
#: largest joint candidate grid (n_headings ** M) that the exhaustive spot check runs on
SPOT_CHECK_MAX_GRID = 31**3

#: labeller(positions (B,M,2), headings (B,M), estimate (B,2), context, rng) ->
#: (headings (B,M), value (B,), feasible (B,))
Labeller = Callable[..., tuple[np.ndarray, np.ndarray, np.ndarray]]


@dataclass(frozen=True)
class DatasetConfig:
    """How a training set is drawn and labelled.

    Attributes
    ----------
    n_uavs : int
    n_samples : int
        Number of configurations (the table has ``n_samples * n_uavs`` rows).
    seed : int
    chunk_size : int
        Configurations per chunk (the unit of parallel work; part of the seed contract).
    cluster_fraction : float
        Share of clustered configurations.
    cluster_radius : float
        Largest formation radius [m] of the clustered configurations.
    range_law : {"log", "uniform"}
        Distribution of ranges over ``[R_l, R_h]`` (log-uniform puts more weight near
        :math:`R_l`, where the closed loop spends most of its time).
    objective, criterion, solver : str
        Passed to :func:`aoaswarm.planners.crto.optimize_headings`.
    spot_check : int
        Configurations per chunk that are also labelled by the exhaustive solver to report
        agreement (skipped when ``n_headings ** M`` exceeds ``31 ** 3``).
    turn_limited : bool
        True (default): labels are the CRTO optimum under the turn limit (what the UAV can
        fly next). False: *paper-style* labels, the best heading over the full circle
        (``full_circle_headings`` candidates, turn limit lifted), a function of the geometry
        only, which the paper mode (no current heading among its inputs) can represent.
    full_circle_headings : int
    variance_term : bool
        Labels with the range-dependent variance information in :math:`J` (default true).
    safety : bool
        True (default): the labels are the *safe* CRTO's (``optimize_headings(safety=True)``,
        what :class:`~aoaswarm.planners.crto.CRTOPlanner` flies): only joint headings that
        keep every UAV's and pair's fallback orbit inside the limits tightened by
        :data:`~aoaswarm.planners.safety.SLACK_M`, least fallback violation where none does.
        The estimate margin of a labelled state is **0**: its emitter is known exactly (the
        configuration is emitter-centred, the estimate *is* the emitter), so there is no
        estimate covariance to widen it by; the labels are "what the safe CRTO does when it
        knows where the emitter is". The flown policy gets the margin of its own estimate
        from the DCAG safety filters at run time (:mod:`aoaswarm.planners.dcag.filter`),
        as the CRTO planner gets it from its covariance. Calm air: the labeller has no wind
        forecast, so the fallback is the orbit. Paper-style labels (``turn_limited=False``)
        are never safe (the fallback is defined on the turn-limited grid): their
        :attr:`label_safety` is ``"none"``. False: the one-step CRTO of the paper (labels
        of the models before the safe planners).
    """

    n_uavs: int
    n_samples: int
    seed: int = 0
    chunk_size: int = 2048
    cluster_fraction: float = 0.5
    cluster_radius: float = 5000.0
    range_law: str = "log"
    objective: str = "instantaneous"
    criterion: str = "trace"
    solver: str = "fast"
    spot_check: int = 16
    turn_limited: bool = True
    full_circle_headings: int = 73
    variance_term: bool = True
    safety: bool = True

    def __post_init__(self):
        object.__setattr__(self, "n_uavs", positive_int("n_uavs", self.n_uavs))
        if self.n_uavs < 2:
            raise InputError(f"`n_uavs` must be >= 2, got {self.n_uavs}")
        object.__setattr__(self, "n_samples", positive_int("n_samples", self.n_samples))
        object.__setattr__(self, "chunk_size", positive_int("chunk_size", self.chunk_size))
        if isinstance(self.seed, bool) or not isinstance(self.seed, int | np.integer):
            raise InputError(f"`seed` must be an integer, got {self.seed!r}")
        if int(self.seed) < 0:
            raise InputError(f"`seed` must be >= 0, got {self.seed}")
        f = positive_scalar("cluster_fraction", self.cluster_fraction, allow_zero=True)
        if f > 1:
            raise InputError(f"`cluster_fraction` must be in [0, 1], got {f}")
        positive_scalar("cluster_radius", self.cluster_radius)
        if self.range_law not in RANGE_LAWS:
            raise InputError(f"`range_law` must be one of {RANGE_LAWS}, got {self.range_law!r}")
        if isinstance(self.spot_check, bool) or int(self.spot_check) < 0:
            raise InputError(f"`spot_check` must be >= 0, got {self.spot_check!r}")
        object.__setattr__(self, "turn_limited", bool(self.turn_limited))
        n = positive_int("full_circle_headings", self.full_circle_headings)
        object.__setattr__(self, "full_circle_headings", n)
        object.__setattr__(self, "variance_term", bool(self.variance_term))
        object.__setattr__(self, "safety", bool(self.safety))

    @property
    def safe_labels(self) -> bool:
        """The labels are the safe CRTO's (``safety`` and turn-limited labels)."""
        return self.safety and self.turn_limited

    @property
    def label_safety(self) -> str:
        """The ``safety`` field of these labels' envelope (:mod:`.envelope` of DCAG)."""
        return SAFE_LABELS if self.safe_labels else NO_LABEL_SAFETY

    def label_context(self, context: PlanningContext) -> PlanningContext:
        """The context the labeller sees (turn limit lifted for paper-style labels)."""
        if self.turn_limited:
            return context
        c = replace(context.constraints, u_max=float(np.pi))
        return replace(context, constraints=c, n_headings=self.full_circle_headings)

    @property
    def n_chunks(self) -> int:
        return -(-self.n_samples // self.chunk_size)

    def chunk_len(self, chunk_index: int) -> int:
        if not 0 <= chunk_index < self.n_chunks:
            raise InputError(f"`chunk_index` must be in [0, {self.n_chunks}), got {chunk_index}")
        return min(self.chunk_size, self.n_samples - chunk_index * self.chunk_size)

    def to_dict(self) -> dict:
        return asdict(self)


def chunk_rng(seed: int, chunk_index: int) -> np.random.Generator:
    """Generator of a chunk: ``SeedSequence(seed).spawn(n)[chunk_index]`` (for any n)."""
    return np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(int(chunk_index),)))


def _ranges(rng, n, r_low, r_high, law):
    u = rng.random(n)
    if law == "log":
        return r_low * np.exp(u * np.log(r_high / r_low))
    return r_low + u * (r_high - r_low)


def sample_configurations(
    n: int, n_uavs: int, constraints: Constraints, rng: np.random.Generator, **options
) -> tuple[np.ndarray, np.ndarray]:
    """Random feasible emitter-centred configurations (emitter at the origin).

    Parameters
    ----------
    n, n_uavs : int
    constraints : Constraints
    rng : numpy.random.Generator
    **options
        ``cluster_fraction``, ``cluster_radius``, ``range_law`` as in :class:`DatasetConfig`.

    Returns
    -------
    positions : ndarray, shape (n, M, 2)
    headings : ndarray, shape (n, M)
        Uniform in :math:`(-\\pi, \\pi]`.
    """
    frac = options.get("cluster_fraction", 0.5)
    radius = options.get("cluster_radius", 5000.0)
    law = options.get("range_law", "log")
    c = constraints
    m = n_uavs
    out = np.empty((0, m, 2))
    while out.shape[0] < n:
        k = 2 * (n - out.shape[0]) + 16
        clustered = rng.random(k) < frac
        # spread: own range and bearing per UAV; the UAV sits at -r (cos phi, sin phi)
        r = _ranges(rng, k * m, c.r_low, c.r_high, law).reshape(k, m)
        phi = rng.uniform(-np.pi, np.pi, (k, m))
        spread = -r[..., None] * np.stack([np.cos(phi), np.sin(phi)], axis=-1)
        # clustered: a formation of log-uniform size around one point of the envelope
        rc = _ranges(rng, k, c.r_low, c.r_high, law)
        pc = rng.uniform(-np.pi, np.pi, k)
        centre = -rc[:, None] * np.stack([np.cos(pc), np.sin(pc)], axis=-1)
        lo = np.log(2.0 * c.c_low)
        size = np.exp(lo + rng.random(k) * (np.log(max(radius, 2.0 * c.c_low)) - lo))
        rho = size[:, None] * np.sqrt(rng.random((k, m)))
        ang = rng.uniform(-np.pi, np.pi, (k, m))
        cluster = centre[:, None, :] + rho[..., None] * np.stack([np.cos(ang), np.sin(ang)], -1)
        pos = np.where(clustered[:, None, None], cluster, spread)
        rr = np.sqrt((pos**2).sum(-1))
        pd = pair_distances(pos)
        ok = (
            np.all((rr >= c.r_low) & (rr <= c.r_high), axis=-1)
            & np.all(pd >= c.c_low, axis=-1)
            & np.all(pd <= c.c_high, axis=-1)
        )
        out = np.concatenate([out, pos[ok]])
    positions = out[:n]
    headings = wrap_pi(rng.uniform(-np.pi, np.pi, (n, m)))
    return positions, np.asarray(headings).reshape(n, m)


def crto_labeller(
    *, solver="fast", objective="instantaneous", criterion="trace", variance_term=True, safety=True
) -> Labeller:
    """Labeller calling :func:`aoaswarm.planners.crto.optimize_headings`.

    ``safety``: the safe CRTO (fallback checks, no estimate margin: ``cov=None``, and no wind
    forecast; see :class:`DatasetConfig`).
    """
    from ..planners.crto import optimize_headings

    def label(positions, headings, estimate, context, rng):
        sol = optimize_headings(
            positions,
            headings,
            estimate,
            context,
            objective=objective,
            criterion=criterion,
            solver=solver,
            variance_term=variance_term,
            rng=rng,
            safety=bool(safety),
            cov=None,
            forecast=None,
        )
        return sol.headings, sol.value, sol.feasible

    return label


@dataclass(frozen=True)
class DatasetChunk:
    """One chunk of labelled configurations (see :func:`generate_chunk`)."""

    index: int
    positions: np.ndarray
    headings: np.ndarray
    labels: np.ndarray
    values: np.ndarray
    feasible: np.ndarray
    spot_checked: int = 0
    spot_agree: int = 0
    spot_value_ratio_sum: float = 0.0
    label_seconds: float = 0.0


def generate_chunk(
    chunk_index: int,
    config: DatasetConfig,
    context: PlanningContext | None = None,
    *,
    labeller: Labeller | None = None,
    reference: Labeller | None = None,
) -> DatasetChunk:
    """Make and label chunk ``chunk_index`` of ``config`` (pure function of its arguments).

    ``labeller`` defaults to CRTO with ``config.solver``; ``reference`` (the spot check)
    defaults to CRTO's exhaustive solver.
    """
    context = context or default_context()
    n = config.chunk_len(chunk_index)
    rng = chunk_rng(config.seed, chunk_index)
    pos, head = sample_configurations(
        n,
        config.n_uavs,
        context.constraints,
        rng,
        cluster_fraction=config.cluster_fraction,
        cluster_radius=config.cluster_radius,
        range_law=config.range_law,
    )
    est = np.zeros((n, 2))
    if labeller is None:
        labeller = crto_labeller(
            solver=config.solver,
            objective=config.objective,
            criterion=config.criterion,
            variance_term=config.variance_term,
            safety=config.safe_labels,
        )
    lctx = config.label_context(context)
    t0 = time.perf_counter()
    labels, values, feasible = labeller(pos, head, est, lctx, rng)
    seconds = time.perf_counter() - t0
    n_check = min(config.spot_check, n)
    if lctx.n_headings**config.n_uavs > SPOT_CHECK_MAX_GRID or config.solver == "exhaustive":
        n_check = 0
    agree, ratio = 0, 0.0
    if n_check:
        if reference is None:
            reference = crto_labeller(
                solver="exhaustive",
                objective=config.objective,
                criterion=config.criterion,
                variance_term=config.variance_term,
                safety=config.safe_labels,
            )
        ref_h, ref_v, _ = reference(pos[:n_check], head[:n_check], est[:n_check], lctx, rng)
        same = np.all(np.abs(wrap_pi(np.asarray(ref_h) - labels[:n_check])) < 1e-9, axis=-1)
        agree = int(same.sum())
        ref_v = np.asarray(ref_v, dtype=np.float64)
        ratio = float(np.sum(np.asarray(values[:n_check]) / ref_v))
    return DatasetChunk(
        chunk_index,
        pos,
        head,
        np.asarray(wrap_pi(labels), dtype=np.float64).reshape(n, config.n_uavs),
        np.asarray(values, dtype=np.float64).reshape(n),
        np.asarray(feasible, dtype=bool).reshape(n),
        n_check,
        agree,
        ratio,
        seconds,
    )


def assemble_chunks(
    chunks, config: DatasetConfig, context: PlanningContext | None = None
) -> HeadingDataset:
    """Join chunks (any order) into the dataset of ``config``; all chunks must be present."""
    from .. import __version__

    context = context or default_context()
    chunks = sorted(chunks, key=lambda c: c.index)
    if [c.index for c in chunks] != list(range(config.n_chunks)):
        raise InputError(
            f"`chunks` must hold chunks 0..{config.n_chunks - 1} once each, got "
            f"{[c.index for c in chunks]}"
        )
    checked = sum(c.spot_checked for c in chunks)
    meta = {
        "kind": "aoaswarm-dcag-dataset",
        "n_uavs": config.n_uavs,
        "config": config.to_dict(),
        "label_safety": config.label_safety,
        "context": context_to_dict(context),
        "emitter": [0.0, 0.0],
        "package_version": __version__,
        "label_seconds": float(sum(c.label_seconds for c in chunks)),
        "spot_check": {
            "n": checked,
            "agreement": (sum(c.spot_agree for c in chunks) / checked) if checked else None,
            "mean_value_ratio": (
                sum(c.spot_value_ratio_sum for c in chunks) / checked if checked else None
            ),
        },
    }
    cat = lambda name: np.concatenate([getattr(c, name) for c in chunks])  # noqa: E731
    return HeadingDataset(
        cat("positions"), cat("headings"), cat("labels"), cat("values"), cat("feasible"), meta
    )


def chunk_task(arg) -> DatasetChunk:
    """Worker entry point: ``arg = (chunk_index, config dict, context dict)`` (plain data)."""
    index, config, context = arg
    return generate_chunk(int(index), DatasetConfig(**config), context_from_dict(context))


def generate_dataset(
    config: DatasetConfig,
    context: PlanningContext | None = None,
    *,
    labeller: Labeller | None = None,
    reference: Labeller | None = None,
    progress: bool = False,
    workers: int = 1,
    scheduler: str | None = None,
) -> HeadingDataset:
    """All chunks of ``config``, assembled; serial, or on ``workers`` local processes or a Dask
    ``scheduler`` (:func:`aoaswarm.parallel.run_chunks`) with the same result."""
    context = context or default_context()
    if workers == 1 and scheduler is None:
        from .._progress import progress_bar as tqdm  # live on a terminal, slow in a log

        chunks = [
            generate_chunk(i, config, context, labeller=labeller, reference=reference)
            for i in tqdm(
                range(config.n_chunks), disable=not progress, desc="labelling", unit="chunk"
            )
        ]
    else:
        if labeller is not None or reference is not None:
            raise InputError("custom `labeller`/`reference` run in this process only (workers=1)")
        from ..parallel import run_chunks

        args = [(i, config.to_dict(), context_to_dict(context)) for i in range(config.n_chunks)]
        chunks = run_chunks(
            chunk_task,
            args,
            workers=workers,
            scheduler=scheduler,
            progress=progress,
            desc="labelling",
            seed=config.seed,
        )
    return assemble_chunks(chunks, config, context)
