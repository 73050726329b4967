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
"""

from __future__ import annotations

import numpy as np

from ._validate import as_float_array, positive_int
from .noise import NoiseModel

#: relative determinant (4 det J / C^2) at or below which J is treated as singular
SINGULAR_RTOL = 1e-12

CRITERIA = ("trace", "det", "max_eig")


def _check_noise(noise) -> NoiseModel:
    if not isinstance(noise, NoiseModel):
        raise ValueError(f"`noise` must be a NoiseModel, got {type(noise).__name__}")
    return noise


def _offsets(sensors, emitter, *, check: bool = True):
    """Emitter-minus-sensor offsets ``(..., M, 2)`` and squared ranges ``(..., M)``."""
    if check:
        s = as_float_array("sensors", sensors, last_dims=(-1, 2))
        t = as_float_array("emitter", emitter, last_dims=(2,))
        if s.shape[-2] < 1:
            raise ValueError("`sensors` must hold at least one sensor, got shape " f"{s.shape}")
        try:
            np.broadcast_shapes(s.shape[:-2], t.shape[:-1])
        except ValueError as exc:
            raise ValueError(
                f"batch shapes of `sensors` {s.shape[:-2]} and `emitter` {t.shape[:-1]} "
                "do not broadcast"
            ) from exc
    else:
        s, t = np.asarray(sensors, dtype=np.float64), np.asarray(emitter, dtype=np.float64)
    d = t[..., None, :] - s
    r2 = d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1]
    if check and np.any(r2 == 0.0):
        idx = np.argwhere(r2 == 0.0)[0]
        raise ValueError(
            f"`sensors` index {int(idx[-1])} lies exactly on the emitter (range 0); "
            "the bearing is undefined"
        )
    return d, r2


def coefficients(sensors, emitter, noise, *, samples=1, variance_term=True, check=True):
    r"""Per-receiver information coefficients.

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
    d, r2 = _offsets(sensors, emitter, check=check)
    r = np.sqrt(r2)
    g = n / (noise.variance(r) * r2)
    h = n * noise.range_information(r) if variance_term else np.zeros_like(g)
    cos2 = (d[..., 0] * d[..., 0] - d[..., 1] * d[..., 1]) / r2
    sin2 = 2.0 * d[..., 0] * d[..., 1] / r2
    return g, h, g + h, h - g, cos2, sin2


def information_sums(sensors, emitter, noise, *, samples=1, variance_term=True, check=True):
    r"""The sums :math:`(C, X, Y)` that determine :math:`J` (each of shape ``(...)``)."""
    _, _, c, dd, cos2, sin2 = coefficients(
        sensors, emitter, noise, samples=samples, variance_term=variance_term, check=check
    )
    return c.sum(axis=-1), (dd * cos2).sum(axis=-1), (dd * sin2).sum(axis=-1)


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
    """
    return fim_from_sums(
        *information_sums(sensors, emitter, noise, samples=samples, variance_term=variance_term)
    )


def _sym2(J):
    J = np.asarray(J, dtype=np.float64)
    if J.shape[-2:] != (2, 2):
        raise ValueError(f"`J` must have shape (..., 2, 2), got {J.shape}")
    return J[..., 0, 0], J[..., 0, 1], J[..., 1, 1]


def _singular(det, tr):
    return ~(det > SINGULAR_RTOL * 0.25 * tr * tr)


def det_of(J) -> np.ndarray:
    """Determinant of 2x2 information matrices ``(..., 2, 2)`` -> ``(...)``."""
    a, b, c = _sym2(J)
    return a * c - b * b


def criterion_of(J, criterion: str = "trace") -> np.ndarray:
    r"""Optimality criterion of the CRLB :math:`J^{-1}` for information matrices ``(..., 2, 2)``.

    ``"trace"``: :math:`\operatorname{tr} J^{-1}` (A-optimality); ``"det"``:
    :math:`\det J^{-1}` (D); ``"max_eig"``: :math:`\lambda_{\max}(J^{-1})` (E). Singular J
    gives ``inf``.
    """
    a, b, c = _sym2(J)
    tr = a + c
    det = a * c - b * b
    sing = _singular(det, tr)
    safe = np.where(sing, 1.0, det)
    if criterion == "trace":
        out = tr / safe
    elif criterion == "det":
        out = 1.0 / safe
    elif criterion == "max_eig":
        # 1 / lambda_min(J) = lambda_max(J) / det J
        half = 0.5 * (a - c)
        lam_max = 0.5 * tr + np.sqrt(half * half + b * b)
        out = lam_max / safe
    else:
        raise ValueError(f"`criterion` must be one of {CRITERIA}, got {criterion!r}")
    return np.where(sing, np.inf, out)


def criterion_from_sums(C, X, Y, criterion: str = "trace") -> np.ndarray:
    """Criterion of :math:`J^{-1}` directly from the sums (no matrix is formed)."""
    C = np.asarray(C, dtype=np.float64)
    R2 = np.asarray(X, dtype=np.float64) ** 2 + np.asarray(Y, dtype=np.float64) ** 2
    det4 = C * C - R2  # 4 det J
    sing = ~(det4 > SINGULAR_RTOL * C * C)
    safe = np.where(sing, 1.0, det4)
    if criterion == "trace":
        out = 4.0 * C / safe
    elif criterion == "det":
        out = 4.0 / safe
    elif criterion == "max_eig":
        out = 2.0 * (C + np.sqrt(R2)) / safe
    else:
        raise ValueError(f"`criterion` must be one of {CRITERIA}, got {criterion!r}")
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


def _criterion(sensors, emitter, noise, samples, variance_term, criterion):
    return criterion_from_sums(
        *information_sums(sensors, emitter, noise, samples=samples, variance_term=variance_term),
        criterion,
    )


def trace_crlb(sensors, emitter, noise, *, samples=1, variance_term=True) -> np.ndarray:
    r""":math:`\operatorname{tr} J^{-1} = 4C/(C^2 - X^2 - Y^2)` (paper eq. 15), shape ``(...)``."""
    return _criterion(sensors, emitter, noise, samples, variance_term, "trace")


def det_fim(sensors, emitter, noise, *, samples=1, variance_term=True) -> np.ndarray:
    r""":math:`\det J = (C^2 - X^2 - Y^2)/4` (the paper's eq. 13 divided by 4), shape ``(...)``."""
    C, X, Y = information_sums(
        sensors, emitter, noise, samples=samples, variance_term=variance_term
    )
    return 0.25 * (C * C - X * X - Y * Y)


def max_eig_crlb(sensors, emitter, noise, *, samples=1, variance_term=True) -> np.ndarray:
    r"""Largest CRLB eigenvalue :math:`2 / (C - \sqrt{X^2+Y^2})` (E-optimality), shape ``(...)``."""
    return _criterion(sensors, emitter, noise, samples, variance_term, "max_eig")


def accumulate(fims, *, prior=None, axis: int = -3) -> np.ndarray:
    r"""Accumulated information :math:`J_{acc}(k) = J_{prior} + \sum_{s \le k} J(s)`.

    Parameters
    ----------
    fims : array_like, shape (..., K, 2, 2)
        Per-step information; the step axis is ``axis`` (default the one before the matrix).
    prior : array_like, shape (2, 2) or broadcastable to (..., 2, 2), optional
        Prior information matrix (inverse prior covariance).
    """
    F = np.asarray(fims, dtype=np.float64)
    if F.shape[-2:] != (2, 2) or F.ndim < 3:
        raise ValueError(f"`fims` must have shape (..., K, 2, 2), got {F.shape}")
    acc = np.cumsum(F, axis=axis)
    if prior is not None:
        P = as_float_array("prior", prior, last_dims=(2, 2))
        acc = acc + np.expand_dims(P, axis=axis) if P.ndim > 2 else acc + P
    return acc


def trace_crlb_chunked(sensors, emitter, noise, *, samples=1, variance_term=True, chunk=8192):
    """:func:`trace_crlb` evaluated in cache-sized chunks over the flattened batch.

    Same result as :func:`trace_crlb`; used for very large batches (benchmarks, maps).
    """
    s = as_float_array("sensors", sensors, last_dims=(-1, 2))
    t = as_float_array("emitter", emitter, last_dims=(2,))
    batch = np.broadcast_shapes(s.shape[:-2], t.shape[:-1])
    s = np.broadcast_to(s, (*batch, *s.shape[-2:])).reshape(-1, *s.shape[-2:])
    t = np.broadcast_to(t, (*batch, 2)).reshape(-1, 2)
    out = np.empty(s.shape[0])
    for i in range(0, s.shape[0], chunk):
        sl = slice(i, i + chunk)
        _offsets(s[sl], t[sl], check=True)
        out[sl] = criterion_from_sums(
            *information_sums(
                s[sl], t[sl], noise, samples=samples, variance_term=variance_term, check=False
            )
        )
    return out.reshape(batch)
