r"""Compiled standard normals, bit for bit those of ``numpy.random.Generator(PCG64)``.

:func:`fill_normals` advances ``B`` PCG64 states and writes their standard normals, the same
numbers in the same order as ``Generator(PCG64(seed)).standard_normal(out=row)`` on each
row (the reference, :class:`aoaswarm.sim.streams.RunStreams` with ``impl="numpy"``):

- PCG64 (XSL-RR 128/64): :math:`s \leftarrow s\,a + c \bmod 2^{128}`, output
  :math:`\mathrm{rotr}_{64}(s_{hi} \oplus s_{lo},\ s_{hi} \gg 58)` of the new state, with
  numpy's multiplier :math:`a` (the 128-bit product is native LLVM ``i128`` arithmetic);
- numpy's 256-layer ziggurat (``random_standard_normal`` of numpy's ``distributions.c``):
  layer ``r & 0xff``, sign bit, 52-bit magnitude; the wedge test with ``exp`` and the tail
  (layer 0) with ``log1p`` of further draws, as numpy, libm's ``exp``/``log1p`` both. The
  tables are the ones numba's own ``Generator`` support carries (the same numbers as
  numpy's ``ziggurat_constants.h``).

It is faster than numpy's loop because the generator step is inlined (numpy calls it through
a function pointer per draw). The state layout is ``(B, 4)`` uint64 ``[s_hi, s_lo, c_hi,
c_lo]`` (:func:`pcg_states` reads it from PCG64 bit generators).

Everything the kernel calls is in this module: numba's disk cache does not notice a change
in another module that a cached function calls.
"""

from __future__ import annotations

import numba
import numpy as np
from llvmlite import ir
from numba.core import types
from numba.extending import intrinsic
from numba.np.random._constants import (
    fi_double,
    ki_double,
    wi_double,
    ziggurat_nor_inv_r,
    ziggurat_nor_r,
)

#: numpy's PCG64 multiplier (``PCG_DEFAULT_MULTIPLIER_128``)
PCG_MULT = (2549297995355413924 << 64) + 4865540595714422341

_KI = np.asarray(ki_double, dtype=np.uint64)
_WI = np.asarray(wi_double, dtype=np.float64)
_FI = np.asarray(fi_double, dtype=np.float64)
_NOR_R = float(ziggurat_nor_r)
_NOR_INV_R = float(ziggurat_nor_inv_r)
_MASK52 = np.uint64(0x000FFFFFFFFFFFFF)
_U8, _U1, _U11, _U58, _U63, _U64, _UFF = (np.uint64(k) for k in (8, 1, 11, 58, 63, 64, 0xFF))
_TO_DOUBLE = 1.0 / 9007199254740992.0
_SIGN = np.array([1.0, -1.0])


@intrinsic
def _pcg_step(typingctx, hi, lo, inc_hi, inc_lo):
    """``s * PCG_MULT + inc mod 2**128`` on ``(hi, lo)`` halves; returns the new halves."""
    u64 = types.uint64
    sig = types.UniTuple(u64, 2)(u64, u64, u64, u64)

    def codegen(context, builder, signature, args):
        i64, i128 = ir.IntType(64), ir.IntType(128)
        sh = ir.Constant(i128, 64)

        def join(h, l):
            return builder.or_(builder.shl(builder.zext(h, i128), sh), builder.zext(l, i128))

        s = builder.add(
            builder.mul(join(args[0], args[1]), ir.Constant(i128, PCG_MULT)), join(args[2], args[3])
        )
        new = (builder.trunc(builder.lshr(s, sh), i64), builder.trunc(s, i64))
        return context.make_tuple(builder, signature.return_type, new)

    return sig, codegen


@numba.njit(cache=True, inline="always")
def _output(hi, lo):
    """XSL-RR output of a state: ``rotr64(hi ^ lo, hi >> 58)``."""
    v = hi ^ lo
    rot = hi >> _U58
    return (v >> rot) | (v << ((_U64 - rot) & _U63))


@numba.njit(cache=True)
def _slow(hi, lo, ih, il, idx, rabs, x):
    """The ziggurat's rejection branches (layer 0 tail, wedge); ``(accepted, x, hi, lo)``."""
    if idx == 0:
        while True:
            hi, lo = _pcg_step(hi, lo, ih, il)
            u1 = np.float64(_output(hi, lo) >> _U11) * _TO_DOUBLE
            hi, lo = _pcg_step(hi, lo, ih, il)
            u2 = np.float64(_output(hi, lo) >> _U11) * _TO_DOUBLE
            xx = -_NOR_INV_R * np.log1p(-u1)
            yy = -np.log1p(-u2)
            if yy + yy > xx * xx:
                if (rabs >> _U8) & _U1:
                    return True, -(_NOR_R + xx), hi, lo
                return True, _NOR_R + xx, hi, lo
    hi, lo = _pcg_step(hi, lo, ih, il)
    u = np.float64(_output(hi, lo) >> _U11) * _TO_DOUBLE
    ok = (_FI[idx - 1] - _FI[idx]) * u + _FI[idx] < np.exp(-0.5 * x * x)
    return ok, x, hi, lo


@numba.njit(cache=True)
def fill_normals(state, out):
    """Fill each row of ``out (B, L)`` with its state's next ``L`` standard normals.

    ``state (B, 4)`` uint64 ``[s_hi, s_lo, c_hi, c_lo]``, advanced in place.
    """
    for b in range(out.shape[0]):
        hi, lo, ih, il = state[b, 0], state[b, 1], state[b, 2], state[b, 3]
        k = 0
        n = out.shape[1]
        while k < n:
            hi, lo = _pcg_step(hi, lo, ih, il)
            r = _output(hi, lo)
            idx = np.int64(r & _UFF)
            r >>= _U8
            rabs = (r >> _U1) & _MASK52
            x = np.float64(np.int64(rabs)) * _WI[idx]  # rabs < 2**52: exact, signed convert
            x = x * _SIGN[np.int64(r & _U1)]  # -x where the sign bit is set (exact)
            if rabs < _KI[idx]:
                out[b, k] = x
                k += 1
                continue
            ok, x, hi, lo = _slow(hi, lo, ih, il, idx, rabs, x)
            if ok:
                out[b, k] = x
                k += 1
        state[b, 0], state[b, 1] = hi, lo


def pcg_states(bit_generators) -> np.ndarray:
    """``(B, 4)`` uint64 states ``[s_hi, s_lo, c_hi, c_lo]`` of PCG64 bit generators."""
    out = np.empty((len(bit_generators), 4), dtype=np.uint64)
    m = (1 << 64) - 1
    for b, bg in enumerate(bit_generators):
        st = bg.state
        if st["bit_generator"] != "PCG64":
            raise ValueError(f"`bit_generators` must be PCG64, got {st['bit_generator']}")
        s, c = st["state"]["state"], st["state"]["inc"]
        out[b] = (s >> 64, s & m, c >> 64, c & m)
    return out
