r"""Internals shared by the batch estimators: validation, guarded geometry, 2x2 algebra.

Nothing here is public API. Shapes: batch ``(...)`` flattened to ``B`` inside the solvers,
``M`` bearings (the sensors of many time steps may be stacked along ``M``).
"""

from __future__ import annotations

import numpy as np

from ..core._validate import as_float_array, positive_int
from ..core.fisher import SINGULAR_RTOL, crlb_of
from ..core.noise import NoiseModel
from ..errors import InputError

#: ranges below this [m] are treated as "estimate on the sensor" (bearing undefined)
MIN_RANGE = 1e-6

#: status codes of :class:`~aoaswarm.estimators.base.EstimateResult`
CONVERGED, MAX_ITER, DEGENERATE, INVALID = 0, 1, 2, 3
STATUS_TEXT = {
    CONVERGED: "converged",
    MAX_ITER: "iteration limit reached",
    DEGENERATE: "singular or degenerate geometry",
    INVALID: "invalid input",
}


def check_noise(noise, *, required: bool = True) -> NoiseModel | None:
    if noise is None and not required:
        return None
    if not isinstance(noise, NoiseModel):
        raise InputError(f"`noise` must be a NoiseModel, got {type(noise).__name__}")
    return noise


def check_inputs(sensors, bearings):
    """Validate and broadcast ``sensors (..., M, 2)`` and ``bearings (..., M)``.

    Returns the batch shape and the arrays flattened to ``(B, M, 2)`` and ``(B, M)``.
    """
    s = as_float_array("sensors", sensors, last_dims=(-1, 2))
    z = as_float_array("bearings", bearings, last_dims=(-1,))
    if s.shape[-2] < 1:
        raise InputError(f"`sensors` must hold at least one sensor, got shape {s.shape}")
    if s.shape[-2] != z.shape[-1]:
        raise InputError(
            f"`bearings` has {z.shape[-1]} entries per batch element but `sensors` has "
            f"{s.shape[-2]} sensors (shapes {z.shape} and {s.shape})"
        )
    try:
        batch = np.broadcast_shapes(s.shape[:-2], z.shape[:-1])
    except ValueError as exc:
        raise InputError(
            f"batch shapes of `sensors` {s.shape[:-2]} and `bearings` {z.shape[:-1]} "
            "do not broadcast"
        ) from exc
    m = s.shape[-2]
    s = np.broadcast_to(s, (*batch, m, 2)).reshape(-1, m, 2)
    z = np.broadcast_to(z, (*batch, m)).reshape(-1, m)
    return batch, s, z


def check_per_bearing(name: str, value, batch, m: int, *, nonnegative: bool = True):
    """Validate an optional per-bearing array (weights, scatter), flattened to ``(B, M)``."""
    a = as_float_array(name, value, last_dims=(-1,))
    if a.shape[-1] != m:
        raise InputError(f"`{name}` must have shape (..., {m}), got {a.shape}")
    try:
        a = np.broadcast_to(a, (*batch, m))
    except ValueError as exc:
        raise InputError(
            f"`{name}` of shape {a.shape} does not broadcast to {(*batch, m)}"
        ) from exc
    if nonnegative and np.any(a < 0):
        raise InputError(f"`{name}` must be non-negative")
    return a.reshape(-1, m)


def check_point(name: str, value, batch):
    """Validate a point ``(..., 2)`` broadcastable to ``batch``, flattened to ``(B, 2)``."""
    x = as_float_array(name, value, last_dims=(2,))
    try:
        x = np.broadcast_to(x, (*batch, 2))
    except ValueError as exc:
        raise InputError(
            f"`{name}` of shape {x.shape} does not broadcast to {(*batch, 2)}"
        ) from exc
    return np.array(x.reshape(-1, 2))


def check_samples(samples) -> int:
    return positive_int("samples", samples)


def offsets(x, s):
    """Offsets ``x - s`` ``(B, M, 2)`` split in components, and guarded squared ranges.

    Returns ``dx, dy, r2, on_sensor`` where ``r2 >= MIN_RANGE**2`` everywhere and
    ``on_sensor`` marks the ranges that were raised to that floor.
    """
    dx = x[:, None, 0] - s[..., 0]
    dy = x[:, None, 1] - s[..., 1]
    r2 = dx * dx + dy * dy
    on = r2 < MIN_RANGE * MIN_RANGE
    return dx, dy, np.maximum(r2, MIN_RANGE * MIN_RANGE), on


def residuals(cos_z, sin_z, dx, dy):
    r"""Wrapped bearing residuals :math:`\mathrm{wrap}_\pi(\hat\phi_i - \phi_i(x))`.

    Computed as :math:`\mathrm{atan2}(\sin(\hat\phi-\phi), \cos(\hat\phi-\phi))` from the
    measured unit vectors and the offsets, so no bearing of ``x`` is formed and no wrap is
    needed.
    """
    return np.arctan2(sin_z * dx - cos_z * dy, cos_z * dx + sin_z * dy)


def bearing_information(dx, dy, r2, var_mean):
    r"""Per-bearing Fisher information terms of the bearing part, summed over ``M``.

    :math:`\sum_i \nabla\phi_i\nabla\phi_i^T/\sigma_i^2` with :math:`\nabla\phi_i =
    (-\Delta y_i, \Delta x_i)/r_i^2`; returns the components ``(a, b, c)`` of the symmetric
    2x2 matrix, each ``(B,)``.
    """
    w = 1.0 / (var_mean * r2 * r2)
    return (w * dy * dy).sum(-1), -(w * dx * dy).sum(-1), (w * dx * dx).sum(-1)


def information(s, x, noise: NoiseModel, samples: int, *, variance_term: bool):
    r"""Fisher information :math:`J` ``(B, 2, 2)`` at ``x (B, 2)`` (guarded, never raises).

    ``samples`` bearing samples per row of ``s``; with ``variance_term`` the information of
    the range-dependent variance :math:`N h_i v_i v_i^T` is added (DESIGN section 4).
    """
    dx, dy, r2, _ = offsets(x, s)
    r = np.sqrt(r2)
    a, b, c = bearing_information(dx, dy, r2, noise.variance(r) / samples)
    if variance_term:
        h = samples * noise.range_information(r) / r2  # h_i v v^T with v = d / r
        a = a + (h * dx * dx).sum(-1)
        b = b + (h * dx * dy).sum(-1)
        c = c + (h * dy * dy).sum(-1)
    return sym(a, b, c)


def sym(a, b, c):
    """Stack symmetric 2x2 components ``(B,)`` into ``(B, 2, 2)``."""
    out = np.empty((*np.shape(a), 2, 2))
    out[..., 0, 0] = a
    out[..., 0, 1] = out[..., 1, 0] = b
    out[..., 1, 1] = c
    return out


def singular(a, b, c):
    """Whether symmetric PSD 2x2 matrices ``[[a, b], [b, c]]`` are numerically singular."""
    det = a * c - b * b
    tr = a + c
    return ~(det > SINGULAR_RTOL * tr * tr) | ~np.isfinite(det)


def solve_sym(a, b, c, p, q):
    """Solve ``[[a, b], [b, c]] x = (p, q)`` for each batch element; singular rows give 0."""
    det = a * c - b * b
    bad = singular(a, b, c)
    inv = 1.0 / np.where(bad, 1.0, det)
    x0 = np.where(bad, 0.0, (c * p - b * q) * inv)
    x1 = np.where(bad, 0.0, (a * q - b * p) * inv)
    return x0, x1, bad


def covariance(J):
    """Inverse of information ``(B, 2, 2)``; ``inf`` where singular (fisher.crlb_of)."""
    return crlb_of(J)


def message(status) -> str:
    """One-line summary of a status array, e.g. ``"converged: 999; iteration limit: 1"``."""
    st = np.asarray(status).ravel()
    if st.size == 0:
        return "empty batch"
    parts = []
    for code, text in STATUS_TEXT.items():
        n = int(np.count_nonzero(st == code))
        if n:
            parts.append(f"{text}: {n}")
    return "; ".join(parts)
