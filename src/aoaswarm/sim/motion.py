r"""Pure motion step of the swarm and the emitter (paper eqs. 38 and 44).

Used by the engine (:mod:`aoaswarm.sim.engine`) with pre-drawn normals, and usable on its own
in the Gymnasium style ``state = motion_step(state, headings, rng, ...)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..dynamics.wind import DrydenWind


@dataclass(frozen=True)
class MotionState:
    """Physical state of ``B`` runs.

    Attributes
    ----------
    positions : ndarray, shape (B, M, 2)
    headings : ndarray, shape (B, M)
    emitter : ndarray, shape (B, 4)
        True emitter ``(x, y, vx, vy)`` (velocity 0 for a stationary emitter).
    gust : ndarray, shape (B, M), or None
        Last Dryden gust value :math:`\nu(k-1)` (None before the first step or without wind).
    """

    positions: np.ndarray
    headings: np.ndarray
    emitter: np.ndarray
    gust: np.ndarray | None = None


def motion_step(
    state: MotionState,
    headings,
    rng: np.random.Generator | None = None,
    *,
    speed: float,
    dt: float,
    wind: DrydenWind | None = None,
    normals=None,
) -> MotionState:
    r"""Advance the swarm and the emitter one step (pure: no input is modified).

    .. math::
        p_i(k+1) = p_i(k) + v_0 T [\cos u_i(k+1), \sin u_i(k+1)]^T + q_i(k), \qquad
        x_t(k+1) = F x_t(k)

    with the wind displacement :math:`q_i(k)` of eq. 44 from the gust
    :math:`\nu(k) = a\nu(k-1) + \sqrt{1-a^2} w(k)` (:math:`\nu(0) = w(0)`), zero without wind,
    and :math:`F` the constant-velocity transition.

    Parameters
    ----------
    headings : array_like, shape (B, M)
        New headings :math:`u(k+1)` [rad] (the caller enforces the turn limit).
    rng : numpy.random.Generator, optional
        Source of the gust normals :math:`w(k)` if ``normals`` is not given.
    normals : array_like, shape (B, M), optional
        Pre-drawn :math:`w(k)` (the engine's per-run streams).
    """
    u = np.asarray(headings, dtype=np.float64)
    p = state.positions
    step = speed * dt
    new = np.empty_like(p)
    new[..., 0] = p[..., 0] + step * np.cos(u)
    new[..., 1] = p[..., 1] + step * np.sin(u)
    gust = None
    if wind is not None:
        if normals is None:
            if rng is None:
                raise ValueError("`rng` or `normals` is needed for the wind gust")
            normals = rng.standard_normal(u.shape)
        w = np.asarray(normals, dtype=np.float64)
        gust = wind.initial(w) if state.gust is None else wind.step(state.gust, w, dt)
        new += wind.displacement(gust, dt)
    e = state.emitter.copy()
    e[..., :2] += dt * e[..., 2:]
    return MotionState(positions=new, headings=u.copy(), emitter=e, gust=gust)
