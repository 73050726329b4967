r"""Register tiles of float32 fma chains in onnxruntime's MLAS order (numba + LLVM IR).

A dense layer ``dst = act(src @ W + b)`` as onnxruntime's ``MatMul`` then ``Add`` (MLAS's
SGEMM) computes it: every output one chain of fused multiply-adds from zero over the inputs
in index order, then the bias in a separate add,

.. math:: o_j = \mathrm{fma}(z_{n-1}, W_{n-1,j}, \dots \mathrm{fma}(z_0, W_{0j}, 0)) + b_j,

bit for bit for rows of up to :data:`MAX_INPUTS` inputs (MLAS slices longer ones in another
order), and ``Tanh`` as MLAS's rational approximation (:func:`tanh32`, the constants of
Eigen's ``ptanh_float``, each step one fma). :func:`tile` makes an intrinsic for a tile of
``n_rows`` rows x ``8 n_vec`` outputs: the ``n_rows x n_vec`` accumulators are ``<8 x
float>`` registers, each input step one broadcast per row, ``n_vec`` weight loads and
``llvm.fma.v8f32`` per accumulator (numba's loop and SLP vectorizers leave such accumulators
in memory or scalar: 42-45 vs ~13 GMAC/s for a 56 x 64 x 64 layer on this VM), ``tanh``
applied to the registers before the store. A row's result does not depend on the tile it
falls in. Weights are float32 ``[W; b]`` ``(n_in + 1, n_pad)`` (:func:`padded`: the bias the
last row, zero columns up to a multiple of :data:`LANES`).

Users: :mod:`._set_forward` (the size-independent model) and :mod:`.forward` (the per-M
nets). numba's disk cache does not notice
a change here in a cached caller elsewhere: clear ``__pycache__`` after editing this module.
"""

from __future__ import annotations

import functools

import numba
import numpy as np
from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

#: longest input row of a layer that :class:`SetCompiledForward` accepts: onnxruntime's MLAS
#: GEMM sums up to this many products in one chain (longer rows it slices, in an order not
#: reproduced here; measured: 256 inputs bit for bit, 265 and 300 not)
MAX_INPUTS = 256
#: outputs per vector (AVX2 float32); weight columns are padded to a multiple of it
LANES = 8

_F = np.float32
# tanh(x) ~ x P(x^2) / Q(x^2) on [-9, 9] (Eigen's ptanh_float, MLAS's MlasTanhKernel)
_TCLAMP = _F(9.0)
_A1, _A3, _A5 = _F(4.89352455891786e-03), _F(6.37261928875436e-04), _F(1.48572235717979e-05)
_A7, _A9 = _F(5.12229709037114e-08), _F(-8.60467152213735e-11)
_A11, _A13 = _F(2.00018790482477e-13), _F(-2.76076847742355e-16)
_B0, _B2 = _F(4.89352518554385e-03), _F(2.26843463243900e-03)
_B4, _B6 = _F(1.18534705686654e-04), _F(1.19825839466702e-06)


@numba.njit(cache=True, error_model="numpy", fastmath={"contract"})
def tanh32(x):
    r""":math:`\tanh x` in float32: :math:`x P(x^2)/Q(x^2)`, ``x`` clamped to [-9, 9], each
    polynomial step one fma (MLAS's ``MlasComputeTanh``, onnxruntime's ``Tanh``, bit for bit;
    within 6e-7 relative of ``np.tanh``; nan for nan)."""
    x = min(max(x, -_TCLAMP), _TCLAMP)
    x2 = x * x
    p = ((((((_A13 * x2 + _A11) * x2 + _A9) * x2 + _A7) * x2 + _A5) * x2 + _A3) * x2 + _A1) * x
    q = ((_B6 * x2 + _B4) * x2 + _B2) * x2 + _B0
    return p / q


_F32 = ir.FloatType()
_V8 = ir.VectorType(_F32, LANES)
_I64 = ir.IntType(64)


def _vconst(v):
    return ir.Constant(_V8, [float(np.float32(v))] * LANES)


def _tanh_ir(builder, fma, v):
    """:func:`tanh32` of a ``<8 x float>`` (the same operations, so the same bits)."""
    lo, hi = _vconst(-_TCLAMP), _vconst(_TCLAMP)
    x = builder.select(builder.fcmp_ordered("<", v, lo), lo, v)
    x = builder.select(builder.fcmp_ordered(">", x, hi), hi, x)
    x2 = builder.fmul(x, x)
    p = _vconst(_A13)
    for c in (_A11, _A9, _A7, _A5, _A3, _A1):
        p = builder.call(fma, [p, x2, _vconst(c)])
    q = _vconst(_B6)
    for c in (_B4, _B2, _B0):
        q = builder.call(fma, [q, x2, _vconst(c)])
    return builder.fdiv(builder.fmul(p, x), q)


@functools.cache
def tile(n_rows: int, n_vec: int, act: bool):
    """An intrinsic ``f(src, r0, n_in, w, j0, dst)`` (made once per arguments): rows
    ``r0 .. r0+n_rows-1`` x outputs ``j0 .. j0 + 8 n_vec - 1`` of
    ``dst = act(src[:, :n_in] @ w[:n_in] + w[n_in])`` (float32 2-D arrays with unit inner
    stride, the bias the last row of ``w``; every output one fma chain from zero over
    ``i = 0 .. n_in-1``, then the bias; ``act``: :func:`tanh32` on the registers before the
    store). ``n_rows * n_vec`` accumulators plus ``n_vec`` weights and a broadcast should
    fit the 16 ymm registers of AVX2 (measured on 56 x 64 x 64 with tanh, this VM: 4 x 2
    37 GMAC/s, 1 x 8 and 1 x 4 24 GMAC/s (load-bound); 4 x 4 spills, 3x slower)."""

    @intrinsic
    def _tile(typingctx, src, r0, n_in, w, j0, dst):
        sig = types.void(src, r0, n_in, w, j0, dst)

        def codegen(context, builder, signature, args):
            a_src, a_r0, a_nin, a_w, a_j0, a_dst = args
            ty = signature.args
            s = context.make_array(ty[0])(context, builder, value=a_src)
            wa = context.make_array(ty[3])(context, builder, value=a_w)
            d = context.make_array(ty[5])(context, builder, value=a_dst)
            s_st = cgutils.unpack_tuple(builder, s.strides)[0]
            w_st = cgutils.unpack_tuple(builder, wa.strides)[0]
            d_st = cgutils.unpack_tuple(builder, d.strides)[0]
            i8p = ir.IntType(8).as_pointer()

            def at(data, offset, ptr_ty):  # byte offset into an array's data
                p = builder.gep(builder.bitcast(data, i8p), [offset], inbounds=True)
                return builder.bitcast(p, ptr_ty.as_pointer())

            def const(v):
                return ir.Constant(_I64, v)

            fty = ir.FunctionType(_V8, [_V8, _V8, _V8])
            fma = cgutils.get_or_insert_function(builder.module, fty, "llvm.fma.v8f32")
            j0b = builder.mul(a_j0, const(4))
            b_off = builder.add(builder.mul(a_nin, w_st), j0b)  # the bias row
            acc = []
            for _ in range(n_rows):
                acc.append([cgutils.alloca_once(builder, _V8) for _ in range(n_vec)])
                for slot in acc[-1]:
                    builder.store(ir.Constant(_V8, [0.0] * LANES), slot)
            bias = [
                builder.load(at(wa.data, builder.add(b_off, const(32 * q)), _V8), align=4)
                for q in range(n_vec)
            ]
            src_off = [builder.mul(builder.add(a_r0, const(r)), s_st) for r in range(n_rows)]
            splat = ir.Constant(ir.VectorType(ir.IntType(32), LANES), [0] * LANES)
            undef = ir.Constant(_V8, ir.Undefined)
            with cgutils.for_range(builder, a_nin) as loop:
                i = loop.index
                w_off = builder.add(builder.mul(i, w_st), j0b)
                wv = [
                    builder.load(at(wa.data, builder.add(w_off, const(32 * q)), _V8), align=4)
                    for q in range(n_vec)
                ]
                i4 = builder.mul(i, const(4))
                for r in range(n_rows):
                    x = builder.load(at(s.data, builder.add(src_off[r], i4), _F32), align=4)
                    xv = builder.insert_element(undef, x, ir.Constant(ir.IntType(32), 0))
                    xv = builder.shuffle_vector(xv, undef, splat)
                    for q in range(n_vec):
                        new = builder.call(fma, [xv, wv[q], builder.load(acc[r][q])])
                        builder.store(new, acc[r][q])
            for r in range(n_rows):
                row_off = builder.add(builder.mul(builder.add(a_r0, const(r)), d_st), j0b)
                for q in range(n_vec):
                    p = at(d.data, builder.add(row_off, const(32 * q)), _V8)
                    v = builder.fadd(builder.load(acc[r][q]), bias[q])
                    builder.store(_tanh_ir(builder, fma, v) if act else v, p, align=4)
            return context.get_dummy_value()

        return sig, codegen

    return _tile


_t42, _t41, _h42, _h41 = (
    tile(4, 2, False),
    tile(4, 1, False),
    tile(4, 2, True),
    tile(4, 1, True),
)


@numba.njit(cache=True, error_model="numpy")
def dense(src, n_rows, wb, act, dst):
    """``dst[:n_rows, :n_pad] = act(src[:n_rows, :n_in] @ W + b)`` (float32; ``act``:
    :func:`tanh32`, else none).

    ``wb`` ``(n_in + 1, n_pad)`` float32: ``W`` and the bias ``b`` as its last row,
    ``n_pad`` a multiple of :data:`LANES`; ``src`` and ``dst`` distinct 2-D float32 scratch
    (unit inner stride) of at least ``n_rows`` rounded up to a multiple of 4 rows (the rows
    past ``n_rows`` are computed too, from whatever they hold). Register tiles of 4 rows x
    16 outputs, the last 8 outputs in tiles of 4 x 8.
    """
    n_in, n_out = wb.shape[0] - 1, wb.shape[1]
    for r in range(0, n_rows, 4):
        j = 0
        while j + 16 <= n_out:
            if act:
                _h42(src, r, n_in, wb, j, dst)
            else:
                _t42(src, r, n_in, wb, j, dst)
            j += 16
        if j < n_out:
            if act:
                _h41(src, r, n_in, wb, j, dst)
            else:
                _t41(src, r, n_in, wb, j, dst)


_r8, _r4, _r2, _r1 = (tile(1, v, False) for v in (8, 4, 2, 1))
_q8, _q4, _q2, _q1 = (tile(1, v, True) for v in (8, 4, 2, 1))


@numba.njit(cache=True, error_model="numpy")
def dense_row(src, r, wb, act, dst):
    """Row ``r`` alone of :func:`dense` (the same bits): tiles of 1 row x 64, 32, 16 and 8
    outputs (one row uses each weight once: load-bound, 24 GMAC/s on this VM, where a 4-row
    tile would compute three rows for nothing)."""
    n_in, n_out = wb.shape[0] - 1, wb.shape[1]
    j = 0
    while j + 64 <= n_out:
        if act:
            _q8(src, r, n_in, wb, j, dst)
        else:
            _r8(src, r, n_in, wb, j, dst)
        j += 64
    if j + 32 <= n_out:
        if act:
            _q4(src, r, n_in, wb, j, dst)
        else:
            _r4(src, r, n_in, wb, j, dst)
        j += 32
    if j + 16 <= n_out:
        if act:
            _q2(src, r, n_in, wb, j, dst)
        else:
            _r2(src, r, n_in, wb, j, dst)
        j += 16
    if j < n_out:
        if act:
            _q1(src, r, n_in, wb, j, dst)
        else:
            _r1(src, r, n_in, wb, j, dst)


def padded(w, b):
    """``[W; b]`` ``(n_in + 1, n_pad)`` float32, zero columns up to a multiple of 8."""
    n_in, n_out = w.shape
    wb = np.zeros((n_in + 1, -(-n_out // LANES) * LANES), dtype=np.float32)
    wb[:n_in, :n_out], wb[n_in, :n_out] = w, b
    return wb
