"""Angle wrapping and encodings (DESIGN section 2).

All functions are vectorized over arbitrary array shapes and work in radians.
"""

from __future__ import annotations

import numpy as np

TWO_PI = 2.0 * np.pi


def wrap_pi(angle):
    r"""Wrap angles to :math:`(-\pi, \pi]`."""
    a = np.asarray(angle, dtype=np.float64)
    w = np.pi - np.mod(np.pi - a, TWO_PI)
    # np.mod can return exactly 2*pi for tiny negative arguments, giving -pi
    w = np.where(w <= -np.pi, w + TWO_PI, w)
    return w if w.ndim else float(w)


def wrap_2pi(angle):
    r"""Wrap angles to :math:`[0, 2\pi)`."""
    a = np.asarray(angle, dtype=np.float64)
    w = np.mod(a, TWO_PI)
    # np.mod can return exactly 2*pi for tiny negative inputs
    w = np.where(w >= TWO_PI, 0.0, w)
    return w if w.ndim else float(w)


def angle_diff(a, b):
    r"""Wrapped difference :math:`\mathrm{wrap}_\pi(a - b)` in :math:`(-\pi, \pi]`."""
    return wrap_pi(np.asarray(a, dtype=np.float64) - np.asarray(b, dtype=np.float64))


def abs_angle_diff(a, b):
    r"""Absolute wrapped difference in :math:`[0, \pi]`."""
    return np.abs(angle_diff(a, b))


def subtended_angle(a, b):
    r"""Subtended angle between two bearings, :math:`|\mathrm{wrap}_\pi(a-b)| \in [0, \pi]`."""
    return abs_angle_diff(a, b)


def dual_encode(angle) -> np.ndarray:
    r"""Paper encoding: the angle in both ranges, ``(..., 2)``.

    Entries: the angle wrapped to :math:`(-\pi,\pi]` and to :math:`[0,2\pi)`.
    """
    a = np.asarray(angle, dtype=np.float64)
    return np.stack([np.asarray(wrap_pi(a)), np.asarray(wrap_2pi(a))], axis=-1)


def dual_decode(encoded) -> np.ndarray:
    r"""Inverse of :func:`dual_encode`: circular mean of the two representations.

    The two entries of the last axis are read as angles (any range) and combined by the
    mean of their unit vectors, result in :math:`(-\pi, \pi]`.
    """
    e = np.asarray(encoded, dtype=np.float64)
    s = np.sin(e).sum(axis=-1)
    c = np.cos(e).sum(axis=-1)
    return np.arctan2(s, c)


def dual_deviation(predicted, target):
    r"""Paper loss: the smaller wrapped deviation of the two representations.

    ``predicted`` is ``(..., 2)`` (outputs in the :math:`[-\pi,\pi]` and :math:`[0,2\pi]`
    ranges), ``target`` is ``(...)``. Each predicted entry is compared with the target
    expressed in the same range *without* wrapping the difference (this is why the paper
    uses two ranges), and the smaller absolute deviation is returned.
    """
    p = np.asarray(predicted, dtype=np.float64)
    t = np.asarray(target, dtype=np.float64)
    d1 = np.abs(p[..., 0] - np.asarray(wrap_pi(t)))
    d2 = np.abs(p[..., 1] - np.asarray(wrap_2pi(t)))
    return np.minimum(d1, d2)


def sincos_encode(angle) -> np.ndarray:
    """Encode angles as ``(..., 2)`` = (sin, cos)."""
    a = np.asarray(angle, dtype=np.float64)
    return np.stack([np.sin(a), np.cos(a)], axis=-1)


def sincos_decode(encoded) -> np.ndarray:
    r"""Inverse of :func:`sincos_encode` (need not be normalized), in :math:`(-\pi, \pi]`."""
    e = np.asarray(encoded, dtype=np.float64)
    return np.arctan2(e[..., 0], e[..., 1])


def bearing(sensors, emitter) -> np.ndarray:
    r"""Bearing of the emitter from each sensor, :math:`\phi_i = \mathrm{atan2}(y_t-y_i, x_t-x_i)`.

    Parameters
    ----------
    sensors : array_like, shape (..., M, 2)
    emitter : array_like, shape (..., 2)

    Returns
    -------
    ndarray, shape (..., M)
    """
    s = np.asarray(sensors, dtype=np.float64)
    t = np.asarray(emitter, dtype=np.float64)
    d = t[..., None, :] - s
    return np.arctan2(d[..., 1], d[..., 0])
