r"""Swarm constraints of the paper (eqs. 39-43, DESIGN section 6).

For the next positions :math:`p_i` and the current emitter estimate :math:`\hat x_t`:

- range: :math:`R_l \le \|p_i - \hat x_t\| \le R_h` (eqs. 40-41);
- anti-collision: :math:`\|p_i - p_j\| \ge c_l` (eq. 43);
- communication: :math:`\|p_i - p_j\| \le c_h` (eq. 42).

The turn limit (eq. 39) is enforced by the candidate set. The *violation* is the sum over
all of these of how far [m] each is exceeded; 0 means feasible.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core._validate import positive_scalar
from ..errors import InputError


@dataclass(frozen=True)
class Constraints:
    """Constraint set; distances in metres, ``u_max`` in radians."""

    u_max: float = np.deg2rad(15.0)
    r_low: float = 1000.0
    r_high: float = 20000.0
    c_low: float = 200.0
    c_high: float = 20000.0

    def __post_init__(self):
        for name in ("u_max", "r_low", "r_high", "c_low", "c_high"):
            unit = "rad" if name == "u_max" else "m"
            v = positive_scalar(name, getattr(self, name), allow_zero=True, unit=unit)
            object.__setattr__(self, name, v)
        check_turn_limit("u_max", self.u_max)
        if self.r_high <= self.r_low:
            raise InputError(f"`r_high` ({self.r_high}) must exceed `r_low` ({self.r_low})")
        if self.c_high <= self.c_low:
            raise InputError(f"`c_high` ({self.c_high}) must exceed `c_low` ({self.c_low})")


def check_turn_limit(name: str, u_max: float) -> float:
    """A turn limit per step in radians, in (0, pi]; the message gives both units."""
    if not 0.0 < u_max <= np.pi:
        raise InputError(
            f"`{name}` must be a turn limit in (0, pi] rad (0-180 deg), got {u_max!r} rad "
            f"({np.rad2deg(u_max):.4g} deg); convert degrees with numpy.deg2rad"
        )
    return u_max


def range_violation(positions, estimate, constraints: Constraints) -> np.ndarray:
    """Per-UAV range violation [m], shape ``(..., M)``."""
    p = np.asarray(positions, dtype=np.float64)
    e = np.asarray(estimate, dtype=np.float64)
    d = p - e[..., None, :]
    r = np.sqrt(d[..., 0] ** 2 + d[..., 1] ** 2)
    return np.maximum(constraints.r_low - r, 0.0) + np.maximum(r - constraints.r_high, 0.0)


def pair_distances(positions) -> np.ndarray:
    """Distances of all pairs i < j, shape ``(..., M*(M-1)/2)`` in the order (1,2), (1,3), ..."""
    p = np.asarray(positions, dtype=np.float64)
    i, j = np.triu_indices(p.shape[-2], k=1)
    d = p[..., i, :] - p[..., j, :]
    return np.sqrt(d[..., 0] ** 2 + d[..., 1] ** 2)


def pair_violation(positions, constraints: Constraints) -> np.ndarray:
    """Per-pair collision + communication violation [m], shape ``(..., M*(M-1)/2)``."""
    dist = pair_distances(positions)
    return np.maximum(constraints.c_low - dist, 0.0) + np.maximum(dist - constraints.c_high, 0.0)


def total_violation(positions, estimate, constraints: Constraints) -> np.ndarray:
    """Total violation [m] of all constraints, shape ``(...)``; 0 where feasible."""
    return range_violation(positions, estimate, constraints).sum(axis=-1) + pair_violation(
        positions, constraints
    ).sum(axis=-1)
