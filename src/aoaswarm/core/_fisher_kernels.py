r"""Compiled (numba) Fisher-information kernel: the sums :math:`(C, X, Y)` and the criteria.

The numpy kernel of :mod:`aoaswarm.core.fisher` (``_sums`` + ``criterion_from_sums``) is
the reference; this one evaluates the same expressions configuration by configuration in
one pass, without numpy's temporaries and per-call overhead. It reproduces the reference's
operations one for one -- the same products and quotients in the same order, the same
fixed pairwise tree over the receivers, no fused multiply-add (numba does not contract
without ``fastmath``) -- so the results are **bit-identical** to the numpy kernel (tested;
the property "a configuration gives the same bits in any batch" therefore holds whichever
kernel the public functions pick).

Noise models with a closed form here: :class:`~aoaswarm.core.noise.RangeDependentNoise`
(``kind = 0``: beyond :math:`r_0`, with :math:`u = 1/r^2`, :math:`q = u/\beta`,
:math:`c = (q + 2) u`, :math:`w = (2 - q) u^2`; without the variance term :math:`c = q u`,
:math:`w = -c u`; within :math:`r_0`, :math:`c = u/\mathrm{floor}`, :math:`w = -c u`) and
:class:`~aoaswarm.core.noise.ConstantNoise` (``kind = 1``: :math:`c = 1/(\sigma^2 r^2)`,
:math:`w = -c / r^2`). Any other model takes the numpy path.

Imported lazily by :mod:`aoaswarm.core.fisher` (numba's import costs ~0.3-0.6 s); compiled
on first use and cached on disk (``cache=True``).
"""

from __future__ import annotations

import numba
import numpy as np

#: output modes of :func:`evaluate`
MODES = {"trace": 0, "det": 1, "max_eig": 2, "det_fim": 3, "sums": 4}

SINGULAR_RTOL = 1e-12  # = aoaswarm.core.fisher.SINGULAR_RTOL (kept here: numba's cache)


#: configurations per block: the block's receiver-major rows (3 x M x BLOCK doubles) stay in L1
BLOCK = 128


@numba.njit(cache=True, error_model="numpy", nogil=True)
def _tree_rows(a, m, k):
    """Row ``0`` of ``a[:m, :k]`` becomes the sum over rows by the tree of ``fisher._rowsum``."""
    n = m
    while n > 1:
        half = n // 2
        for r in range(half):
            for l in range(k):
                a[r, l] = a[r, l] + a[r + half, l]
        if n % 2:
            for l in range(k):
                a[half - 1, l] += a[n - 1, l]
        n = half


@numba.njit(cache=True, error_model="numpy", nogil=True)
def _geometry(dx, dy):
    """``r^2``, ``dx^2 - dy^2`` and ``dx dy`` (the order of operations of ``fisher._sums``)."""
    p = dx * dx
    dy2 = dy * dy
    return p + dy2, p - dy2, dx * dy


@numba.njit(cache=True, error_model="numpy", nogil=True)
def evaluate(s, t, out, mode, kind, p0, p1, p2, samples, variance_term):
    """Criterion (or sums) of every configuration ``i`` of ``s`` ``(n, M, 2)``, ``t`` ``(n, 2)``.

    ``mode``: 0 tr, 1 det, 2 max eig of the CRLB, 3 det J (clipped at 0), 4 the sums
    ``out[i] = (C, X, Y)``; ``out`` is ``(n, 3)`` for the sums, else ``(n, 1)``. ``kind`` 0:
    range-dependent noise with ``p0 = r0^2``, ``p1 = 1/beta``, ``p2 = 1/floor``; 1: constant
    noise with ``p0 = sigma^2``. ``samples`` multiplies the sums (as a float, as numpy does).

    Blocks of :data:`BLOCK` configurations are evaluated receiver-major (the inner loops run
    over the configurations of the block, branch-free, so LLVM vectorizes them).
    """
    n, m = s.shape[0], s.shape[1]
    cb = np.empty((m, BLOCK))
    xb = np.empty((m, BLOCK))  # dx, then d cos(2 phi)
    yb = np.empty((m, BLOCK))  # dy, then d sin(2 phi) / 2
    for i0 in range(0, n, BLOCK):
        k = min(BLOCK, n - i0)
        # offsets, transposed to receiver-major rows (the same subtraction as numpy's)
        for l in range(k):
            tx = t[i0 + l, 0]
            ty = t[i0 + l, 1]
            for j in range(m):
                xb[j, l] = tx - s[i0 + l, j, 0]
                yb[j, l] = ty - s[i0 + l, j, 1]
        for j in range(m):
            xr, yr, cr = xb[j], yb[j], cb[j]
            if kind == 0 and variance_term:
                for l in range(k):
                    r2, dc, ds = _geometry(xr[l], yr[l])
                    u = 1.0 / r2
                    q = u * p1
                    cf = (q + 2.0) * u
                    wf = ((2.0 - q) * u) * u
                    cn = u * p2
                    wn = (-cn) * u
                    far = r2 > p0
                    w = wf if far else wn
                    cr[l] = cf if far else cn
                    xr[l] = dc * w
                    yr[l] = ds * w
            elif kind == 0:
                for l in range(k):
                    r2, dc, ds = _geometry(xr[l], yr[l])
                    u = 1.0 / r2
                    cf = (u * p1) * u
                    cn = u * p2
                    c = cf if r2 > p0 else cn
                    w = (-c) * u
                    cr[l] = c
                    xr[l] = dc * w
                    yr[l] = ds * w
            else:
                for l in range(k):
                    r2, dc, ds = _geometry(xr[l], yr[l])
                    c = 1.0 / (p0 * r2)
                    w = (-c) / r2
                    cr[l] = c
                    xr[l] = dc * w
                    yr[l] = ds * w
        _tree_rows(cb, m, k)
        _tree_rows(xb, m, k)
        _tree_rows(yb, m, k)
        for l in range(k):
            i = i0 + l
            C = cb[0, l]
            X = xb[0, l]
            Y = 2.0 * yb[0, l]
            if samples != 1.0:
                C = samples * C
                X = samples * X
                Y = samples * Y
            if mode == 4:
                out[i, 0] = C
                out[i, 1] = X
                out[i, 2] = Y
            elif mode == 3:
                v = 0.25 * (C * C - X * X - Y * Y)
                out[i, 0] = 0.0 if v < 0.0 else v
            else:
                R2 = X * X + Y * Y
                det4 = C * C - R2
                ok = det4 > SINGULAR_RTOL * C * C  # False for NaN
                safe = det4 if ok else 1.0
                if mode == 0:
                    v = 4.0 * C / safe
                elif mode == 1:
                    v = 4.0 / safe
                else:
                    v = 2.0 * (C + np.sqrt(R2 if ok else 0.0)) / safe
                out[i, 0] = v if ok else np.inf
