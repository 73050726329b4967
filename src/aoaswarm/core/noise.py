r"""Bearing noise models (paper eq. 2, DESIGN section 3).

A noise model maps the emitter-to-receiver range :math:`r` to the variance of one bearing
sample. Besides the variance it exposes the information that a range-dependent variance
carries about the range,

.. math:: h(r) = \frac{1}{2}\left(\frac{\partial_r \sigma^2(r)}{\sigma^2(r)}\right)^2,

which is the second FIM term of DESIGN section 4 (``h = 2 / r**2`` for ``r > r0`` under
:class:`RangeDependentNoise`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ._validate import positive_scalar

#: accepted per-sample bearing standard deviation [rad]: no sensor resolves a nanoradian
#: (1e-300 made the information inf and the filter start NaN); above pi a bearing carries
#: no direction
STD_RANGE = (1e-9, math.pi)
#: accepted ``r0`` [m] of the range-dependent model (``beta = a / (snr0 r0^2)`` stays normal)
R0_RANGE = (1e-3, 1e9)


class NoiseModel:
    """Interface: bearing-noise variance as a function of range (vectorized over ``r``)."""

    def variance(self, r):  # pragma: no cover - interface
        raise NotImplementedError

    def dvariance_dr(self, r):  # pragma: no cover - interface
        raise NotImplementedError

    def std(self, r):
        """Standard deviation of one bearing sample [rad]."""
        return np.sqrt(self.variance(r))

    def range_information(self, r):
        r"""Range information per sample, :math:`(\partial_r\sigma^2/\sigma^2)^2/2`."""
        ratio = self.dvariance_dr(r) / self.variance(r)
        return 0.5 * ratio * ratio

    def information_terms(self, r2, *, variance_term=True):
        r"""Per-sample FIM coefficients :math:`(g, h)` as functions of the squared range.

        :math:`g = 1/(\sigma^2(r) r^2)` (bearing information) and :math:`h` =
        :meth:`range_information`; ``h`` is ``None`` when ``variance_term`` is false (and, in
        subclasses, wherever :math:`h \equiv 0`). This is the hot
        path of :mod:`aoaswarm.core.fisher`; subclasses may override it with a closed form.

        Parameters
        ----------
        r2 : ndarray, shape (...)
            Squared ranges [m^2], positive.
        """
        r2 = np.asarray(r2, dtype=np.float64)
        r = np.sqrt(r2)
        g = 1.0 / (self.variance(r) * r2)
        return g, (self.range_information(r) if variance_term else None)

    def sum_terms(self, r2, *, variance_term=True):
        r"""Hot-path hook of the FIM sums: :math:`(c, w)` with :math:`c = g + h`,
        :math:`w = d / r^2 = (h - g)/r^2`, from :meth:`information_terms`.

        Subclasses may override it with a fused closed form; it must give each element the
        same bits whatever the other elements of ``r2`` are.
        """
        g, h = self.information_terms(r2, variance_term=variance_term)
        if h is None:
            return g, -g / r2
        return g + h, (h - g) / r2


@dataclass(frozen=True)
class RangeDependentNoise(NoiseModel):
    r"""Distance-dependent bearing noise of the paper (eq. 2).

    .. math::
        \sigma^2(r) = \frac{a}{\mathrm{SNR}_0}\,\max\!\left(1, \frac{r^2}{r_0^2}\right)

    Parameters
    ----------
    a : float
        Path-loss constant (paper: 0.01).
    snr0 : float
        Minimum SNR, linear (our default 10; the paper gives none).
    r0 : float
        Range [m] below which the variance is constant (our default 1000 m).
    """

    a: float = 0.01
    snr0: float = 10.0
    r0: float = 1000.0

    def __post_init__(self):
        for name in ("a", "snr0", "r0"):
            object.__setattr__(self, name, positive_scalar(name, getattr(self, name)))
        std = math.sqrt(self.a / self.snr0)
        if not STD_RANGE[0] <= std <= STD_RANGE[1]:
            raise InputError(
                f"`a` = {self.a:g} with snr0 = {self.snr0:g} gives the bearing standard "
                f"deviation sqrt(a / snr0) = {std:.3g} rad; it must be in "
                f"[{STD_RANGE[0]:g}, {STD_RANGE[1]:.4g}] rad"
            )
        if not R0_RANGE[0] <= self.r0 <= R0_RANGE[1]:
            raise InputError(
                f"`r0` must be in [{R0_RANGE[0]:g}, {R0_RANGE[1]:g}] m, got {self.r0:g}"
            )

    @property
    def beta(self) -> float:
        r""":math:`\beta = a / (\mathrm{SNR}_0 r_0^2)` [rad^2 / m^2]."""
        return self.a / (self.snr0 * self.r0 * self.r0)

    @property
    def floor(self) -> float:
        r"""Variance for :math:`r \le r_0`, :math:`a / \mathrm{SNR}_0`."""
        return self.a / self.snr0

    def variance(self, r):
        """Variance of one bearing sample [rad^2] at range ``r`` [m]."""
        r = np.asarray(r, dtype=np.float64)
        return np.where(r > self.r0, self.beta * r * r, self.floor)

    def dvariance_dr(self, r):
        """Derivative of the variance with respect to range (0 for ``r <= r0``)."""
        r = np.asarray(r, dtype=np.float64)
        return np.where(r > self.r0, 2.0 * self.beta * r, 0.0)

    def range_information(self, r):
        """``2 / r**2`` beyond ``r0``, else 0 (closed form)."""
        r = np.asarray(r, dtype=np.float64)
        with np.errstate(divide="ignore"):
            return np.where(r > self.r0, 2.0 / (r * r), 0.0)

    def information_terms(self, r2, *, variance_term=True):
        r"""Closed form of :meth:`NoiseModel.information_terms` from :math:`r^2` (no sqrt).

        Beyond :math:`r_0`: :math:`g = 1/(\beta r^4)`, :math:`h = 2/r^2`; within:
        :math:`g = \mathrm{SNR}_0/(a r^2)`, :math:`h = 0`. The branch test is
        :math:`r^2 > r_0^2`.
        """
        r2 = np.asarray(r2, dtype=np.float64)
        u = 1.0 / r2
        far = r2 > self.r0 * self.r0
        # every branch evaluates the same expressions, so results do not depend on the batch
        if far.all():
            return u * (u * (1.0 / self.beta)), (2.0 * u if variance_term else None)
        if not far.any():
            return u * (1.0 / self.floor), None
        g = u * np.where(far, u * (1.0 / self.beta), 1.0 / self.floor)
        return g, (np.where(far, 2.0 * u, 0.0) if variance_term else None)

    def sum_terms(self, r2, *, variance_term=True):
        r"""Fused :math:`(c, w = d/r^2)`: beyond :math:`r_0`, with :math:`u = 1/r^2` and
        :math:`q = u/\beta`, :math:`c = (q + 2) u` and :math:`w = (2 - q) u^2` (or
        :math:`c = q u`, :math:`w = -c u` without the variance term); within,
        :math:`c = u / \mathrm{floor}`, :math:`w = -c u`.
        """
        r2 = np.asarray(r2, dtype=np.float64)
        u = 1.0 / r2
        far = r2 > self.r0 * self.r0
        all_far = far.all()
        if all_far or far.any():
            q = u * (1.0 / self.beta)
            if variance_term:
                c_far = q + 2.0
                c_far *= u
                w_far = 2.0 - q
                w_far *= u
                w_far *= u
            else:
                c_far = q * u
                w_far = -c_far
                w_far *= u
            del q
            if all_far:
                return c_far, w_far
        c_near = u * (1.0 / self.floor)
        w_near = -c_near
        w_near *= u
        if not far.any():
            return c_near, w_near
        # every branch evaluates the same expressions, so results do not depend on the batch
        return np.where(far, c_far, c_near), np.where(far, w_far, w_near)


@dataclass(frozen=True)
class ConstantNoise(NoiseModel):
    """Range-independent bearing noise with standard deviation ``sigma`` [rad]."""

    sigma: float = 0.01

    def __post_init__(self):
        object.__setattr__(self, "sigma", positive_scalar("sigma", self.sigma, unit="rad"))
        if not STD_RANGE[0] <= self.sigma <= STD_RANGE[1]:
            raise InputError(
                f"`sigma` must be in [{STD_RANGE[0]:g}, {STD_RANGE[1]:.4g}] rad, got {self.sigma:g}"
            )

    def variance(self, r):
        r = np.asarray(r, dtype=np.float64)
        return np.full(r.shape, self.sigma**2) if r.ndim else self.sigma**2

    def dvariance_dr(self, r):
        r = np.asarray(r, dtype=np.float64)
        return np.zeros(r.shape) if r.ndim else 0.0

    def range_information(self, r):
        return self.dvariance_dr(r)

    def information_terms(self, r2, *, variance_term=True):
        r""":math:`g = 1/(\sigma^2 r^2)`; ``h`` is ``None`` (a constant variance carries none)."""
        return 1.0 / (self.sigma**2 * np.asarray(r2, dtype=np.float64)), None
