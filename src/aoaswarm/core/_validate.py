"""Input validation shared by the numerical core (messages name the argument)."""

from __future__ import annotations

import numpy as np

from ..errors import InputError


def as_float_array(
    name: str, value, *, last_dims: tuple[int, ...] = (), check_finite: bool = True
) -> np.ndarray:
    """Convert ``value`` to a finite float64 array whose trailing shape is ``last_dims``.

    ``-1`` in ``last_dims`` accepts any size. Raises ``InputError`` naming ``name``.
    ``check_finite=False`` leaves the NaN/inf test to the caller (e.g. chunk by chunk).
    """
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"`{name}` must be numeric, got {type(value).__name__}") from exc
    nd = len(last_dims)
    if arr.ndim < nd:
        want = "(..., " + ", ".join("M" if d == -1 else str(d) for d in last_dims) + ")"
        raise InputError(f"`{name}` must have shape {want}, got {arr.shape}")
    for got, want in zip(arr.shape[arr.ndim - nd :], last_dims, strict=True):
        if want != -1 and got != want:
            wanted = "(..., " + ", ".join("M" if d == -1 else str(d) for d in last_dims) + ")"
            raise InputError(f"`{name}` must have shape {wanted}, got {arr.shape}")
    if check_finite and not np.all(np.isfinite(arr)):
        raise InputError(f"`{name}` contains NaN or inf")
    return arr


def positive_scalar(name: str, value, *, allow_zero: bool = False, unit: str = "") -> float:
    """Validate a finite positive (or non-negative) scalar; ``unit`` goes into the message."""
    if isinstance(value, bool | np.bool_):
        raise InputError(f"`{name}` must be a number, got {value!r}")
    try:
        x = float(value)
    except (TypeError, ValueError) as exc:
        raise InputError(f"`{name}` must be a number, got {value!r}") from exc
    if not np.isfinite(x) or x < 0 or (x == 0 and not allow_zero):
        kind = "non-negative" if allow_zero else "positive"
        raise InputError(
            f"`{name}` must be finite and {kind}{f' [{unit}]' if unit else ''}, got {value!r}"
        )
    return x


def positive_int(name: str, value) -> int:
    """Validate an integer >= 1 (integral floats such as ``3.0`` are accepted)."""
    if isinstance(value, bool | np.bool_ | str | bytes):
        raise InputError(f"`{name}` must be a positive integer, got {value!r}")
    if not isinstance(value, int | np.integer):
        try:
            if float(value) != int(value):
                raise ValueError
            value = int(value)
        except (TypeError, ValueError, OverflowError) as exc:
            raise InputError(f"`{name}` must be a positive integer, got {value!r}") from exc
    if value < 1:
        raise InputError(f"`{name}` must be a positive integer, got {value!r}")
    return int(value)
