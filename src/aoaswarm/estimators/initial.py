r"""Filter initialization from the first step's bearings (closed-loop start of the EKF).

:func:`initial_estimate` returns a prior mean and a covariance that is always finite and
symmetric positive definite, also for the near-collinear first geometry of the paper
(three UAVs 400 m apart, 11 km from the emitter, bearings within 2 degrees):

1. ML from the default start (BC-PLE; with ``scatter`` the ``"full"`` model, whose
   range-dependent variance fixes the range even when the bearing lines are nearly
   parallel), falling back to the BC-PLE estimate, then to a point on the mean bearing ray
   at ``fallback_range``, whichever is the first to be *plausible*: finite, in front of
   every sensor (all bearing residuals below 90 degrees) and within ``max_range`` on average;
2. covariance :math:`P_0 = k\,(J(\hat x) + I/s^2)^{-1}` with :math:`J` the Fisher
   information at the estimate (with the variance term when ``scatter`` is given),
   a weak regularizing prior of standard deviation :math:`s` (default: the mean range of
   the estimate, so the along-range uncertainty of parallel lines is about the range
   itself) and inflation :math:`k` (default 4, i.e. twice the standard deviation).
"""

from __future__ import annotations

import numpy as np

from ..core._validate import positive_scalar
from ._common import (
    DEGENERATE,
    check_inputs,
    check_noise,
    check_per_bearing,
    check_samples,
    information,
    offsets,
    residuals,
    sym,
)
from .ml import ml
from .pseudolinear import bc_ple


def _plausible(s, cz, sz, x, max_range):
    dx, dy, r2, on = offsets(x, s)
    e = residuals(cz, sz, dx, dy)
    fin = np.isfinite(x).all(-1)
    return (
        fin & (np.abs(e) < 0.5 * np.pi).all(-1) & (np.sqrt(r2).mean(-1) <= max_range) & ~on.any(-1)
    )


def initial_estimate(
    sensors,
    bearings,
    noise,
    *,
    samples,
    scatter=None,
    inflate=4.0,
    prior_std=None,
    max_range=50_000.0,
    fallback_range=10_000.0,
    velocity_std=None,
):
    """Prior mean and covariance for a recursive filter from one step's bearings.

    Parameters
    ----------
    sensors : array_like, shape (..., M, 2)
    bearings : array_like, shape (..., M)
        Mean bearings [rad] of ``samples`` samples each.
    noise : NoiseModel
    samples : int
        ``N``.
    scatter : array_like, shape (..., M), optional
        Scatter of the samples; enables the ``"full"`` ML model (module docstring).
    inflate : float
        Variance inflation ``k`` of the covariance.
    prior_std : float, optional
        Standard deviation [m] of the regularizing prior (default: the estimate's mean
        range, at least 1 km).
    max_range : float
        Estimates farther than this on average [m] are not plausible.
    fallback_range : float
        Range [m] of the last-resort point on the mean bearing ray.
    velocity_std : float, optional
        If given, return a constant-velocity state ``(x, y, 0, 0)`` with this standard
        deviation [m/s] on each velocity component.

    Returns
    -------
    x0 : ndarray, shape (..., 2) or (..., 4)
    P0 : ndarray, shape (..., 2, 2) or (..., 4, 4)
        Finite, symmetric positive definite.
    """
    check_noise(noise)
    n = check_samples(samples)
    inflate = positive_scalar("inflate", inflate)
    max_range = positive_scalar("max_range", max_range)
    fallback_range = positive_scalar("fallback_range", fallback_range)
    if prior_std is not None:
        prior_std = positive_scalar("prior_std", prior_std)
    if velocity_std is not None:
        velocity_std = positive_scalar("velocity_std", velocity_std)
    batch, s, z = check_inputs(sensors, bearings)
    sc = None if scatter is None else check_per_bearing("scatter", scatter, batch, s.shape[1])
    model = "bearing" if sc is None else "full"
    cz, sz = np.cos(z), np.sin(z)

    bc = bc_ple(s, z, noise=noise, samples=n)
    x_bc = bc.x
    res = ml(s, z, noise=noise, samples=n, model=model, scatter=sc, max_iter=50)
    ok_ml = (res.status != DEGENERATE) & _plausible(s, cz, sz, res.x, max_range)
    ok_bc = (bc.status != DEGENERATE) & _plausible(s, cz, sz, x_bc, max_range)
    ray = np.stack([cz.mean(-1), sz.mean(-1)], axis=-1)
    norm = np.hypot(ray[:, 0], ray[:, 1])
    ray = np.where(norm[:, None] > 1e-12, ray / np.maximum(norm, 1e-12)[:, None], [1.0, 0.0])
    x_fb = s.mean(axis=1) + fallback_range * ray
    x = np.where(ok_ml[:, None], res.x, np.where(ok_bc[:, None], x_bc, x_fb))

    J = information(s, x, noise, n, variance_term=sc is not None)
    if prior_std is None:
        _, _, r2, _ = offsets(x, s)
        ps = np.maximum(np.sqrt(r2).mean(-1), 1000.0)
    else:
        ps = np.full(x.shape[0], prior_std)
    a = J[:, 0, 0] + 1.0 / ps**2
    b = J[:, 0, 1]
    c = J[:, 1, 1] + 1.0 / ps**2
    det = a * c - b * b  # > 0: J is PSD and the prior is PD
    P = inflate * sym(c / det, -b / det, a / det)
    if velocity_std is not None:
        x = np.concatenate([x, np.zeros_like(x)], axis=-1)
        P4 = np.zeros((x.shape[0], 4, 4))
        P4[:, :2, :2] = P
        P4[:, 2, 2] = P4[:, 3, 3] = velocity_std**2
        P = P4
    k = x.shape[-1]
    return x.reshape(*batch, k), P.reshape(*batch, k, k)
