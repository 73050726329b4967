"""Kernel choice for the public Fisher functions: one numpy pass, chunks, or compiled.

:func:`evaluate` is the one driver behind :func:`~aoaswarm.core.fisher.trace_crlb`,
:func:`~aoaswarm.core.fisher.det_fim`, :func:`~aoaswarm.core.fisher.max_eig_crlb` and
:func:`~aoaswarm.core.fisher.information_sums` (hence ``fim`` and ``crlb``). All three
kernels give the same bits for a configuration (tested), so the choice changes only the
speed. Inputs are validated for shape first; NaN/inf and a receiver on the emitter are looked
for only in configurations whose result is not finite (they always make it so).
"""

from __future__ import annotations

import math
import sys

import numpy as np

from ..errors import InputError
from . import fisher as _f
from ._validate import as_float_array, positive_int
from .noise import ConstantNoise, RangeDependentNoise

KERNELS = ("auto", "numpy", "chunked", "compiled")
OUTPUTS = ("trace", "det", "max_eig", "det_fim", "sums")
_KERNEL_MODULE = "aoaswarm.core._fisher_kernels"
_compiled_unavailable = False
_numpy_evals = 0  # receiver evaluations done by the numpy kernels in this process (auto)


def _noise_params(noise):
    """``(kind, p0, p1, p2)`` of the compiled kernel, or ``None`` (no closed form there)."""
    if type(noise) is RangeDependentNoise:
        return 0, noise.r0 * noise.r0, 1.0 / noise.beta, 1.0 / noise.floor
    if type(noise) is ConstantNoise:
        return 1, noise.sigma**2, 0.0, 0.0
    return None


def _load_compiled():
    """The compiled kernel module, or ``None`` where numba cannot be imported."""
    global _compiled_unavailable
    if _compiled_unavailable:
        return None
    try:
        from . import _fisher_kernels
    except ImportError:  # pragma: no cover - numba is a dependency
        _compiled_unavailable = True
        return None
    return _fisher_kernels


def compiled_loaded() -> bool:
    """Whether this process has loaded the compiled kernel (then small batches use it too)."""
    return _KERNEL_MODULE in sys.modules


def kernel_for(configs: int, receivers: int, noise) -> str:
    """The kernel that the public functions use for a batch: ``numpy``, ``chunked`` or ``compiled``.

    ``compiled`` (numba) for a noise model it has a closed form of, once this batch and the
    receiver evaluations (``configs x receivers``) that the numpy kernels have done in this
    process reach :data:`~aoaswarm.core.fisher.COMPILED_MIN_EVALS` (then loading the
    compiled kernel costs less than the numpy work it replaces), and from then on (or once
    something else has loaded it) for every batch of at least
    :data:`~aoaswarm.core.fisher.COMPILED_WARM_MIN_EVALS` evaluations; else ``chunked``
    from :data:`~aoaswarm.core.fisher.CHUNK_MIN` configurations, else ``numpy`` (one pass).
    """
    global _numpy_evals
    evals = configs * receivers
    if (
        not _compiled_unavailable
        and evals >= _f.COMPILED_WARM_MIN_EVALS
        and _noise_params(noise) is not None
        and (_numpy_evals + evals >= _f.COMPILED_MIN_EVALS or compiled_loaded())
    ):
        return "compiled"
    _numpy_evals += evals
    return "chunked" if configs >= _f.CHUNK_MIN else "numpy"


def evaluate(
    sensors,
    emitter,
    noise,
    *,
    samples=1,
    variance_term=True,
    output="trace",
    check=True,
    kernel="auto",
    chunk=None,
):
    """A Fisher criterion (or the sums) of every configuration, by the chosen kernel.

    Parameters
    ----------
    sensors : array_like, shape (..., M, 2)
    emitter : array_like, shape (..., 2)
    noise : NoiseModel
    output : {"trace", "det", "max_eig", "det_fim", "sums"}
        tr / det / largest eigenvalue of the CRLB (``inf`` where singular), det J (clipped
        at 0), or the sums ``(C, X, Y)`` (a tuple).
    check : bool
        Validate (``False``: inputs already validated; a bad one gives non-finite values).
    kernel : {"auto", "numpy", "chunked", "compiled"}
        ``auto`` = :func:`kernel_for`; ``compiled`` falls back to ``chunked`` for a noise
        model without a closed form in the compiled kernel.
    chunk : int, optional
        Configurations per chunk of the chunked kernel (default ``fisher.DEFAULT_CHUNK``).

    Returns
    -------
    ndarray, shape (...), or a tuple of three for ``output="sums"``
    """
    _f._check_noise(noise)
    if output not in OUTPUTS:
        raise InputError(f"`output` must be one of {OUTPUTS}, got {output!r}")
    if kernel not in KERNELS:
        raise InputError(f"`kernel` must be one of {KERNELS}, got {kernel!r}")
    chunk = _f.DEFAULT_CHUNK if chunk is None else positive_int("chunk", chunk)
    if check:
        samples = positive_int("samples", samples)
        s, t = _f._validated(sensors, emitter, check_finite=False)
    else:
        s, t = np.asarray(sensors, dtype=np.float64), np.asarray(emitter, dtype=np.float64)
    batch = np.broadcast_shapes(s.shape[:-2], t.shape[:-1])
    m = s.shape[-2]
    n = math.prod(batch)
    if kernel == "auto":
        kernel = kernel_for(n, m, noise)
    if kernel == "numpy":
        return _f._numpy_pass(s, t, noise, samples, variance_term, output, check)
    s = np.ascontiguousarray(np.broadcast_to(s, (*batch, m, 2)).reshape(-1, m, 2))
    t = np.ascontiguousarray(np.broadcast_to(t, (*batch, 2)).reshape(-1, 2))
    params = _noise_params(noise)
    module = _load_compiled() if kernel == "compiled" and params is not None else None
    if module is not None:
        out = np.empty((n, 3 if output == "sums" else 1))
        module.evaluate(
            s, t, out, module.MODES[output], *params, float(samples), bool(variance_term)
        )
        if output != "sums":
            out = out[:, 0]
    else:
        out = _chunked(s, t, noise, samples, variance_term, output, chunk)
    if check:
        bad = ~np.isfinite(out)
        if bad.ndim == 2:
            bad = bad.any(axis=1)
        if bad.any():
            _raise_for_rows(s, t, np.flatnonzero(bad), batch)
    if output == "sums":
        return tuple(out[:, k].reshape(batch) for k in range(3))
    return out.reshape(batch)


def _chunked(s, t, noise, samples, variance_term, output, chunk):
    """The numpy kernel chunk by chunk over flat ``s`` ``(n, M, 2)``, ``t`` ``(n, 2)``."""
    n, m = s.shape[0], s.shape[1]
    out = np.empty((n, 3) if output == "sums" else n)
    # receiver-major offset buffers, reused by every chunk (they stay warm in cache)
    width = min(chunk, n)
    buf_x, buf_y = np.empty((m, width)), np.empty((m, width))
    for i in range(0, n, chunk):
        sl = slice(i, i + chunk)
        k = min(chunk, n - i)
        dx, dy = buf_x[:, :k], buf_y[:, :k]
        np.subtract(t[sl, 0], s[sl, :, 0].T, out=dx)
        np.subtract(t[sl, 1], s[sl, :, 1].T, out=dy)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            C, X, Y, _ = _f._sums(dx, dy, noise, variance_term)
            if samples != 1:
                C, X, Y = samples * C, samples * X, samples * Y
            res = _f._from_sums(C, X, Y, output)
        if output == "sums":
            out[sl, 0], out[sl, 1], out[sl, 2] = res
        else:
            out[sl] = res
    return out


def _raise_for_rows(s, t, rows, batch) -> None:
    """Raise the ValueError that the configurations ``rows`` (non-finite results) deserve."""
    dx = t[rows, None, 0] - s[rows, :, 0]
    dy = t[rows, None, 1] - s[rows, :, 1]
    r2 = dx * dx + dy * dy
    zero = np.argwhere(r2 == 0.0)
    if zero.size:
        row = int(zero[0, 0])
        _f._raise_on_emitter(r2[row : row + 1], offset=int(rows[row]), batch=batch)
    as_float_array("sensors", s[rows])
    as_float_array("emitter", t[rows])
