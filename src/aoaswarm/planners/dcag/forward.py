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
  kernel), then the bias is added;
- ``Tanh``: MLAS's rational approximation :math:`v P(v^2) / Q(v^2)`, :math:`v =
  \mathrm{clip}(x, -9, 9)`;

both in the register tiles of :mod:`._tiles` (agent ``a``'s rows of all runs through its
layers together; one run: tiles of 1 row x 64 outputs, ~24 GMAC/s on the 2-core VM against
~11 for the same order written as numba loops).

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

from ._tiles import dense, dense_row, padded

#: what :class:`~aoaswarm.planners.dcag.policy.DCAGPolicy` uses by default: the compiled
#: pass for small calls, onnxruntime for large ones (the same bits either way: module
#: docstring); ``"compiled"`` and ``"onnxruntime"`` force one of them
DEFAULT_FORWARD = "auto"

#: multiply-adds per call (rows x per-row MACs) up to which ``forward="auto"`` uses the
#: compiled pass; above it onnxruntime's batched float32 GEMMs are faster (measured on the
#: 2-core VM, 2026-12-17: the compiled pass 5.8x / 5.1x / 2.7x faster for one run of M = 2 / 3
#: / 8, equal at ~0.5-1e6 MACs, onnxruntime ~2x faster from 3e6: BENCHMARKS.md, dcag)
COMPILED_MAX_MACS = 500_000


#: ``layout`` header of :func:`mlp_forward`: number of layers, widest layer, outputs, relu;
#: then per layer ``[offset, n_in, n_pad, 0]``
_L_N, _L_WIDTH, _L_OUT, _L_RELU, _L_HEAD = 0, 1, 2, 3, 4


@numba.njit(cache=True, error_model="numpy", nogil=True)
def mlp_forward(x, flat, layout, out):
    """``out[b, a] = MLP_a(x[b, a])`` for float32 ``x`` ``(B, M, F)`` into float32 ``out``
    ``(B, M, O)``.

    ``flat``: for every layer and agent the float32 ``[W_a; b_a]`` ``(n_in + 1, n_pad)``
    (:func:`._tiles.padded`: the ONNX initializers, the bias the last row, zero columns up
    to a multiple of 8), one after the other; ``layout`` (int64): ``[n_layers, width, O,
    relu]``, then per layer ``[offset, n_in, n_pad, 0]`` (:class:`CompiledForward` builds
    both). Agent ``a``'s ``B`` rows go through its layers together (:func:`._tiles.dense`:
    tiles of 4 rows; one run: :func:`._tiles.dense_row`), ReLU applied after the store.
    """
    nb, m, nf = x.shape
    n_layers, width = layout[_L_N], layout[_L_WIDTH]
    relu = layout[_L_RELU] != 0
    n_o = out.shape[2]
    rows = -(-max(nb, 1) // 4) * 4
    s0 = np.zeros((rows, width), dtype=np.float32)
    s1 = np.zeros((rows, width), dtype=np.float32)
    for a in range(m):
        for b in range(nb):
            for i in range(nf):
                s0[b, i] = x[b, a, i]
        src, dst = s0, s1
        for layer in range(n_layers):
            q = _L_HEAD + 4 * layer
            off, n_in, n_pad = layout[q], layout[q + 1], layout[q + 2]
            size = (n_in + 1) * n_pad
            wb = flat[off + a * size : off + (a + 1) * size].reshape((n_in + 1, n_pad))
            act = layer < n_layers - 1
            if nb == 1:
                dense_row(src, 0, wb, act and not relu, dst)
            else:
                dense(src, nb, wb, act and not relu, dst)
            if act and relu:
                for b in range(nb):
                    for j in range(n_pad):
                        if not dst[b, j] > 0.0:  # onnxruntime's Relu: max(x, 0)
                            dst[b, j] = 0.0 if dst[b, j] == dst[b, j] else dst[b, j]
            src, dst = dst, src
        for b in range(nb):
            for j in range(n_o):
                out[b, a, j] = src[b, j]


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
        # the kernel's copy (mlp_forward): every layer and agent as [W_a; b_a], the columns
        # padded to a multiple of 8, in one float32 array
        kw = [[padded(w[a], b[a]) for a in range(self.n_uavs)] for w, b in zip(ws, bs, strict=True)]
        self.width = max([self.n_features] + [k[0].shape[1] for k in kw])
        parts, layout, off = [], [len(kw), self.width, self.n_outputs, int(self.relu)], 0
        for k in kw:
            layout += [off, k[0].shape[0] - 1, k[0].shape[1], 0]
            parts += [wb.ravel() for wb in k]
            off += sum(wb.size for wb in k)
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
