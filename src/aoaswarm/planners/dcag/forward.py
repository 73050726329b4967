r"""Compiled (numba) forward pass of the DCAG networks, weights read from the ONNX file.

The exported graph (:mod:`aoaswarm.learning.export`) is one small MLP per agent, batched:
``Transpose(1, 0, 2)``, then per layer ``MatMul(W_l)``, ``Add(b_l)`` and ``Tanh`` or ``Relu``
(none after the last), then ``Transpose(1, 0, 2)``:

.. math:: z^{(0)}_{a} = x_{a}, \qquad z^{(l+1)}_{a} = \sigma\!\left(z^{(l)}_{a} W^{(l)}_{a}
   + b^{(l)}_{a}\right), \qquad y_a = z^{(L-1)}_{a} W^{(L-1)}_{a} + b^{(L-1)}_{a}

:class:`CompiledForward` reads the initializers with ``onnx.numpy_helper`` (it refuses any
other graph, so the caller keeps onnxruntime for it) and evaluates the same function with
onnxruntime's own float32 arithmetic, agent by agent:

- ``MatMul`` then ``Add``: each output starts from 0, the products are added in input order
  with one fused multiply-add each (the accumulation order of onnxruntime's MLAS GEMM
  kernel), then the bias is added (:func:`dense32`);
- ``Tanh``: MLAS's rational approximation :math:`v P(v^2) / Q(v^2)`, :math:`v =
  \mathrm{clip}(x, -9, 9)` (:func:`tanh32`).

The outputs are then onnxruntime's **bit for bit** whenever onnxruntime runs its GEMM
(two or more runs in the batch): 0 difference on 10^5 random feature rows of every bundled
model and on 4e5 tanh arguments (``tests/planners/test_dcag_forward.py``). onnxruntime on a
batch of one run takes a matrix-vector path with another summation order, up to 7.6e-6
(2.5e-7 relative) off its own batched outputs: the compiled pass gives a run the same bits
alone as in any batch. Both are float32: against a float64 numpy forward of the same weights
they are up to 9.2e-6 off (outputs up to 26).

:data:`DEFAULT_FORWARD` (``"auto"``): the compiled pass up to :data:`COMPILED_MAX_MACS`
multiply-adds per call, onnxruntime's batched GEMMs above it, so the choice never changes a
decision. onnxruntime stays the reference (``forward = "onnxruntime"``).

Compiled on first use and cached on disk (``cache=True``).
"""

from __future__ import annotations

import itertools

import numba
import numpy as np

#: what :class:`~aoaswarm.planners.dcag.policy.DCAGPolicy` uses by default: the compiled
#: pass for small calls, onnxruntime for large ones (the same bits either way: module
#: docstring); ``"compiled"`` and ``"onnxruntime"`` force one of them
DEFAULT_FORWARD = "auto"

#: multiply-adds per call (rows x per-row MACs) up to which ``forward="auto"`` uses the
#: compiled pass; above it onnxruntime's batched float32 GEMMs are faster (measured on the
#: 2-core VM, 2026-12-17: the compiled pass 5.8x / 5.1x / 2.7x faster for one run of M = 2 / 3
#: / 8, equal at ~0.5-1e6 MACs, onnxruntime ~2x faster from 3e6: BENCHMARKS.md, dcag)
COMPILED_MAX_MACS = 500_000


_F32 = np.float32
# onnxruntime's Tanh (MLAS ``MlasComputeTanh``): the rational minimax form on [-9, 9]
_TA = tuple(_F32(v) for v in (4.89352455891786e-03, 6.37261928875436e-04, 1.48572235717979e-05,
                               5.12229709037114e-08, -8.60467152213735e-11,
                               2.00018790482477e-13, -2.76076847742355e-16))  # fmt: skip
_TB = tuple(_F32(v) for v in (4.89352518554385e-03, 2.26843463243900e-03,
                               1.18534705686654e-04, 1.19825839466702e-06))  # fmt: skip
_A1, _A3, _A5, _A7, _A9, _A11, _A13 = _TA
_B0, _B2, _B4, _B6 = _TB
_LO, _HI = _F32(-9.0), _F32(9.0)


@numba.njit(inline="always", cache=True, error_model="numpy", fastmath={"contract"})
def tanh32(x):
    r""":math:`\tanh x` in float32 as onnxruntime computes it: :math:`v = \mathrm{clip}(x, -9,
    9)`, :math:`s = v^2`, :math:`v\,P(s) / Q(s)` (degree 6 / 3 in ``s``, Horner, one FMA per
    step; branch-free, so the output loops vectorize). Inlined: the bits are onnxruntime's
    where the caller is compiled with ``fastmath={"contract"}`` (the FMAs), as
    :func:`mlp_forward` is."""
    v = min(max(x, _LO), _HI)
    s = v * v
    p = s * _A13 + _A11
    p = p * s + _A9
    p = p * s + _A7
    p = p * s + _A5
    p = p * s + _A3
    p = p * s + _A1
    q = s * _B6 + _B4
    q = q * s + _B2
    q = q * s + _B0
    return (p * v) / q


@numba.njit(inline="always", cache=True, error_model="numpy", fastmath={"contract"})
def dense32(h, n_in, wa, ba, acc):
    """``acc[j] = (sum_i h[i] wa[i, j]) + ba[j]`` in float32: the products added from zero in
    input order, one FMA each, then the bias (onnxruntime's ``MatMul`` then ``Add``, bit for
    bit), four inputs per pass over the outputs."""
    n_out = wa.shape[1]
    for j in range(n_out):
        acc[j] = _F32(0.0)
    n4 = n_in - n_in % 4
    for i in range(0, n4, 4):
        h0, h1, h2, h3 = h[i], h[i + 1], h[i + 2], h[i + 3]
        w0, w1, w2, w3 = wa[i], wa[i + 1], wa[i + 2], wa[i + 3]
        for j in range(n_out):
            t = acc[j]
            t += h0 * w0[j]
            t += h1 * w1[j]
            t += h2 * w2[j]
            t += h3 * w3[j]
            acc[j] = t
    for i in range(n4, n_in):
        hi = h[i]
        wi = wa[i]
        for j in range(n_out):
            acc[j] += hi * wi[j]
    for j in range(n_out):
        acc[j] = acc[j] + ba[j]


#: ``layout`` header of :func:`mlp_forward`: number of layers, widest layer, outputs, relu
_L_N, _L_WIDTH, _L_OUT, _L_RELU, _L_HEAD = 0, 1, 2, 3, 4


@numba.njit(cache=True, error_model="numpy", nogil=True, fastmath={"contract"})
def mlp_forward(x, flat, layout, out):
    """``out[b, a] = MLP_a(x[b, a])`` for float32 ``x`` ``(B, M, F)`` into float32 ``out``
    ``(B, M, O)``.

    ``flat``: every layer's float32 weights ``(M, n_in, n_out)`` and biases ``(M, n_out)``
    (the ONNX initializers; the last layer's outputs padded with zero columns to a multiple
    of 8, ``O`` <= its width), one after the other; ``layout`` (int64): ``[n_layers, width,
    O, relu]``, then per layer ``[weight offset, n_in, n_out, bias offset]``
    (:class:`CompiledForward` builds both).
    """
    nb, m, nf = x.shape
    n_layers, width = layout[_L_N], layout[_L_WIDTH]
    relu = layout[_L_RELU] != 0
    n_o = out.shape[2]
    h = np.empty(width, np.float32)
    acc = np.empty(width, np.float32)
    for b in range(nb):
        for a in range(m):
            for i in range(nf):
                h[i] = x[b, a, i]
            for layer in range(n_layers):
                q = _L_HEAD + 4 * layer
                w_off, n_in, n_out, b_off = layout[q], layout[q + 1], layout[q + 2], layout[q + 3]
                wa = flat[w_off + a * n_in * n_out : w_off + (a + 1) * n_in * n_out]
                dense32(h, n_in, wa.reshape((n_in, n_out)), flat[b_off + a * n_out :], acc)
                if layer == n_layers - 1:
                    for j in range(n_o):
                        out[b, a, j] = acc[j]
                elif relu:
                    for j in range(n_out):
                        h[j] = acc[j] if acc[j] > 0.0 else _F32(0.0)
                else:
                    for j in range(n_out):
                        h[j] = tanh32(acc[j])


class CompiledForward:
    """The networks of an exported DCAG model, evaluated by :func:`mlp_forward`.

    Parameters
    ----------
    model : bytes
        The serialized ONNX model (the same bytes onnxruntime loads).

    Raises
    ------
    ValueError
        The graph is not the exported per-agent MLP (the caller then keeps onnxruntime).
    """

    def __init__(self, model: bytes):
        import onnx
        from onnx import numpy_helper

        graph = onnx.load_from_string(model).graph
        init = {t.name: numpy_helper.to_array(t) for t in graph.initializer}
        nodes = list(graph.node)
        ops = [n.op_type for n in nodes]
        if len(nodes) < 5 or ops[0] != "Transpose" or ops[-1] != "Transpose":
            raise ValueError("not an exported DCAG MLP graph (Transpose ... Transpose)")
        ws, bs, acts = [], [], []
        k = 1
        while k < len(nodes) - 1:
            mm, add = nodes[k], nodes[k + 1]
            if mm.op_type != "MatMul" or add.op_type != "Add":
                raise ValueError(f"not an exported DCAG MLP graph (node {k}: {mm.op_type})")
            w = init.get(mm.input[1])
            b = init.get(add.input[1])
            if w is None or b is None or w.ndim != 3 or b.shape != (w.shape[0], 1, w.shape[2]):
                raise ValueError(f"not an exported DCAG MLP graph (layer weights at node {k})")
            ws.append(np.array(w, dtype=np.float32))  # writable: faster code
            bs.append(np.array(b[:, 0, :], dtype=np.float32))
            k += 2
            if nodes[k].op_type in ("Tanh", "Relu"):
                acts.append(nodes[k].op_type)
                k += 1
        if len(acts) != len(ws) - 1 or len(set(acts)) > 1:
            raise ValueError("not an exported DCAG MLP graph (activations)")
        for prev, nxt in itertools.pairwise(ws):
            if prev.shape[2] != nxt.shape[1] or prev.shape[0] != nxt.shape[0]:
                raise ValueError("not an exported DCAG MLP graph (layer shapes)")
        #: the ONNX initializers: float32 ``(M, n_in, n_out)`` weights, ``(M, n_out)`` biases
        self.weights = tuple(ws)
        self.biases = tuple(bs)
        self.relu = acts[:1] == ["Relu"]
        self.n_uavs, self.n_features = ws[0].shape[0], ws[0].shape[1]
        self.n_outputs = ws[-1].shape[2]
        # the kernel's copy (mlp_forward): the last layer padded with zero outputs to a
        # multiple of 8, everything in one float32 array
        pad = -self.n_outputs % 8
        m = self.n_uavs
        last_w = np.concatenate([ws[-1], np.zeros((m, ws[-1].shape[1], pad), np.float32)], 2)
        last_b = np.concatenate([bs[-1], np.zeros((m, pad), np.float32)], 1)
        kw, kb = (*ws[:-1], last_w), (*bs[:-1], last_b)
        self.width = max([self.n_features] + [w.shape[2] for w in kw])
        parts, layout, off = [], [len(kw), self.width, self.n_outputs, int(self.relu)], 0
        for w, b in zip(kw, kb, strict=True):
            layout += [off, w.shape[1], w.shape[2], off + w.size]
            parts += [w.ravel(), b.ravel()]
            off += w.size + b.size
        self.flat = np.concatenate(parts).astype(np.float32)
        self.layout = np.array(layout, dtype=np.int64)
        #: multiply-adds per feature row (one agent of one run)
        self.macs_per_row = sum(w.shape[1] * w.shape[2] for w in ws)

    def __call__(self, features, out=None) -> np.ndarray:
        """Outputs ``(B, M, O)`` float32 of float32 features ``(B, M, F)`` (validated)."""
        x = np.ascontiguousarray(features, dtype=np.float32)
        if x.ndim != 3 or x.shape[1:] != (self.n_uavs, self.n_features):
            from ...errors import InputError

            raise InputError(
                f"`features` must have shape (B, {self.n_uavs}, {self.n_features}), got {x.shape}"
            )
        if out is None:
            out = np.empty((x.shape[0], self.n_uavs, self.n_outputs), dtype=np.float32)
        mlp_forward(x, self.flat, self.layout, out)
        return out
