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

Layout: the sensors arrive configuration-major ``(n, M, 2)``; each block of :data:`BLOCK`
configurations is first transposed to receiver-major rows (the offsets ``dx``, ``dy`` of
receiver ``j`` for every configuration of the block), tiles of 4 configurations x 4
receivers at a time with vector shuffles (:func:`_tile4`; the same subtraction
``t - s`` per element, so the same bits), which made the kernel ~15 % faster on cached
data (BENCHMARKS.md, fisher); the remaining receivers and configurations are copied one by
one. While a block is computed, the lines of the block :data:`AHEAD` blocks on are
prefetched, a share before each receiver row (:func:`_prefetch`): from memory the kernel
was ~15-20 % faster with it (the hardware prefetcher does not run ahead while the block is
computed from L1).

Imported lazily by :mod:`aoaswarm.core.fisher` (numba's import costs ~0.3-0.6 s); compiled
on first use and cached on disk (``cache=True``).
"""

from __future__ import annotations

import numba
import numpy as np
from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

#: output modes of :func:`evaluate`
MODES = {"trace": 0, "det": 1, "max_eig": 2, "det_fim": 3, "sums": 4}

SINGULAR_RTOL = 1e-12  # = aoaswarm.core.fisher.SINGULAR_RTOL (kept here: numba's cache)


#: configurations per block: the block's receiver-major rows (3 x M x BLOCK doubles) stay in L1
BLOCK = 64

#: prefetch distance in blocks (BENCHMARKS.md, fisher)
AHEAD = 2


_V4 = ir.VectorType(ir.DoubleType(), 4)


@intrinsic
def _tile4(typingctx, sf, a, per, tf, ta, xf, yf, o, w):
    """Offsets of 4 configurations x 4 receivers, transposed: for ``c, j < 4``
    ``xf[o + j w + c] = tf[ta + 2c] - sf[a + c per + 2j]`` and ``yf`` the same with ``+ 1``
    (flat float64 arrays; ``sf``/``tf`` the sensors/emitters, ``xf``/``yf`` the block rows).
    Loads 10 and stores 8 vectors of 4 doubles, transposed by shuffles."""
    sig = types.void(sf, a, per, tf, ta, xf, yf, o, w)

    def codegen(context, builder, signature, args):
        ptrs = {
            k: context.make_array(signature.args[k])(context, builder, args[k]).data
            for k in (0, 3, 5, 6)
        }
        a_, per_, ta_, o_, w_ = args[1], args[2], args[4], args[7], args[8]
        i64 = ir.IntType(64)
        vp = _V4.as_pointer()

        def at(k, off):
            return builder.bitcast(builder.gep(ptrs[k], [off]), vp)

        def shuf(x, y, mask):
            return builder.shuffle_vector(x, y, ir.Constant(ir.VectorType(ir.IntType(32), 4), mask))

        def even_odd(k, off):  # (v[0], v[2], v[4], v[6]), (v[1], v[3], v[5], v[7]) at off
            v0 = builder.load(at(k, off), align=8)
            v1 = builder.load(at(k, builder.add(off, ir.Constant(i64, 4))), align=8)
            return shuf(v0, v1, [0, 2, 4, 6]), shuf(v0, v1, [1, 3, 5, 7])

        tx, ty = even_odd(3, ta_)
        rows = [
            even_odd(0, builder.add(a_, builder.mul(per_, ir.Constant(i64, c)))) for c in range(4)
        ]
        for comp, tv, dst in ((0, tx, 5), (1, ty, 6)):
            r0, r1, r2, r3 = (r[comp] for r in rows)  # row c: receivers j .. j + 3 of config c
            q0, q1 = shuf(r0, r1, [0, 4, 2, 6]), shuf(r0, r1, [1, 5, 3, 7])
            q2, q3 = shuf(r2, r3, [0, 4, 2, 6]), shuf(r2, r3, [1, 5, 3, 7])
            cols = (
                shuf(q0, q2, [0, 1, 4, 5]),
                shuf(q1, q3, [0, 1, 4, 5]),
                shuf(q0, q2, [2, 3, 6, 7]),
                shuf(q1, q3, [2, 3, 6, 7]),
            )
            for j, col in enumerate(cols):  # column j: receiver j of configs c .. c + 3
                off = builder.add(o_, builder.mul(w_, ir.Constant(i64, j)))
                builder.store(builder.fsub(tv, col), at(dst, off), align=8)
        return context.get_dummy_value()

    return sig, codegen


@intrinsic
def _prefetch(typingctx, arr, idx):
    """Prefetch the cache line of ``arr[idx]`` (flat float64 array) for reading."""
    sig = types.void(arr, idx)

    def codegen(context, builder, signature, args):
        data = context.make_array(signature.args[0])(context, builder, args[0]).data
        i8p, i32 = ir.IntType(8).as_pointer(), ir.IntType(32)
        fnty = ir.FunctionType(ir.VoidType(), [i8p, i32, i32, i32])
        fn = cgutils.get_or_insert_function(builder.module, fnty, "llvm.prefetch.p0i8")
        ptr = builder.bitcast(builder.gep(data, [args[1]]), i8p)
        # read, highest locality, data cache; a prefetch never faults (any address is fine)
        builder.call(fn, [ptr, ir.Constant(i32, 0), ir.Constant(i32, 3), ir.Constant(i32, 1)])
        return context.get_dummy_value()

    return sig, codegen


@numba.njit(cache=True, error_model="numpy", nogil=True)
def _offsets_block(s, t, i0, k, xb, yb):
    """``xb[j, l] = t[i0 + l, 0] - s[i0 + l, j, 0]`` (``yb``: component 1) for ``l < k``."""
    m = s.shape[1]
    per = 2 * m
    sf, tf = s.reshape(-1), t.reshape(-1)
    xf, yf = xb.reshape(-1), yb.reshape(-1)
    w = xb.shape[1]
    m4, k4 = m - m % 4, k - k % 4
    for l in range(0, k4, 4):
        for j in range(0, m4, 4):
            _tile4(sf, (i0 + l) * per + 2 * j, per, tf, 2 * (i0 + l), xf, yf, j * w + l, w)
        for j in range(m4, m):
            for c in range(l, l + 4):
                xb[j, c] = t[i0 + c, 0] - s[i0 + c, j, 0]
                yb[j, c] = t[i0 + c, 1] - s[i0 + c, j, 1]
    for l in range(k4, k):
        tx = t[i0 + l, 0]
        ty = t[i0 + l, 1]
        for j in range(m):
            xb[j, l] = tx - s[i0 + l, j, 0]
            yb[j, l] = ty - s[i0 + l, j, 1]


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
    sf, tf = s.reshape(-1), t.reshape(-1)
    per = 2 * m
    share = 8 * ((BLOCK * per + 8 * m - 1) // (8 * m))  # doubles prefetched per receiver row
    for i0 in range(0, n, BLOCK):
        k = min(BLOCK, n - i0)
        # offsets, transposed to receiver-major rows (the same subtraction as numpy's)
        _offsets_block(s, t, i0, k, xb, yb)
        ahead = i0 + AHEAD * BLOCK
        for q in range(2 * ahead, min(2 * (ahead + BLOCK), tf.size), 8):
            _prefetch(tf, q)
        for j in range(m):
            lo = ahead * per + j * share
            for q in range(lo, min(lo + share, sf.size), 8):
                _prefetch(sf, q)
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
