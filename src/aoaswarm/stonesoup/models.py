r"""Stone Soup measurement model of our bearing (paper eqs. 1-2) and the EKF updater for it.

:class:`RangeDependentBearing` is Stone Soup's ``Cartesian2DToBearing`` with

- the **range-dependent noise** of DESIGN section 3 for the mean of ``samples`` = N bearings,
  :math:`R(x) = \sigma^2(r(x)) / N`, :math:`r(x) = |p(x) - s|` (``s`` =
  ``translation_offset``). Stone Soup's Kalman updaters ask ``covar(**kwargs)`` without the
  state, so the state at which the range is taken is passed as ``noise_state``:
  ``model.covar(noise_state=prediction)``; :class:`RangeDependentEKFUpdater` does that for
  you (with the predicted state, as :class:`aoaswarm.estimators.EKF` does), and so does
  ``updater.update(hypothesis, noise_state=prediction)`` with Stone Soup's own
  ``ExtendedKalmanUpdater``;
- the **analytic Jacobian** (Stone Soup's bearing model has none: it takes forward
  differences),

  .. math::
      \frac{\partial\phi}{\partial(x, y)} = \frac{1}{r^2}\,(-\Delta y,\ \Delta x),
      \qquad (\Delta x, \Delta y) = p(x) - s

  at the state's ``mapping`` entries, 0 elsewhere (a yaw ``rotation_offset`` shifts the
  bearing by a constant; roll and pitch are refused).
"""

from __future__ import annotations

import numpy as np
from stonesoup.base import Property
from stonesoup.models.measurement.nonlinear import Cartesian2DToBearing
from stonesoup.types.array import CovarianceMatrix, StateVector
from stonesoup.updater.kalman import ExtendedKalmanUpdater

from ..core.noise import NoiseModel, RangeDependentNoise


def _vector(state) -> np.ndarray:
    sv = getattr(state, "state_vector", state)
    return np.asarray(sv, dtype=np.float64).reshape(-1)


class RangeDependentBearing(Cartesian2DToBearing):
    """Bearing of the mean of N samples with range-dependent noise (module docstring)."""

    noise_covar: CovarianceMatrix = Property(
        default_factory=lambda: CovarianceMatrix([[np.nan]]),
        doc="Not a fixed covariance: NaN (the covariance is sigma^2(r)/N, see :meth:`covar`)",
    )
    noise: NoiseModel = Property(
        default=None, doc="Per-sample bearing noise; default RangeDependentNoise() (paper/ours)"
    )
    samples: int = Property(default=1, doc="N, bearing samples averaged into one measurement")

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        if self.noise is None:
            self.noise = RangeDependentNoise()
        if int(self.samples) != self.samples or self.samples < 1:
            raise ValueError(f"`samples` must be an integer >= 1, got {self.samples!r}")
        rot = np.asarray(self.rotation_offset, dtype=np.float64).reshape(-1)
        if np.any(rot[:2] != 0):
            raise ValueError("`rotation_offset`: only a yaw rotation (third entry) is supported")
        if len(self.mapping) != 2:
            raise ValueError(f"`mapping` must name the x and y entries, got {self.mapping!r}")

    def _offsets(self, state):
        x = _vector(state)
        s = np.asarray(self.translation_offset, dtype=np.float64).reshape(-1)[:2]
        return x[self.mapping[0]] - s[0], x[self.mapping[1]] - s[1]

    def range_to(self, state) -> float:
        """Range [m] from the sensor to the position of ``state``."""
        dx, dy = self._offsets(state)
        return float(np.hypot(dx, dy))

    def covar(self, noise_state=None, **kwargs) -> CovarianceMatrix:
        r""":math:`R = \sigma^2(r)/N` at the range of ``noise_state`` (required)."""
        if noise_state is None:
            raise ValueError(
                "RangeDependentBearing.covar needs `noise_state` (the state whose range sets "
                "the noise); use RangeDependentEKFUpdater or pass noise_state=prediction"
            )
        var = float(self.noise.variance(self.range_to(noise_state))) / self.samples
        return CovarianceMatrix([[var]])

    def jacobian(self, state, **kwargs) -> np.ndarray:
        r"""Analytic :math:`\partial\phi/\partial x`, shape ``(1, ndim_state)``."""
        dx, dy = self._offsets(state)
        r2 = dx * dx + dy * dy
        if r2 == 0:
            raise ValueError("the state's position is on the sensor: the bearing is undefined")
        H = np.zeros((1, self.ndim_state))
        H[0, self.mapping[0]] = -dy / r2
        H[0, self.mapping[1]] = dx / r2
        return H


class RangeDependentEKFUpdater(ExtendedKalmanUpdater):
    """Stone Soup's EKF updater taking :class:`RangeDependentBearing` noise at the prediction."""

    def predict_measurement(
        self, predicted_state, measurement_model=None, measurement_noise=True, **kwargs
    ):
        model = self._check_measurement_model(measurement_model)
        if isinstance(model, RangeDependentBearing):
            kwargs.setdefault("noise_state", predicted_state)
        return super().predict_measurement(
            predicted_state, measurement_model=model, measurement_noise=measurement_noise, **kwargs
        )


def position_vector(x, y, ndim: int = 2, mapping=(0, 1)) -> StateVector:
    """A Stone Soup state vector of ``ndim`` entries with ``x``, ``y`` at ``mapping``."""
    v = np.zeros(ndim)
    v[mapping[0]], v[mapping[1]] = x, y
    return StateVector(v)
