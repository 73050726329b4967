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
  own :math:`[r_a/R_h,\ \rho(r_a - R_l),\ \cos(u_a-\phi_a),\ \sin(u_a-\phi_a),\
  \mathrm{wrap}_\pi(u_a-\phi_a)/\pi]` and, per other UAV ``j``, :math:`[r_j/R_h,\
  \cos(\phi_j-\phi_a),\ \sin(\phi_j-\phi_a),\ \cos(u_j-\phi_a),\ \sin(u_j-\phi_a),\
  \rho(\|p_j-p_a\| - c_l)]` (``5 + 6(M-1)`` values), where
  :math:`\rho(d) = \exp(-\max(d, 0) / (5 v_0 T))` flags a nearly active constraint.

These numpy functions are the reference (and what training uses); the run-time policy
computes the same features and decoding in compiled kernels
(:mod:`aoaswarm.planners.dcag._kernels`, ``DCAGPolicy.decide(..., impl="numba")``), checked
against them by ``tests/learning/test_learning_kernels.py``.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from ...core.angles import dual_decode, wrap_2pi, wrap_pi
from ...errors import InputError
from .spec import PolicySpec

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


@lru_cache(maxsize=64)
def _indices(m: int):
    """Flat indices of ``(a, j)`` pairs: the others of each agent in index order, ``(M, M-1)``."""
    order = agent_order(m)
    flat = np.arange(m)[:, None] * m + order[:, 1:]
    return flat.reshape(-1)


def check_view(local_positions, local_headings, local_estimates):
    """Validated local views: contiguous float64 ``(B, M, M, 2)``, ``(B, M, M)``, ``(B, M, 2)``."""
    lp = np.ascontiguousarray(local_positions, dtype=np.float64)
    lh = np.ascontiguousarray(local_headings, dtype=np.float64)
    le = np.ascontiguousarray(local_estimates, dtype=np.float64)
    if lp.ndim != 4 or lp.shape[1] != lp.shape[2] or lp.shape[3] != 2:
        raise InputError(f"`local_positions` must have shape (B, M, M, 2), got {lp.shape}")
    b, m = lp.shape[:2]
    if lh.shape != (b, m, m):
        raise InputError(f"`local_headings` must have shape {(b, m, m)}, got {lh.shape}")
    if le.shape != (b, m, 2):
        raise InputError(f"`local_estimates` must have shape {(b, m, 2)}, got {le.shape}")
    return lp, lh, le


def as_complex(points) -> np.ndarray:
    """``(..., 2)`` float64 points as ``(...)`` complex numbers ``x + iy`` (a view if possible)."""
    p = np.ascontiguousarray(points, dtype=np.float64)
    return p.view(np.complex128)[..., 0]


def cis(angle) -> np.ndarray:
    """:math:`e^{i\\theta} = \\cos\\theta + i \\sin\\theta` (faster than ``np.exp(1j * x)``)."""
    a = np.asarray(angle, dtype=np.float64)
    out = np.empty(a.shape, dtype=np.complex128)
    np.cos(a, out=out.real)
    np.sin(a, out=out.imag)
    return out


def encode(spec: PolicySpec, local_positions, local_headings, local_estimates) -> np.ndarray:
    """Feature rows ``(B, M, F)`` (float64) of every agent from its own local view.

    Computed with complex numbers (positions ``x + iy``, directions :math:`e^{i\theta}`):
    relative angles are products with the conjugate of the reference direction, so the
    whole swarm costs a few dozen array operations whatever ``B`` and ``M`` are.
    """
    lp, lh, le = check_view(local_positions, local_headings, local_estimates)
    return encode_checked(spec, lp, lh, le)


@lru_cache(maxsize=64)
def _improved_layout(m: int):
    """Gather index ``(M * F,)`` into the per-run source row of :func:`encode_checked`, and
    the offsets subtracted before the proximity indicators ``(M * M + M,)``.

    Source row: ``w`` (``M * M`` pairs x [cos, sin of the relative bearing, cos, sin of the
    relative heading]), ``r / R_h`` (``M * M``), the indicators (``M * M`` pairs, then ``M``
    own range indicators) and the own wrapped relative heading / pi (``M``).
    """
    mm = m * m
    w0, r0, t0, a0 = 0, 4 * mm, 5 * mm, 6 * mm + m
    idx = []
    for a, row in enumerate(agent_order(m)):
        s = a * m + a
        idx += [r0 + s, t0 + mm + a, w0 + 4 * s + 2, w0 + 4 * s + 3, a0 + a]
        for j in row[1:]:
            q = a * m + j
            idx += [r0 + q, *range(w0 + 4 * q, w0 + 4 * q + 4), t0 + q]
    idx = np.array(idx, dtype=np.intp)
    idx.flags.writeable = False
    return idx


@lru_cache(maxsize=64)
def _offsets(m: int, c_low: float, r_low: float) -> np.ndarray:
    off = np.concatenate([np.full(m * m, c_low), np.full(m, r_low)])
    off.flags.writeable = False
    return off


def encode_checked(spec: PolicySpec, lp, lh, le, dtype=np.float64, cis_lh=None) -> np.ndarray:
    """:func:`encode` for inputs already validated (contiguous float64 of the right shapes).

    ``dtype``: of the returned features (``float32`` for onnxruntime: the same values as
    casting the float64 features). ``cis_lh``: :func:`cis` of ``lh`` if already computed.
    """
    b, m = lp.shape[:2]
    if m != spec.n_uavs:
        raise InputError(f"the view has {m} UAVs, the policy is for {spec.n_uavs}")
    zp = lp.view(np.complex128)[..., 0]  # (B, M, M): agent a's belief of UAV j
    dz = le.view(np.complex128) - zp  # estimate (B, M, 1) minus UAV j
    r = np.abs(dz)
    diag = slice(None, None, m + 1)  # the (a, a) entries of a flattened (M, M) block
    if spec.mode == "paper":
        others = _indices(m)
        phi = np.angle(dz)
        g = np.empty((b, m, m, 3))
        g[..., 0] = r * (1.0 / spec.r_high)
        g[..., 1] = wrap_pi(phi)
        g[..., 2] = wrap_2pi(phi)
        g = g.reshape(b, m * m, 3)
        out = np.empty((b, m, 3 * m), dtype=dtype)
        out[..., :3] = g[:, diag]
        out[..., 3:] = np.take(g, others, axis=1).reshape(b, m, 3 * (m - 1))
        return out
    mm = m * m
    src = np.empty((b, 6 * mm + 2 * m))  # the source row, see _improved_layout
    # w[..., 0] = e^{i phi_j} (unit vector toward the estimate), w[..., 1] = e^{i u_j}
    w = src[:, : 4 * mm].view(np.complex128).reshape(b, m, m, 2)
    np.divide(dz, r, out=w[..., 0])
    if cis_lh is None:
        np.cos(lh, out=w[..., 1].real)
        np.sin(lh, out=w[..., 1].imag)
    else:
        w[..., 1] = cis_lh
    w *= w.reshape(b, mm, 2)[:, diag, None, 0, None].conj()  # relative to the own bearing
    rs = src[:, 4 * mm : 5 * mm]
    np.multiply(r.reshape(b, mm), 1.0 / spec.r_high, out=rs)
    # proximity indicators: |p_j - p_a| - c_l for the pairs, r_a - R_l for the own range
    t = src[:, 5 * mm : 6 * mm + m]
    np.abs(zp - zp.reshape(b, mm)[:, diag, None], out=t[:, :mm].reshape(b, m, m))
    np.multiply(rs[:, diag], spec.r_high, out=t[:, mm:])
    t -= _offsets(m, spec.c_low, spec.r_low)
    np.maximum(t, 0.0, out=t)
    t *= -1.0 / (PROXIMITY_STEPS * spec.step)
    np.exp(t, out=t)
    wf = src[:, : 4 * mm].reshape(b, mm, 4)[:, diag]  # own (B, M, 4)
    ang = src[:, 6 * mm + m :]
    np.arctan2(wf[..., 3], wf[..., 2], out=ang)
    ang *= 1.0 / np.pi
    out = src.take(_improved_layout(m), axis=1).astype(dtype, copy=False)
    return out.reshape(b, m, spec.n_features)


def _wrap_pi(a: np.ndarray) -> np.ndarray:
    """:func:`~aoaswarm.core.angles.wrap_pi` of a float64 array (same values, fewer calls)."""
    w = np.pi - np.mod(np.pi - a, 2.0 * np.pi)
    low = w <= -np.pi
    if low.any():  # np.mod can return exactly 2*pi for tiny negative arguments
        w[low] += 2.0 * np.pi
    return w


@lru_cache(maxsize=64)
def _turn_offsets(u_max: float, n_headings: int) -> np.ndarray:
    t = np.linspace(-u_max, u_max, n_headings)  # = PolicySpec.turn_offsets
    t.flags.writeable = False
    return t


def decode(spec: PolicySpec, outputs, current) -> np.ndarray:
    r"""Next headings ``(B, M)`` in :math:`(-\pi, \pi]` from network outputs ``(B, M, O)``.

    - ``"dual"``: the circular mean of the two outputs read as angles
      (:func:`~aoaswarm.core.angles.dual_decode`), then turned toward at the turn limit. The
      paper's loss trains only the better of the two outputs per sample, so at run time either
      may be off; of the rules we measured (the output away from its own wrap point, the one
      deeper inside its continuous half, the circular mean) the mean deviates least.
    - ``"classes"``: the candidate turn of the largest logit.
    - ``"sincos"``: ``atan2(sin, cos)`` of the turn, clipped to :math:`\pm u_{max}`.
    """
    cur = np.asarray(current, dtype=np.float64)
    if spec.head == "classes":  # argmax is the same on float32 outputs (exact cast)
        k = np.asarray(outputs).argmax(axis=-1)
        return _wrap_pi(cur + _turn_offsets(spec.u_max, spec.n_headings)[k])
    o = np.asarray(outputs, dtype=np.float64)
    if spec.head == "dual":
        delta = np.clip(wrap_pi(dual_decode(o) - cur), -spec.u_max, spec.u_max)
    else:
        delta = np.clip(np.arctan2(o[..., 0], o[..., 1]), -spec.u_max, spec.u_max)
    return wrap_pi(cur + delta)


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
    "agent_order",
    "as_complex",
    "check_view",
    "cis",
    "decode",
    "encode",
    "encode_checked",
    "full_view",
    "own_bearing",
    "targets",
]
