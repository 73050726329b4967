"""Planner interface: what a heading planner sees and returns (DESIGN section 6).

The simulator calls :meth:`Planner.plan` once per step for all Monte Carlo runs at once.
Shapes use ``B`` runs and ``M`` UAVs. The emitter truth is never part of a view.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

from ..core._validate import positive_int, positive_scalar
from ..core.noise import NoiseModel
from ..dynamics.constraints import Constraints
from ..dynamics.wind import DrydenWind
from ..errors import InputError


@dataclass(frozen=True)
class SwarmView:
    """What the planners may know at one decision.

    Attributes
    ----------
    positions : ndarray, shape (B, M, 2)
        Current UAV positions (each UAV knows its own exactly).
    headings : ndarray, shape (B, M)
        Current headings :math:`u_i(k)` [rad].
    estimate : ndarray, shape (B, 2)
        Current emitter estimate of the (central) estimator.
    info : ndarray, shape (B, 2, 2)
        Accumulated information about the emitter position (inverse of the estimator's
        position covariance), for accumulated objectives.
    step : int
        Index of the decision (0 for the first).
    local_positions : ndarray, shape (B, M, M, 2), optional
        ``local_positions[b, a, j]``: where agent ``a`` believes UAV ``j`` is (received over
        the comms model; exact for ``j == a``). Distributed planners read only this.
    local_headings : ndarray, shape (B, M, M), optional
        Agent ``a``'s belief of UAV ``j``'s current heading.
    local_estimates : ndarray, shape (B, M, 2), optional
        Each agent's own emitter estimate.
    active : ndarray of bool, shape (B, M), optional
        True where the UAV is still flying, measuring and sending (None: all). A lost UAV
        (:mod:`aoaswarm.sim.faults`) keeps its last position; planners fly the others.
    """

    positions: np.ndarray
    headings: np.ndarray
    estimate: np.ndarray
    info: np.ndarray
    step: int = 0
    local_positions: np.ndarray | None = None
    local_headings: np.ndarray | None = None
    local_estimates: np.ndarray | None = None
    active: np.ndarray | None = None

    @property
    def batch(self) -> int:
        return self.positions.shape[0]

    @property
    def n_uavs(self) -> int:
        return self.positions.shape[1]


@dataclass(frozen=True)
class PlanningContext:
    """Fixed parameters a planner needs: motion, constraints, noise model, wind.

    ``wind`` is the scenario's wind model (None in calm air) and ``wind_prediction`` how the
    safe planners predict it: ``"known"`` (the mean given), ``"estimated"`` (each UAV from
    its own ground track) or ``"none"`` (planned as calm air).
    """

    speed: float
    dt: float
    constraints: Constraints
    noise: NoiseModel
    samples: int = 50
    n_headings: int = 31
    wind: DrydenWind | None = None
    wind_prediction: str = "none"

    def __post_init__(self):
        for name, unit in (("speed", "m/s"), ("dt", "s")):
            v = positive_scalar(name, getattr(self, name), unit=unit)
            object.__setattr__(self, name, v)
        for name in ("samples", "n_headings"):
            object.__setattr__(self, name, positive_int(name, getattr(self, name)))
        if not isinstance(self.constraints, Constraints):
            raise InputError(
                f"`constraints` must be a Constraints, got {type(self.constraints).__name__}"
            )
        if not isinstance(self.noise, NoiseModel):
            raise InputError(f"`noise` must be a NoiseModel, got {type(self.noise).__name__}")


def parse_flag(name: str, value) -> bool:
    """A boolean planner option, also from its command-line string form (``--planner-option``)."""
    if isinstance(value, bool | np.bool_):
        return bool(value)
    text = str(value).strip().lower()
    if text in ("1", "true", "yes", "on"):
        return True
    if text in ("0", "false", "no", "off"):
        return False
    raise InputError(f"`{name}` must be true or false, got {value!r}")


class Planner(ABC):
    """Heading planner: one call decides the next headings of every UAV in every run."""

    #: short name used on the command line and in results
    name: str = "planner"
    #: whether the planner runs on a central node (its decision is then delayed)
    centralized: bool = False
    #: whether ``plan`` draws from ``rng``; the simulator then calls it once per run (views
    #: of batch 1, each with that run's own generator), so results do not depend on how runs
    #: are batched or chunked. Deterministic planners leave it False and get whole batches.
    per_run_rng: bool = False

    def reset(self, *, batch: int, n_uavs: int, context: PlanningContext) -> None:  # noqa: B027
        """Called once before a simulation; planners with per-run state reset it here."""

    @abstractmethod
    def plan(
        self, view: SwarmView, context: PlanningContext, rng: np.random.Generator
    ) -> np.ndarray:
        """Next headings :math:`u(k+1)`, shape ``(B, M)``, each within the turn limit."""

    def decision_delay(self, context: PlanningContext) -> float:
        """Seconds between the measurements a decision uses and its application (0 = none)."""
        return 0.0
