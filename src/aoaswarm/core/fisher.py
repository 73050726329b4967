r"""Fisher information and CRLB of AOA localization (paper eqs. 3-15, DESIGN section 4).

Per bearing sample, with :math:`u_i = (-\sin\phi_i, \cos\phi_i)` and
:math:`v_i = (\cos\phi_i, \sin\phi_i)`,

.. math::
    J = \sum_i g_i\, u_i u_i^T + h_i\, v_i v_i^T, \qquad
    g_i = \frac{1}{\sigma_i^2 r_i^2}, \qquad
    h_i = \frac{1}{2}\left(\frac{\partial_r\sigma_i^2}{\sigma_i^2}\right)^2

and ``samples`` independent samples multiply :math:`J`. With :math:`c_i = g_i + h_i`,
:math:`d_i = h_i - g_i`, :math:`C = \sum c_i`, :math:`X = \sum d_i\cos 2\phi_i`,
:math:`Y = \sum d_i \sin 2\phi_i`:

.. math::
    J = \tfrac12\begin{bmatrix} C + X & Y \\ Y & C - X\end{bmatrix},\quad
    \det J = \tfrac14 (C^2 - X^2 - Y^2),\quad
    \operatorname{tr} J^{-1} = \frac{4C}{C^2 - X^2 - Y^2}.

Shapes: sensors ``(..., M, 2)``, emitter ``(..., 2)``, FIMs ``(..., 2, 2)``; every function
broadcasts over leading batch dimensions. Singular information gives ``inf`` (never NaN).

Speed: the public functions pick their kernel from the batch size themselves (see
:func:`kernel_for`): one numpy pass for small batches, cache-sized chunks from
:data:`CHUNK_MIN` configurations, and the compiled kernel of
:mod:`aoaswarm.core._fisher_kernels` (numba, bit-identical to the numpy kernel, which stays
the reference) from :data:`COMPILED_MIN_EVALS` receiver evaluations or once it is loaded.
:func:`information_sums` and :func:`coefficients` take ``check=False`` for inputs the caller
has validated. The sums are formed from the offsets without trigonometry:
:math:`d_i \cos 2\phi_i = w_i (\Delta x_i^2 - \Delta y_i^2)` and :math:`d_i \sin 2\phi_i =
2 w_i \Delta x_i \Delta y_i` with :math:`w_i = d_i / r_i^2`, receiver-major (``(M, ...)``)
so that every operation runs over long contiguous rows.
"""

from __future__ import annotations

import warnings

import numpy as np

from ..errors import InputError
from ._validate import as_float_array, positive_int
from .noise import NoiseModel

#: relative determinant (4 det J / C^2) at or below which J is treated as singular
SINGULAR_RTOL = 1e-12

CRITERIA = ("trace", "det", "max_eig")

#: configurations per chunk of the chunked numpy kernel; ~0.3 MB per temporary at M = 8
DEFAULT_CHUNK = 4096

#: batch size (configurations) from which the numpy path runs in chunks (below one chunk
#: both are the same computation; measured: BENCHMARKS.md, fisher)
CHUNK_MIN = DEFAULT_CHUNK

#: receiver evaluations (this batch plus what the numpy kernels have done in this process)
#: from which the public functions load the compiled kernel: numba's import and the cached
#: kernel cost ~0.6 s once per process (quiet VM), what the chunked numpy kernel needs for ~3e7
#: evaluations (BENCHMARKS.md, fisher); once loaded it serves every batch from
#: :data:`COMPILED_WARM_MIN_EVALS` evaluations (it is faster at every size measured)
COMPILED_MIN_EVALS = 30_000_000
COMPILED_WARM_MIN_EVALS = 1


def _check_noise(noise) -> NoiseModel:
    if not isinstance(noise, NoiseModel):
        raise InputError(f"`noise` must be a NoiseModel, got {type(noise).__name__}")
    return noise


def _check_criterion(criterion) -> str:
    if criterion not in CRITERIA:
        raise InputError(f"`criterion` must be one of {CRITERIA}, got {criterion!r}")
    return criterion


def _validated(sensors, emitter, *, check_finite=True):
    """Validated float arrays ``(..., M, 2)`` and ``(..., 2)`` with broadcastable batches."""
    s = as_float_array("sensors", sensors, last_dims=(-1, 2), check_finite=check_finite)
    t = as_float_array("emitter", emitter, last_dims=(2,), check_finite=check_finite)
    if s.shape[-2] < 1:
        raise InputError(f"`sensors` must hold at least one sensor, got shape {s.shape}")
    try:
        np.broadcast_shapes(s.shape[:-2], t.shape[:-1])
    except ValueError as exc:
        raise InputError(
            f"batch shapes of `sensors` {s.shape[:-2]} and `emitter` {t.shape[:-1]} "
            "do not broadcast"
        ) from exc
    return s, t


def _raise_on_emitter(r2, *, rows: bool = False, offset: int = 0, batch=None) -> None:
    """Raise the ValueError for the first zero in ``r2`` (naming sensor and batch index).

    ``r2`` is ``(..., M)``, or receiver-major ``(M, ...)`` when ``rows``; a chunk ``(M, n)``
    of a flattened ``batch`` starting at ``offset`` when ``batch`` is given.
    """
    idx = [int(i) for i in np.argwhere(r2 == 0.0)[0]]
    sensor, lead = (idx[0], idx[1:]) if rows else (idx[-1], idx[:-1])
    if batch is not None:
        lead = [int(i) for i in np.unravel_index(offset + lead[0], batch)] if batch else []
    where = f" (batch index {tuple(lead)})" if lead else ""
    raise InputError(
        f"`sensors` index {sensor}{where} lies exactly on the emitter (range 0); "
        "the bearing is undefined"
    )


def _offsets(sensors, emitter, *, check: bool = True):
    """Offsets ``dx, dy`` (emitter minus sensor) and squared ranges ``r2``, each ``(..., M)``."""
    if check:
        s, t = _validated(sensors, emitter)
    else:
        s, t = np.asarray(sensors, dtype=np.float64), np.asarray(emitter, dtype=np.float64)
    dx = t[..., None, 0] - s[..., 0]
    dy = t[..., None, 1] - s[..., 1]
    r2 = dx * dx + dy * dy
    if check and not r2.all():
        _raise_on_emitter(r2)
    return dx, dy, r2


def _offsets_rows(s, t):
    """Receiver-major offsets ``dx, dy`` of shape ``(M, ...)`` (emitter minus sensor)."""
    batch = np.broadcast_shapes(s.shape[:-2], t.shape[:-1])
    # sensors (..., M, 2) -> (M, ...) with the batch left-padded to the broadcast rank
    s = s.reshape((1,) * (len(batch) + 2 - s.ndim) + s.shape)
    out = []
    for k in range(2):
        d = np.empty((s.shape[-2], *batch))
        np.subtract(t[..., k], np.moveaxis(s[..., k], -1, 0), out=d)
        out.append(d)
    return out


def _rowsum(a):
    """Sum over the first (receiver) axis by a fixed pairwise tree (depends on M only)."""
    if a.shape[0] == 1:
        return a[0].copy()
    while a.shape[0] > 1:
        half = a.shape[0] // 2
        top = a[:half] + a[half : 2 * half]
        if a.shape[0] % 2:
            top[-1] += a[-1]
        a = top
    return a[0]


def _sums(dx, dy, noise, variance_term, *, check=False):
    r"""Per-sample :math:`(C, X, Y)` and :math:`r^2` from receiver-major offsets ``(M, ...)``.

    The hot kernel. Every operation is elementwise on contiguous rows, and the sums over
    receivers follow a fixed order (never BLAS), so a configuration gives bit-identical sums
    in any batch or chunk (serial and parallel runs agree exactly). ``check`` raises for a
    zero range; ``dx`` and ``dy`` are overwritten.
    """
    # in place where possible: few live temporaries keep the chunk in cache
    p = dx * dx
    dx *= dy  # dx y
    dy *= dy
    r2 = p + dy
    p -= dy  # dx^2 - dy^2
    if check and not r2.all():
        _raise_on_emitter(r2, rows=True)
    c, w = noise.sum_terms(r2, variance_term=variance_term)  # w = d / r^2
    p *= w  # d cos(2 phi)
    dx *= w  # d sin(2 phi) / 2
    return _rowsum(c), _rowsum(p), 2.0 * _rowsum(dx), r2


def coefficients(sensors, emitter, noise, *, samples=1, variance_term=True, check=True):
    r"""Per-receiver information coefficients.

    Parameters
    ----------
    sensors : array_like, shape (..., M, 2)
    emitter : array_like, shape (..., 2)
    noise : NoiseModel
    samples : int
        Bearing samples per receiver; every coefficient is multiplied by it.
    variance_term : bool
        Include :math:`h_i` (otherwise it is 0).
    check : bool
        Validate the inputs (pass ``False`` only for inputs already validated).

    Returns
    -------
    g, h, c, d : ndarray, shape (..., M)
        Bearing information :math:`g_i`, range-variance information :math:`h_i` (0 when
        ``variance_term`` is false), :math:`c_i = g_i + h_i`, :math:`d_i = h_i - g_i`, each
        already multiplied by ``samples``.
    cos2, sin2 : ndarray, shape (..., M)
        :math:`\cos 2\phi_i`, :math:`\sin 2\phi_i`.
    """
    _check_noise(noise)
    n = positive_int("samples", samples) if check else samples
    dx, dy, r2 = _offsets(sensors, emitter, check=check)
    g, h = noise.information_terms(r2, variance_term=variance_term)
    g = n * g
    h = np.zeros_like(g) if h is None else n * h
    cos2 = (dx * dx - dy * dy) / r2
    sin2 = 2.0 * dx * dy / r2
    return g, h, g + h, h - g, cos2, sin2


def information_sums(sensors, emitter, noise, *, samples=1, variance_term=True, check=True):
    r"""The sums :math:`(C, X, Y)` that determine :math:`J`, each of shape ``(...)``.

    :math:`C = N\sum_i c_i`, :math:`X = N\sum_i d_i \cos 2\phi_i`,
    :math:`Y = N\sum_i d_i \sin 2\phi_i` for ``samples`` :math:`= N`. With ``check=False``
    nothing is validated, and a sensor on the emitter gives non-finite sums silently (the
    criteria then report ``inf``).
    """
    return evaluate(
        sensors,
        emitter,
        noise,
        samples=samples,
        variance_term=variance_term,
        output="sums",
        check=check,
    )


def _numpy_pass(s, t, noise, samples, variance_term, output, check):
    """The reference numpy kernel over the whole batch in one pass (validated ``s``, ``t``)."""
    if check:
        s, t = as_float_array("sensors", s), as_float_array("emitter", t)
        C, X, Y, _ = _sums(*_offsets_rows(s, t), noise, variance_term, check=True)
    else:
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            C, X, Y, _ = _sums(*_offsets_rows(s, t), noise, variance_term)
    if samples != 1:
        C, X, Y = samples * C, samples * X, samples * Y
    return _from_sums(C, X, Y, output)


def _from_sums(C, X, Y, output):
    """What ``output`` asks for from the sums (see :func:`evaluate`)."""
    if output == "sums":
        return C, X, Y
    if output == "det_fim":
        return np.maximum(0.25 * (C * C - X * X - Y * Y), 0.0)
    with np.errstate(invalid="ignore", over="ignore"):
        return criterion_from_sums(C, X, Y, output)


def fim_from_sums(C, X, Y) -> np.ndarray:
    r""":math:`J = \frac12[[C+X, Y],[Y, C-X]]`, shape ``(..., 2, 2)``."""
    C, X, Y = np.broadcast_arrays(*(np.asarray(v, dtype=np.float64) for v in (C, X, Y)))
    out = np.empty((*C.shape, 2, 2))
    out[..., 0, 0] = 0.5 * (C + X)
    out[..., 1, 1] = 0.5 * (C - X)
    out[..., 0, 1] = out[..., 1, 0] = 0.5 * Y
    return out


def fim(sensors, emitter, noise, *, samples=1, variance_term=True) -> np.ndarray:
    """Fisher information matrix of the emitter position, shape ``(..., 2, 2)``.

    Parameters
    ----------
    sensors : array_like, shape (..., M, 2)
        Receiver positions [m].
    emitter : array_like, shape (..., 2)
        Emitter position [m].
    noise : NoiseModel
        Bearing noise model (e.g. :class:`~aoaswarm.RangeDependentNoise`).
    samples : int
        Independent bearing samples per receiver (``N``); J scales linearly.
    variance_term : bool
        Include the information of the range-dependent variance (the paper's model).

    Raises
    ------
    ValueError
        Non-finite or mis-shaped input (naming the argument), ``samples < 1``, or a sensor
        exactly on the emitter (naming the sensor index).
    """
    return fim_from_sums(
        *information_sums(sensors, emitter, noise, samples=samples, variance_term=variance_term)
    )


def _sym2(J):
    J = np.asarray(J, dtype=np.float64)
    if J.ndim < 2 or J.shape[-2:] != (2, 2):
        raise InputError(f"`J` must have shape (..., 2, 2), got {J.shape}")
    return J[..., 0, 0], J[..., 0, 1], J[..., 1, 1]


def _singular(det, tr):
    # also true for NaN (never let NaN through as a finite criterion)
    return ~(det > SINGULAR_RTOL * 0.25 * tr * tr)


def det_of(J) -> np.ndarray:
    """Determinant of 2x2 information matrices ``(..., 2, 2)`` -> ``(...)``."""
    a, b, c = _sym2(J)
    return a * c - b * b


def criterion_of(J, criterion: str = "trace") -> np.ndarray:
    r"""Optimality criterion of the CRLB :math:`J^{-1}` for information matrices ``(..., 2, 2)``.

    ``"trace"``: :math:`\operatorname{tr} J^{-1}` (A-optimality); ``"det"``:
    :math:`\det J^{-1}` (D); ``"max_eig"``: :math:`\lambda_{\max}(J^{-1})` (E). Singular J
    (:math:`\det J \le 10^{-12} (\operatorname{tr} J)^2 / 4`) gives ``inf``.
    """
    _check_criterion(criterion)
    a, b, c = _sym2(J)
    tr = a + c
    det = a * c - b * b
    sing = _singular(det, tr)
    safe = np.where(sing, 1.0, det)
    if criterion == "trace":
        out = tr / safe
    elif criterion == "det":
        out = 1.0 / safe
    else:
        # 1 / lambda_min(J) = lambda_max(J) / det J
        half = 0.5 * (a - c)
        lam_max = 0.5 * tr + np.sqrt(half * half + b * b)
        out = np.where(sing, 1.0, lam_max) / safe
    return np.where(sing, np.inf, out)


def criterion_from_sums(C, X, Y, criterion: str = "trace") -> np.ndarray:
    r"""Criterion of :math:`J^{-1}` directly from the sums (no matrix is formed).

    ``"trace"``: :math:`4C/(C^2-X^2-Y^2)` (eq. 15); ``"det"``: :math:`4/(C^2-X^2-Y^2)`;
    ``"max_eig"``: :math:`2/(C - \sqrt{X^2+Y^2})`, computed as
    :math:`2(C+\sqrt{X^2+Y^2})/(C^2-X^2-Y^2)`. Singular (:math:`C^2 - X^2 - Y^2 \le
    10^{-12} C^2`) or non-finite sums give ``inf``.
    """
    _check_criterion(criterion)
    C = np.asarray(C, dtype=np.float64)
    X = np.asarray(X, dtype=np.float64)
    Y = np.asarray(Y, dtype=np.float64)
    R2 = X * X + Y * Y
    det4 = C * C - R2  # 4 det J
    ok = det4 > SINGULAR_RTOL * C * C  # False for NaN (no warning)
    if ok.all():  # fast path, same values as below
        if criterion == "trace":
            return 4.0 * C / det4
        if criterion == "det":
            return 4.0 / det4
        return 2.0 * (C + np.sqrt(R2)) / det4
    sing = ~ok
    safe = np.where(sing, 1.0, det4)
    if criterion == "trace":
        out = 4.0 * C / safe
    elif criterion == "det":
        out = 4.0 / safe
    else:
        out = 2.0 * (C + np.sqrt(np.where(sing, 0.0, R2))) / safe
    return np.where(sing, np.inf, out)


def crlb_of(J) -> np.ndarray:
    """Inverse of 2x2 information matrices; singular ones give a matrix of ``inf``."""
    a, b, c = _sym2(J)
    det = a * c - b * b
    sing = _singular(det, a + c)
    safe = np.where(sing, 1.0, det)
    out = np.empty(np.shape(J))
    out[..., 0, 0] = c / safe
    out[..., 1, 1] = a / safe
    out[..., 0, 1] = out[..., 1, 0] = -b / safe
    out[sing] = np.inf
    return out


def crlb(sensors, emitter, noise, *, samples=1, variance_term=True) -> np.ndarray:
    """CRLB :math:`J^{-1}` ``(..., 2, 2)``; all-``inf`` where J is singular."""
    return crlb_of(fim(sensors, emitter, noise, samples=samples, variance_term=variance_term))


def trace_crlb(sensors, emitter, noise, *, samples=1, variance_term=True) -> np.ndarray:
    r""":math:`\operatorname{tr} J^{-1} = 4C/(C^2 - X^2 - Y^2)` (paper eq. 15), shape ``(...)``.

    ``inf`` where J is singular (collinear geometry, one receiver without the variance term).
    Large batches run chunked or compiled (:func:`kernel_for`), with the same bits.
    """
    return evaluate(sensors, emitter, noise, samples=samples, variance_term=variance_term)


def det_fim(sensors, emitter, noise, *, samples=1, variance_term=True) -> np.ndarray:
    r""":math:`\det J = (C^2 - X^2 - Y^2)/4` (the paper's eq. 13 divided by 4), shape ``(...)``.

    Round-off below zero (singular geometry) is returned as 0.
    """
    return evaluate(
        sensors, emitter, noise, samples=samples, variance_term=variance_term, output="det_fim"
    )


def max_eig_crlb(sensors, emitter, noise, *, samples=1, variance_term=True) -> np.ndarray:
    r"""Largest CRLB eigenvalue :math:`2 / (C - \sqrt{X^2+Y^2})` (E-optimality), shape ``(...)``."""
    return evaluate(
        sensors, emitter, noise, samples=samples, variance_term=variance_term, output="max_eig"
    )


def accumulate(fims, *, prior=None, axis: int = -3) -> np.ndarray:
    r"""Accumulated information :math:`J_{acc}(k) = J_{prior} + \sum_{s \le k} J(s)`.

    Parameters
    ----------
    fims : array_like, shape (..., K, 2, 2)
        Per-step information; the step axis is ``axis`` (default the one before the matrix).
    prior : array_like, shape (2, 2) or (..., 2, 2) without the step axis, optional
        Prior information matrix (inverse prior covariance), added to every step.

    Returns
    -------
    ndarray, shape (..., K, 2, 2)
        The running sums; the last entry along ``axis`` is the whole trajectory's information.
    """
    F = as_float_array("fims", fims, last_dims=(2, 2))
    if F.ndim < 3:
        raise InputError(f"`fims` must have shape (..., K, 2, 2), got {F.shape}")
    ax = axis - F.ndim if axis >= 0 else axis
    if not (-F.ndim <= ax <= -3):
        raise InputError(f"`axis` must name a batch axis before the 2x2 matrix, got {axis}")
    acc = np.cumsum(F, axis=ax)
    if prior is not None:
        P = as_float_array("prior", prior, last_dims=(2, 2))
        if P.ndim > 2:
            P = np.expand_dims(P, axis=ax)
        try:
            acc = acc + P
        except ValueError as exc:
            raise InputError(
                f"`prior` of shape {np.shape(prior)} does not broadcast with `fims` {F.shape}"
            ) from exc
    return acc


def trace_crlb_chunked(
    sensors,
    emitter,
    noise,
    *,
    samples=1,
    variance_term=True,
    chunk=DEFAULT_CHUNK,
    criterion="trace",
    check=True,
):
    """Deprecated: :func:`trace_crlb` (and :func:`max_eig_crlb`) chunk large batches themselves.

    Kept as an alias of :func:`evaluate` with ``kernel="chunked"`` (same results, bit for bit);
    emits a ``DeprecationWarning``.
    """
    warnings.warn(
        "fisher.trace_crlb_chunked is deprecated: trace_crlb/max_eig_crlb pick the fast kernel "
        "themselves (fisher.evaluate(..., kernel='chunked') forces this one)",
        DeprecationWarning,
        stacklevel=2,
    )
    _check_criterion(criterion)
    return evaluate(
        sensors,
        emitter,
        noise,
        samples=samples,
        variance_term=variance_term,
        output=criterion,
        check=check,
        kernel="chunked",
        chunk=chunk,
    )


from ._fisher_batch import evaluate, kernel_for  # noqa: E402, F401  (uses the kernels above)
