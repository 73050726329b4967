r"""Outlier bearings: each bearing's normalized innovation squared (NIS) and a per-sensor flag.

Before an estimator takes the bearings of a step, each new mean bearing :math:`\bar z_i` is
compared with the bearing predicted from the estimate it has so far, :math:`\hat x` with
covariance :math:`P` (a filter: its prediction over ``T``; a batch estimator: the previous
step's estimate and covariance):

.. math::
    \nu_i = \mathrm{wrap}_\pi\big(\bar z_i - \phi_i(\hat x)\big), \qquad
    S_i = h_i P h_i^T + \sigma^2(\hat r_i)/N, \qquad
    d_i = \nu_i^2 / S_i,

with :math:`h_i = (-\Delta y, \Delta x)/\hat r_i^2` the bearing's gradient (the EKF's
:math:`H`). For a consistent estimator and a sensor that works, :math:`d_i \sim \chi^2_1`
(the innovations of successive steps are independent, so a sum over ``W`` steps is
:math:`\chi^2_W`).

**Gate.** A bearing with :math:`d_i > \chi^2_{1}(q)`, ``q =`` :data:`GATE_QUANTILE`, is counted
as an exceedance: a fraction ``1 - q`` of a working sensor's bearings exceed it.

**Flag.** Sensor ``i`` of a run is flagged at the first step ``t`` whose window sum over the
last :data:`WINDOW` tested steps exceeds the :math:`\chi^2_W` quantile ``1 -`` :data:`FLAG_ALPHA`
(fewer tested steps ``n < W``: :math:`\chi^2_n`). ``FLAG_ALPHA`` is small because the test is
repeated at every step.

**Which estimators.** The test needs a covariance that matches the estimator's error. The
EKF, PLKF and ML have it (unfaulted, paper-3uav, 20 runs x 150 steps: mean NIS 0.97-1.04
per UAV, gate exceedances 0.9-1.4%); the PLE and BC-PLE do not (their bias is far beyond
their first-order covariance: unfaulted mean NIS 160-940), so for them the NIS is recorded
but nothing is flagged (:data:`APPLIES_TO`; the report says why).

The estimators are not made robust by this (they still use the bearing); it says that they
are not, and which sensor's bearings disagree from which step (:mod:`aoaswarm.sim.faults`).
After a fault the estimate is pulled off and the *working* sensors' innovations grow too;
the sensor the estimate disagrees with most (largest window sum at the flag) is
:attr:`ConsistencyReport.culprit`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.angles import wrap_pi
from ..errors import InputError

#: per-bearing gate: quantile ``q`` of :math:`\chi^2_1` (a working sensor exceeds it 1% of steps)
GATE_QUANTILE = 0.99
#: steps in the flag's window sum
WINDOW = 10
#: per-step false-alarm probability of the flag's window test
FLAG_ALPHA = 1e-6
#: estimator kinds whose covariance the test can trust (module docstring)
APPLIES_TO = ("ekf", "plkf", "ml")


def bearing_nis(x, P, sensors, bearings, noise, *, samples: int = 1, mask=None) -> np.ndarray:
    r"""Normalized innovation squared :math:`d_i` of each bearing (module docstring).

    Parameters
    ----------
    x : array_like, shape (n, k)
        Estimate before the bearings (``k >= 2``; the first two entries are the position [m]).
    P : array_like, shape (n, k, k)
        Its covariance (position block used).
    sensors : array_like, shape (n, M, 2)
    bearings : array_like, shape (n, M)
        Mean bearings [rad].
    noise : NoiseModel
    samples : int
        ``N`` samples per mean bearing.
    mask : array_like of bool, shape (n, M), optional
        Bearings received (False: not tested).

    Returns
    -------
    ndarray, shape (n, M)
        :math:`d_i`; NaN where not tested (masked, a non-finite estimate or covariance, an
        estimate on the sensor).
    """
    x = np.asarray(x, dtype=np.float64)
    P = np.asarray(P, dtype=np.float64)
    s = np.asarray(sensors, dtype=np.float64)
    z = np.asarray(bearings, dtype=np.float64)
    if x.ndim != 2 or P.shape != (*x.shape, x.shape[-1]) or s.shape != (*z.shape, 2):
        raise InputError(
            f"`x` (n, k), `P` (n, k, k), `sensors` (n, M, 2) and `bearings` (n, M) expected, "
            f"got {x.shape}, {P.shape}, {s.shape}, {z.shape}"
        )
    dx = x[:, None, 0] - s[..., 0]
    dy = x[:, None, 1] - s[..., 1]
    r2 = dx * dx + dy * dy
    ok = (r2 > 1e-12) & np.all(np.isfinite(P[:, :2, :2]), axis=(-2, -1))[:, None]
    ok &= np.isfinite(z) & np.isfinite(r2)
    if mask is not None:
        ok &= np.asarray(mask, dtype=bool)
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        r2s = np.where(ok, r2, 1.0)
        h0, h1 = -dy / r2s, dx / r2s
        a, b, c = P[:, None, 0, 0], P[:, None, 0, 1], P[:, None, 1, 1]
        S = h0 * h0 * a + 2.0 * h0 * h1 * b + h1 * h1 * c
        S = S + noise.variance(np.sqrt(r2s)) / samples
        nu = np.asarray(wrap_pi(np.where(ok, z, 0.0) - np.arctan2(dy, dx)))
        d = nu * nu / S
    return np.where(ok & np.isfinite(d), d, np.nan)


@dataclass(frozen=True)
class ConsistencyReport:
    """Outlier statistics of a run set from the NIS ``(B, T, M)`` (module docstring).

    Attributes
    ----------
    tested, exceeded : ndarray of int, shape (B, M)
        Bearings tested and those above the gate.
    first_flag : ndarray of int, shape (B, M)
        Step at which sensor ``i`` of run ``b`` is first flagged; -1 where never.
    culprit : ndarray of int, shape (B,)
        0-based sensor whose window sum is largest at the run's first flag; -1: no flag.
    why : str or None
        Why nothing can be flagged (the estimator's covariance is not trusted); None: the
        test applies.
    """

    tested: np.ndarray
    exceeded: np.ndarray
    first_flag: np.ndarray
    culprit: np.ndarray
    gate_quantile: float = GATE_QUANTILE
    window: int = WINDOW
    flag_alpha: float = FLAG_ALPHA
    why: str | None = None

    @property
    def flagged(self) -> np.ndarray:
        """``(B, M)`` bool: sensor flagged at some step."""
        return self.first_flag >= 0

    def summary(self) -> dict:
        """The ``"outliers"`` object of ``simulate --json``: per UAV (1-based) the runs in
        which its bearings were flagged inconsistent, from which step (median and earliest
        over those runs), and in how many runs it was the culprit."""
        B, M = self.tested.shape
        uavs = []
        for i in range(M):
            f = self.first_flag[:, i]
            hit = f >= 0
            uavs.append(
                {
                    "uav": i + 1,
                    "exceed_rate": float(
                        self.exceeded[:, i].sum() / max(1, self.tested[:, i].sum())
                    ),
                    "runs_flagged": int(hit.sum()),
                    "runs_culprit": int(np.sum(self.culprit == i)),
                    "first_step_median": int(np.median(f[hit])) if hit.any() else None,
                    "first_step_min": int(f[hit].min()) if hit.any() else None,
                }
            )
        suspects = [u["uav"] for u in uavs if u["runs_culprit"] > 0]
        return {
            "applies": self.why is None,
            "why": self.why,
            "gate_quantile": self.gate_quantile,
            "expected_exceed_rate": 1.0 - self.gate_quantile,
            "window": self.window,
            "flag_alpha": self.flag_alpha,
            "runs": int(B),
            "runs_flagged": int(np.sum(self.culprit >= 0)),
            "inconsistent_uavs": None if self.why else suspects,
            "uavs": uavs,
        }

    def sentence(self) -> str:
        """One line for the text summary."""
        s = self.summary()
        if self.why:
            return f"outlier bearings: not tested ({self.why})"
        if not s["inconsistent_uavs"]:
            return (
                f"outlier bearings: none flagged (NIS window test, {self.window} steps, "
                f"alpha {self.flag_alpha:g}; gate exceedances {_rates(s)} vs "
                f"{s['expected_exceed_rate']:.0%} expected)"
            )
        parts = []
        for u in s["uavs"]:
            if u["runs_culprit"]:
                parts.append(
                    f"UAV {u['uav']} in {u['runs_culprit']}/{s['runs']} runs from step "
                    f"{u['first_step_median']} (median)"
                )
        return (
            "outlier bearings: the estimates disagree with "
            + "; ".join(parts)
            + f" (NIS window test, {self.window} steps, alpha {self.flag_alpha:g}); the "
            "estimators do not reject them, so the estimate is unreliable from there"
        )


def _rates(s) -> str:
    return ", ".join(f"{u['exceed_rate']:.1%}" for u in s["uavs"])


def consistency_report(
    nis,
    *,
    kind: str | None = None,
    gate_quantile: float = GATE_QUANTILE,
    window: int = WINDOW,
    flag_alpha: float = FLAG_ALPHA,
) -> ConsistencyReport:
    r"""Gate exceedances and window flags of the NIS ``(B, T, M)`` (NaN: not tested).

    ``kind`` is the estimator that produced it; one outside :data:`APPLIES_TO` gets no flag
    (``why`` says so). The counts of the gate are kept either way.
    """
    from scipy.stats import chi2

    d = np.asarray(nis, dtype=np.float64)
    if d.ndim != 3:
        raise InputError(f"`nis` must have shape (B, T, M), got {d.shape}")
    if not 0.0 < gate_quantile < 1.0 or not 0.0 < flag_alpha < 1.0 or window < 1:
        raise InputError("`gate_quantile` and `flag_alpha` must be in (0, 1), `window` >= 1")
    B, T, M = d.shape
    tested = np.isfinite(d)
    exceeded = tested & (np.where(tested, d, 0.0) > chi2.ppf(gate_quantile, 1))
    # window sums over the last `window` tested steps (a step untested adds nothing)
    v = np.where(tested, d, 0.0)
    cv = np.concatenate([np.zeros((B, 1, M)), np.cumsum(v, axis=1)], axis=1)
    cn = np.concatenate([np.zeros((B, 1, M)), np.cumsum(tested, axis=1)], axis=1)
    lo = np.maximum(np.arange(1, T + 1) - window, 0)
    wsum = cv[:, 1:] - cv[:, lo]
    wn = cn[:, 1:] - cn[:, lo]
    thr = np.where(wn > 0, chi2.isf(flag_alpha, np.maximum(wn, 1)), np.inf)
    why = None
    if kind is not None and kind not in APPLIES_TO:
        why = (
            f"estimator.kind {kind!r} is biased beyond its first-order covariance, so its "
            "innovations cannot tell a faulty sensor; use ekf, plkf or ml"
        )
    hit = tested & (wsum > thr) & (why is None)
    any_hit = hit.any(axis=1)
    first = np.where(any_hit, hit.argmax(axis=1), -1)
    culprit = np.full(B, -1, dtype=np.int64)
    rows = np.flatnonzero(any_hit.any(axis=1))
    if rows.size:
        t0 = np.where(any_hit[rows], first[rows], T).min(axis=1)
        culprit[rows] = np.argmax(wsum[rows, t0] / thr[rows, t0], axis=1)
    return ConsistencyReport(
        tested=tested.sum(axis=1),
        exceeded=exceeded.sum(axis=1),
        first_flag=first.astype(np.int64),
        culprit=culprit,
        gate_quantile=float(gate_quantile),
        window=int(window),
        flag_alpha=float(flag_alpha),
        why=why,
    )
