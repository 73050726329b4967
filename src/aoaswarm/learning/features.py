r"""Feature encoding, output decoding and training targets of the DCAG networks.

Every function is batched over runs ``B`` and agents ``M`` and *local*: agent ``a``'s feature
row is computed from agent ``a``'s view only,

- ``local_positions[:, a]`` ``(B, M, 2)``: where agent ``a`` believes each UAV is,
- ``local_headings[:, a]`` ``(B, M)``: agent ``a``'s belief of each UAV's current heading,
- ``local_estimates[:, a]`` ``(B, 2)``: agent ``a``'s own emitter estimate,

reordered *self first, then the others in index order*. With :math:`r_j`, :math:`\phi_j` the
range and bearing of the estimate from UAV ``j`` (in agent ``a``'s view) and :math:`u_j` the
current headings:

- paper mode: :math:`[r_j / R_h,\ \mathrm{wrap}_\pi\phi_j,\ \mathrm{wrap}_{2\pi}\phi_j]_{j}`
  (``3M`` values);
- improved mode, in the frame rotated by the UAV's own bearing :math:`\phi_a`:
  own :math:`[r_a/R_h,\ \rho(r_a - R_l),\ \sin(u_a-\phi_a),\ \cos(u_a-\phi_a),\
  \mathrm{wrap}_\pi(u_a-\phi_a)/\pi]` and, per other UAV ``j``, :math:`[r_j/R_h,\
  \sin(\phi_j-\phi_a),\ \cos(\phi_j-\phi_a),\ \sin(u_j-\phi_a),\ \cos(u_j-\phi_a),\
  \rho(\|p_j-p_a\| - c_l)]` (``5 + 6(M-1)`` values), where
  :math:`\rho(d) = \exp(-\max(d, 0) / (5 v_0 T))` flags a nearly active constraint.
"""

from __future__ import annotations

import numpy as np

from ..core.angles import TWO_PI, wrap_2pi, wrap_pi
from .base import PolicySpec

#: distance scale of the proximity indicators, in steps v0*T
PROXIMITY_STEPS = 5.0


def agent_order(n_uavs: int) -> np.ndarray:
    """``order[a]`` = ``[a, 0, 1, ..., a-1, a+1, ...]`` (self first), shape ``(M, M)``."""
    idx = np.arange(n_uavs)
    others = np.array([np.delete(idx, a) for a in idx]).reshape(n_uavs, n_uavs - 1)
    return np.concatenate([idx[:, None], others], axis=1)


def full_view(positions, headings, estimate):
    """Local views under perfect comms: every agent knows every UAV and one shared estimate.

    ``positions (B, M, 2)``, ``headings (B, M)``, ``estimate (B, 2)`` ->
    ``(B, M, M, 2)``, ``(B, M, M)``, ``(B, M, 2)``.
    """
    p = np.asarray(positions, dtype=np.float64)
    h = np.asarray(headings, dtype=np.float64)
    e = np.asarray(estimate, dtype=np.float64)
    m = p.shape[-2]
    return (
        np.broadcast_to(p[:, None], (p.shape[0], m, m, 2)),
        np.broadcast_to(h[:, None], (h.shape[0], m, m)),
        np.broadcast_to(e[:, None], (e.shape[0], m, 2)),
    )


def _ordered(local_positions, local_headings, local_estimates):
    lp = np.asarray(local_positions, dtype=np.float64)
    lh = np.asarray(local_headings, dtype=np.float64)
    le = np.asarray(local_estimates, dtype=np.float64)
    if lp.ndim != 4 or lp.shape[1] != lp.shape[2] or lp.shape[3] != 2:
        raise ValueError(f"`local_positions` must have shape (B, M, M, 2), got {lp.shape}")
    b, m = lp.shape[:2]
    if lh.shape != (b, m, m):
        raise ValueError(f"`local_headings` must have shape {(b, m, m)}, got {lh.shape}")
    if le.shape != (b, m, 2):
        raise ValueError(f"`local_estimates` must have shape {(b, m, 2)}, got {le.shape}")
    order = agent_order(m)
    rows = np.arange(m)[:, None]
    return lp[:, rows, order], lh[:, rows, order], le


def encode(spec: PolicySpec, local_positions, local_headings, local_estimates) -> np.ndarray:
    """Feature rows ``(B, M, F)`` (float64) of every agent from its own local view."""
    p, h, e = _ordered(local_positions, local_headings, local_estimates)
    if p.shape[1] != spec.n_uavs:
        raise ValueError(f"the view has {p.shape[1]} UAVs, the policy is for {spec.n_uavs}")
    d = e[:, :, None, :] - p  # (B, M, M, 2): estimate minus UAV j, agent a's view
    r = np.sqrt(d[..., 0] ** 2 + d[..., 1] ** 2)
    phi = np.arctan2(d[..., 1], d[..., 0])
    if spec.mode == "paper":
        f = np.stack([r / spec.r_high, wrap_pi(phi), wrap_2pi(phi)], axis=-1)
        return f.reshape(*f.shape[:2], -1)
    scale = PROXIMITY_STEPS * spec.step
    ref = phi[..., :1]
    rel_phi = phi[..., 1:] - ref
    rel_h = h - ref
    own = [
        r[..., 0] / spec.r_high,
        np.exp(-np.maximum(r[..., 0] - spec.r_low, 0.0) / scale),
        np.sin(rel_h[..., 0]),
        np.cos(rel_h[..., 0]),
    ]
    dp = p[:, :, 1:] - p[:, :, :1]
    dist = np.sqrt(dp[..., 0] ** 2 + dp[..., 1] ** 2)
    others = np.stack(
        [
            r[..., 1:] / spec.r_high,
            np.sin(rel_phi),
            np.cos(rel_phi),
            np.sin(rel_h[..., 1:]),
            np.cos(rel_h[..., 1:]),
            np.exp(-np.maximum(dist - spec.c_low, 0.0) / scale),
        ],
        axis=-1,
    )
    own_f = np.stack(own, axis=-1)
    # trailing slot: the own heading relative to the bearing once more as a signed angle / pi
    extra = (wrap_pi(rel_h[..., 0]) / np.pi)[..., None]
    return np.concatenate([own_f, extra, others.reshape(*others.shape[:2], -1)], axis=-1)


def decode(spec: PolicySpec, outputs, current) -> np.ndarray:
    r"""Next headings ``(B, M)`` in :math:`(-\pi, \pi]` from network outputs ``(B, M, O)``.

    - ``"dual"``: the heading in the :math:`[-\pi, \pi]` output where that output lies within
      :math:`\pi/2` of 0 (far from its own wrap point), else the :math:`[0, 2\pi]` output
      (then far from *its* wrap point); then turned toward at the turn limit.
    - ``"classes"``: the candidate turn of the largest logit.
    - ``"sincos"``: ``atan2(sin, cos)`` of the turn, clipped to :math:`\pm u_{max}`.
    """
    o = np.asarray(outputs, dtype=np.float64)
    cur = np.asarray(current, dtype=np.float64)
    if spec.head == "dual":
        p1, p2 = o[..., 0], o[..., 1]
        desired = np.where(np.abs(p1) <= 0.5 * np.pi, p1, p2)
        delta = np.clip(wrap_pi(desired - cur), -spec.u_max, spec.u_max)
    elif spec.head == "classes":
        delta = spec.turn_offsets[np.argmax(o, axis=-1)]
    else:
        delta = np.clip(np.arctan2(o[..., 0], o[..., 1]), -spec.u_max, spec.u_max)
    return wrap_pi(cur + delta)


def desired_heading(spec: PolicySpec, outputs) -> np.ndarray:
    """Paper mode only: the unclipped heading the network asks for (used in the deviation)."""
    o = np.asarray(outputs, dtype=np.float64)
    return wrap_pi(np.where(np.abs(o[..., 0]) <= 0.5 * np.pi, o[..., 0], o[..., 1]))


def targets(spec: PolicySpec, labels, current) -> np.ndarray:
    """Training targets from label headings ``(N, M)`` and current headings ``(N, M)``.

    ``"dual"``: ``(N, M, 2)`` the label in both ranges; ``"classes"``: ``(N, M)`` int class of
    the label's turn; ``"sincos"``: ``(N, M, 2)`` sin and cos of the turn.
    """
    lab = np.asarray(labels, dtype=np.float64)
    delta = wrap_pi(lab - np.asarray(current, dtype=np.float64))
    if spec.head == "dual":
        return np.stack([wrap_pi(lab), wrap_2pi(lab)], axis=-1)
    if spec.head == "classes":
        width = 2.0 * spec.u_max / (spec.n_headings - 1)
        k = np.rint((delta + spec.u_max) / width).astype(np.int64)
        return np.clip(k, 0, spec.n_headings - 1)
    return np.stack([np.sin(delta), np.cos(delta)], axis=-1)


def own_bearing(local_positions, local_estimates) -> np.ndarray:
    """Bearing of its own estimate from each agent, ``(B, M)``."""
    lp = np.asarray(local_positions, dtype=np.float64)
    le = np.asarray(local_estimates, dtype=np.float64)
    m = lp.shape[1]
    own = lp[:, np.arange(m), np.arange(m)]
    d = le - own
    return np.arctan2(d[..., 1], d[..., 0])


__all__ = [
    "TWO_PI",
    "agent_order",
    "decode",
    "desired_heading",
    "encode",
    "full_view",
    "own_bearing",
    "targets",
]
