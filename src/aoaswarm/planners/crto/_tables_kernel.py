r"""Compiled copy of the CRTO problem tables in calm air (:func:`.base.build_problem`).

:func:`build_problem` returns the :class:`~.base.HeadingProblem` that
:func:`.base.build_problem` returns for ``forecast=None``, with the per-candidate geometry
and the violation tables computed in numba kernels instead of ~100 small numpy
operations. The information terms are compiled too for the noise models with a closed form
in :mod:`aoaswarm.core._fisher_kernels` (range-dependent and constant noise: the expressions
of :func:`aoaswarm.core.fisher.coefficients` in the same order, so the same bits); any other
model takes :func:`aoaswarm.core.fisher.coefficients`. The constants of a constraint set
(candidate offsets, tightened limits, turn radius) are cached per set, and ``pair_active``
is found while the pair tables are filled. The numpy builder and
:mod:`aoaswarm.planners.safety` stay the reference: a test compares every table with
theirs, so a change of the formulas there makes it fail until this copy follows.

Without safety (the paper's one-step constraints, eqs. 40-43), for the next positions
:math:`p_{ij}`: unary :math:`\max(R_l - r_{ij}, 0) + \max(r_{ij} - R_h, 0)`, pair
:math:`\max(c_l - d, 0) + \max(d - c_h, 0)` of the distance of the two next positions,
computed only for the pairs whose current distance is within :math:`2 v_0 T` of a limit
(the others are 0).

With safety, the calm orbit of :mod:`aoaswarm.planners.safety` against the limits
tightened by the slack: turn direction :math:`s` (extreme candidates keep their turn, the
others turn away from the estimate), circle centre
:math:`c = p_{ij} + \rho\, e(h + s(\frac\pi2 + \frac\theta2))`, vertex phase
:math:`\varphi_0 = h - s(\frac\pi2 - \frac\theta2)`, estimate margin
:math:`m_h = \min(3\sigma, m_{cap})`, :math:`\sigma = \sqrt{\ell^T P \ell}` along
:math:`\ell = c - \hat x`, toward :math:`R_l` the near-side margin :math:`1/m_l = 1/(3\sigma) +
1/r` (:math:`r` the UAV's range now; :math:`m_{cap}` where the covariance is not finite),
range violation :math:`\max(R_l + m_l - \max(\|\ell\| - \rho, \rho\cos\frac\theta2 -
\|\ell\|), 0) + \max(\|\ell\| + \rho + m_h - R_h, 0)`, and the pair tables of the orbit
bounds (same / opposite turns, see :mod:`aoaswarm.planners.safety`) for the pairs whose discs
holding all candidates' circles can break a limit.
"""

from __future__ import annotations

from functools import lru_cache

import numba
import numpy as np

from ...core._fisher_batch import _noise_params
from .. import _safety_kernel as _wind
from .. import safety as _safety
from .._safety_kernel import wrap_pi
from ..safety_margin import _range_margins
from .base import HeadingProblem, candidate_information, prior_sums

_JIT = {"cache": True, "error_model": "numpy", "nogil": True}
_TWO_PI = 2.0 * np.pi


@numba.njit(**_JIT)
def _geometry(p, u, e, off, step, cand, nxt, on_top):
    """Candidates ``cand (B, M, n)``, next positions ``nxt (B, M, n, 2)``; a next position
    exactly on the estimate is marked in ``on_top`` and shifted by 1 m in ``flat``."""
    B, M, n = cand.shape
    flat = np.empty((B, M * n, 2))
    for b in range(B):
        for i in range(M):
            for j in range(n):
                h = wrap_pi(u[b, i] + off[j])
                cand[b, i, j] = h
                qx = p[b, i, 0] + step * np.cos(h)
                qy = p[b, i, 1] + step * np.sin(h)
                nxt[b, i, j, 0] = qx
                nxt[b, i, j, 1] = qy
                dx, dy = qx - e[b, 0], qy - e[b, 1]
                top = dx * dx + dy * dy == 0.0
                on_top[b, i * n + j] = top
                flat[b, i * n + j, 0] = qx + 1.0 if top else qx
                flat[b, i * n + j, 1] = qy + 1.0 if top else qy
    return flat


@numba.njit(**_JIT)
def _information(flat, e, on_top, kind, p0, p1, p2, samples, variance_term, c, x, y):
    """``c, x, y (B, M n)`` of :func:`.base.candidate_information` for a closed-form noise
    model (``kind``, ``p0..p2`` as :func:`aoaswarm.core._fisher_batch._noise_params`): per
    candidate, with ``dx, dy`` = estimate - position, ``g`` and ``h`` of the noise model
    times ``samples``, ``c = g + h``, ``d = h - g``, ``x = d (dx^2 - dy^2) / r^2``,
    ``y = d (2 dx dy) / r^2``; 0 for a candidate on top of the estimate."""
    B, L = on_top.shape
    for b in range(B):
        for q in range(L):
            if on_top[b, q]:
                c[b, q] = 0.0
                x[b, q] = 0.0
                y[b, q] = 0.0
                continue
            dx = e[b, 0] - flat[b, q, 0]
            dy = e[b, 1] - flat[b, q, 1]
            r2 = dx * dx + dy * dy
            if kind == 0:
                u = 1.0 / r2
                far = r2 > p0
                g = u * (u * p1) if far else u * p2
                h = 2.0 * u if far and variance_term else 0.0
            else:
                g = 1.0 / (p0 * r2)
                h = 0.0
            g = samples * g
            h = samples * h
            d = h - g
            c[b, q] = g + h
            x[b, q] = d * ((dx * dx - dy * dy) / r2)
            y[b, q] = d * (2.0 * dx * dy / r2)


@numba.njit(**_JIT)
def _plain_tables(p, nxt, e, reach, r_low, r_high, c_low, c_high, unary, pair, act):
    """One-step violation tables (module docstring, without safety); ``act`` the pairs with
    a non-zero entry."""
    B, M, n, _ = nxt.shape
    for b in range(B):
        for i in range(M):
            for j in range(n):
                dx, dy = nxt[b, i, j, 0] - e[b, 0], nxt[b, i, j, 1] - e[b, 1]
                r = np.sqrt(dx * dx + dy * dy)
                unary[b, i, j] = max(r_low - r, 0.0) + max(r - r_high, 0.0)
        for i in range(M - 1):
            for k in range(i + 1, M):
                gx, gy = p[b, i, 0] - p[b, k, 0], p[b, i, 1] - p[b, k, 1]
                now = np.sqrt(gx * gx + gy * gy)
                if not (now - reach < c_low or now + reach > c_high):
                    continue
                for s in range(n):
                    for t in range(n):
                        dx = nxt[b, i, s, 0] - nxt[b, k, t, 0]
                        dy = nxt[b, i, s, 1] - nxt[b, k, t, 1]
                        d = np.sqrt(dx * dx + dy * dy)
                        v = max(c_low - d, 0.0) + max(d - c_high, 0.0)
                        if v > 0.0:  # the table starts at 0
                            pair[b, i, k, s, t] = v
                            pair[b, k, i, t, s] = v
                            act[b, i, k] = True
                            act[b, k, i] = True


@numba.njit(**_JIT)
def _orbit_tables(p, cand, nxt, e, off, cov, has_cov, lim, rho, k_sigma, cap, unary, pair, act):
    """Calm-orbit fallback tables (module docstring, with safety); ``lim`` = (u_max, r_low,
    r_high, c_low, c_high) already tightened by the slack; ``pair`` starts at 0, ``act``
    gets the pairs with a non-zero entry."""
    B, M, n = cand.shape
    u_max, r_low, r_high, c_low, c_high = lim[0], lim[1], lim[2], lim[3], lim[4]
    cosh = np.cos(0.5 * u_max)
    cx = np.empty((M, n))
    cy = np.empty((M, n))
    turn = np.empty((M, n))
    sh = np.empty((M, n))
    ch = np.empty((M, n))
    mx = np.empty(M)
    my = np.empty(M)
    rad = np.empty(M)
    two_rho = 2.0 * rho
    # |relative position - c_ij| <= 2 rho on both kinds of pair: far pairs are 0 (1 um spare
    # for rounding)
    far_lo = c_low + two_rho + 1e-6
    far_hi = c_high - two_rho - 1e-6
    for b in range(B):
        bad = has_cov and not (
            np.isfinite(cov[b, 0, 0])
            and np.isfinite(cov[b, 0, 1])
            and np.isfinite(cov[b, 1, 0])
            and np.isfinite(cov[b, 1, 1])
        )
        for i in range(M):
            ex, ey = e[b, 0] - p[b, i, 0], e[b, 1] - p[b, i, 1]
            rx, ry = p[b, i, 0] - e[b, 0], p[b, i, 1] - e[b, 1]
            rng_i = np.sqrt(rx**2 + ry**2)  # the UAV's range now (the near margin's r)
            for j in range(n):
                h = cand[b, i, j]
                if np.abs(off[j]) >= u_max * (1.0 - 1e-9):
                    s = np.sign(off[j])
                else:
                    s = -1.0 if np.cos(h) * ey - np.sin(h) * ex > 0 else 1.0
                turn[i, j] = s
                a = h + s * (0.5 * np.pi + 0.5 * u_max)
                qx = nxt[b, i, j, 0] + rho * np.cos(a)
                qy = nxt[b, i, j, 1] + rho * np.sin(a)
                cx[i, j], cy[i, j] = qx, qy
                half = 0.5 * (h - s * (0.5 * np.pi - 0.5 * u_max))
                sh[i, j], ch[i, j] = np.sin(half), np.cos(half)
                lx, ly = qx - e[b, 0], qy - e[b, 1]
                dc = np.sqrt(lx * lx + ly * ly)
                m, sig = 0.0, 0.0  # toward R_h (capped k sigma); sigma along the sight line
                if has_cov:
                    nn = dc if dc > 0 else 1.0
                    ux, uy = lx / nn, ly / nn
                    var = (
                        cov[b, 0, 0] * ux * ux
                        + (cov[b, 0, 1] + cov[b, 1, 0]) * ux * uy
                        + cov[b, 1, 1] * uy * uy
                    )
                    # numpy's maximum propagates NaN (no usable covariance): margin cap
                    sig = np.sqrt(var if var > 0.0 or var != var else 0.0)
                    m = k_sigma * sig
                    m = min(m, cap) if np.isfinite(m) else cap
                    if not np.isfinite(sig):
                        sig = np.inf
                # toward R_l: the near-side margin 1/m = 1/(k sigma) + 1/r (safety_margin)
                ks = k_sigma * sig
                low = rng_i if np.isinf(ks) else ks * rng_i / (ks + rng_i)
                if bad:
                    low = cap
                rmin = max(dc - rho, rho * cosh - dc)
                unary[b, i, j] = max(r_low + low - rmin, 0.0) + max(dc + rho + m - r_high, 0.0)
            # the disc holding every candidate's circle
            sx, sy = 0.0, 0.0
            for j in range(n):
                sx += cx[i, j]
                sy += cy[i, j]
            mx[i], my[i] = sx / n, sy / n
            r = 0.0
            for j in range(n):
                dx, dy = cx[i, j] - mx[i], cy[i, j] - my[i]
                r = max(r, np.sqrt(dx * dx + dy * dy))
            rad[i] = r + rho
        for i in range(M - 1):
            for k in range(i + 1, M):
                dx, dy = mx[i] - mx[k], my[i] - my[k]
                d = np.sqrt(dx * dx + dy * dy)
                r = rad[i] + rad[k]
                if not (d - r < c_low or d + r > c_high):
                    continue
                for s in range(n):
                    sa, ca = sh[i, s], ch[i, s]
                    for t in range(n):
                        sb, cb = sh[k, t], ch[k, t]
                        dx = cx[i, s] - cx[k, t]
                        dy = cy[i, s] - cy[k, t]
                        dist = np.sqrt(dx * dx + dy * dy)
                        if far_lo <= dist <= far_hi:
                            # both orbits stay within [c_l, c_h]: every bound below gives 0
                            continue
                        if turn[i, s] == turn[k, t]:
                            amp = two_rho * np.abs(sa * cb - ca * sb)
                            dmin = max(dist - amp, amp * cosh - dist)
                            dmax = dist + amp
                        else:
                            proj = -(sa * cb + ca * sb) * dx + (ca * cb - sa * sb) * dy
                            along = max(np.abs(proj) - two_rho, 0.0)
                            dmin = np.sqrt(max(dist * dist - proj * proj, 0.0) + along * along)
                            dmax = dist + two_rho
                        v = max(c_low - dmin, 0.0) + max(dmax - c_high, 0.0)
                        if v > 0.0:
                            pair[b, i, k, s, t] = v
                            pair[b, k, i, t, s] = v
                            act[b, i, k] = True
                            act[b, k, i] = True


@lru_cache(maxsize=64)
def _constants(u_max, r_low, r_high, c_low, c_high, n, speed, dt):
    """Per constraint set and grid: candidate offsets, the wrapped offsets of the safety
    tables, the limits tightened by the slack and the turn radius (read-only arrays)."""
    from ...dynamics.constraints import Constraints

    off = np.linspace(-u_max, u_max, n) if n > 1 else np.zeros(1)
    wrapped = np.pi - np.mod(np.pi - off, _TWO_PI)  # wrap_pi(0 + off), as the reference
    wrapped = np.where(wrapped <= -np.pi, wrapped + _TWO_PI, wrapped)
    lim = _safety.with_slack(Constraints(u_max, r_low, r_high, c_low, c_high))
    lims = np.array([lim.u_max, lim.r_low, lim.r_high, lim.c_low, lim.c_high])
    for a in (off, wrapped, lims):
        a.flags.writeable = False
    return off, wrapped, lims, _safety.turn_radius(speed, dt, lim.u_max)


def build_problem(
    positions,
    headings,
    estimate,
    *,
    speed: float,
    dt: float,
    constraints,
    noise,
    samples: int,
    n_headings: int,
    criterion: str,
    prior_info=None,
    variance_term: bool = True,
    safety: bool = False,
    cov=None,
    forecast=None,
) -> HeadingProblem:
    """:func:`.base.build_problem` (same arguments), compiled; with ``safety`` and a wind
    ``forecast`` the outbound tables of :func:`_wind_tables`."""
    p = np.ascontiguousarray(positions, dtype=np.float64)
    e = np.ascontiguousarray(estimate, dtype=np.float64)
    u = np.ascontiguousarray(headings, dtype=np.float64)
    B, M, _ = p.shape
    n = n_headings
    c0 = constraints
    off, wrapped, lims, rho = _constants(
        c0.u_max, c0.r_low, c0.r_high, c0.c_low, c0.c_high, n, float(speed), float(dt)
    )
    cand = np.empty((B, M, n))
    nxt = np.empty((B, M, n, 2))
    on_top = np.empty((B, M * n), dtype=np.bool_)
    flat = _geometry(p, u, e, off, float(speed * dt), cand, nxt, on_top)
    params = _noise_params(noise)
    if params is None:  # no closed form compiled: the numpy terms (any noise model)
        c, x, y, prior = candidate_information(
            flat, e, noise, samples, variance_term, on_top, (B, M, n), prior_info
        )
    else:
        c, x, y = np.empty((B, M, n)), np.empty((B, M, n)), np.empty((B, M, n))
        flat_view = (t.reshape(B, M * n) for t in (c, x, y))
        _information(flat, e, on_top, *params, float(samples), bool(variance_term), *flat_view)
        prior = prior_sums(prior_info, B)
    unary = np.empty((B, M, n))
    pair = np.zeros((B, M, M, n, n))
    act = np.zeros((B, M, M), dtype=np.bool_)
    if safety and forecast is not None:
        step = float(speed * dt)
        _wind_tables(p, cand, e, step, wrapped, lims, rho, cov, forecast, unary, pair, act)
    elif safety:
        has_cov = cov is not None
        cv = np.ascontiguousarray(cov, dtype=np.float64) if has_cov else np.zeros((1, 2, 2))
        _orbit_tables(
            p,
            cand,
            nxt,
            e,
            wrapped,
            cv,
            has_cov,
            lims,
            rho,
            float(_safety.K_SIGMA),
            float(_safety.MARGIN_CAP_M),
            unary,
            pair,
            act,
        )
    else:
        _plain_tables(
            p,
            nxt,
            e,
            2.0 * speed * dt,
            float(c0.r_low),
            float(c0.r_high),
            float(c0.c_low),
            float(c0.c_high),
            unary,
            pair,
            act,
        )
    return HeadingProblem(cand, c, x, y, prior, unary, pair, act, criterion)


def _wind_tables(p, cand, e, step, offsets, lims, rho, cov, forecast, unary, pair, act):
    """``safety.fallback_tables`` with a ``forecast`` (the outbound fallback), compiled:
    paths and range table in :mod:`aoaswarm.planners._safety_kernel`; the margins and the
    pre-selection of the pairs by the discs holding their paths are the reference's numpy
    code (:func:`~aoaswarm.planners.safety_margin._range_margins`,
    :meth:`~aoaswarm.planners.safety.Fallbacks.discs`). Fills ``unary``, ``pair``, ``act``."""
    B, M, n = cand.shape
    u_max, r_low, r_high, c_low, c_high = (float(v) for v in lims)
    H = _safety.outbound_steps(u_max)
    grid = float(np.min(np.diff(offsets))) if n > 1 else 0.0
    drift = np.ascontiguousarray(forecast.drift, dtype=np.float64)
    path = np.empty((B, M, n, H + 2, 2))
    u_last = np.empty((B, M, n))
    _wind.outbound_paths(p, cand, e, step, u_max, grid, drift, path, u_last)
    gm = np.ascontiguousarray(forecast.margin(np.arange(1, H + 2, dtype=np.float64)))
    est = e[:, None, :]
    los = path[..., 1, :] - est[..., None, :]
    margins = _range_margins(cov, los, None, _safety._norm(p - est)[..., None])
    ml, mh = (np.ascontiguousarray(np.broadcast_to(m, (B, M, n)), float) for m in margins)
    vel = np.empty((B, M, n, 2))
    _wind.outbound_unary(path, u_last, e, step, drift, gm, ml, mh, r_low, r_high, unary, vel)
    fb = _safety.Fallbacks("outbound", unary, rho, path=path, velocity=vel, margin=gm)
    I, K = np.triu_indices(M, k=1)
    centre, rad = fb.discs()
    d = _safety._norm(centre[:, I] - centre[:, K])
    r = rad[:, I] + rad[:, K] + np.sqrt(gm[:, I].max(axis=-1) ** 2 + gm[:, K].max(axis=-1) ** 2)
    need = ((d - r) < c_low) | ((d + r) > c_high)  # as safety.fallback_tables
    _wind.outbound_pairs_into(path, vel, gm, I, K, need, c_low, c_high, pair, act)
