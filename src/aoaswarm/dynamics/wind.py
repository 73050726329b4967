r"""Wind gusts: Dryden longitudinal turbulence driving the displacement of paper eq. 44.

The gust :math:`\nu_i(k)` of UAV :math:`i` is a unit-variance Gauss-Markov sequence, the
discretised first-order Dryden longitudinal shaping filter with correlation time
:math:`L / V`:

.. math::
    \nu(k+1) = a\,\nu(k) + \sqrt{1 - a^2}\; w(k), \qquad a = e^{-V T / L},
    \qquad w(k) \sim \mathcal N(0, 1),

started in its stationary law :math:`\nu(0) \sim \mathcal N(0, 1)`, so that for every
:math:`k`: :math:`E\nu = 0`, :math:`\operatorname{Var}\nu = 1` and the autocorrelation at lag
:math:`\ell` is :math:`a^{|\ell|}`. The displacement of eq. 44 added to the planned waypoint is

.. math:: q_i(k) = (\bar v + \kappa\, \nu_i(k))\,[\cos\psi, \sin\psi]^T\, T .

Defaults: the paper's :math:`\psi = \pi/4`, :math:`\bar v = 20` m/s, :math:`\kappa = 10`; the
paper gives no turbulence scale or airspeed, so ours are :math:`L = 533` m (the MIL-F-8785C
longitudinal scale length above 2000 ft, 1750 ft) and :math:`V = v_0 = 100` m/s (the UAV
airspeed), i.e. a correlation time of 5.33 s.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core._validate import positive_scalar
from ..errors import InputError

#: our default Dryden longitudinal scale length [m] (MIL-F-8785C, 1750 ft)
DEFAULT_SCALE_LENGTH = 533.0


@dataclass(frozen=True)
class DrydenWind:
    r"""Dryden gust model and eq. 44 parameters.

    Parameters
    ----------
    mean : float
        Mean wind speed :math:`\bar v` [m/s] (paper: 20).
    gain : float
        Gust scale :math:`\kappa` [m/s per unit gust] (paper: 10).
    direction : float
        Wind direction :math:`\psi` [rad], counter-clockwise from +x (paper: :math:`\pi/4`).
    scale_length : float
        Turbulence scale length :math:`L` [m] (ours: 533).
    airspeed : float
        Airspeed :math:`V` [m/s] setting the correlation time :math:`L/V` (ours: 100).
    """

    mean: float = 20.0
    gain: float = 10.0
    direction: float = np.pi / 4
    scale_length: float = DEFAULT_SCALE_LENGTH
    airspeed: float = 100.0

    def __post_init__(self):
        for name in ("mean", "gain"):
            object.__setattr__(
                self, name, positive_scalar(name, getattr(self, name), allow_zero=True)
            )
        for name in ("scale_length", "airspeed"):
            object.__setattr__(self, name, positive_scalar(name, getattr(self, name)))
        d = float(self.direction)
        if not np.isfinite(d):
            raise InputError(f"`direction` must be finite, got {self.direction!r}")
        object.__setattr__(self, "direction", d)

    @property
    def correlation_time(self) -> float:
        """:math:`L / V` [s]."""
        return self.scale_length / self.airspeed

    def coefficient(self, dt: float) -> float:
        r"""One-step correlation :math:`a = e^{-V T / L}` for a step of ``dt`` seconds."""
        return float(np.exp(-positive_scalar("dt", dt) / self.correlation_time))

    def initial(self, w) -> np.ndarray:
        """Stationary start :math:`\\nu(0) = w` from standard normals ``w`` ``(..., M)``."""
        return np.asarray(w, dtype=np.float64).copy()

    def step(self, gust, w, dt: float) -> np.ndarray:
        r"""Next gust :math:`a\nu + \sqrt{1-a^2}\,w`, same shape as ``gust``."""
        a = self.coefficient(dt)
        return a * np.asarray(gust, dtype=np.float64) + np.sqrt(1.0 - a * a) * np.asarray(w)

    def displacement(self, gust, dt: float) -> np.ndarray:
        r"""Eq. 44 displacement :math:`(\bar v + \kappa\nu)[\cos\psi, \sin\psi]T`, ``(B, M, 2)``."""
        g = np.asarray(gust, dtype=np.float64)
        speed = (self.mean + self.gain * g) * positive_scalar("dt", dt)
        out = np.empty((*g.shape, 2))
        out[..., 0] = speed * np.cos(self.direction)
        out[..., 1] = speed * np.sin(self.direction)
        return out


def dryden_sequence(wind: DrydenWind, n_steps: int, shape, *, dt: float, rng) -> np.ndarray:
    """Gust sequence of ``n_steps`` values, shape ``(n_steps, *shape)`` (for checks and plots).

    Draws ``n_steps * prod(shape)`` standard normals from ``rng`` in one call.
    """
    shape = tuple(np.atleast_1d(shape).astype(int)) if np.ndim(shape) else (int(shape),)
    if int(n_steps) < 1:
        raise InputError(f"`n_steps` must be >= 1, got {n_steps}")
    w = rng.standard_normal((int(n_steps), *shape))
    a = wind.coefficient(dt)
    b = np.sqrt(1.0 - a * a)
    out = np.empty_like(w)
    out[0] = w[0]
    for k in range(1, int(n_steps)):
        out[k] = a * out[k - 1] + b * w[k]
    return out
