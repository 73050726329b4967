"""Emitter estimators (DESIGN sections 3-4, 10): measurements, batch and recursive estimators.

- :func:`measure`: N noisy bearings per sensor and their sufficient statistics;
- :func:`ple`, :func:`bc_ple`, :func:`wiv`: closed-form pseudo-linear estimators;
- :func:`ml`: batched maximum likelihood, ``model="bearing"`` or ``"full"``;
- :class:`EKF`, :class:`PLKF`: recursive filters (stationary or constant-velocity emitter);
- :func:`initial_estimate`: filter start from one step's bearings;
- :func:`bearing_nis`, :func:`consistency_report`: outlier bearings (NIS, per-sensor flag).
"""

from .base import EstimateResult, FilterState, RecursiveEstimator
from .consistency import ConsistencyReport, bearing_nis, consistency_report
from .ekf import EKF, FLAG_NOT_PD, FLAG_ON_SENSOR, PLKF, KalmanState, nees
from .initial import initial_estimate
from .measurement import Measurement, measure
from .ml import ml
from .pseudolinear import bc_ple, ple, wiv

__all__ = [
    "EKF",
    "FLAG_NOT_PD",
    "FLAG_ON_SENSOR",
    "PLKF",
    "ConsistencyReport",
    "EstimateResult",
    "FilterState",
    "KalmanState",
    "Measurement",
    "RecursiveEstimator",
    "bc_ple",
    "bearing_nis",
    "consistency_report",
    "initial_estimate",
    "measure",
    "ml",
    "nees",
    "ple",
    "wiv",
]
