r"""Safety of the swarm on its true paths (DESIGN section 12).

A **violation on the true path** is a UAV whose true range to the true emitter is below
:math:`R_l` or above :math:`R_h`, or a pair closer than :math:`c_l` or farther than
:math:`c_h`, by more than ``tol_m`` (1 m), checked at every step *and* along the straight
segments between steps (every UAV and the emitter move linearly from step ``t - 1`` to ``t``).

Along a segment the relative vector of two linear motions (UAV-UAV, or UAV-emitter) is
:math:`d(s) = d_0 + s\,\Delta`, :math:`s \in [0, 1]`, :math:`\Delta = d_1 - d_0`. Its norm is
convex in :math:`s`, so the closest approach is at

.. math::
    s^* = \operatorname{clip}\Big(-\frac{d_0 \cdot \Delta}{\|\Delta\|^2},\ 0,\ 1\Big), \qquad
    \min_s \|d(s)\| = \|d_0 + s^* \Delta\|,

(:math:`s^* = 0` when :math:`\Delta = 0`) and the farthest point is an endpoint,
:math:`\max_s \|d(s)\| = \max(\|d_0\|, \|d_1\|)`. For the range to a stationary emitter this
is the nearest point of the segment to the emitter.

**Steps.** Step ``t = 0`` is the start point; step ``t >= 1`` is the motion of decision
``t - 1``: the closed segment from the positions at ``t - 1`` to those at ``t``. A step
violates a kind when the extreme over that step (point or segment) passes the bound by more
than ``tol_m``. The per-run extremes are over all steps; run-steps are the ``B (K+1)`` pairs
``(b, t)``.

**Lost UAVs** (``active[b, t, i]`` False) are left out: a UAV's point at ``t`` counts only when
it is active at ``t``, its segment into ``t`` only when it is active at ``t - 1`` and ``t``
(else only the point at ``t``), a pair only when both UAVs count.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..dynamics.constraints import Constraints
from ..errors import InputError

KINDS = ("collision", "range_low", "range_high", "comms")


def segment_min_distance(d0, d1) -> np.ndarray:
    r"""Closest approach :math:`\min_{s\in[0,1]} \|d_0 + s(d_1 - d_0)\|` of a linear relative
    motion, ``(..., 2)`` -> ``(...)`` (module docstring)."""
    d0 = np.asarray(d0, dtype=np.float64)
    delta = np.asarray(d1, dtype=np.float64) - d0
    dd = np.einsum("...i,...i->...", delta, delta)
    num = -np.einsum("...i,...i->...", d0, delta)
    s = np.divide(num, dd, out=np.zeros_like(dd), where=dd > 0.0)
    s = np.clip(s, 0.0, 1.0)
    c = d0 + s[..., None] * delta
    return np.sqrt(np.einsum("...i,...i->...", c, c))


def _norm(d) -> np.ndarray:
    return np.sqrt(d[..., 0] ** 2 + d[..., 1] ** 2)


def _step_extremes(rel, ok_point, ok_seg):
    """Min and max of ``|rel|`` over each step ``(B, K+1, X)``; ``rel`` is ``(B, K+1, X, 2)``.

    Entries that do not count are ``+inf`` (min) and ``-inf`` (max)."""
    r = _norm(rel)
    lo = r.copy()
    hi = r.copy()
    if r.shape[1] > 1:
        seg = segment_min_distance(rel[:, :-1], rel[:, 1:])
        end = np.maximum(r[:, :-1], r[:, 1:])
        lo[:, 1:] = np.where(ok_seg, seg, r[:, 1:])
        hi[:, 1:] = np.where(ok_seg, end, r[:, 1:])
    return np.where(ok_point, lo, np.inf), np.where(ok_point, hi, -np.inf)


@dataclass(frozen=True)
class SafetyMetrics:
    r"""Safety of ``B`` runs on their true paths (module docstring for the definitions).

    Attributes
    ----------
    step_min_pair_distance_m, step_max_pair_distance_m : ndarray, shape (B, K+1)
        Smallest / largest distance of any counted pair over each step (point at ``t = 0``,
        segment into ``t`` after); ``+inf`` / ``-inf`` where no pair counts (M = 1).
    step_min_range_m, step_max_range_m : ndarray, shape (B, K+1)
        Smallest / largest true range of any counted UAV to the true emitter over each step.
    constraints : Constraints
        The bounds :math:`R_l, R_h, c_l, c_h` checked.
    tol_m : float
        A bound is violated when passed by more than this [m].
    """

    step_min_pair_distance_m: np.ndarray
    step_max_pair_distance_m: np.ndarray
    step_min_range_m: np.ndarray
    step_max_range_m: np.ndarray
    constraints: Constraints
    tol_m: float = 1.0

    # -- per run-step ------------------------------------------------------------------
    def step_flags(self, kind: str) -> np.ndarray:
        """Run-steps ``(B, K+1)`` violating one kind: collision (< c_l), range_low (< R_l),
        range_high (> R_h) or comms (> c_h), each by more than ``tol_m``."""
        c, tol = self.constraints, self.tol_m
        if kind == "collision":
            return self.step_min_pair_distance_m < c.c_low - tol
        if kind == "comms":
            return self.step_max_pair_distance_m > c.c_high + tol
        if kind == "range_low":
            return self.step_min_range_m < c.r_low - tol
        if kind == "range_high":
            return self.step_max_range_m > c.r_high + tol
        raise InputError(f"`kind` must be one of {', '.join(KINDS)}, got {kind!r}")

    @property
    def violating(self) -> np.ndarray:
        """Run-steps ``(B, K+1)`` with a violation of any kind."""
        out = np.zeros(self.step_min_range_m.shape, dtype=bool)
        for kind in KINDS:
            out |= self.step_flags(kind)
        return out

    # -- per run -----------------------------------------------------------------------
    @property
    def runs(self) -> int:
        return int(self.step_min_range_m.shape[0])

    @property
    def min_pair_distance_m(self) -> np.ndarray:
        """Closest approach of any pair in each run ``(B,)`` [m] (inf when M = 1)."""
        return self.step_min_pair_distance_m.min(axis=1, initial=np.inf)

    @property
    def max_pair_distance_m(self) -> np.ndarray:
        return self.step_max_pair_distance_m.max(axis=1, initial=-np.inf)

    @property
    def min_range_m(self) -> np.ndarray:
        """Smallest true range of any UAV in each run ``(B,)`` [m]."""
        return self.step_min_range_m.min(axis=1, initial=np.inf)

    @property
    def max_range_m(self) -> np.ndarray:
        """Largest true range of any UAV in each run ``(B,)`` [m]."""
        return self.step_max_range_m.max(axis=1, initial=-np.inf)

    @property
    def counts(self) -> dict[str, np.ndarray]:
        """Number of violating steps of each kind in each run, ``kind -> (B,)`` int."""
        return {k: np.count_nonzero(self.step_flags(k), axis=1) for k in KINDS}

    @property
    def violating_steps(self) -> np.ndarray:
        """Number of steps with any violation in each run ``(B,)``."""
        return np.count_nonzero(self.violating, axis=1)

    @property
    def first_violation(self) -> np.ndarray:
        """First violating step of each run ``(B,)``, -1 when the run is clean."""
        v = self.violating
        return np.where(v.any(axis=1), np.argmax(v, axis=1), -1)

    # -- over runs ---------------------------------------------------------------------
    @property
    def violating_runs(self) -> int:
        return int(np.count_nonzero(self.violating.any(axis=1)))

    @property
    def violating_run_steps(self) -> float:
        """Share of run-steps ``(b, t)``, ``t = 0..K``, with any violation."""
        v = self.violating
        return float(v.mean()) if v.size else 0.0

    def summary(self) -> dict:
        """The ``safety`` object of ``simulate --json`` (DESIGN section 10); non-finite
        extremes (no pair, no counted UAV) are written as null by the JSON writer."""
        return {
            "min_pair_distance_m": float(self.min_pair_distance_m.min(initial=np.inf)),
            "min_range_m": float(self.min_range_m.min(initial=np.inf)),
            "max_range_m": float(self.max_range_m.max(initial=-np.inf)),
            "violating_runs": self.violating_runs,
            "violating_run_steps": self.violating_run_steps,
            "counts": {k: int(v.sum()) for k, v in self.counts.items()},
        }

    def line(self) -> str:
        """One-line text summary (``aoaswarm simulate`` without ``--json``)."""
        s = self.summary()
        c = s["counts"]

        def m(v):
            return f"{v:.0f} m" if np.isfinite(v) else "-"

        return (
            f"safety (true paths): {s['violating_runs']}/{self.runs} runs and "
            f"{100.0 * s['violating_run_steps']:.2f} % of run-steps violating "
            f"(collision {c['collision']}, range_low {c['range_low']}, "
            f"range_high {c['range_high']}, comms {c['comms']} steps); closest pair "
            f"{m(s['min_pair_distance_m'])}, true range {m(s['min_range_m'])}.."
            f"{m(s['max_range_m'])}"
        )


def evaluate_safety(
    positions, emitter, constraints: Constraints, *, active=None, tol_m: float = 1.0
) -> SafetyMetrics:
    """Safety metrics of true paths (module docstring for the definitions).

    Parameters
    ----------
    positions : array_like, shape (B, K+1, M, 2)
        True UAV positions [m].
    emitter : array_like, shape (B, K+1, 2) or (B, 2)
        True emitter position [m] (a moving emitter moves linearly between steps).
    constraints : Constraints
        ``r_low``, ``r_high``, ``c_low``, ``c_high`` are checked (``u_max`` is not: the
        engine clips the turn).
    active : array_like of bool, shape (B, K+1, M), optional
        False where a UAV is lost (left out); default all active.
    tol_m : float
        Violations by at most this many metres are not counted.

    Returns
    -------
    SafetyMetrics
    """
    if not isinstance(constraints, Constraints):
        raise InputError(f"`constraints` must be a Constraints, got {type(constraints).__name__}")
    p = np.asarray(positions, dtype=np.float64)
    if p.ndim != 4 or p.shape[-1] != 2:
        raise InputError(f"`positions` must have shape (B, K+1, M, 2), got {p.shape}")
    B, K1, M = p.shape[:3]
    e = np.asarray(emitter, dtype=np.float64)
    if e.shape == (B, 2):
        e = np.broadcast_to(e[:, None, :], (B, K1, 2))
    elif e.shape != (B, K1, 2):
        raise InputError(f"`emitter` must have shape {(B, K1, 2)} or {(B, 2)}, got {e.shape}")
    if not (np.all(np.isfinite(p)) and np.all(np.isfinite(e))):
        raise InputError("`positions` and `emitter` must be finite")
    tol = float(tol_m)
    if not np.isfinite(tol) or tol < 0.0:
        raise InputError(f"`tol_m` must be a finite number >= 0, got {tol_m!r}")
    if active is None:
        act = np.ones((B, K1, M), dtype=bool)
    else:
        act = np.asarray(active)
        if act.shape != (B, K1, M) or act.dtype != bool:
            raise InputError(f"`active` must be a bool array of shape {(B, K1, M)}")
    seg = act[:, 1:] & act[:, :-1]  # (B, K, M)

    r_lo, r_hi = _step_extremes(p - e[:, :, None, :], act, seg)
    i, j = np.triu_indices(M, k=1)
    d_lo, d_hi = _step_extremes(
        p[:, :, i] - p[:, :, j], act[..., i] & act[..., j], seg[..., i] & seg[..., j]
    )
    return SafetyMetrics(
        step_min_pair_distance_m=d_lo.min(axis=2, initial=np.inf),
        step_max_pair_distance_m=d_hi.max(axis=2, initial=-np.inf),
        step_min_range_m=r_lo.min(axis=2, initial=np.inf),
        step_max_range_m=r_hi.max(axis=2, initial=-np.inf),
        constraints=constraints,
        tol_m=tol,
    )
