r"""A labelled DCAG training set (:class:`HeadingDataset`: arrays, metadata, Parquet) and the
JSON form of the planning context it was labelled with.

:mod:`aoaswarm.learning.dataset` makes these sets; this module holds what a made set *is*,
so that training and the CLI can read one without the generator.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass

import numpy as np

from ..core.angles import wrap_2pi, wrap_pi
from ..core.noise import RangeDependentNoise
from ..dynamics.constraints import Constraints
from ..errors import InputError
from ..planners.base import PlanningContext
from ..planners.dcag.features import encode, full_view, targets
from .base import PolicySpec

#: key of the JSON metadata in the Parquet schema
PARQUET_KEY = b"aoaswarm.dataset"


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
            raise InputError(f"unknown noise model {kind!r} in the metadata")
        return PlanningContext(
            speed=float(d["speed"]),
            dt=float(d["dt"]),
            constraints=Constraints(**d["constraints"]),
            noise=noises[kind](**nd),
            samples=int(d["samples"]),
            n_headings=int(d["n_headings"]),
        )
    except (KeyError, TypeError) as exc:
        raise InputError(f"invalid planning context in the metadata: {exc}") from exc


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
            raise InputError(f"`test_fraction` must be in (0, 1), got {test_fraction}")
        perm = np.random.default_rng(seed).permutation(self.n_configs)
        n_test = max(1, round(test_fraction * self.n_configs))
        if n_test >= self.n_configs:
            raise InputError(f"dataset of {self.n_configs} configurations is too small to split")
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
            raise InputError(f"cannot read dataset {path}: {exc}") from exc
        raw = (table.schema.metadata or {}).get(PARQUET_KEY)
        if raw is None:
            raise InputError(f"{path} is not an aoaswarm dataset (no {PARQUET_KEY.decode()} key)")
        meta = json.loads(raw)
        m = int(meta["n_uavs"])
        cols = {c: table[c].to_numpy() for c in table.column_names}
        n = len(cols["config"]) // m
        if n * m != len(cols["config"]) or not np.array_equal(
            cols["uav"], np.tile(np.arange(m), n)
        ):
            raise InputError(f"{path}: rows are not (configuration, UAV) in order")
        ds = cls(
            np.stack([cols["x"], cols["y"]], axis=-1).reshape(n, m, 2),
            cols["heading_pi"].reshape(n, m).astype(np.float64),
            cols["Phi_pi"].reshape(n, m).astype(np.float64),
            cols["value"].reshape(n, m)[:, 0].astype(np.float64),
            cols["feasible"].reshape(n, m)[:, 0].astype(bool),
            {k: v for k, v in meta.items() if k != "data_hash"},
        )
        if meta.get("data_hash") not in (None, ds.data_hash()):
            raise InputError(f"{path}: data hash does not match its metadata (file altered?)")
        return ds
