r"""Estimate margins of the safety layer (:mod:`aoaswarm.planners.safety`, DESIGN section 12).

**Estimate margin.** The range limits are held against :math:`\hat x` widened along the
line of sight :math:`\ell` of each checked point, with :math:`\sigma_\ell^2 = \ell^T P \ell`
from the estimator's covariance :math:`P`; under the filter's Gaussian approximation the
range error along :math:`\ell` is :math:`N(0, \sigma_\ell^2)` and :math:`k = 3`
(:data:`K_SIGMA`) leaves a one-sided 0.13 % per check.

- *Toward* :math:`R_l` (the limit that keeps the aircraft out of the exclusion zone) the
  margin is not capped. :math:`P` is the inverse information *at* :math:`\hat x`, and a
  bearings-only fix is far from Gaussian when :math:`k\sigma_\ell` is comparable to the
  range :math:`r` (the symmetric margin would then put the emitter on the sensor). A
  hypothetical emitter :math:`x'` closer by :math:`m` along :math:`\ell` would have been
  seen with more parallax: every bearing's information is :math:`\propto 1/d^2` and the
  sensors are nearer to :math:`x'`, so its standard deviation along :math:`\ell` shrinks
  with the range. Scaling the whole geometry by :math:`\lambda` scales :math:`\sigma` by
  :math:`\lambda` (by :math:`\lambda^2` for a fixed far baseline); we use the linear law,
  :math:`\sigma(x') \le \sigma_\ell\,(1 - m/r)`, which the tests check with the Fisher
  information of random approach paths (2-5 UAVs, 1-80 steps of history, :math:`r - m \ge
  2b` for a swarm of width :math:`b`: worst ratio 0.96; the squared law fails there, up to
  1.8, where a long approach history is the baseline), and a bearing noise
  :math:`\sigma_\theta(d)` that grows with range only helps. :math:`x'` is excluded at
  :math:`k` sigma when :math:`m > k\sigma(x')`; the margin is the root of the equality,
  :math:`m = k\sigma_\ell(1 - m/r)`, with :math:`r` the UAV's current range to
  :math:`\hat x` (the sensors', not the candidate orbit's: with an uninformative estimate
  :math:`m \approx r` is then the same for all of a UAV's candidates and the least violation
  still ranks them by their orbit's range, instead of a margin that grows with the orbit's
  range and cancels it; measured: straight, M = 2, paper localization, 200 runs: 2/200
  violating runs, a pair at 147 m and a range of 649 m with the orbit's range, 0/200 with the
  UAV's), i.e.

  .. math:: \frac1m = \frac1{k\sigma_\ell} + \frac1r

  (:func:`near_margin`): :math:`m \approx k\sigma_\ell` once the estimate is good
  (:math:`k\sigma_\ell \ll r`) and :math:`m < r` always (the near side of a fix is bounded
  by the parallax a nearer emitter would have shown, where a symmetric :math:`k\sigma_\ell`
  of several km would put it on the sensor). An uninformative estimate keeps the swarm out
  until the fix is good, and a spike of :math:`\sigma_\ell` (the ML's first steps) makes a
  decision unsafe rather than letting it in. A fixed cap
  (300 m, the first safe planners) let the truth in: measured with the paper's
  localization at M = 2, an estimate 513 m beyond the truth at 1.8 km with
  :math:`3\sigma_\ell` = 931 m, and the true path then dipped to 809 m.
- *Toward* :math:`R_h` the margin is :math:`\min(k\sigma_\ell, m_{cap})`,
  :math:`m_{cap} = 300` m (:data:`MARGIN_CAP_M`): in the first steps from the paper's start
  (11 km, a 400 m baseline) :math:`3\sigma_\ell` is several km, an uncapped far-side margin
  would make every candidate infeasible against :math:`R_h` (20 km), and the far limit is
  not where the aircraft are at risk (flying in, the true range shrinks). No usable
  covariance (a singular first step): both margins are :math:`m_{cap}`.
"""

from __future__ import annotations

import numpy as np

#: k of the k-sigma estimate margin along each line of sight (one-sided 0.13 %)
K_SIGMA = 3.0
#: largest estimate margin [m] (see the module docstring)
MARGIN_CAP_M = 300.0


def covariance_from_info(info) -> np.ndarray | None:
    """Covariance ``(B, 2, 2)`` from the view's information; NaN where it is not usable."""
    if info is None:
        return None
    J = np.asarray(info, dtype=np.float64)
    with np.errstate(invalid="ignore"):  # inf information: no usable covariance
        det = J[..., 0, 0] * J[..., 1, 1] - J[..., 0, 1] * J[..., 1, 0]
    ok = np.all(np.isfinite(J), axis=(-2, -1)) & (det > 0)
    out = np.full(J.shape, np.nan)
    d = np.where(ok, det, 1.0)
    out[..., 0, 0] = J[..., 1, 1] / d
    out[..., 1, 1] = J[..., 0, 0] / d
    out[..., 0, 1] = -J[..., 0, 1] / d
    out[..., 1, 0] = -J[..., 1, 0] / d
    out[~ok] = np.nan
    return out


def estimate_margin(cov, los, *, k: float = K_SIGMA, cap: float = MARGIN_CAP_M) -> np.ndarray:
    r""":math:`\min(k\sqrt{\ell^T P \ell}, m_{cap})` for lines of sight ``los (B, ..., 2)``.

    ``cov`` ``(B, 2, 2)`` (NaN rows: no usable covariance, margin ``cap``) or None (0).
    """
    los = np.asarray(los, dtype=np.float64)
    if cov is None:
        return np.zeros(los.shape[:-1])
    P = np.asarray(cov, dtype=np.float64).reshape((cov.shape[0],) + (1,) * (los.ndim - 2) + (2, 2))
    n = np.sqrt(los[..., 0] ** 2 + los[..., 1] ** 2)
    n = np.where(n > 0, n, 1.0)
    lx, ly = los[..., 0] / n, los[..., 1] / n
    var = P[..., 0, 0] * lx * lx + (P[..., 0, 1] + P[..., 1, 0]) * lx * ly + P[..., 1, 1] * ly * ly
    m = k * np.sqrt(np.maximum(var, 0.0))
    return np.where(np.isfinite(m), np.minimum(m, cap), cap)


def near_margin(sigma_m, rng, *, k: float = K_SIGMA) -> np.ndarray:
    r"""Margin toward :math:`R_l`: the root of :math:`m = k\sigma(1 - m/r)`,
    :math:`1/m = 1/(k\sigma) + 1/r` (module docstring).

    ``sigma_m``: the standard deviation along the line of sight at the estimate; ``rng``: the
    range of the estimate from the sensor (the UAV now: the hypothetical emitter is nearer
    to the sensors that measured it, whatever candidate is checked). :math:`m \to k\sigma` for
    :math:`k\sigma \ll r` and :math:`m < r` always.
    """
    ks = k * np.asarray(sigma_m, dtype=np.float64)
    r = np.asarray(rng, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(np.isinf(ks), r, ks * r / (ks + r))


def _range_margins(cov, los, est_margin, rng):
    """Margins ``(toward R_l, toward R_h)`` along ``los``; ``rng``: the sensors' range."""
    if est_margin is not None:
        return est_margin, est_margin
    sig = estimate_margin(cov, los, k=1.0, cap=np.inf)
    low = near_margin(sig, rng)
    if cov is not None:  # no usable covariance (a singular first step): the capped margin
        bad = ~np.all(np.isfinite(np.asarray(cov)), axis=(-2, -1))
        low = np.where(bad.reshape(bad.shape + (1,) * (low.ndim - 1)), MARGIN_CAP_M, low)
    return low, estimate_margin(cov, los)
