r"""UAV kinematics (paper eq. 38) and candidate headings (the paper's :math:`\vartheta`, eq. 36).

.. math:: p_i(k+1) = p_i(k) + v_0 T [\cos u_i(k+1), \sin u_i(k+1)]^T
"""

from __future__ import annotations

import numpy as np

from ..core.angles import wrap_pi
from ..errors import InputError


def advance(positions, headings, *, speed: float, dt: float) -> np.ndarray:
    """Next positions ``(..., M, 2)`` after flying ``dt`` seconds at ``speed`` along ``headings``.

    Parameters
    ----------
    positions : array_like, shape (..., M, 2)
    headings : array_like, shape (..., M)
        New headings :math:`u_i(k+1)` [rad].
    """
    p = np.asarray(positions, dtype=np.float64)
    u = np.asarray(headings, dtype=np.float64)
    step = speed * dt
    out = np.empty(np.broadcast_shapes(p.shape, (*u.shape, 2)))
    out[..., 0] = p[..., 0] + step * np.cos(u)
    out[..., 1] = p[..., 1] + step * np.sin(u)
    return out


def candidate_headings(headings, *, u_max: float, n_headings: int) -> np.ndarray:
    r"""Candidate next headings :math:`u_i(k) + \mathrm{linspace}(-u_{max}, u_{max}, n)`.

    Returns
    -------
    ndarray, shape (..., M, n_headings), wrapped to :math:`(-\pi, \pi]`.
    """
    if n_headings < 1:
        raise InputError(f"`n_headings` must be >= 1, got {n_headings}")
    offsets = np.linspace(-u_max, u_max, n_headings) if n_headings > 1 else np.zeros(1)
    return wrap_pi(np.asarray(headings, dtype=np.float64)[..., None] + offsets)


def clip_turn(current, desired, *, u_max: float) -> np.ndarray:
    """Turn from ``current`` toward ``desired`` by at most ``u_max`` (shortest way)."""
    cur = np.asarray(current, dtype=np.float64)
    delta = np.clip(wrap_pi(np.asarray(desired, dtype=np.float64) - cur), -u_max, u_max)
    return wrap_pi(cur + delta)


def turn_toward(current, command, *, u_max: float) -> np.ndarray:
    """Next heading of a UAV flying toward a commanded heading: the command itself when it is
    within ``u_max`` of ``current``, else ``current`` turned by ``u_max`` toward it.

    The central command link (:class:`aoaswarm.sim.comms.CommandLink`) and the delay-aware
    planners' prediction of it (:mod:`aoaswarm.planners.pending`) share this one rule.
    """
    cur = np.asarray(current, dtype=np.float64)
    cmd = np.asarray(command, dtype=np.float64)
    dev = np.abs(wrap_pi(cmd - cur))
    return np.where(dev <= u_max, cmd, clip_turn(cur, cmd, u_max=u_max))
