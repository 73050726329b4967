"""Slow, obvious reference implementations the tests compare the library against."""

from __future__ import annotations

import numpy as np

from aoaswarm.core import fisher
from aoaswarm.core.angles import wrap_2pi, wrap_pi
from aoaswarm.dynamics.constraints import total_violation
from aoaswarm.dynamics.kinematics import advance, candidate_headings
from aoaswarm.planners.dcag.features import PROXIMITY_STEPS


def encode_loop(spec, lp, lh, le):
    """Feature rows built agent by agent, run by run, with plain trigonometry."""
    B, M = lp.shape[:2]
    out = np.empty((B, M, spec.n_features))
    for b in range(B):
        for a in range(M):
            order = [a] + [j for j in range(M) if j != a]
            d = le[b, a] - lp[b, a, order]
            r = np.hypot(d[:, 0], d[:, 1])
            phi = np.arctan2(d[:, 1], d[:, 0])
            h = lh[b, a, order]
            if spec.mode == "paper":
                out[b, a] = np.column_stack([r / spec.r_high, wrap_pi(phi), wrap_2pi(phi)]).ravel()
                continue
            scale = PROXIMITY_STEPS * spec.step
            f = [
                r[0] / spec.r_high,
                np.exp(-max(r[0] - spec.r_low, 0.0) / scale),
                np.cos(h[0] - phi[0]),
                np.sin(h[0] - phi[0]),
                wrap_pi(h[0] - phi[0]) / np.pi,
            ]
            for k in range(1, M):
                dist = np.hypot(*(lp[b, a, order[k]] - lp[b, a, a]))
                f += [
                    r[k] / spec.r_high,
                    np.cos(phi[k] - phi[0]),
                    np.sin(phi[k] - phi[0]),
                    np.cos(h[k] - phi[0]),
                    np.sin(h[k] - phi[0]),
                    np.exp(-max(dist - spec.c_low, 0.0) / scale),
                ]
            out[b, a] = f
    return out


def exhaustive_labeller(positions, headings, estimate, context, rng=None):
    """Stand-in CRTO labeller: brute force over the joint candidate grid (small M only)."""
    c = context.constraints
    cand = candidate_headings(headings, u_max=c.u_max, n_headings=context.n_headings)
    B, M, n = cand.shape
    grids = np.meshgrid(*[np.arange(n)] * M, indexing="ij")
    idx = np.stack([g.ravel() for g in grids], axis=-1)  # (J, M)
    joint = cand[:, np.arange(M)[None, :], idx]  # (B, J, M)
    nxt = advance(positions[:, None], joint, speed=context.speed, dt=context.dt)
    val = fisher.trace_crlb(nxt, estimate[:, None], context.noise, samples=context.samples)
    viol = total_violation(nxt, estimate[:, None], c)
    val = np.where(np.isfinite(val), val, np.finfo(float).max)
    order = np.lexsort((val, viol), axis=-1)[:, 0]
    best = joint[np.arange(B), order]
    return best, val[np.arange(B), order], viol[np.arange(B), order] == 0.0


def safety_loop(u, lp, lh, le, context):
    """The DCAG safety filter written agent by agent with the library's violation functions."""
    c = context.constraints
    step = context.speed * context.dt
    margin = 2.0 * step * np.sin(0.5 * c.u_max)
    B, M = u.shape
    out = u.copy()
    for b in range(B):
        for a in range(M):
            cur = lh[b, a, a]
            cands = np.append(
                candidate_headings(cur, u_max=c.u_max, n_headings=context.n_headings), u[b, a]
            )
            viol = []
            for h in cands:
                p = lp[b, a, a] + step * np.array([np.cos(h), np.sin(h)])
                r = np.hypot(*(p - le[b, a]))
                v = max(c.r_low - r, 0.0) + max(r - c.r_high, 0.0)
                for j in range(M):
                    if j == a:
                        continue
                    q = lp[b, a, j] + step * np.array([np.cos(lh[b, a, j]), np.sin(lh[b, a, j])])
                    d = np.hypot(*(p - q))
                    v += max(c.c_low + margin - d, 0.0) + max(d - (c.c_high - margin), 0.0)
                viol.append(v)
            viol = np.array(viol)
            if viol[-1] > 0:
                best = viol[:-1].min()
                ok = np.flatnonzero(viol[:-1] <= best + 1e-9)
                k = ok[np.argmin(np.abs(wrap_pi(cands[ok] - u[b, a])))]
                out[b, a] = cands[k]
    return out
