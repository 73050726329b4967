r"""Regroup after a lost UAV: phase keeping on the standoff orbit (issue 13).

**Why a layer.** When a swarm loses a UAV, the others fly on with the one-step planners.
They reach the standoff circle :math:`r = R_l` at different times: the first one there
orbits at the fastest phase rate the range limit allows, :math:`v_0 / R_l` (5.7 deg per
step for the paper's numbers), while the others are still diving and gain almost no phase.
By the time they all orbit, their spacing is fixed. On the orbit a one-step planner cannot
change the spacing. The phase rate of a UAV at range :math:`r` whose heading is
:math:`\delta` off the tangent is

.. math:: \dot\varphi = \frac{v_0 \cos\delta}{r},

so a heading change alters it only to second order in :math:`\delta`, while the range
changes to first order, and going inside :math:`R_l` is forbidden. A pair of the paper's
three UAVs settles at about 117 deg, not the 90 deg of :func:`~aoaswarm.core.geometry.
optimal_angles` (BENCHMARKS, "Lost UAV"). Changing the spacing means losing phase on
purpose: the UAV that is ahead of its slot flies a slower, wider path until the spacing is
right. This is coordinated standoff tracking, with phase kept through the path and not
through the speed, because the speed is fixed here.

**Slots.** Take the active UAVs (``m`` of them) in the order of their phase along the
orbit direction :math:`s = \mathrm{sign}\sum_j \Delta\varphi_j` (the direction the swarm
turns around the estimate). Start from the UAV after the largest empty arc (the *rear*).
UAV ``j`` has phase :math:`g_j = s(\varphi_j - \varphi_{rear}) \bmod 2\pi` and rank
:math:`k_j`, and its slot is :math:`\sigma_j = k_j \pi / m`. For equal ranges this fan is
optimal for the trace and the determinant of the CRLB: :math:`\sum_j e^{2 i \varphi_j} = 0`
(the ``m``-th roots of unity in the doubled angle). For ``m = 2`` the slot is 90 deg, which
is ``optimal_angles`` for any two ranges. Each UAV has a slot error
:math:`d_j = g_j - \sigma_j`. The *reference* is the UAV with the least :math:`d_j`. It
flies as the planner decides. Every other UAV is :math:`e_j = d_j - \min_l d_l \ge 0`
ahead of where the reference's slot puts it.

**Law.** When the reference is on the standoff orbit (its range at most :math:`R_l + \rho`,
where :math:`\rho` is the turn radius of :func:`~aoaswarm.planners.safety.turn_radius`),
every UAV ``j`` with :math:`e_j > 0` must lose phase on the reference at the rate that
closes its error with time constant :math:`\tau`:

.. math:: s\,\Delta\varphi_j \;\le\; s\,\Delta\varphi_{ref} - e_j / \tau .

Here :math:`\Delta\varphi` is the phase change over one step of the heading flown
(:func:`phase_steps`). If the bound holds at every step, then :math:`e_j(k) \le e_j(0)
(1 - 1/\tau)^k`. We take :math:`\tau = \lceil (\pi/2) / u_{max} \rceil` steps (6 for
15 deg), the quarter-turn time. A UAV at :math:`R_l` needs that long to swing its velocity
from the tangent to the radial, which is where its phase rate is zero. A shorter
:math:`\tau` asks for phase rates the heading cannot reach in time, and the UAV then turns
back and forth at the turn limit. A longer :math:`\tau` only regroups more slowly.
Before the reference reaches the orbit the layer does nothing. The planners open the
angle themselves on the approach (the measured medians pass 90 deg at step 100-110), and
a far-out reference has no phase rate to keep.

**Choice.** The planners keep their own decision wherever it meets the bound (so a swarm
that never lost a UAV flies exactly as before, and so does a regrouped one). Otherwise a
yielding UAV takes, among the candidates that meet the bound, the one its planner scores
best: CRTO its criterion over the candidates that are as safe as its own choice
(:func:`aoaswarm.planners.crto.active.regroup_solution`); a DCAG agent the candidate nearest
its network's heading (:func:`choose_nearest`), which then goes through the priority
protocol. If no candidate meets the bound, the UAV takes the one that loses the most phase.
Safety comes first: CRTO takes no candidate less safe than its own choice, and the DCAG
protocol filters every heading.

**Scope and cost.** The planners apply the layer to a swarm reduced to a pair
(:data:`MAX_ACTIVE`); :func:`roles` takes any number. Regrouping buys the instantaneous
geometry, not the accumulated one. A pair that orbits at a fixed angle turns the geometry
with it, and over one turn :math:`\sum_k u_\perp u_\perp^T` is isotropic whatever the
angle, so the accumulated information grows at the same rate at 117 deg as at 90 deg. The
excursion that regroups it is paid in range. Measured for the paper's pair (BENCHMARKS, "Lost
UAV"): the instantaneous CRLB trace is 1.26x smaller at 90 deg, but the accumulated bound is
4 % larger at step 200 and 2 % larger at step 300.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.angles import wrap_pi
from .safety import turn_radius

#: the planners regroup a swarm reduced to at most this many active UAVs. Measured (10 runs,
#: seed 5, 5 UAVs from the paper's start, UAV 2 lost at step 60, 250 steps): with four left
#: the fan had not formed by the end (median :math:`|\overline{e^{2i\varphi}}|` 0.78 -> 0.25
#: for CRTO) and the UAVs flew wide (median range 1357 vs 1018 m), the accumulated bound 37 %
#: worse (0.649 vs 0.474 m); for a pair it costs 2-10 % and meets issue 13 (BENCHMARKS)
MAX_ACTIVE = 2


def tau_steps(u_max: float) -> int:
    r"""Time constant :math:`\tau = \lceil (\pi/2) / u_{max} \rceil` [steps] of the law."""
    return int(np.ceil(0.5 * np.pi / u_max - 1e-9))


def phase_steps(positions, headings, estimate, *, speed: float, dt: float):
    r"""Phase change :math:`\Delta\varphi` [rad] and range change :math:`\Delta r` [m]
    around the estimate over one step flying ``headings``.

    :math:`\Delta\varphi = \mathrm{wrap}_\pi\big(\angle(p + v_0 T e(h) - \hat x) -
    \angle(p - \hat x)\big)`, :math:`\Delta r = \|p + v_0 T e(h) - \hat x\| - \|p - \hat x\|`.

    Parameters
    ----------
    positions : array_like, shape (..., 2)
    headings : array_like, shape (...)
        Heading flown over the step [rad].
    estimate : array_like, shape (..., 2)
        Emitter estimate, broadcast against ``positions``.
    """
    p = np.asarray(positions, dtype=np.float64)
    h = np.asarray(headings, dtype=np.float64)
    e = np.asarray(estimate, dtype=np.float64)
    d0 = p - e
    d1x = d0[..., 0] + speed * dt * np.cos(h)
    d1y = d0[..., 1] + speed * dt * np.sin(h)
    dphi = wrap_pi(np.arctan2(d1y, d1x) - np.arctan2(d0[..., 1], d0[..., 0]))
    return dphi, np.hypot(d1x, d1y) - np.hypot(d0[..., 0], d0[..., 1])


def projected_rate(dphi, dr, direction, r_low: float) -> np.ndarray:
    r"""Rate [rad/step] of the projected phase :math:`\hat\psi = s\varphi - (r - R_l)/R_l`:
    :math:`s\,\Delta\varphi - \Delta r / R_l` (``direction`` :math:`s` broadcast)."""
    return np.asarray(direction) * np.asarray(dphi) - np.asarray(dr) / r_low


@dataclass(frozen=True)
class Roles:
    r"""Who yields and how much (see the module docstring).

    Attributes
    ----------
    direction : ndarray, shape (B,)
        Orbit direction :math:`s = \pm 1`.
    error : ndarray, shape (B, M)
        Projected phase error :math:`e_j \ge 0` [rad] ahead of the slot (0 if inactive).
    reference : ndarray of int, shape (B,)
        Index of the reference UAV.
    bound : ndarray, shape (B, M)
        Largest allowed projected phase rate of a yielding UAV [rad/step].
    yielding : ndarray of bool, shape (B, M)
        UAVs that must meet ``bound`` this step.
    """

    direction: np.ndarray
    error: np.ndarray
    reference: np.ndarray
    bound: np.ndarray
    yielding: np.ndarray


def roles(
    positions,
    dphi,
    estimate,
    active,
    *,
    r_low: float,
    r_on: float,
    tau: float,
    rate: float,
    max_active: int | None = None,
):
    r"""Slots, errors and the yielding UAVs of every run (module docstring).

    Parameters
    ----------
    positions : array_like, shape (B, M, 2)
    dphi : array_like, shape (B, M)
        Phase steps (:func:`phase_steps`) of the headings the UAVs fly (planned or heard):
        they give the orbit direction.
    estimate : array_like, shape (B, 2)
    active : array_like of bool, shape (B, M)
    r_low : float
        Standoff radius :math:`R_l` [m].
    r_on : float
        The layer acts once an active UAV is within ``r_on`` of the estimate.
    tau : float
        Time constant [steps].
    rate : float
        The reference's projected phase rate :math:`v_0 T / R_l` [rad/step].
    max_active : int, optional
        Act only in runs with at most this many active UAVs (None: any number).

    Returns
    -------
    Roles
    """
    p = np.asarray(positions, dtype=np.float64)
    w = np.asarray(dphi, dtype=np.float64)
    e = np.asarray(estimate, dtype=np.float64)
    act = np.asarray(active, dtype=bool)
    B, M = w.shape
    rows, cols = np.arange(B)[:, None], np.arange(B)
    m = act.sum(axis=1)
    mm = np.maximum(m, 1)
    s = np.where(np.where(act, w, 0.0).sum(axis=1) < 0.0, -1.0, 1.0)
    d = p - e[:, None, :]
    r = np.hypot(d[..., 0], d[..., 1])
    two_pi = 2.0 * np.pi
    proj = s[:, None] * np.arctan2(d[..., 1], d[..., 0]) - (r - r_low) / r_low
    psi = np.where(act, np.mod(proj, two_pi), 2.0 * two_pi)  # inactive sort last
    order = np.argsort(psi, axis=1, kind="stable")
    srt = psi[rows, order]
    k = np.arange(M)
    # gap after sorted element k: to k + 1; the last active one wraps to the first
    nxt = np.where(k[None, :] == (m - 1)[:, None], srt[:, :1] + two_pi, np.roll(srt, -1, 1))
    gaps = np.where(k[None, :] < m[:, None], nxt - srt, -np.inf)
    rear_pos = (np.argmax(gaps, axis=1) + 1) % mm
    g = np.mod(psi - psi[cols, order[cols, rear_pos]][:, None], two_pi)
    rank = np.empty_like(order)
    rank[rows, order] = (k[None, :] - rear_pos[:, None]) % mm[:, None]
    dev = np.where(act, g - rank * np.pi / mm[:, None], np.inf)
    ref = np.argmin(dev, axis=1)
    err = np.where(act, dev - dev[cols, ref][:, None], 0.0)
    bound = rate - err / tau
    on = (m >= 2) & (np.where(act, r, np.inf).min(axis=1) <= r_on)
    if max_active is not None:
        on &= m <= max_active
    return Roles(s, err, ref, bound, on[:, None] & act & (err > 0.0))


def context_roles(positions, headings, estimate, active, context) -> Roles:
    """:func:`roles` with the phase steps of ``headings``, the limits of a
    :class:`~aoaswarm.planners.base.PlanningContext` and :data:`MAX_ACTIVE`."""
    c = context.constraints
    dphi, _ = phase_steps(
        positions, headings, estimate[..., None, :], speed=context.speed, dt=context.dt
    )
    rho = turn_radius(context.speed, context.dt, c.u_max)
    return roles(
        positions,
        dphi,
        estimate,
        active,
        r_low=c.r_low,
        r_on=c.r_low + rho,
        tau=tau_steps(c.u_max),
        rate=context.speed * context.dt / c.r_low,
        max_active=MAX_ACTIVE,
    )


def excess(positions, headings, estimate, roles_: Roles, context) -> np.ndarray:
    """Projected phase rate of flying ``headings (B, ..., M)`` minus each UAV's bound
    ``(B, ..., M)``: <= 0 where the heading meets it."""
    h = np.asarray(headings, dtype=np.float64)
    B, M = roles_.bound.shape
    extra = h.ndim - 2
    ex = (B,) + (1,) * extra
    p = np.asarray(positions, dtype=np.float64).reshape((B,) + (1,) * extra + (M, 2))
    e = np.asarray(estimate, dtype=np.float64).reshape((B,) + (1,) * extra + (1, 2))
    dphi, dr = phase_steps(p, h, e, speed=context.speed, dt=context.dt)
    s = roles_.direction.reshape((*ex, 1))
    rate = projected_rate(dphi, dr, s, context.constraints.r_low)
    return rate - roles_.bound.reshape((*ex, M))


def choose_nearest(proposed, candidates, excess) -> np.ndarray:
    r"""Heading nearest ``proposed`` among the candidates that meet the bound.

    Parameters
    ----------
    proposed : array_like, shape (B,)
        The planner's heading [rad]; kept where it meets the bound (its excess is <= 0).
    candidates : array_like, shape (B, n)
        Candidate headings [rad] (the turn-limited grid).
    excess : array_like, shape (B, n + 1)
        :math:`s\,\Delta\varphi - \text{bound}` of ``proposed`` (column 0) and of every
        candidate: a heading meets the bound where it is <= 0. Where no candidate meets it,
        the candidate of least excess is taken.
    """
    u = np.asarray(proposed, dtype=np.float64)
    cand = np.asarray(candidates, dtype=np.float64)
    x = np.asarray(excess, dtype=np.float64)
    ok = x[:, 1:] <= 0.0
    dist = np.where(ok, np.abs(wrap_pi(cand - u[:, None])), np.inf)
    pick = np.where(ok.any(axis=1), np.argmin(dist, axis=1), np.argmin(x[:, 1:], axis=1))
    out = cand[np.arange(cand.shape[0]), pick]
    return np.where(x[:, 0] <= 0.0, u, out)
