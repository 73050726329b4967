r"""Compiled (numba) forward pass of the size-independent DCAG model (:mod:`.setpolicy`).

The exported graph (:func:`aoaswarm.learning.settrain.to_onnx`) evaluates, for agent ``a``
with own row :math:`x_a` (5), neighbour rows :math:`y_{ak}` (7) and mask :math:`m_{ak}`
over the ``K`` slots:

.. math:: h_{ak} = \phi(y_{ak}), \qquad c_a = \textstyle\sum_k m_{ak}, \qquad
   s_a = \textstyle\sum_k m_{ak} h_{ak}, \qquad
   \bar h_a = s_a / \max(c_a, 1),

.. math:: \hat h_a = \min(c_a, 1)\, \max_k \big(h_{ak} + 10^4 (m_{ak} - 1)\big), \qquad
   \ell_a = \rho\big([x_a, \mathrm{pool}_a]\big),

with :math:`\mathrm{pool}_a` one of :math:`\bar h_a` (``mean``), :math:`\hat h_a` (``max``),
:math:`s_a` (``sum``) or :math:`[\bar h_a, \hat h_a]` (``mean+max``), :math:`\phi` the
encoder (``MatMul``, ``Add``, ``Tanh`` per layer) and :math:`\rho` the head (the same, no
``Tanh`` after the last layer). An agent that hears nobody gets a zero pooled code; with no
slots at all (``K = 0``) the graph's ``ReduceMax`` of an empty axis is :math:`-\infty` and
:math:`\hat h_a = -\infty \cdot 0` is nan, as onnxruntime gives; this kernel does the same.

:func:`set_forward_into` evaluates that function in float32 with onnxruntime's own order of
operations, so that its logits equal onnxruntime's **bit for bit** (measured on 10^5 random
agents of the bundled model, M = 2..12, random and fractional masks, agents that hear
nobody, and on small models of every pooling; ``tests/planners/test_dcag_set_forward.py``):

- ``MatMul`` then ``Add`` (MLAS's SGEMM): every output one chain of fused multiply-adds from
  zero over the inputs in index order, :math:`o_j = \mathrm{fma}(z_{n-1}, W_{n-1,j}, \dots
  \mathrm{fma}(z_0, W_{0j}, 0)) + b_j`. MLAS slices rows of more than :data:`MAX_INPUTS`
  inputs in another order, so :class:`SetCompiledForward` refuses such layers;
- ``Tanh``: MLAS's rational approximation (:func:`tanh32`, the constants of Eigen's
  ``ptanh_float``), each step one fma;
- ``ReduceSum`` over the slots (a 1-row MLAS GEMM with ones): :func:`_masked_sum`'s order;
  ``Mul``, ``Sub``, ``Div``, ``Max``, ``Min`` one rounding each (no contraction).

The chains run in register tiles of 4 rows x 16 outputs (LLVM IR intrinsics on ``<8 x
float>`` with ``llvm.fma.v8f32``: numba's loop and SLP vectorizers leave the accumulators in
memory or scalar; 42-45 vs ~13 GMAC/s for a 56 x 64 x 64 layer on this VM), ``tanh`` applied
to the registers before the store. A row's result does not depend on the tile it falls in,
so a run's logits are the same alone and inside any batch (as onnxruntime's are). Weights
are padded with zero columns to a multiple of 8 outputs, the bias stored as their last row.

Compiled on first use and cached on disk (``cache=True``); everything the kernels call is
in this module (numba's cache does not notice changes in another module).
"""

from __future__ import annotations

import numba
import numpy as np
from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

from ...errors import InputError

#: integer code of each pooling of :data:`.setpolicy.POOLINGS` for :func:`set_forward_into`
POOL_CODES = {"mean": 0, "max": 1, "sum": 2, "mean+max": 3}
#: the exporter's penalty of a masked slot in the max pooling
MASK_NEG = 1.0e4
#: longest input row of a layer that :class:`SetCompiledForward` accepts: onnxruntime's MLAS
#: GEMM sums up to this many products in one chain (longer rows it slices, in an order not
#: reproduced here; measured: 256 inputs bit for bit, 265 and 300 not)
MAX_INPUTS = 256
#: outputs per vector (AVX2 float32); weight columns are padded to a multiple of it
LANES = 8

_F = np.float32
_NEG = _F(MASK_NEG)
_ONE = _F(1.0)
_ZERO = _F(0.0)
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


def _tile(n_rows: int, n_vec: int, act: bool):
    """An intrinsic ``tile(src, r0, n_in, w, j0, dst)``: rows ``r0 .. r0+n_rows-1`` x
    outputs ``j0 .. j0 + 8 n_vec - 1`` of ``dst = act(src[:, :n_in] @ w[:n_in] + w[n_in])``
    (float32 2-D arrays with unit inner stride, the bias the last row of ``w``; every output
    one fma chain over ``i = 0 .. n_in-1``; ``act``: :func:`tanh32` on the registers before
    the store)."""

    @intrinsic
    def tile(typingctx, src, r0, n_in, w, j0, dst):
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

    return tile


_t42, _t41, _h42, _h41 = (
    _tile(4, 2, False),
    _tile(4, 1, False),
    _tile(4, 2, True),
    _tile(4, 1, True),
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


@numba.njit(cache=True, error_model="numpy")
def _masked_sum(src, r0, k, e, ms, out, c):
    r"""``out[c + j]`` :math:`= \sum_s h_{r_0+s, j} m_s` for ``j < e`` in onnxruntime's order
    (its ``ReduceSum`` over the slots is a 1-row MLAS GEMM with ones): blocks of 4 slots
    summed in order, the blocks added in order, then a pair and a single for the rest, e.g.
    ``K = 7``: :math:`(((p_0 + p_1) + p_2) + p_3) + (p_4 + p_5)) + p_6`, :math:`p_s = h_s m_s`
    (measured bit for bit against onnxruntime for K = 1..11); 0 for ``K = 0``."""
    if k == 0:
        for j in range(e):
            out[c + j] = _ZERO
    s = 0
    while s + 4 <= k:
        m0, m1, m2, m3 = ms[s], ms[s + 1], ms[s + 2], ms[s + 3]
        h0, h1, h2, h3 = src[r0 + s], src[r0 + s + 1], src[r0 + s + 2], src[r0 + s + 3]
        if s == 0:
            for j in range(e):
                out[c + j] = ((h0[j] * m0 + h1[j] * m1) + h2[j] * m2) + h3[j] * m3
        else:
            for j in range(e):
                out[c + j] += ((h0[j] * m0 + h1[j] * m1) + h2[j] * m2) + h3[j] * m3
        s += 4
    if k - s >= 2:
        m0, m1 = ms[s], ms[s + 1]
        h0, h1 = src[r0 + s], src[r0 + s + 1]
        if s == 0:
            for j in range(e):
                out[c + j] = h0[j] * m0 + h1[j] * m1
        else:
            for j in range(e):
                out[c + j] += h0[j] * m0 + h1[j] * m1
        s += 2
    if k - s == 1:
        m0, h0 = ms[s], src[r0 + s]
        if s == 0:
            for j in range(e):
                out[c + j] = h0[j] * m0
        else:
            for j in range(e):
                out[c + j] += h0[j] * m0


@numba.njit(cache=True, error_model="numpy")
def _masked_max(src, r0, k, e, ms, out, c):
    r"""``out[c + j]`` :math:`= \max_s (h_{r_0+s, j} + 10^4 (m_s - 1))` (``-inf`` for
    ``K = 0``)."""
    for j in range(e):
        out[c + j] = -np.inf
    for s in range(k):
        pen = (ms[s] - _ONE) * _NEG
        h = src[r0 + s]
        for j in range(e):
            v = h[j] + pen
            out[c + j] = v if v > out[c + j] else out[c + j]


@numba.njit(cache=True, error_model="numpy")
def set_forward_runs(own, nbr, mask, enc, head, pool, s0, s1, x0, x1, out):
    """Logits ``out (G, M, n)`` of ``G`` runs: ``own (G, M, 5)``, ``nbr (G, M, K, 7)``,
    ``mask (G, M, K)`` float32.

    ``enc``, ``head``: tuples of the padded float32 layers ``(n_in + 1, n_pad)``, the bias
    the last row (:attr:`SetCompiledForward.enc`, ``.head``); ``pool``: :data:`POOL_CODES`;
    ``s0``, ``s1`` float32 scratch of at least ``G M K`` rows, ``x0``, ``x1`` of ``G M``,
    each rounded up to a multiple of 4, ``width`` columns (:func:`workspace`). Callable from
    other numba functions (no allocation). The layers run over the ``G M K`` neighbour rows
    and the ``G M`` agent rows at once; each row's
    arithmetic does not depend on ``G`` or its place.
    """
    g, m, k = mask.shape
    n_own, n_nb = own.shape[2], nbr.shape[3]
    n_pool = 2 if pool == 3 else 1
    e = (head[0].shape[0] - 1 - n_own) // n_pool  # width of the pooled code
    for b in range(g):
        for a in range(m):
            for s in range(k):
                row = s0[(b * m + a) * k + s]
                for i in range(n_nb):
                    row[i] = nbr[b, a, s, i]
    src, dst = s0, s1
    for layer in range(len(enc)):
        dense(src, g * m * k, enc[layer], True, dst)
        src, dst = dst, src
    for b in range(g):
        for a in range(m):
            row, r0 = b * m + a, (b * m + a) * k
            for i in range(n_own):
                x0[row, i] = own[b, a, i]
            cnt = _ZERO
            for s in range(k):
                cnt += mask[b, a, s]
            den, anyh = max(cnt, _ONE), min(cnt, _ONE)
            xa, ms = x0[row], mask[b, a]
            c = n_own
            if pool != 1:  # the masked sum, then the mean
                _masked_sum(src, r0, k, e, ms, xa, c)
                if pool != 2:
                    for j in range(e):
                        xa[c + j] = xa[c + j] / den
                c += e
            if pool == 1 or pool == 3:  # the penalized max, zero for an agent hearing nobody
                _masked_max(src, r0, k, e, ms, xa, c)
                for j in range(e):
                    xa[c + j] = xa[c + j] * anyh
    src, dst = x0, x1
    n_head = len(head)
    for layer in range(n_head):
        dense(src, g * m, head[layer], layer < n_head - 1, dst)
        src, dst = dst, src
    n = out.shape[2]
    for b in range(g):
        for a in range(m):
            for j in range(n):
                out[b, a, j] = src[b * m + a, j]


#: neighbour rows per call of :func:`set_forward_runs` in :func:`set_forward_into` (runs are
#: grouped so that the register tiles of small swarms are full; no effect on the values)
CHUNK_ROWS = 128


@numba.njit(cache=True, error_model="numpy")
def chunk_runs(m, k):
    """Runs per :func:`set_forward_runs` call of :func:`set_forward_into`."""
    return max(1, CHUNK_ROWS // max(m * k, 1))


@numba.njit(cache=True, error_model="numpy")
def workspace(g, m, k, width):
    """Scratch ``(s0, s1, x0, x1)`` of :func:`set_forward_runs` for ``G`` runs of ``M``
    agents with ``K`` slots."""
    n, n4 = g * m * k, -(-max(g * m * k, 1) // 4) * 4  # whole register tiles (:func:`dense`)
    a, a4 = g * m, -(-max(g * m, 1) // 4) * 4
    s0, x0 = np.empty((n4, width), dtype=np.float32), np.empty((a4, width), dtype=np.float32)
    s0[n:], x0[a:] = 0.0, 0.0  # the tile rows past the last run's are read, never written
    return s0, np.empty_like(s0), x0, np.empty_like(x0)


@numba.njit(cache=True, error_model="numpy")
def set_forward_into(own, nbr, mask, enc, head, pool, width, out):
    """``out[b] = set network(own[b], nbr[b], mask[b])`` for every run ``b``.

    ``own (B, M, 5)``, ``nbr (B, M, K, 7)``, ``mask (B, M, K)`` float32; ``out (B, M, n)``
    float32; ``width``: :attr:`SetCompiledForward.width`. In groups of :func:`chunk_runs`
    runs (:func:`set_forward_runs`); a run's logits do not depend on the others.
    """
    nb, m, k = mask.shape
    g = min(chunk_runs(m, k), max(nb, 1))
    s0, s1, x0, x1 = workspace(g, m, k, width)
    for b0 in range(0, nb, g):
        b1 = min(b0 + g, nb)
        set_forward_runs(
            own[b0:b1], nbr[b0:b1], mask[b0:b1], enc, head, pool,
            s0, s1, x0, x1, out[b0:b1],
        )  # fmt: skip


def _padded(w, b):
    """``[W; b]`` ``(n_in + 1, n_pad)`` float32, zero columns up to a multiple of 8."""
    n_in, n_out = w.shape
    wb = np.zeros((n_in + 1, -(-n_out // LANES) * LANES), dtype=np.float32)
    wb[:n_in, :n_out], wb[n_in, :n_out] = w, b
    return wb


def _expected_nodes(n_enc: int, n_head: int, parts: list[str]) -> list[tuple]:
    """``(op, inputs, outputs)`` of the graph of :func:`aoaswarm.learning.settrain.to_onnx`."""
    nodes = []

    def dense_nodes(prefix, cur, n, act_last):
        for i in range(n):
            nodes.append(("MatMul", [cur, f"{prefix}W{i}"], [f"{prefix}m{i}"]))
            nodes.append(("Add", [f"{prefix}m{i}", f"{prefix}b{i}"], [f"{prefix}a{i}"]))
            cur = f"{prefix}a{i}"
            if i < n - 1 or act_last:
                nodes.append(("Tanh", [cur], [f"{prefix}t{i}"]))
                cur = f"{prefix}t{i}"
        return cur

    h = dense_nodes("enc", "neighbours", n_enc, True)
    nodes += [
        ("Unsqueeze", ["mask", "ax2"], ["m3"]),
        ("ReduceSum", ["mask", "ax1"], ["cnt"]),
        ("Mul", [h, "m3"], ["hm"]),
        ("ReduceSum", ["hm", "ax1"], ["hsum"]),
        ("Max", ["cnt", "one"], ["cntc"]),
        ("Div", ["hsum", "cntc"], ["hmean"]),
        ("Sub", ["m3", "one"], ["m3m1"]),
        ("Mul", ["m3m1", "neg"], ["pen"]),
        ("Add", [h, "pen"], ["hpen"]),
        ("ReduceMax", ["hpen"], ["hmax0"]),
        ("Min", ["cnt", "one"], ["any"]),
        ("Mul", ["hmax0", "any"], ["hmax"]),
        ("Concat", ["own", *parts], ["x"]),
    ]
    out = dense_nodes("head", "x", n_head, False)
    nodes.append(("Identity", [out], ["logits"]))
    return nodes


_PARTS = {"mean": ["hmean"], "max": ["hmax"], "sum": ["hsum"], "mean+max": ["hmean", "hmax"]}
_ATTRS = {  # node output -> required attributes
    "cnt": {"keepdims": 1},
    "hsum": {"keepdims": 0},
    "hmax0": {"axes": [1], "keepdims": 0},
    "x": {"axis": 1},
}


class SetCompiledForward:
    """The size-independent network of an exported model, evaluated by :func:`set_forward_into`.

    Parameters
    ----------
    model : bytes
        A size-independent policy as serialized ONNX (what :class:`.setpolicy.SetPolicy`
        hands onnxruntime).

    Raises
    ------
    ValueError
        Not the graph of :func:`aoaswarm.learning.settrain.to_onnx` (nodes, wiring,
        attributes, constants and initializer shapes are checked; the caller then keeps
        onnxruntime).

    Notes
    -----
    The logits equal onnxruntime's bit for bit (module docstring); both are float32, up to
    1.5e-5 x max(1, |y|) from a float64 forward of the same weights (bundled model, outputs
    up to 18).
    """

    def __init__(self, model: bytes):
        import onnx
        from onnx import helper, numpy_helper

        try:
            graph = onnx.load_from_string(model).graph
        except Exception as exc:  # protobuf's own exception types
            raise ValueError(f"not an ONNX model: {exc}") from exc
        init = {t.name: numpy_helper.to_array(t) for t in graph.initializer}
        names = (
            [n for n in init if n.startswith("encW")],
            [n for n in init if n.startswith("headW")],
        )
        n_enc, n_head = len(names[0]), len(names[1])
        concat = [n for n in graph.node if n.op_type == "Concat"]
        parts = list(concat[0].input[1:]) if len(concat) == 1 else []
        pooling = next((p for p, v in _PARTS.items() if v == parts), None)
        if pooling is None or n_enc < 1 or n_head < 1:
            raise ValueError("not an exported DCAG set graph (pooling / layers)")
        want = _expected_nodes(n_enc, n_head, parts)
        got = [(n.op_type, list(n.input), list(n.output)) for n in graph.node]
        if got != want:
            raise ValueError("not an exported DCAG set graph (nodes)")
        for node in graph.node:
            need = _ATTRS.get(node.output[0])
            if need is not None:
                have = {a.name: helper.get_attribute_value(a) for a in node.attribute}
                if any(_plain(have.get(key)) != val for key, val in need.items()):
                    raise ValueError(f"not an exported DCAG set graph (attributes of {node.name})")
        io = ([i.name for i in graph.input], [o.name for o in graph.output])
        consts = {"ax1": [1], "ax2": [2], "one": 1.0, "neg": MASK_NEG}
        if io != (["own", "neighbours", "mask"], ["logits"]) or any(
            key not in init or init[key].ravel().tolist() != np.ravel(v).tolist()
            for key, v in consts.items()
        ):
            raise ValueError("not an exported DCAG set graph (inputs / constants)")
        enc = self._layers(init, "enc", n_enc)
        head = self._layers(init, "head", n_head)
        n_own = head[0][0].shape[0] - (2 if pooling == "mean+max" else 1) * enc[-1][0].shape[1]
        if n_own < 1:
            raise ValueError("not an exported DCAG set graph (head input width)")
        self.pooling, self.pool = pooling, POOL_CODES[pooling]
        self.n_own, self.n_neighbour = n_own, enc[0][0].shape[0]
        self.n_outputs = head[-1][0].shape[1]
        #: multiply-adds per neighbour slot (encoder) and per agent (head)
        self.macs_per_slot = sum(w.size for w, _ in enc)
        self.macs_per_agent = sum(w.size for w, _ in head)
        #: the encoder's and the head's layers: float32 ``[W; b]`` ``(n_in + 1, n_pad)``
        self.enc = tuple(_padded(w, b) for w, b in enc)
        self.head = tuple(_padded(w, b) for w, b in head)
        #: scratch row width: the widest padded layer or input row
        widths = [self.n_neighbour, head[0][0].shape[0]] + [
            w.shape[1] for w in self.enc + self.head
        ]
        self.width = max(widths)

    @staticmethod
    def _layers(init, prefix, n):
        out = []
        for i in range(n):
            w, b = init.get(f"{prefix}W{i}"), init.get(f"{prefix}b{i}")
            if w is None or b is None or w.ndim != 2 or b.shape != (w.shape[1],):
                raise ValueError(f"not an exported DCAG set graph ({prefix} layer {i})")
            if w.shape[0] > MAX_INPUTS:
                raise ValueError(
                    f"not an exported DCAG set graph this pass reproduces ({prefix} layer {i}: "
                    f"{w.shape[0]} inputs > {MAX_INPUTS})"
                )
            if out and out[-1][0].shape[1] != w.shape[0]:
                raise ValueError(f"not an exported DCAG set graph ({prefix} layer {i} shape)")
            out.append((np.asarray(w, dtype=np.float32), np.asarray(b, dtype=np.float32)))
        return out

    def macs(self, agents: int, slots: int) -> int:
        """Multiply-adds of one call on ``agents`` agents with ``slots`` neighbour slots."""
        return int(agents) * (int(slots) * self.macs_per_slot + self.macs_per_agent)

    def __call__(self, own, nbr, mask, out=None) -> np.ndarray:
        """Logits ``(B, M, n)`` float32 of ``own (B, M, 5)``, ``nbr (B, M, K, 7)``,
        ``mask (B, M, K)`` (validated, converted to contiguous float32)."""
        own = np.ascontiguousarray(own, dtype=np.float32)
        nbr = np.ascontiguousarray(nbr, dtype=np.float32)
        mask = np.ascontiguousarray(mask, dtype=np.float32)
        if own.ndim != 3 or own.shape[2] != self.n_own:
            raise InputError(f"`own` must have shape (B, M, {self.n_own}), got {own.shape}")
        b, m = own.shape[:2]
        if nbr.ndim != 4 or nbr.shape[:2] != (b, m) or nbr.shape[3] != self.n_neighbour:
            raise InputError(
                f"`nbr` must have shape ({b}, {m}, K, {self.n_neighbour}), got {nbr.shape}"
            )
        if mask.shape != nbr.shape[:3]:
            raise InputError(f"`mask` must have shape {nbr.shape[:3]}, got {mask.shape}")
        if out is None:
            out = np.empty((b, m, self.n_outputs), dtype=np.float32)
        set_forward_into(own, nbr, mask, self.enc, self.head, self.pool, self.width, out)
        return out


def _plain(value):
    return list(value) if isinstance(value, list | tuple) else value
