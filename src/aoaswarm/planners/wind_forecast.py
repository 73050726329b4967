r"""Wind forecast of the safe planners: mean drift (known or estimated) and gust margin.

See :mod:`aoaswarm.planners.safety` ("Wind: outbound", "Gust margin") for how the
planners use it. The gust displacement of eq. 44 summed over :math:`n` steps,
:math:`G_n = \kappa T \sum_{j<n} \nu_j`, is Gaussian with variance :math:`\kappa^2 T^2 S_n`,

.. math:: S_n = \sum_{j,l<n} a^{|j-l|} = n\frac{1+a}{1-a} - \frac{2a(1-a^n)}{(1-a)^2},

and a point :math:`n` steps ahead keeps :math:`z_q \kappa T \sqrt{S_{\min(n, n_c)}}` from
the limits (:meth:`WindForecast.margin`), :math:`z_q` the one-sided quantile
:data:`GUST_QUANTILE`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..dynamics.wind import DrydenWind

#: one-sided quantile of the gust spread kept as margin
GUST_QUANTILE = 0.99
#: z of GUST_QUANTILE (standard normal, 2.3263478740)
_Z_GUST = 2.3263478740408408
#: wind prediction modes of the scenario field ``wind.prediction``
WIND_PREDICTIONS = ("known", "estimated", "none")


def gust_variance_steps(a: float, n) -> np.ndarray:
    r""":math:`S_n = \sum_{j,l<n} a^{|j-l|}`: variance of a sum of ``n`` unit AR(1) values."""
    n = np.asarray(n, dtype=np.float64)
    if a >= 1.0:
        return n * n
    return n * (1.0 + a) / (1.0 - a) - 2.0 * a * (1.0 - a**n) / (1.0 - a) ** 2


# -- wind forecast ------------------------------------------------------------------
@dataclass(frozen=True)
class WindForecast:
    r"""What a planner predicts of the wind over its fallback.

    Attributes
    ----------
    drift : ndarray, shape (B, M, 2)
        Predicted mean displacement per step :math:`\bar w T` [m] of each UAV.
    gust_sigma : float
        One-step gust displacement spread :math:`\kappa T` [m].
    coefficient : float
        Dryden one-step correlation :math:`a`.
    corr_steps : int
        :math:`n_c = \lceil L/(VT)\rceil`, the steps over which the gust spread grows.
    drift_sigma : ndarray, shape (B, M)
        Spread of the drift estimate per step [m] (0 when the mean wind is known).
    """

    drift: np.ndarray
    gust_sigma: float
    coefficient: float
    corr_steps: int
    drift_sigma: np.ndarray

    def rows(self, sl) -> WindForecast:
        """The forecast of the batch rows ``sl``."""
        return WindForecast(
            self.drift[sl],
            self.gust_sigma,
            self.coefficient,
            self.corr_steps,
            self.drift_sigma[sl],
        )

    def uavs(self, sl) -> WindForecast:
        """The forecast of the UAVs ``sl`` (second axis)."""
        return WindForecast(
            self.drift[:, sl],
            self.gust_sigma,
            self.coefficient,
            self.corr_steps,
            self.drift_sigma[:, sl],
        )

    def margin(self, n) -> np.ndarray:
        r"""Gust + drift-error margin [m] of a point ``n`` steps ahead, ``(B, M, *n.shape)``."""
        n = np.atleast_1d(np.asarray(n, dtype=np.float64))
        g = (
            _Z_GUST
            * self.gust_sigma
            * np.sqrt(gust_variance_steps(self.coefficient, np.minimum(n, self.corr_steps)))
        )
        return g + _Z_GUST * self.drift_sigma[..., None] * n


def known_forecast(wind: DrydenWind, dt: float, shape) -> WindForecast:
    """Forecast from the scenario's wind model (mean given), for UAV batch ``shape = (B, M)``."""
    drift = np.zeros((*shape, 2))
    drift[..., 0] = wind.mean * dt * np.cos(wind.direction)
    drift[..., 1] = wind.mean * dt * np.sin(wind.direction)
    return WindForecast(
        drift=drift,
        gust_sigma=wind.gain * dt,
        coefficient=wind.coefficient(dt),
        corr_steps=int(np.ceil(wind.correlation_time / dt - 1e-9)),
        drift_sigma=np.zeros(shape),
    )


class DriftTracker:
    r"""Each UAV's estimate of its mean wind drift from its own ground track.

    The residual :math:`q_i(k-1) = p_i(k) - p_i(k-1) - v_0 T e(u_i(k))` is the wind
    displacement the UAV suffered (its own position is exact); the mean of the residuals so
    far estimates :math:`\bar w T`. Its spread is that of the mean of :math:`k` AR(1) gusts,
    :math:`\kappa T \sqrt{S_k}/k` (the gust statistics :math:`\kappa, L` are assumed known
    from the scenario; only the mean wind is estimated). Before the first residual the
    drift is 0 with the spread of one gust, :math:`\kappa T` plus the wind's mean.

    The simulator calls a planner with ``per_run_rng`` once per run with batch-1 views in run
    order; :meth:`update` then cycles through the rows it was reset with.
    """

    def __init__(self, wind: DrydenWind, dt: float, speed: float):
        self.wind, self.dt, self.speed = wind, float(dt), float(speed)
        self.batch = 0

    def reset(self, batch: int, n_uavs: int) -> None:
        self.batch, self.m = int(batch), int(n_uavs)
        self.sum = np.zeros((self.batch, self.m, 2))
        self.count = 0
        self.last: np.ndarray | None = None
        self._row = 0
        self._step = -1

    def update(self, positions, headings, step: int) -> WindForecast:
        """Add the residual of the view at ``step``; forecast for these rows."""
        p = np.asarray(positions, dtype=np.float64)
        u = np.asarray(headings, dtype=np.float64)
        B, M = u.shape
        if self.batch == 0 or M != self.m:
            self.reset(B, M)
        if B == self.batch:
            rows = slice(None)
        else:  # per-run calls (batch-1 views in run order)
            if step != self._step:
                self._row, self._step = 0, step
            r = self._row % self.batch
            rows = slice(r, r + B)
            self._row += B
        if self.last is None:
            self.last = np.full((self.batch, self.m, 2), np.nan)
            self.cnt = np.zeros(self.batch, dtype=np.int64)
        prev = self.last[rows]
        ok = np.all(np.isfinite(prev), axis=(-2, -1))
        q = p - prev
        q[..., 0] -= self.speed * self.dt * np.cos(u)
        q[..., 1] -= self.speed * self.dt * np.sin(u)
        s = self.sum[rows]
        s[ok] += q[ok]
        self.sum[rows] = s
        c = self.cnt[rows]
        c[ok] += 1
        self.cnt[rows] = c
        self.last[rows] = p
        a = self.wind.coefficient(self.dt)
        kt = self.wind.gain * self.dt
        k = np.maximum(c, 1).astype(np.float64)
        drift = s / k[:, None, None]
        spread = kt * np.sqrt(gust_variance_steps(a, k)) / k
        spread = np.where(c > 0, spread, kt + self.wind.mean * self.dt)
        return WindForecast(
            drift=drift,
            gust_sigma=kt,
            coefficient=a,
            corr_steps=int(np.ceil(self.wind.correlation_time / self.dt - 1e-9)),
            drift_sigma=np.broadcast_to(spread[:, None], (B, M)).copy(),
        )


class WindPredictor:
    """A planner's wind forecast per decision from ``context.wind`` and
    ``context.wind_prediction`` (``"known"``: the scenario's mean; ``"estimated"``: each
    UAV's :class:`DriftTracker`; ``"none"`` or no wind: calm air, the orbit fallback)."""

    def __init__(self):
        self.tracker: DriftTracker | None = None

    def reset(self, context, batch: int, n_uavs: int) -> None:
        wind = getattr(context, "wind", None)
        mode = getattr(context, "wind_prediction", "none")
        self.tracker = None
        if wind is not None and mode == "estimated":
            self.tracker = DriftTracker(wind, context.dt, context.speed)
            self.tracker.reset(batch, n_uavs)

    def __call__(self, positions, headings, step: int, context) -> WindForecast | None:
        wind = getattr(context, "wind", None)
        mode = getattr(context, "wind_prediction", "none")
        if wind is None or mode == "none":
            return None
        if mode == "known":
            return known_forecast(wind, context.dt, np.shape(headings))
        if self.tracker is None:
            self.tracker = DriftTracker(wind, context.dt, context.speed)
        return self.tracker.update(positions, headings, step)
