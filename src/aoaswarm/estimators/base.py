"""Estimator interfaces: batch result type and the recursive-filter protocol.

Shapes: ``B`` batch (any leading dims for batch estimators), ``M`` sensors, state dim ``n``
(2 for a stationary emitter, 4 for constant velocity: ``(x, y, vx, vy)``).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

from ..core.noise import NoiseModel


@dataclass(frozen=True)
class EstimateResult:
    """Result of a batch estimator (SciPy style: never raises on non-convergence).

    Attributes
    ----------
    x : ndarray, shape (..., 2)
        Emitter position estimate [m] (finite; the start value where a solve failed).
    cov : ndarray, shape (..., 2, 2)
        Estimated covariance (inverse Fisher information at ``x``); ``inf`` where singular.
    success : ndarray of bool, shape (...)
    status : ndarray of int, shape (...)
        0 converged, 1 iteration limit, 2 singular/degenerate geometry, 3 invalid input.
    message : str
        Summary of the statuses.
    n_iter : ndarray of int, shape (...)
    """

    x: np.ndarray
    cov: np.ndarray
    success: np.ndarray
    status: np.ndarray
    message: str
    n_iter: np.ndarray


@dataclass(frozen=True)
class FilterState:
    """State of a recursive filter: mean ``x`` ``(B, n)`` and covariance ``P`` ``(B, n, n)``."""

    x: np.ndarray
    P: np.ndarray

    @property
    def position(self) -> np.ndarray:
        return self.x[..., :2]

    @property
    def position_cov(self) -> np.ndarray:
        return self.P[..., :2, :2]


class RecursiveEstimator(ABC):
    """A filter updated step by step in the closed loop (EKF, pseudo-linear KF)."""

    @abstractmethod
    def initialize(self, x0, P0) -> FilterState:
        """Initial state from mean ``(B, n)`` and covariance ``(B, n, n)`` (or broadcastable)."""

    @abstractmethod
    def predict(self, state: FilterState, dt: float) -> FilterState:
        """Time update over ``dt`` seconds."""

    @abstractmethod
    def update(
        self,
        state: FilterState,
        sensors,
        bearings,
        noise: NoiseModel,
        *,
        samples: int = 1,
        mask=None,
    ) -> FilterState:
        """Measurement update with mean bearings ``(B, M)`` from ``sensors`` ``(B, M, 2)``.

        ``mask`` ``(B, M)`` of bool marks the bearings received (False: skipped).
        """
