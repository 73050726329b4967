"""The framework of the figure tasks: settings and profiles, claims and records, the run context.

A figure task is a function ``task(run: Run) -> list[Record]``. :class:`Run` hands it the
:class:`Settings` and lazily computed, shared results (simulations, datasets, trained
networks); a :class:`Record` per panel holds its files, the paper's caption and the
:class:`Claim` rows (the paper's statement beside our measured value).
"""

from __future__ import annotations

import json
import math
import sys
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from ..core._validate import positive_int
from ..errors import InputError
from .verdicts import ALL_VERDICTS, INFO, Rule

# -- settings ---------------------------------------------------------------------------------

#: per profile: Monte Carlo runs, steps (None = scenario's), training set size, checkpoints
#: (generations), timing swarm sizes and repeats, estimator Monte Carlo runs, map grid,
#: states for the solver comparison
PROFILES: dict[str, dict] = {
    "full": {
        "runs": 1000,
        "steps": None,
        "dataset_samples": 20000,
        "checkpoints": (0, 100, 1000, 10000),
        "timing_uavs": (2, 3, 4, 5, 6, 7, 8),
        "timing_repeats": 20,
        "efficiency_runs": 2000,
        "map_points": 161,
        "solver_states": 30,
        "improved_generations": 1000,
    },
    "quick": {
        "runs": 100,
        "steps": None,
        "dataset_samples": 2000,
        "checkpoints": (0, 100, 1000),
        "timing_uavs": (2, 3, 4, 5, 6, 7, 8),
        "timing_repeats": 7,
        "efficiency_runs": 500,
        "map_points": 101,
        "solver_states": 8,
        "improved_generations": 300,
    },
    "tiny": {
        "runs": 4,
        "steps": 40,
        "dataset_samples": 200,
        "checkpoints": (0, 2, 5, 10),
        "timing_uavs": (2, 3, 5),
        "timing_repeats": 2,
        "efficiency_runs": 40,
        "map_points": 21,
        "solver_states": 2,
        "improved_generations": 3,
        "optimizer": "cmaes",
    },
}


@dataclass(frozen=True)
class Settings:
    """What one :func:`reproduce` call does (see :data:`PROFILES`).

    Attributes
    ----------
    profile : {"full", "quick", "tiny"}
    runs : int
        Monte Carlo runs of every closed-loop figure (paper: 1000).
    steps : int or None
        Decisions per run; None keeps each scenario's (200).
    seed : int
        Root seed of everything random (simulations, datasets, training, estimator runs).
    workers, scheduler
        Scale-out of the simulations and the dataset (:func:`aoaswarm.parallel.run_chunks`).
    dataset_samples : int
        Configurations of the DCAG training set (M = 2) of Table 1 and Figs. 10-11.
    checkpoints : tuple of int
        Generations of the paper-mode network (CMA-ES, the paper's evolutionary training)
        whose checkpoints fly in Fig. 11; the last is its training length.
    improved_generations : int
        Training length of our improved-mode network (second row of Fig. 10).
    optimizer : {"adam", "cmaes"}
        Training of the improved-mode network.
        Training of the main (improved-mode) network of Figs. 10-11.
    localization : {"paper", "preset"}
        Estimator of the closed-loop figures. ``"paper"`` (default): the paper's localization,
        ML on the mean bearings (:data:`PAPER_LOCALIZATION`), under which its planner claims
        are made. ``"preset"``: the presets' own estimator (our EKF that also uses the scatter
        of the N samples; with its range information the straight line closes most of its gap
        to the optimized paths).
    overrides : tuple of (str, value)
        Scenario fields changed for every closed-loop figure (``--set wind.gain=5``), applied
        after ``localization``.
    only : tuple of str, optional
        Run only these tasks (keys of :data:`FIGURES`).
    """

    profile: str = "quick"
    runs: int = 100
    steps: int | None = None
    seed: int = 2019
    workers: int = 1
    scheduler: str | None = None
    dataset_samples: int = 2000
    checkpoints: tuple[int, ...] = (0, 100, 1000)
    optimizer: str = "adam"
    timing_uavs: tuple[int, ...] = (2, 3, 4, 5, 6, 7, 8)
    timing_repeats: int = 7
    efficiency_runs: int = 500
    map_points: int = 101
    solver_states: int = 8
    improved_generations: int = 300
    localization: str = "paper"
    overrides: tuple[tuple[str, object], ...] = ()
    only: tuple[str, ...] | None = None

    def __post_init__(self):
        if self.profile not in PROFILES:
            raise InputError(f"`profile` must be one of {tuple(PROFILES)}, got {self.profile!r}")
        for name in (
            "runs",
            "dataset_samples",
            "timing_repeats",
            "efficiency_runs",
            "workers",
            "improved_generations",
        ):
            object.__setattr__(self, name, positive_int(name, getattr(self, name)))
        if self.steps is not None:
            object.__setattr__(self, "steps", positive_int("steps", self.steps))
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise InputError(f"`seed` must be a non-negative integer, got {self.seed!r}")
        if self.localization not in ("paper", "preset"):
            raise InputError(
                f"`localization` must be 'paper' or 'preset', got {self.localization!r}"
            )
        if self.optimizer not in ("adam", "cmaes"):
            raise InputError(f"`optimizer` must be 'adam' or 'cmaes', got {self.optimizer!r}")
        cps = tuple(sorted({int(c) for c in self.checkpoints}))
        if not cps or cps[0] < 0:
            raise InputError(f"`checkpoints` must be non-negative generations, got {cps}")
        object.__setattr__(self, "checkpoints", cps)
        if self.map_points < 5 or self.solver_states < 1:
            raise InputError("`map_points` must be >= 5 and `solver_states` >= 1")
        if any(m < 2 for m in self.timing_uavs):
            raise InputError(f"`timing_uavs` must be >= 2, got {self.timing_uavs}")
        if self.only is not None:
            from .reproduce import FIGURES

            unknown = sorted(set(self.only) - set(FIGURES))
            if unknown:
                raise InputError(
                    f"`only`: unknown task(s) {', '.join(unknown)}; valid: {', '.join(FIGURES)}"
                )
        if self.workers > 1 and self.scheduler:
            raise InputError("`workers` and `scheduler` are exclusive: give one of them")

    @property
    def generations(self) -> int:
        """Training length of the paper-mode network: the last checkpoint."""
        return self.checkpoints[-1]

    def to_json(self) -> dict:
        d = asdict(self)
        d["overrides"] = [[k, v] for k, v in self.overrides]
        return d


#: scenario fields of the paper's localization (ML on mean bearings, sec. IV: "maximum
#: likelihood (ML) estimator [4], pseudo-linear estimator [2]"), used by the closed-loop figures
PAPER_LOCALIZATION = {"estimator.kind": "ml", "estimator.scatter": False}


def settings_for(profile: str = "quick", **changes) -> Settings:
    """Settings of a profile, with some fields changed (``runs=50``, ``seed=1``...)."""
    if profile not in PROFILES:
        raise InputError(f"`profile` must be one of {tuple(PROFILES)}, got {profile!r}")
    base = {**PROFILES[profile], "profile": profile}
    base.update({k: v for k, v in changes.items() if v is not None})
    return Settings(**base)


# -- records ----------------------------------------------------------------------------------
VERDICTS = ALL_VERDICTS


@dataclass
class Claim:
    """One paper statement, the criterion fixed before the run, and what we measured.

    ``verdict``: one of :data:`aoaswarm.experiments.verdicts.VERDICTS` (``"agrees"``,
    ``"partly"``, ``"disagrees"``, ``"not comparable"``), or ``"info"`` for a measurement of
    ours beside the claims. ``criterion``: the rule's text, printed beside the claim.
    ``value`` holds the raw measurement. Build claims with :func:`claim`.
    """

    what: str
    paper: str
    ours: str
    verdict: str = INFO
    value: object = None
    criterion: str = ""

    def __post_init__(self):
        if self.verdict not in ALL_VERDICTS:
            raise ValueError(f"`verdict` must be one of {ALL_VERDICTS}, got {self.verdict!r}")
        if not self.criterion:
            raise ValueError("`criterion` must state the rule of the verdict")


def claim(what: str, paper: str, ours: str, rule: Rule, value, *, judged=None) -> Claim:
    """A :class:`Claim` judged by ``rule`` on ``judged`` (default: ``value``)."""
    v = rule.judge(value if judged is None else judged)
    return Claim(what, paper, ours, v, value, rule.text)


@dataclass
class Record:
    """One figure panel or table: files, the paper's caption, claims, parameters, notes."""

    key: str
    title: str
    caption: str
    image: str | None = None
    data: str | None = None
    claims: list[Claim] = field(default_factory=list)
    params: dict = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    seconds: float = 0.0
    group: str = "paper"
    #: the reproduce task that makes this record (``aoaswarm reproduce --only TASK``)
    task: str = ""

    def to_json(self) -> dict:
        d = asdict(self)
        d["claims"] = [asdict(c) for c in self.claims]
        return d


# -- the run context --------------------------------------------------------------------------
class Run:
    """State shared by the figure tasks of one :func:`reproduce` call (lazy caches).

    Simulations, training sets and trained networks are computed on first use and reused by
    later figures (Fig. 14 reuses Fig. 13's no-wind DCAG runs, Fig. 11 the checkpoints of
    Fig. 10, ...).
    """

    def __init__(self, settings: Settings, out: Path, *, progress: bool = True):
        self.settings = settings
        self.out = Path(out)
        self.progress = progress
        self._sims: dict = {}
        self._cache: dict = {}
        self.used_scenarios: dict[str, object] = {}

    # -- messages ----------------------------------------------------------------------------
    def log(self, text: str) -> None:
        if self.progress:
            sys.stderr.write(f"[reproduce] {text}\n")
            sys.stderr.flush()

    # -- files -------------------------------------------------------------------------------
    def path(self, name: str) -> Path:
        p = self.out / name
        p.parent.mkdir(parents=True, exist_ok=True)
        return p

    def cached(self, key, make: Callable):
        """``make()`` once per key for this run."""
        if key not in self._cache:
            self._cache[key] = make()
        return self._cache[key]

    # -- scenarios and simulations -----------------------------------------------------------
    def scenario(self, name: str, **changes):
        """Preset ``name`` with this run's runs/steps/seed and ``--set`` overrides (the
        parameter table records this), then a figure's own ``changes`` (e.g. fewer runs)."""
        from ..sim import preset

        s = self.settings
        upd = dict(PAPER_LOCALIZATION) if s.localization == "paper" else {}
        upd.update(s.overrides)
        upd.update({"runs": s.runs, "seed": s.seed})
        if s.steps is not None:
            upd["steps"] = s.steps
        sc = preset(name).with_updates(upd)
        self.used_scenarios.setdefault(name, sc)
        return sc.with_updates(changes) if changes else sc

    def _sim_key(self, scenario, planner: str, options: dict | None):
        opts = dict(options or {})
        return (scenario.to_json(), planner, json.dumps(opts, sort_keys=True, default=str))

    def has_simulation(self, scenario, planner: str, options: dict | None = None) -> bool:
        """Whether :meth:`simulate` already ran this scenario and planner in this run."""
        return self._sim_key(scenario, planner, options) in self._sims

    def simulate(self, scenario, planner: str, options: dict | None = None, *, label: str = ""):
        """Closed-loop Monte Carlo of ``scenario`` with a planner given by name (cached).

        Serial in this process, or in chunks of runs on Dask workers
        (:func:`aoaswarm.parallel.run_chunks`) when ``workers > 1`` or a scheduler is set;
        the chunks are merged with :func:`aoaswarm.sim.merge_results` (identical numbers).
        """
        opts = dict(options or {})
        key = self._sim_key(scenario, planner, options)
        if key in self._sims:
            return self._sims[key]
        s = self.settings
        t0 = time.perf_counter()
        self.log(
            f"  simulate {label or planner}: {scenario.name}, {scenario.runs} runs x "
            f"{scenario.steps} steps"
        )
        if s.workers == 1 and not s.scheduler:
            from ..sim import simulate_runs

            res = simulate_runs(
                scenario,
                np.arange(scenario.runs),
                planner=planner,
                planner_options=opts or None,
                progress=self.progress,
            )
        else:
            from ..parallel import run_chunks, split_runs
            from ..sim import merge_results, simulate_chunk

            n_chunks = max(1, min(scenario.runs, 4 * max(s.workers, 2)))
            size = math.ceil(scenario.runs / n_chunks)
            chunks = [
                {
                    "scenario": scenario.to_json(),
                    "runs": list(r),
                    "planner": planner,
                    "planner_options": opts or None,
                }
                for r in split_runs(scenario.runs, size)
            ]
            parts = run_chunks(
                simulate_chunk,
                chunks,
                workers=s.workers,
                scheduler=s.scheduler,
                progress=self.progress,
                desc=f"simulate {label or planner}",
                seed=scenario.seed,
            )
            res = merge_results(parts)
        if res.interrupted:
            raise KeyboardInterrupt
        self.log(f"  ... {label or planner} done in {time.perf_counter() - t0:.1f} s")
        self._sims[key] = res
        return res
