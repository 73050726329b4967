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

import hashlib
import json
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace

import numpy as np

from ..core._validate import positive_int, positive_scalar
from ..core.angles import wrap_2pi, wrap_pi
from ..core.noise import RangeDependentNoise
from ..dynamics.constraints import Constraints, pair_distances
from ..planners.base import PlanningContext
from .base import PolicySpec
from .features import encode, full_view, targets

RANGE_LAWS = ("log", "uniform")
#: key of the JSON metadata in the Parquet schema
PARQUET_KEY = b"aoaswarm.dataset"
#: largest joint candidate grid (n_headings ** M) that the exhaustive spot check runs on
SPOT_CHECK_MAX_GRID = 31**3

#: labeller(positions (B,M,2), headings (B,M), estimate (B,2), context, rng) ->
#: (headings (B,M), value (B,), feasible (B,))
Labeller = Callable[..., tuple[np.ndarray, np.ndarray, np.ndarray]]


def default_context() -> PlanningContext:
    """The paper's planning context (DESIGN sections 3 and 6): v0 = 100 m/s, T = 1 s, ..."""
    return PlanningContext(
        speed=100.0, dt=1.0, constraints=Constraints(), noise=RangeDependentNoise(), samples=50
    )


def context_to_dict(context: PlanningContext) -> dict:
    """JSON-able description of a planning context (for metadata)."""
    noise = context.noise
    nd = {"type": type(noise).__name__}
    try:
        nd.update(asdict(noise))
    except TypeError:
        pass
    return {
        "speed": context.speed,
        "dt": context.dt,
        "constraints": asdict(context.constraints),
        "noise": nd,
        "samples": context.samples,
        "n_headings": context.n_headings,
    }


def context_from_dict(d: dict) -> PlanningContext:
    """Inverse of :func:`context_to_dict` (``ValueError`` for an unknown noise model)."""
    from ..core.noise import ConstantNoise

    try:
        nd = dict(d["noise"])
        kind = nd.pop("type")
        noises = {"RangeDependentNoise": RangeDependentNoise, "ConstantNoise": ConstantNoise}
        if kind not in noises:
            raise ValueError(f"unknown noise model {kind!r} in the metadata")
        return PlanningContext(
            speed=float(d["speed"]),
            dt=float(d["dt"]),
            constraints=Constraints(**d["constraints"]),
            noise=noises[kind](**nd),
            samples=int(d["samples"]),
            n_headings=int(d["n_headings"]),
        )
    except (KeyError, TypeError) as exc:
        raise ValueError(f"invalid planning context in the metadata: {exc}") from exc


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

    def __post_init__(self):
        object.__setattr__(self, "n_uavs", positive_int("n_uavs", self.n_uavs))
        if self.n_uavs < 2:
            raise ValueError(f"`n_uavs` must be >= 2, got {self.n_uavs}")
        object.__setattr__(self, "n_samples", positive_int("n_samples", self.n_samples))
        object.__setattr__(self, "chunk_size", positive_int("chunk_size", self.chunk_size))
        if isinstance(self.seed, bool) or not isinstance(self.seed, int | np.integer):
            raise ValueError(f"`seed` must be an integer, got {self.seed!r}")
        if int(self.seed) < 0:
            raise ValueError(f"`seed` must be >= 0, got {self.seed}")
        f = positive_scalar("cluster_fraction", self.cluster_fraction, allow_zero=True)
        if f > 1:
            raise ValueError(f"`cluster_fraction` must be in [0, 1], got {f}")
        positive_scalar("cluster_radius", self.cluster_radius)
        if self.range_law not in RANGE_LAWS:
            raise ValueError(f"`range_law` must be one of {RANGE_LAWS}, got {self.range_law!r}")
        if isinstance(self.spot_check, bool) or int(self.spot_check) < 0:
            raise ValueError(f"`spot_check` must be >= 0, got {self.spot_check!r}")
        object.__setattr__(self, "turn_limited", bool(self.turn_limited))
        n = positive_int("full_circle_headings", self.full_circle_headings)
        object.__setattr__(self, "full_circle_headings", n)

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
            raise ValueError(f"`chunk_index` must be in [0, {self.n_chunks}), got {chunk_index}")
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


def crto_labeller(*, solver="fast", objective="instantaneous", criterion="trace") -> Labeller:
    """Labeller calling :func:`aoaswarm.planners.crto.optimize_headings`."""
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
            rng=rng,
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
            solver=config.solver, objective=config.objective, criterion=config.criterion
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
                solver="exhaustive", objective=config.objective, criterion=config.criterion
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


@dataclass(frozen=True)
class HeadingDataset:
    """A labelled DCAG training set (configurations ``N``, UAVs ``M``).

    Attributes
    ----------
    positions : ndarray, shape (N, M, 2)
        UAV positions [m], emitter (= estimate) at the origin.
    headings : ndarray, shape (N, M)
        Current headings :math:`u(k)`.
    labels : ndarray, shape (N, M)
        CRTO-optimal next headings :math:`u^*(k+1)`.
    values : ndarray, shape (N,)
        CRTO objective at the label.
    feasible : ndarray of bool, shape (N,)
    metadata : dict
    """

    positions: np.ndarray
    headings: np.ndarray
    labels: np.ndarray
    values: np.ndarray
    feasible: np.ndarray
    metadata: dict

    @property
    def n_configs(self) -> int:
        return self.positions.shape[0]

    @property
    def n_uavs(self) -> int:
        return self.positions.shape[1]

    def context(self) -> PlanningContext:
        """The planning context the labels were made with (from the metadata)."""
        return context_from_dict(self.metadata["context"])

    @property
    def estimates(self) -> np.ndarray:
        return np.zeros((self.n_configs, 2))

    def data_hash(self) -> str:
        """sha256 of the positions, headings and labels (float64, C order)."""
        h = hashlib.sha256()
        for a in (self.positions, self.headings, self.labels):
            h.update(np.ascontiguousarray(a, dtype=np.float64).tobytes())
        return h.hexdigest()

    def subset(self, idx) -> HeadingDataset:
        idx = np.asarray(idx)
        return HeadingDataset(
            self.positions[idx],
            self.headings[idx],
            self.labels[idx],
            self.values[idx],
            self.feasible[idx],
            self.metadata,
        )

    def split(self, test_fraction: float, seed: int) -> tuple[HeadingDataset, HeadingDataset]:
        """Random train/test split of configurations (both UAVs of a configuration together)."""
        if not 0.0 < test_fraction < 1.0:
            raise ValueError(f"`test_fraction` must be in (0, 1), got {test_fraction}")
        perm = np.random.default_rng(seed).permutation(self.n_configs)
        n_test = max(1, round(test_fraction * self.n_configs))
        if n_test >= self.n_configs:
            raise ValueError(f"dataset of {self.n_configs} configurations is too small to split")
        return self.subset(np.sort(perm[n_test:])), self.subset(np.sort(perm[:n_test]))

    def features(self, spec: PolicySpec) -> np.ndarray:
        """Feature rows ``(N, M, F)`` under full information."""
        return encode(spec, *full_view(self.positions, self.headings, self.estimates))

    def targets(self, spec: PolicySpec) -> np.ndarray:
        return targets(spec, self.labels, self.headings)

    # -- Parquet ----------------------------------------------------------------------------
    def to_table(self):
        """The dataset as a :class:`pyarrow.Table`, one row per (configuration, UAV)."""
        import pyarrow as pa

        n, m = self.n_configs, self.n_uavs
        d = -self.positions  # emitter at the origin: vector UAV -> emitter
        r = np.sqrt((d**2).sum(-1))
        phi = np.arctan2(d[..., 1], d[..., 0])
        lab = self.labels
        cols = {
            "config": np.repeat(np.arange(n, dtype=np.int64), m),
            "uav": np.tile(np.arange(m, dtype=np.int16), n),
            "r": r,
            "phi_pi": wrap_pi(phi),
            "phi_2pi": wrap_2pi(phi),
            "Phi_pi": wrap_pi(lab),
            "Phi_2pi": wrap_2pi(lab),
            "x": self.positions[..., 0],
            "y": self.positions[..., 1],
            "heading_pi": wrap_pi(self.headings),
            "heading_2pi": wrap_2pi(self.headings),
            "turn": wrap_pi(lab - self.headings),
            "value": np.repeat(self.values, m),
            "feasible": np.repeat(self.feasible, m),
        }
        cols = {k: np.asarray(v).reshape(-1) for k, v in cols.items()}
        meta = dict(self.metadata, data_hash=self.data_hash())
        table = pa.table(cols)
        return table.replace_schema_metadata({PARQUET_KEY: json.dumps(meta).encode()})

    def save(self, path) -> None:
        import pyarrow.parquet as pq

        pq.write_table(self.to_table(), str(path))

    @classmethod
    def load(cls, path) -> HeadingDataset:
        """Read a dataset written by :meth:`save`; a foreign or corrupt file is a ValueError."""
        import pyarrow.parquet as pq

        try:
            table = pq.read_table(str(path))
        except (OSError, ValueError) as exc:  # pyarrow raises ArrowInvalid (a ValueError)
            raise ValueError(f"cannot read dataset {path}: {exc}") from exc
        raw = (table.schema.metadata or {}).get(PARQUET_KEY)
        if raw is None:
            raise ValueError(f"{path} is not an aoaswarm dataset (no {PARQUET_KEY.decode()} key)")
        meta = json.loads(raw)
        m = int(meta["n_uavs"])
        cols = {c: table[c].to_numpy() for c in table.column_names}
        n = len(cols["config"]) // m
        if n * m != len(cols["config"]) or not np.array_equal(
            cols["uav"], np.tile(np.arange(m), n)
        ):
            raise ValueError(f"{path}: rows are not (configuration, UAV) in order")
        ds = cls(
            np.stack([cols["x"], cols["y"]], axis=-1).reshape(n, m, 2),
            cols["heading_pi"].reshape(n, m).astype(np.float64),
            cols["Phi_pi"].reshape(n, m).astype(np.float64),
            cols["value"].reshape(n, m)[:, 0].astype(np.float64),
            cols["feasible"].reshape(n, m)[:, 0].astype(bool),
            {k: v for k, v in meta.items() if k != "data_hash"},
        )
        if meta.get("data_hash") not in (None, ds.data_hash()):
            raise ValueError(f"{path}: data hash does not match its metadata (file altered?)")
        return ds


def assemble_chunks(
    chunks, config: DatasetConfig, context: PlanningContext | None = None
) -> HeadingDataset:
    """Join chunks (any order) into the dataset of ``config``; all chunks must be present."""
    from .. import __version__

    context = context or default_context()
    chunks = sorted(chunks, key=lambda c: c.index)
    if [c.index for c in chunks] != list(range(config.n_chunks)):
        raise ValueError(
            f"`chunks` must hold chunks 0..{config.n_chunks - 1} once each, got "
            f"{[c.index for c in chunks]}"
        )
    checked = sum(c.spot_checked for c in chunks)
    meta = {
        "kind": "aoaswarm-dcag-dataset",
        "n_uavs": config.n_uavs,
        "config": config.to_dict(),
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
        from tqdm.auto import tqdm

        chunks = [
            generate_chunk(i, config, context, labeller=labeller, reference=reference)
            for i in tqdm(
                range(config.n_chunks), disable=not progress, desc="labelling", unit="chunk"
            )
        ]
    else:
        if labeller is not None or reference is not None:
            raise ValueError("custom `labeller`/`reference` run in this process only (workers=1)")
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
