r"""Safety layer of the planners: keep a known fallback feasible (DESIGN section 12).

A candidate heading :math:`h` of UAV :math:`i` is *safe* when the path "fly :math:`h` for one
step, then the fallback manoeuvre for ever" keeps every constraint (eqs. 40-43) against the
estimate widened by a margin. A planner that only takes safe candidates is recursively
feasible: the continuation of the fallback it committed to is again a safe candidate one step
later (it is on the candidate grid, see below), so a safe move always exists. This module
turns a candidate set into violation tables [m] of those paths: per UAV ``unary (B, M, n)``
(range, eqs. 40-41) and per pair ``pair (B, P, n, n)`` (anti-collision and comms, eqs.
42-43), both 0 where the fallback is safe; centralized planners need every UAV and every
pair of the joint choice at 0 (pairs checked jointly). The planners also compare their
choice with the *committed continuation* (every UAV flying on along the fallback it chose
one step earlier) and keep it where it is better (CRTO's ``continuation``, straight's fixed
choices of the others): that joint candidate was safe at the previous estimate, so a safe
choice never depends on the solver finding it.

**Calm air: the orbit.** The fallback keeps turning at :math:`u_{max} = \theta` in a
direction :math:`s = \pm 1`: the extreme candidates (a turn of :math:`\pm\theta`) keep
turning their own way, every other candidate turns away from the estimate
(:func:`fallback_directions`). The continuation of a fallback is then the extreme
candidate :math:`u_i(k+1) + s\theta`, whose fallback is the same circle. Flying
:math:`h` then :math:`h + s\theta, h + 2s\theta, \dots` puts the vertices
:math:`p(k+1+n) = c + \rho\, e\big(\varphi_0 + s n\theta\big)` on one circle, with
:math:`e(a) = [\cos a, \sin a]`,

.. math::
    \rho = \frac{v_0 T}{2 \sin(\theta / 2)}, \qquad
    c = p(k+1) + \rho\, e\big(h + s(\tfrac{\pi}{2} + \tfrac{\theta}{2})\big), \qquad
    \varphi_0 = h - s(\tfrac{\pi}{2} - \tfrac{\theta}{2})

(chord :math:`2\rho\sin(\theta/2) = v_0 T`; the paper's numbers give :math:`\rho = 383` m);
the current position :math:`p(k)` is vertex :math:`n = -1` of the same circle. The path
(the chords between vertices, as flown) lies in the annulus :math:`\rho\cos(\theta/2) \le
\|x - c\| \le \rho` and repeats after :math:`2\pi/\theta` steps (24 for 15 deg), so the orbit
is invariant and its check is closed form, for all time, with no rollout:

- range to :math:`\hat x`: :math:`\ge \max(\|c - \hat x\| - \rho,\ \rho\cos\frac\theta2 -
  \|c - \hat x\|)` and :math:`\le \|c - \hat x\| + \rho`;
- a pair turning the same way: :math:`p_i - p_j = c_{ij} + \rho[e(\varphi_i) - e(\varphi_j)]`
  rotates rigidly: a circle of radius :math:`A = 2\rho|\sin\frac{\varphi_i -
  \varphi_j}{2}|` around :math:`c_{ij} = c_i - c_j`, so the distance is :math:`\ge
  \max(\|c_{ij}\| - A,\ A\cos\frac\theta2 - \|c_{ij}\|)` (the chords) and :math:`\le
  \|c_{ij}\| + A`;
- a pair turning opposite ways: :math:`e(\varphi_i + n\theta) - e(\varphi_j - n\theta) =
  2\sin(\frac{\varphi_i - \varphi_j}{2} + n\theta)\, e(\frac{\varphi_i + \varphi_j}{2} +
  \frac\pi2)`: the relative position moves on the fixed segment :math:`c_{ij} + t\,\hat n`,
  :math:`|t| \le 2\rho`; the distance is at least the origin's distance to that segment
  and at most :math:`\|c_{ij}\| + 2\rho`.

These bounds are exact up to the chord sag :math:`A(1 - \cos\frac\theta2)` (0.9 % of
:math:`A`); the tests compare them with a brute-force rollout of the fallback.

**Wind: outbound.** A circle drifts with the mean wind :math:`\bar w` (:math:`|\bar w| 2\pi
/ \theta\, T` = 480 m per circle in the paper's wind), so it is not invariant. The fallback
turns at most :math:`\theta` per step toward the outward radial from the estimate (the turn
rounded to the candidate grid, so the continuation is a candidate), then flies out along
it; the ground speed outward is :math:`\ge v_0 - |\bar w| > 0`. The turn takes at most
:math:`\lceil \pi/\theta \rceil` steps, so the path is rolled out
:math:`H = \lceil\pi/\theta\rceil + 1` steps with the predicted mean drift
:math:`\bar w T` per step, each segment checked at its nearest point (range) and each pair
at the closest approach of the two linear motions; after :math:`H` every UAV flies a
straight ray with constant ground velocity :math:`g_i`, and a distance
:math:`\|a + t b\|` is convex in :math:`t`, so the closed-form minimum over :math:`t \ge 0`
of the ray (range and pairs) covers all later time. The upper limits :math:`R_h, c_h` are
checked over the rollout only: flying out, the fallback reaches :math:`R_h` only after
:math:`(R_h - R_l)/(v_0 + |\bar w|)` steps (> 150 s for the paper), long after the next
decision has replaced it.

**Estimate margin.** :mod:`aoaswarm.planners.safety_margin` (derived there): toward
:math:`R_l` the uncapped near-side margin :math:`1/m = 1/(k\sigma_\ell) + 1/r`, toward
:math:`R_h` :math:`\min(k\sigma_\ell, 300\ \mathrm{m})`.

**Gust margin.** The gust displacement of eq. 44 summed over :math:`n` steps,
:math:`G_n = \kappa T \sum_{j<n} \nu_j`, is Gaussian with variance
:math:`\kappa^2 T^2 S_n`, :math:`S_n = \sum_{j,l<n} a^{|j-l|} = n\frac{1+a}{1-a} -
\frac{2a(1-a^n)}{(1-a)^2}` (:func:`gust_variance_steps`). Every checked point :math:`n`
steps ahead keeps :math:`z_q\,\kappa T\sqrt{S_{\min(n, n_c)}}` from the limits, with
:math:`z_q` the one-sided quantile :math:`q = 0.99` (:data:`GUST_QUANTILE`) and
:math:`n_c = \lceil L / (V T)\rceil` the Dryden correlation time in steps (6 for the
paper's wind): the planner re-plans every step, and a gust excursion longer than the
correlation time is one the next decisions see and turn away from; a pair's relative gust
is the difference of two independent gusts, :math:`\sqrt 2` times that. With an estimated
mean wind the error of the estimate, :math:`\sigma_{\bar w}` per step, adds
:math:`z_q\, n\, \sigma_{\bar w}` (:class:`DriftTracker`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.angles import wrap_pi
from ..dynamics.constraints import Constraints
from .safety_margin import (  # noqa: F401  (re-exported: the margins)
    K_SIGMA,
    MARGIN_CAP_M,
    _range_margins,
    covariance_from_info,
    estimate_margin,
    near_margin,
)
from .wind_forecast import (  # noqa: F401  (re-exported: the safety layer's wind side)
    GUST_QUANTILE,
    WIND_PREDICTIONS,
    DriftTracker,
    WindForecast,
    WindPredictor,
    gust_variance_steps,
    known_forecast,
)

#: hysteresis [m]: planners choose fallbacks that keep every limit with this slack, and
#: report a decision unsafe only when a chosen fallback breaks a limit by more than it. The
#: estimate (and its margin) moves a little between decisions (sub-metre to a few metres per
#: step once it has converged); without slack the continuation the planner committed to,
#: chosen right at the boundary, is a few centimetres short one step later
SLACK_M = 10.0


def turn_radius(speed: float, dt: float, u_max: float) -> float:
    r""":math:`\rho = v_0 T / (2\sin(u_{max}/2))`, the circle through the vertices of a turn at
    :math:`u_{max}` per step."""
    return float(speed * dt / (2.0 * np.sin(0.5 * u_max)))


def orbit_steps(u_max: float) -> int:
    r"""Steps of one full fallback circle, :math:`\lceil 2\pi/u_{max}\rceil`."""
    return int(np.ceil(2.0 * np.pi / u_max - 1e-9))


def outbound_steps(u_max: float) -> int:
    r"""Rollout length of the outbound fallback, :math:`\lceil \pi/u_{max}\rceil + 1`."""
    return int(np.ceil(np.pi / u_max - 1e-9)) + 1


def with_slack(c: Constraints, slack: float = SLACK_M) -> Constraints:
    """The limits tightened by ``slack`` [m] (``r_low``, ``c_low`` up; ``r_high``, ``c_high``
    down)."""
    return Constraints(
        u_max=c.u_max,
        r_low=c.r_low + slack,
        r_high=c.r_high - slack,
        c_low=c.c_low + slack,
        c_high=c.c_high - slack,
    )


# -- geometry helpers ---------------------------------------------------------------
def _unit(a):
    return np.stack([np.cos(a), np.sin(a)], axis=-1)


def _norm(v):
    return np.sqrt(v[..., 0] ** 2 + v[..., 1] ** 2)


def segment_distance(a, b, q=None):
    """Distance from ``q`` (default the origin) to the segments ``a -> b`` (``(..., 2)``)."""
    if q is not None:
        a, b = a - q, b - q
    d = b - a
    dd = d[..., 0] ** 2 + d[..., 1] ** 2
    t = -(a[..., 0] * d[..., 0] + a[..., 1] * d[..., 1]) / np.where(dd > 0, dd, 1.0)
    t = np.clip(t, 0.0, 1.0)
    return _norm(a + t[..., None] * d)


def ray_distance(a, v, q=None):
    """Least distance from ``q`` (default the origin) to the rays ``a + t v``, ``t >= 0``."""
    if q is not None:
        a = a - q
    vv = v[..., 0] ** 2 + v[..., 1] ** 2
    t = -(a[..., 0] * v[..., 0] + a[..., 1] * v[..., 1]) / np.where(vv > 0, vv, 1.0)
    t = np.maximum(t, 0.0)
    return _norm(a + t[..., None] * v)


def fallback_directions(positions, candidates, offsets, estimate, u_max) -> np.ndarray:
    """Turn direction ``s`` (+1 left, -1 right) of each candidate's orbit, ``(B, M, n)``.

    The extreme candidates (a turn of ``u_max``) keep turning their own way, so a committed
    fallback's continuation (the extreme candidate one step later) has the same circle; every
    other candidate turns away from the estimate, the circle with the larger range.
    """
    off = np.broadcast_to(np.asarray(offsets, dtype=np.float64), np.shape(candidates))
    d = np.asarray(estimate)[..., None, :] - np.asarray(positions)[..., None, :]  # (B, M, 1, 2)
    cross = np.cos(candidates) * d[..., 1] - np.sin(candidates) * d[..., 0]
    s = np.where(cross > 0, -1.0, 1.0)
    extreme = np.abs(off) >= u_max * (1.0 - 1e-9)
    return np.where(extreme, np.sign(off), s)


def outbound_turn(positions, headings, estimate, u_max, grid_step=None) -> np.ndarray:
    """Next turn of the outbound fallback: toward the outward radial from ``estimate``,
    clipped to ``u_max`` and rounded to ``grid_step`` (so that it is a candidate).

    ``positions (..., 2)``, ``headings (...)``, ``estimate`` broadcastable to ``positions``.
    """
    d = np.asarray(positions, dtype=np.float64) - np.asarray(estimate, dtype=np.float64)
    turn = np.clip(wrap_pi(np.arctan2(d[..., 1], d[..., 0]) - headings), -u_max, u_max)
    if grid_step:
        turn = np.round(turn / grid_step) * grid_step
    return turn


# -- the fallbacks ------------------------------------------------------------------
@dataclass(frozen=True)
class Fallbacks:
    """Each candidate's fallback, its range violation and what the pair checks need.

    Attributes
    ----------
    kind : {"orbit", "outbound"}
    unary : ndarray, shape (B, M, n)
        Range violation [m] (eqs. 40-41) of the path against the widened estimate, 0 = safe.
    centre, turn, phase : ndarray, shapes (B, M, n, 2), (B, M, n), (B, M, n)
        Orbit: circle centre, direction ``s`` and the phase of vertex 0 (module docstring).
    path, velocity, margin : ndarray, shapes (B, M, n, H+2, 2), (B, M, n, 2), (B, M, H+1)
        Outbound: the rolled-out path from ``p(k)``, the ground displacement per step of the
        ray after it, and the gust margin of each segment's far end.
    rho : float
        Turn radius [m].
    """

    kind: str
    unary: np.ndarray
    rho: float
    centre: np.ndarray | None = None
    turn: np.ndarray | None = None
    phase: np.ndarray | None = None
    path: np.ndarray | None = None
    velocity: np.ndarray | None = None
    margin: np.ndarray | None = None

    def take(self, rows) -> Fallbacks:
        """The fallbacks of the batch rows ``rows``."""

        def sl(a):
            return None if a is None else a[rows]

        return Fallbacks(
            self.kind,
            self.unary[rows],
            self.rho,
            sl(self.centre),
            sl(self.turn),
            sl(self.phase),
            sl(self.path),
            sl(self.velocity),
            sl(self.margin),
        )

    def discs(self) -> tuple[np.ndarray, np.ndarray]:
        """A disc ``(centre (B, M, 2), radius (B, M))`` holding every candidate's fallback."""
        if self.kind == "orbit":  # the candidates' circles, radius rho around their centres
            centre = self.centre.mean(axis=-2)
            return centre, _norm(self.centre - centre[..., None, :]).max(axis=-1) + self.rho
        pts = self.path.reshape(*self.path.shape[:2], -1, 2)
        centre = pts.mean(axis=-2)
        return centre, _norm(pts - centre[..., None, :]).max(axis=-1)


def fallbacks(
    positions,
    candidates,
    offsets,
    estimate,
    *,
    speed,
    dt,
    constraints: Constraints,
    cov=None,
    forecast: WindForecast | None = None,
    est_margin=None,
    grid_step=None,
) -> Fallbacks:
    """Fallbacks of every candidate: the calm orbit (``forecast`` None) or outbound in wind.

    Parameters
    ----------
    positions : array_like, shape (B, M, 2)
    candidates : array_like, shape (B, M, n)
        Candidate next headings [rad].
    offsets : array_like, shape (n,) or (B, M, n)
        The turn of each candidate (its sign sets the orbit's direction).
    estimate : array_like, shape (B, 2) or (B, M, 2)
        The shared estimate, or each UAV's own.
    cov : array_like, shape (B, 2, 2), optional
        Estimate covariance (margin :func:`estimate_margin`); None: no estimate margin.
    forecast : WindForecast, optional
    est_margin : float, optional
        A fixed estimate margin [m] instead of the one from ``cov``.
    grid_step : float, optional
        Spacing of the candidate grid [rad] the outbound turns are rounded to (default: from
        1-D ``offsets``).
    """
    c = constraints
    p = np.asarray(positions, dtype=np.float64)
    cand = np.asarray(candidates, dtype=np.float64)
    B, M, _ = p.shape
    e = np.asarray(estimate, dtype=np.float64)
    if e.ndim == 2:
        e = np.broadcast_to(e[:, None, :], (B, M, 2))
    off = np.asarray(offsets, dtype=np.float64)
    rho = turn_radius(speed, dt, c.u_max)
    if forecast is None:
        s = fallback_directions(p, cand, off, e, c.u_max)
        nxt = p[..., None, :] + speed * dt * _unit(cand)
        centre = nxt + rho * _unit(cand + s * (0.5 * np.pi + 0.5 * c.u_max))
        phase = cand - s * (0.5 * np.pi - 0.5 * c.u_max)
        rel = centre - e[..., None, :]
        dc = _norm(rel)
        ml, mh = _range_margins(cov, rel, est_margin, _norm(p - e)[..., None])
        rmin = np.maximum(dc - rho, rho * np.cos(0.5 * c.u_max) - dc)
        unary = np.maximum(c.r_low + ml - rmin, 0.0) + np.maximum(dc + rho + mh - c.r_high, 0.0)
        return Fallbacks("orbit", unary, rho, centre=centre, turn=s, phase=phase)
    H = outbound_steps(c.u_max)
    grid = grid_step
    if grid is None and off.ndim == 1 and off.size > 1:
        grid = float(np.min(np.diff(off)))
    path, u_last = rollout(
        p,
        cand,
        off,
        e,
        speed=speed,
        dt=dt,
        u_max=c.u_max,
        steps=H,
        mode="outbound",
        drift=forecast.drift,
        grid_step=grid,
    )
    est = e[..., None, None, :]
    gm = forecast.margin(np.arange(1, H + 2, dtype=np.float64))  # (B, M, H+1)
    g4 = gm[:, :, None, :]
    ml, mh = _range_margins(
        cov, path[..., 1, :] - e[..., None, :], est_margin, _norm(p - e)[..., None]
    )
    seg = segment_distance(path[..., :-1, :], path[..., 1:, :], est)  # (B, M, n, H+1)
    vel = speed * dt * _unit(u_last) + forecast.drift[..., None, :]
    tail = ray_distance(path[..., -1, :], vel, e[..., None, :]) - g4[..., -1]
    rmin = np.minimum((seg - g4).min(axis=-1), tail)
    rmax = (_norm(path[..., 1:, :] - est) + g4).max(axis=-1)
    unary = np.maximum(c.r_low + ml - rmin, 0.0) + np.maximum(rmax + mh - c.r_high, 0.0)
    return Fallbacks("outbound", unary, rho, path=path, velocity=vel, margin=gm)


def pair_table(
    fa: Fallbacks, ia, fb: Fallbacks, ib, constraints: Constraints, *, impl: str = "numba"
) -> np.ndarray:
    """Collision + comms violation [m] of UAVs ``fa[ia]`` with ``fb[ib]`` on their fallbacks.

    ``ia``, ``ib``: UAV indices ``(P,)`` into the two sets (the same set for a joint check).
    Returns ``(B, P, n_a, n_b)``: entry ``[b, q, s, t]`` for UAV ``ia[q]`` on its candidate
    ``s`` and UAV ``ib[q]`` on ``t`` (module docstring: both fly their fallbacks). ``impl``
    (outbound fallbacks only): ``"numba"`` (:mod:`aoaswarm.planners._safety_kernel`) or the
    ``"numpy"`` reference, equal in the tests.
    """
    if impl not in ("numba", "numpy"):
        raise ValueError(f"`impl` must be 'numba' or 'numpy', got {impl!r}")
    c = constraints
    ia, ib = np.asarray(ia), np.asarray(ib)
    if fa.kind == "orbit":
        rho, cosh = fa.rho, np.cos(0.5 * c.u_max)
        cx = fa.centre[..., 0][:, ia, :, None] - fb.centre[..., 0][:, ib, None, :]
        cy = fa.centre[..., 1][:, ia, :, None] - fb.centre[..., 1][:, ib, None, :]
        dist = np.sqrt(cx * cx + cy * cy)
        same = fa.turn[:, ia, :, None] == fb.turn[:, ib, None, :]
        # half-angle products instead of sin/cos of (B, P, n, n) arrays
        sa, ca = np.sin(0.5 * fa.phase[:, ia, :, None]), np.cos(0.5 * fa.phase[:, ia, :, None])
        sb, cb = np.sin(0.5 * fb.phase[:, ib, None, :]), np.cos(0.5 * fb.phase[:, ib, None, :])
        amp = 2.0 * rho * np.abs(sa * cb - ca * sb)  # 2 rho |sin((phi_a - phi_b) / 2)|
        same_min = np.maximum(dist - amp, amp * cosh - dist)
        # opposite turns: the segment c_ij + t n, |t| <= 2 rho, n = e((phi_a + phi_b)/2 + pi/2)
        proj = -(sa * cb + ca * sb) * cx + (ca * cb - sa * sb) * cy  # c_ij . n
        along = np.maximum(np.abs(proj) - 2.0 * rho, 0.0)
        opp_min = np.sqrt(np.maximum(dist * dist - proj * proj, 0.0) + along * along)
        dmin = np.where(same, same_min, opp_min)
        dmax = dist + np.where(same, amp, 2.0 * rho)
    elif impl == "numba":
        from ._safety_kernel import outbound_pair_table

        pm = np.sqrt(fa.margin[:, ia] ** 2 + fb.margin[:, ib] ** 2)
        return outbound_pair_table(
            fa.path[:, ia],
            fb.path[:, ib],
            fa.velocity[:, ia],
            fb.velocity[:, ib],
            pm,
            c.c_low,
            c.c_high,
        )
    else:
        a = fa.path[:, ia, :, None] - fb.path[:, ib, None, :]  # (B, P, na, nb, H+2, 2)
        # independent gusts (and drift errors) of the two UAVs: margins add in quadrature
        pm = np.sqrt(fa.margin[:, ia] ** 2 + fb.margin[:, ib] ** 2)[:, :, None, None, :]
        dmin = (segment_distance(a[..., :-1, :], a[..., 1:, :]) - pm).min(axis=-1)
        rv = fa.velocity[:, ia, :, None] - fb.velocity[:, ib, None, :]
        dmin = np.minimum(dmin, ray_distance(a[..., -1, :], rv) - pm[..., -1])
        dmax = (_norm(a[..., 1:, :]) + pm).max(axis=-1)
    return np.maximum(c.c_low - dmin, 0.0) + np.maximum(dmax - c.c_high, 0.0)


def fallback_tables(
    positions,
    candidates,
    offsets,
    estimate,
    *,
    speed,
    dt,
    constraints: Constraints,
    cov=None,
    forecast: WindForecast | None = None,
    est_margin=None,
) -> FallbackTables:
    """Per-UAV and per-pair violation tables of every candidate's fallback (joint check)."""
    fb = fallbacks(
        positions,
        candidates,
        offsets,
        estimate,
        speed=speed,
        dt=dt,
        constraints=constraints,
        cov=cov,
        forecast=forecast,
        est_margin=est_margin,
    )
    c = constraints
    B, M, n = fb.unary.shape
    I, K = np.triu_indices(M, k=1)
    # per run and pair: can the two discs holding all candidates' fallbacks break eq. 42/43?
    centre, rad = fb.discs()
    d = _norm(centre[:, I] - centre[:, K])
    r = rad[:, I] + rad[:, K]
    if fb.margin is not None:  # the largest gust margin of each pair, per run
        r = r + np.sqrt(fb.margin[:, I].max(axis=-1) ** 2 + fb.margin[:, K].max(axis=-1) ** 2)
    need = ((d - r) < c.c_low) | ((d + r) > c.c_high)  # (B, P)
    sel = np.nonzero(need.any(axis=0))[0]
    I, K, need = I[sel], K[sel], need[:, sel]
    pair = np.zeros((B, I.size, n, n))
    for q in range(I.size):
        rows = np.nonzero(need[:, q])[0]
        if rows.size == B:
            pair[:, q] = pair_table(fb, I[q : q + 1], fb, K[q : q + 1], c)[:, 0]
        elif rows.size:
            sub = fb.take(rows)
            pair[rows, q] = pair_table(sub, I[q : q + 1], sub, K[q : q + 1], c)[:, 0]
    return FallbackTables(fb.unary, pair, I, K)


@dataclass(frozen=True)
class FallbackTables:
    """Violation [m] of each candidate's fallback path (0 = safe).

    Attributes
    ----------
    unary : ndarray, shape (B, M, n)
        Range limits (eqs. 40-41) against the widened estimate.
    pair : ndarray, shape (B, P', n, n)
        ``pair[b, q, s, t]``: anti-collision + comms (eqs. 42-43) of UAV ``I[q]`` on candidate
        ``s`` with UAV ``K[q]`` on candidate ``t``, for the pairs ``(I, K)`` that can meet.
    I, K : ndarray of int, shape (P',)
    """

    unary: np.ndarray
    pair: np.ndarray
    I: np.ndarray
    K: np.ndarray


def rollout(
    positions,
    candidates,
    offsets,
    estimate,
    *,
    speed,
    dt,
    u_max,
    steps,
    mode,
    drift=None,
    grid_step=None,
):
    """Brute-force path of each candidate's fallback, ``(B, M, n, steps + 2, 2)``.

    Index 0 is ``p(k)``, 1 is ``p(k+1)`` (the candidate flown), then ``steps`` fallback
    steps; also returns the headings of the last step ``(B, M, n)``. ``mode``: ``"orbit"``
    (turn at ``u_max`` in the candidate's direction) or ``"outbound"`` (turn toward the
    outward radial from ``estimate (B, M, 2)``, the turn rounded to ``grid_step``). ``drift``
    ``(B, M, 2)``: displacement added every step.
    """
    p0 = np.asarray(positions, dtype=np.float64)
    cand = np.asarray(candidates, dtype=np.float64)
    B, M, n = cand.shape
    out = np.empty((B, M, n, steps + 2, 2))
    p = np.broadcast_to(p0[..., None, :], (B, M, n, 2)).copy()
    dr = np.zeros((B, M, 1, 2)) if drift is None else np.asarray(drift)[..., None, :]
    out[..., 0, :] = p
    u = cand.copy()
    est = np.asarray(estimate, dtype=np.float64)
    s = fallback_directions(p0, cand, offsets, est, u_max)
    est = est[..., None, :]
    for j in range(steps + 1):
        if j > 0:
            if mode == "orbit":
                u = u + s * u_max
            else:
                u = wrap_pi(u + outbound_turn(p, u, est, u_max, grid_step))
        p = p + speed * dt * _unit(u) + dr
        out[..., j + 1, :] = p
    return out, u
