r"""Bearing measurements: N noisy samples per sensor and step, and their sufficient statistics.

Measurement model (paper eqs. 1-2, DESIGN section 3): each of the ``N`` samples of sensor
``i`` is

.. math:: \hat\phi_{i,k} = \phi_i(x_t) + e_{i,k}, \qquad e_{i,k} \sim \mathcal N(0, \sigma^2(r_i)),

independent over sensors and samples, with the variance at the *true* range. The per-step
sufficient statistics are the sample mean and the scatter (sum of squared deviations),

.. math::
    \bar\phi_i = \phi_i + \bar e_i \sim \mathcal N(\phi_i, \sigma_i^2 / N), \qquad
    S_i = \sum_k (e_{i,k} - \bar e_i)^2 \sim \sigma_i^2\,\chi^2_{N-1},

independent of each other (Gaussian samples).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core._validate import as_float_array, positive_int
from ..core.angles import wrap_pi
from ..errors import InputError
from ._common import check_noise


@dataclass(frozen=True)
class Measurement:
    """Bearing measurements of one or many steps.

    Attributes
    ----------
    mean : ndarray, shape (..., M)
        Mean bearing of the ``n`` samples [rad], wrapped to :math:`(-\\pi, \\pi]`.
    scatter : ndarray, shape (..., M)
        Sum of squared deviations of the samples about their mean [rad^2].
    samples : ndarray, shape (..., M, n), or None
        The raw samples, each wrapped to :math:`(-\\pi, \\pi]` (only with
        ``return_samples=True``). Their mean and scatter are those of the unwrapped samples
        (``phi + e``), so unwrap about ``mean`` before recomputing them.
    n : int
        Samples per sensor and step (``N``).
    """

    mean: np.ndarray
    scatter: np.ndarray
    samples: np.ndarray | None
    n: int


def measure(sensors, emitter, noise, *, samples, rng, return_samples=False) -> Measurement:
    """Simulate ``samples`` noisy bearings per sensor and return their statistics.

    Parameters
    ----------
    sensors : array_like, shape (..., M, 2)
        Receiver positions [m].
    emitter : array_like, shape (..., 2)
        True emitter position [m]; batch shapes broadcast with ``sensors``.
    noise : NoiseModel
        Per-sample variance :math:`\\sigma^2(r)` at the true range.
    samples : int
        ``N >= 1`` samples per sensor (DESIGN default 50).
    rng : numpy.random.Generator
        The only source of randomness; all normals are drawn in one call, shape
        ``(..., M, N)``, so the same generator state gives the same measurement.
    return_samples : bool
        Also return the raw samples.

    Returns
    -------
    Measurement

    Raises
    ------
    ValueError
        Malformed input, or a sensor exactly on the emitter (bearing undefined).
    """
    check_noise(noise)
    n = positive_int("samples", samples)
    if not isinstance(rng, np.random.Generator):
        raise InputError(f"`rng` must be a numpy.random.Generator, got {type(rng).__name__}")
    s = as_float_array("sensors", sensors, last_dims=(-1, 2))
    t = as_float_array("emitter", emitter, last_dims=(2,))
    if s.shape[-2] < 1:
        raise InputError(f"`sensors` must hold at least one sensor, got shape {s.shape}")
    try:
        batch = np.broadcast_shapes(s.shape[:-2], t.shape[:-1])
    except ValueError as exc:
        raise InputError(
            f"batch shapes of `sensors` {s.shape[:-2]} and `emitter` {t.shape[:-1]} "
            "do not broadcast"
        ) from exc
    d = t[..., None, :] - s
    d = np.broadcast_to(d, (*batch, s.shape[-2], 2))
    r2 = d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1]
    if np.any(r2 == 0.0):
        idx = np.argwhere(r2 == 0.0)[0]
        raise InputError(
            f"`sensors` index {int(idx[-1])} lies exactly on the emitter (range 0); "
            "the bearing is undefined"
        )
    phi = np.arctan2(d[..., 1], d[..., 0])
    std = np.sqrt(noise.variance(np.sqrt(r2)))
    z = rng.standard_normal((*phi.shape, n))
    zbar = z.mean(axis=-1)
    # S / sigma^2 = sum z^2 - N zbar^2 (chi^2_{N-1}); clip the rounding of the difference
    chi2 = np.maximum(np.einsum("...k,...k->...", z, z) - n * zbar * zbar, 0.0)
    mean = np.asarray(wrap_pi(phi + std * zbar))
    raw = np.asarray(wrap_pi(phi[..., None] + std[..., None] * z)) if return_samples else None
    return Measurement(mean=mean, scatter=std * std * chi2, samples=raw, n=n)
