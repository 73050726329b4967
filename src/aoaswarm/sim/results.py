r"""Simulation results: per-run arrays, the metrics over runs, NetCDF files.

Time index ``t = 0..K``: at ``t`` the swarm measures, the estimate is updated, and (for
``t < K``) decision ``t`` moves the swarm to ``t + 1``. Per-run arrays are kept (so chunks of
runs merge exactly); the metrics are computed from them:

.. math::
    \mathrm{RMSE}(t) = \Big(\frac1B \sum_b \|\hat x_b(t) - x_b(t)\|^2\Big)^{1/2}, \qquad
    \mathrm{bound}(t) = \Big(\frac1B \sum_b \operatorname{tr} J_{acc,b}(t)^{-1}\Big)^{1/2},

with :math:`J_{acc,b}(t)` the information accumulated along run ``b``'s true path (so the
bound is that of the mean squared error over runs), the subtended angles
:math:`\varphi_{ij}(t) = |\mathrm{wrap}_\pi(\phi_i - \phi_j)|` at the true emitter averaged
over runs, and the position NEES :math:`e^T P^{-1} e` averaged over runs (2 degrees of
freedom: 2 for a consistent filter). The public per-step metrics (``rmse``, ``crlb_bound``,
``subtended``, ``nees``) have one entry per step ``t = 1..K``; the dataset also holds
``t = 0`` (the initial estimate).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field, replace
from functools import cached_property
from pathlib import Path

import numpy as np

from ..core.angles import wrap_pi
from ..core.fisher import crlb_of
from ..errors import InputError
from .safety import SafetyMetrics, evaluate_safety
from .scenario import Scenario, scenario_from_json


@dataclass(frozen=True)
class Violations:
    """Constraint violations of every decision [m; rad for ``turn``], 0 where satisfied.

    Attributes
    ----------
    turn : ndarray, shape (B, K, M)
        Requested turn beyond ``u_max`` (the engine clips it; eq. 39).
    range : ndarray, shape (B, K, M)
        Range violation (eqs. 40-41) of the reached positions against the estimate the
        decision used.
    range_true : ndarray, shape (B, K, M)
        The same against the true emitter.
    pair : ndarray, shape (B, K, P)
        Collision + comms violation (eqs. 42-43) of the reached positions.
    unsafe : ndarray of bool, shape (B, K), optional
        Decisions at which a safe planner found no candidate whose fallback keeps the
        constraints (it took the least violation; :mod:`aoaswarm.planners.safety`). None
        where the planner does not report it (``safety=off``).
    """

    turn: np.ndarray
    range: np.ndarray
    range_true: np.ndarray
    pair: np.ndarray
    unsafe: np.ndarray | None = None

    @property
    def total(self) -> np.ndarray:
        """Total violation of each run and decision ``(B, K)`` (against the estimate)."""
        return self.range.sum(-1) + self.pair.sum(-1) + self.turn.sum(-1)

    @property
    def count(self) -> int:
        """Number of (run, decision) pairs with any violation against the estimate."""
        return int(np.count_nonzero(self.total > 0))

    def summary(self) -> dict:
        return {
            "decisions_violating": self.count,
            "max_turn_excess_deg": float(np.rad2deg(self.turn.max(initial=0.0))),
            "max_range_m": float(self.range.max(initial=0.0)),
            "max_range_true_m": float(self.range_true.max(initial=0.0)),
            "max_pair_m": float(self.pair.max(initial=0.0)),
        }


def information_of(cov) -> np.ndarray:
    """Inverse of 2x2 covariances ``(..., 2, 2)``: 0 where a covariance is not finite
    (no information), ``inf`` where it is singular."""
    P = np.asarray(cov, dtype=np.float64)
    bad = ~np.all(np.isfinite(P), axis=(-2, -1))
    if not bad.any():
        return crlb_of(P)
    out = crlb_of(np.where(bad[..., None, None], np.eye(2), P))
    out[bad] = 0.0
    return out


def pair_labels(m: int) -> list[str]:
    i, j = np.triu_indices(m, k=1)
    return [f"{a + 1}-{b + 1}" for a, b in zip(i, j, strict=True)]


def subtended_angles(positions, emitter) -> np.ndarray:
    r"""Subtended angles :math:`|\mathrm{wrap}_\pi(\phi_i - \phi_j)|` ``(..., P)``, pairs i < j."""
    d = emitter[..., None, :] - positions
    phi = np.arctan2(d[..., 1], d[..., 0])
    i, j = np.triu_indices(positions.shape[-2], k=1)
    return np.abs(wrap_pi(phi[..., i] - phi[..., j]))


@dataclass(frozen=True)
class SimulationResult:
    r"""Everything one simulation produced (see the module docstring for the time index).

    Attributes
    ----------
    scenario : Scenario
    planner : str
    seed : int
    run_index : ndarray of int, shape (B,)
        Global index of each run (its random stream is ``SeedSequence(seed).spawn(runs)[b]``).
    positions : ndarray, shape (B, K+1, M, 2)
    headings : ndarray, shape (B, K+1, M)
    estimates : ndarray, shape (B, K+1, n)
        Emitter state estimate (n = 2, or 4 for a constant-velocity filter) of the fusion
        node (distributed estimation: of the comms leader).
    position_cov : ndarray, shape (B, K+1, 2, 2)
    emitter : ndarray, shape (B, K+1, 2)
        True emitter position.
    crlb_trace : ndarray, shape (B, K+1)
        :math:`\operatorname{tr} J_{acc}(t)^{-1}` along each true path.
    violations : Violations
    decision_wall_s : ndarray, shape (K,)
        Wall time of all planner calls of each decision, summed over the batch's calls.
    interrupted : bool
        The run was stopped (Ctrl-C); the arrays hold the finished steps only.
    local_estimates : ndarray, shape (B, K+1, M, n), optional
        Each UAV's own estimate (distributed estimation only).
    active : ndarray of bool, shape (B, K+1, M), optional
        False where a UAV is lost (faults); None: all active. Lost UAVs are left out of
        :attr:`safety`.
    nis : ndarray, shape (B, K+1, M), optional
        Normalized innovation squared of each UAV's bearing against the fusion node's
        estimate before it (NaN: not tested); :attr:`outliers` flags inconsistent sensors
        from it (:mod:`aoaswarm.estimators.consistency`).
    """

    scenario: Scenario
    planner: str
    seed: int
    run_index: np.ndarray
    positions: np.ndarray
    headings: np.ndarray
    estimates: np.ndarray
    position_cov: np.ndarray
    emitter: np.ndarray
    crlb_trace: np.ndarray
    violations: Violations
    decision_wall_s: np.ndarray
    interrupted: bool = False
    local_estimates: np.ndarray | None = None
    attrs: dict = field(default_factory=dict)
    active: np.ndarray | None = None
    nis: np.ndarray | None = None

    # -- sizes -----------------------------------------------------------------------
    @property
    def runs(self) -> int:
        return int(self.positions.shape[0])

    @property
    def steps(self) -> int:
        """Finished decisions K (fewer than the scenario's after an interrupt)."""
        return int(self.positions.shape[1]) - 1

    @property
    def n_uavs(self) -> int:
        return int(self.positions.shape[2])

    # -- metrics over runs (t = 1..K) ------------------------------------------------
    def rmse_all(self) -> np.ndarray:
        """RMSE at every time ``t = 0..K``, shape ``(K+1,)``."""
        e = self.estimates[..., :2] - self.emitter
        return np.sqrt(np.mean(e[..., 0] ** 2 + e[..., 1] ** 2, axis=0))

    @property
    def rmse(self) -> np.ndarray:
        """RMSE over runs of the position estimate at steps 1..K, shape ``(K,)`` [m]."""
        return self.rmse_all()[1:]

    def crlb_bound_all(self) -> np.ndarray:
        return np.sqrt(np.mean(self.crlb_trace, axis=0))

    @property
    def crlb_bound(self) -> np.ndarray:
        r""":math:`(\mathrm{mean}_b \operatorname{tr} J_{acc}^{-1})^{1/2}` at steps 1..K."""
        return self.crlb_bound_all()[1:]

    def subtended_all(self) -> np.ndarray:
        return subtended_angles(self.positions, self.emitter).mean(axis=0)

    @property
    def subtended(self) -> np.ndarray:
        """Mean over runs of each pair's subtended angle [rad], ``(K, P)``."""
        return self.subtended_all()[1:]

    def nees_runs(self) -> np.ndarray:
        """Position NEES of every run and time ``(B, K+1)``."""
        e = self.estimates[..., :2] - self.emitter
        info = information_of(self.position_cov)
        with np.errstate(invalid="ignore"):  # inf information (singular P) times 0 error
            out = np.einsum("...i,...ij,...j->...", e, info, e)
        return np.where(np.isnan(out), np.inf, out)

    @property
    def nees(self) -> np.ndarray:
        """Mean over runs of the position NEES at steps 1..K, ``(K,)`` (2 if consistent)."""
        return self.nees_runs().mean(axis=0)[1:]

    @property
    def final_rmse(self) -> float:
        r = self.rmse
        return float(r[-1]) if r.size else float("nan")

    @property
    def decision_time(self) -> np.ndarray:
        """Mean wall time of one swarm decision at each step [s], ``(K,)``."""
        return self.decision_wall_s / self.runs

    @property
    def decision_time_s(self) -> float:
        """Mean wall time of one swarm decision [s] (batch wall time / runs, over steps)."""
        d = self.decision_time
        return float(d.mean()) if d.size else float("nan")

    @cached_property
    def safety(self) -> SafetyMetrics:
        """Violations of the constraints on the true paths, at the steps and along the
        segments between them (:mod:`aoaswarm.sim.safety`, DESIGN section 12)."""
        return evaluate_safety(
            self.positions, self.emitter, self.scenario.constraint_set(), active=self.active
        )

    @cached_property
    def outliers(self):
        """Per-UAV bearing consistency from :attr:`nis`, a
        :class:`~aoaswarm.estimators.consistency.ConsistencyReport`; None without NIS."""
        if self.nis is None:
            return None
        from ..estimators.consistency import consistency_report

        return consistency_report(self.nis, kind=self.scenario.estimator.kind)

    def summary(self, results_path=None) -> dict:
        """The ``aoaswarm simulate --json`` object (DESIGN section 10)."""
        out = self.outliers
        return {
            "planner": self.planner,
            "runs": self.runs,
            "steps": self.steps,
            "rmse": self.rmse.tolist(),
            "crlb_bound": self.crlb_bound.tolist(),
            "final_rmse": self.final_rmse,
            "subtended_deg": np.rad2deg(self.subtended).tolist(),
            "decision_time_s": self.decision_time_s,
            "results": None if results_path is None else str(results_path),
            "safety": self.safety.summary(),
            "outliers": None if out is None else out.summary(),
        }

    # -- files -----------------------------------------------------------------------
    def to_dataset(self):
        """An :class:`xarray.Dataset`, dims ``(run, step, uav, xy)`` (+ decision, pair, state)."""
        import xarray as xr

        from .. import __version__

        K1, M = self.positions.shape[1:3]
        n = self.estimates.shape[-1]
        v = self.violations
        data = {
            "positions": (("run", "step", "uav", "xy"), self.positions),
            "headings": (("run", "step", "uav"), self.headings),
            "estimates": (("run", "step", "state"), self.estimates),
            "position_cov": (("run", "step", "xy", "xy_"), self.position_cov),
            "emitter": (("run", "step", "xy"), self.emitter),
            "crlb_trace": (("run", "step"), self.crlb_trace),
            "violation_turn": (("run", "decision", "uav"), v.turn),
            "violation_range": (("run", "decision", "uav"), v.range),
            "violation_range_true": (("run", "decision", "uav"), v.range_true),
            "violation_pair": (("run", "decision", "pair"), v.pair),
            "decision_wall_s": (("decision",), self.decision_wall_s),
            "rmse": (("step",), self.rmse_all()),
            "crlb_bound": (("step",), self.crlb_bound_all()),
            "subtended": (("step", "pair"), self.subtended_all()),
        }
        if self.local_estimates is not None:
            data["local_estimates"] = (("run", "step", "uav", "state"), self.local_estimates)
        if self.active is not None:
            data["active"] = (("run", "step", "uav"), self.active.astype(np.int8))
        if self.nis is not None:
            data["nis"] = (("run", "step", "uav"), self.nis)
        sf = self.safety  # for readers of the file; load_results recomputes it from the paths
        for name in ("min_pair_distance", "max_pair_distance", "min_range", "max_range"):
            data[f"safety_step_{name}"] = (("run", "step"), getattr(sf, f"step_{name}_m"))
        data["safety_violating"] = (("run", "step"), sf.violating.astype(np.int8))
        if v.unsafe is not None:
            data["planner_unsafe"] = (("run", "decision"), v.unsafe.astype(np.int8))
        coords = {
            "run": np.asarray(self.run_index, dtype=np.int64),
            "step": np.arange(K1),
            "decision": np.arange(K1 - 1),
            "uav": np.arange(1, M + 1),
            "xy": ["x", "y"],
            "xy_": ["x", "y"],
            "pair": pair_labels(M),
            "state": ["x", "y", "vx", "vy"][:n],
        }
        attrs = {
            "scenario": self.scenario.to_json(),
            "planner": self.planner,
            "seed": int(self.seed),
            "aoaswarm_version": __version__,
            "interrupted": int(self.interrupted),
            "steps_done": self.steps,
            "title": f"aoaswarm simulation {self.scenario.name} ({self.planner})",
            "extra": json.dumps(self.attrs),
        }
        return xr.Dataset(data, coords=coords, attrs=attrs)

    def save(self, path) -> Path:
        """Write one NetCDF file (h5netcdf engine); returns the path."""
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        tmp = p.with_name(p.name + ".part")
        self.to_dataset().to_netcdf(tmp, engine="h5netcdf")
        tmp.replace(p)
        return p

    @classmethod
    def from_dataset(cls, ds) -> SimulationResult:
        a = ds.attrs
        le = ds["local_estimates"].values if "local_estimates" in ds else None
        act = ds["active"].values.astype(bool) if "active" in ds else None
        return cls(
            scenario=scenario_from_json(a["scenario"]),
            planner=str(a["planner"]),
            seed=int(a["seed"]),
            run_index=ds["run"].values.astype(np.int64),
            positions=ds["positions"].values,
            headings=ds["headings"].values,
            estimates=ds["estimates"].values,
            position_cov=ds["position_cov"].values,
            emitter=ds["emitter"].values,
            crlb_trace=ds["crlb_trace"].values,
            violations=Violations(
                turn=ds["violation_turn"].values,
                range=ds["violation_range"].values,
                range_true=ds["violation_range_true"].values,
                pair=ds["violation_pair"].values,
                unsafe=ds["planner_unsafe"].values.astype(bool) if "planner_unsafe" in ds else None,
            ),
            decision_wall_s=ds["decision_wall_s"].values,
            interrupted=bool(int(a.get("interrupted", 0))),
            local_estimates=le,
            attrs=json.loads(a.get("extra", "{}")),
            active=act,
            nis=ds["nis"].values if "nis" in ds else None,
        )


def result_nbytes(scenario: Scenario, runs: int) -> int:
    """Bytes of the per-run arrays of a :class:`SimulationResult` of ``runs`` runs (the
    engine's working copies double it)."""
    M, K1 = scenario.n_uavs, scenario.steps + 1
    dim = 4 if scenario.filter_motion == "cv" else 2
    per_step = 2 * M + M + dim + 4 + 2 + 1 + M  # positions, headings, estimate, cov, ...
    per_step += M * dim if scenario.estimator.distributed else 0
    per_step += 3 * M + M * (M - 1) // 2  # violations
    return int(8 * runs * K1 * per_step)


def check_memory(scenario: Scenario, runs: int) -> None:
    """Refuse, naming ``runs``, a simulation whose results would not fit in this machine's
    memory (twice :func:`result_nbytes` above 80 % of the physical memory)."""
    import os

    try:
        total = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):  # pragma: no cover - not POSIX
        return
    need = 2 * result_nbytes(scenario, runs)
    if need > 0.8 * total:
        raise InputError(
            f"runs: {runs} runs x {scenario.steps + 1} steps x {scenario.n_uavs} UAVs need "
            f"~{need / 1e9:.3g} GB for the results, more than this machine's "
            f"{total / 1e9:.3g} GB of memory allows; use fewer runs or steps"
        )


def load_results(path) -> SimulationResult:
    """Read a results file written by :meth:`SimulationResult.save`."""
    import xarray as xr

    p = Path(path)
    if not p.is_file():
        raise InputError(f"`path`: no results file at {p}")
    try:
        with xr.open_dataset(p, engine="h5netcdf") as ds:
            ds.load()
            return SimulationResult.from_dataset(ds)
    except (OSError, KeyError, ValueError) as exc:  # also a file cut short on disk
        raise InputError(f"`path`: {p} is not an aoaswarm results file ({exc})") from None


_RUN_FIELDS = ("positions", "headings", "estimates", "position_cov", "emitter", "crlb_trace")


def _active_or_all(res: SimulationResult) -> np.ndarray:
    if res.active is not None:
        return res.active
    return np.ones(res.positions.shape[:3], dtype=bool)


def merge_results(parts) -> SimulationResult:
    """Concatenate results of disjoint run subsets of one simulation, ordered by run index.

    The parts must share scenario, planner, seed and finished steps. Metrics of the merged
    result equal those of one simulation of all the runs (bit for bit).
    """
    parts = list(parts)
    if not parts:
        raise ValueError("`parts` must hold at least one result")
    first = parts[0]
    for p in parts[1:]:
        if p.scenario != first.scenario or p.seed != first.seed or p.planner != first.planner:
            raise ValueError("`parts` come from different simulations (scenario, seed, planner)")
        if p.steps != first.steps:
            raise ValueError(f"`parts` have different steps ({p.steps} vs {first.steps})")
    idx = np.concatenate([p.run_index for p in parts])
    if np.unique(idx).size != idx.size:
        raise ValueError("`parts` overlap: a run index appears twice")
    order = np.argsort(idx, kind="stable")

    def cat(get):
        return np.concatenate([get(p) for p in parts], axis=0)[order]

    kw = {f: cat(lambda p, f=f: getattr(p, f)) for f in _RUN_FIELDS}
    viol = Violations(
        **{
            f: cat(lambda p, f=f: getattr(p.violations, f))
            for f in ("turn", "range", "range_true", "pair")
        },
        unsafe=None
        if any(p.violations.unsafe is None for p in parts)
        else cat(lambda p: p.violations.unsafe),
    )
    le = None
    if first.local_estimates is not None:
        le = cat(lambda p: p.local_estimates)
    kw["nis"] = cat(lambda p: p.nis) if all(p.nis is not None for p in parts) else None
    if any(p.active is not None for p in parts):
        kw["active"] = cat(lambda p: _active_or_all(p))
    return replace(
        first,
        run_index=idx[order],
        violations=viol,
        decision_wall_s=np.sum([p.decision_wall_s for p in parts], axis=0),
        interrupted=any(p.interrupted for p in parts),
        local_estimates=le,
        **kw,
    )
