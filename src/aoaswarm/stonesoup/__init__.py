"""Stone Soup plug-in (optional: ``pip install stonesoup``): our bearing model and planner.

- :class:`RangeDependentBearing`: paper eqs. 1-2 as a Stone Soup measurement model, with the
  range-dependent noise of the mean of N bearings and the analytic Jacobian;
  :class:`RangeDependentEKFUpdater`: Stone Soup's EKF updater taking that noise at the
  prediction (:mod:`aoaswarm.stonesoup.models`).
- :class:`HeadingMovable` (+ :class:`HeadingActionGenerator`, :class:`ChangeHeadingAction`):
  Stone Soup platforms flying our UAV kinematics by heading actions;
  :class:`RangeDependentBearingSensor`; :class:`CRTOSensorManager`, a Stone Soup sensor
  manager steering the platforms with CRTO; :class:`CRLBReward`, the CRTO objective as a
  Stone Soup reward function; :func:`swarm_platforms` builds the swarm
  (:mod:`aoaswarm.stonesoup.platforms`).

``examples/stonesoup_emitter.py`` tracks the paper's emitter with them.
"""

from __future__ import annotations

try:
    import stonesoup  # noqa: F401
except ImportError:  # pragma: no cover - the extra is missing
    raise ImportError("aoaswarm.stonesoup needs Stone Soup: pip install stonesoup") from None

from .models import RangeDependentBearing, RangeDependentEKFUpdater, position_vector
from .platforms import (
    ChangeHeadingAction,
    CRLBReward,
    CRTOSensorManager,
    HeadingActionGenerator,
    HeadingMovable,
    RangeDependentBearingSensor,
    swarm_platforms,
)

__all__ = [
    "CRLBReward",
    "CRTOSensorManager",
    "ChangeHeadingAction",
    "HeadingActionGenerator",
    "HeadingMovable",
    "RangeDependentBearing",
    "RangeDependentBearingSensor",
    "RangeDependentEKFUpdater",
    "position_vector",
    "swarm_platforms",
]
