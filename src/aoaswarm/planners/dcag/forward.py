r"""Compiled (numba) forward pass of the DCAG networks, weights read from the ONNX file.

The exported graph (:mod:`aoaswarm.learning.export`) is one small MLP per agent, batched:
``Transpose(1, 0, 2)``, then per layer ``MatMul(W_l)``, ``Add(b_l)`` and ``Tanh`` or ``Relu``
(none after the last), then ``Transpose(1, 0, 2)``:

.. math:: z^{(0)}_{a} = x_{a}, \qquad z^{(l+1)}_{a} = \sigma\!\left(z^{(l)}_{a} W^{(l)}_{a}
   + b^{(l)}_{a}\right), \qquad y_a = z^{(L-1)}_{a} W^{(L-1)}_{a} + b^{(L-1)}_{a}

:class:`CompiledForward` reads the initializers with ``onnx.numpy_helper`` (it refuses any
other graph, so the caller keeps onnxruntime for it) and evaluates the same function in
float64 from the float32 weights and features, agent by agent; the result is rounded to
float32 like onnxruntime's. onnxruntime stays the reference (and the faster path for large
batches: its MLAS GEMMs win from ~1e5 multiply-adds per call, :data:`COMPILED_MAX_MACS`),
and the default of :class:`~aoaswarm.planners.dcag.policy.DCAGPolicy` (:data:`DEFAULT_FORWARD`).
Agreement (``tests/planners/test_dcag_forward.py``, 10^5 random feature rows per bundled
model): within 1e-6 x max(1, |y|) of a float64 numpy forward (the final float32 rounding);
onnxruntime, float32 throughout, is itself up to 9.2e-6 off that reference for the 64x64
nets (outputs up to 26), so compiled and onnxruntime differ by up to 9.5e-6 (4.5e-6
relative; 1.0-1.7e-6 for the paper-mode nets); class decisions equal wherever the top two
logits are not within 1e-4; flown paths identical in a 100-run x 200-step closed loop for
the bundled "classes" models (M = 2, 3). The paper-mode models' continuous ("dual") heads
move with the ~1e-6 output difference (decisions within 9e-7 rad of onnxruntime's on the
same views), so their flown paths part after a few steps. The size-independent model
(:mod:`.setpolicy`) has no compiled pass: onnxruntime evaluates it.

``tanh`` uses :math:`\tanh|x| = (1 - e)/(1 + e)`, :math:`e = e^{-2|x|}`, with the
polynomial ``exp_neg`` of :mod:`._kernels` (2 ulp; absolute error of tanh < 1e-15).
Compiled on first use and cached on disk (``cache=True``).
"""

from __future__ import annotations

import itertools

import numba
import numpy as np

from ._kernels import exp_neg

#: what :class:`~aoaswarm.planners.dcag.policy.DCAGPolicy` uses by default: onnxruntime, so
#: that a run's decisions do not depend on how many runs share its batch (onnxruntime's
#: batched graph gives the same bits at any batch size; the compiled pass differs from it by
#: ~1e-6 relative, which can flip a near-tie). ``"compiled"`` is opt-in
#: (``policy.forward = "compiled"``), as is ``"auto"``.
DEFAULT_FORWARD = "onnxruntime"

#: multiply-adds per call (rows x per-row MACs) up to which
#: :class:`~aoaswarm.planners.dcag.policy.DCAGPolicy` uses the compiled forward pass when its
#: ``forward`` is ``"auto"``; above it onnxruntime's batched float32 GEMMs are faster
#: (measured: equal at ~7e4-1.2e5 MACs, BENCHMARKS.md, dcag)
COMPILED_MAX_MACS = 100_000


@numba.njit(cache=True, error_model="numpy", nogil=True)
def _tanh(x):
    e = exp_neg(-2.0 * abs(x))
    t = (1.0 - e) / (1.0 + e)
    return t if x >= 0.0 else -t


@numba.njit(cache=True, error_model="numpy", nogil=True, fastmath={"contract"})
def mlp_forward(x, ws, bs, relu, width, out):
    """``out[b, a] = MLP_a(x[b, a])`` for float32 ``x`` ``(B, M, F)`` into float32 ``out``.

    ``ws``: tuple of float32 ``(M, n_in, n_out)`` weights (the ONNX initializers, read as
    float32: each product is formed in float64 from the exact float32 value, bit for bit
    what float64 copies give, at half the memory traffic: 1.2x faster at M = 8, whose
    float64 weights (580 kB) do not fit a 512 kB L2), ``bs`` of float64 ``(M, n_out)``
    biases; ``relu``: ReLU instead of tanh on the hidden layers; ``width``: the widest layer.
    """
    nb, m, nf = x.shape
    n_layers = len(ws)
    h = np.empty(width)
    acc = np.empty(width)
    for b in range(nb):
        for a in range(m):
            for i in range(nf):
                h[i] = x[b, a, i]
            n_in = nf
            for layer in range(n_layers):
                w = ws[layer]
                bias = bs[layer]
                n_out = w.shape[2]
                wa = w[a]
                ba = bias[a]
                for j in range(n_out):
                    acc[j] = ba[j]
                # eight input rows per pass over the outputs (contiguous rows: vectorized)
                n8 = n_in - n_in % 8
                for i in range(0, n8, 8):
                    h0, h1, h2, h3 = h[i], h[i + 1], h[i + 2], h[i + 3]
                    h4, h5, h6, h7 = h[i + 4], h[i + 5], h[i + 6], h[i + 7]
                    w0, w1, w2, w3 = wa[i], wa[i + 1], wa[i + 2], wa[i + 3]
                    w4, w5, w6, w7 = wa[i + 4], wa[i + 5], wa[i + 6], wa[i + 7]
                    for j in range(n_out):
                        acc[j] += (
                            (h0 * np.float64(w0[j]) + h1 * np.float64(w1[j]))
                            + (h2 * np.float64(w2[j]) + h3 * np.float64(w3[j]))
                        ) + (
                            (h4 * np.float64(w4[j]) + h5 * np.float64(w5[j]))
                            + (h6 * np.float64(w6[j]) + h7 * np.float64(w7[j]))
                        )
                for i in range(n8, n_in):
                    hi = h[i]
                    wi = wa[i]
                    for j in range(n_out):
                        acc[j] += hi * np.float64(wi[j])
                if layer == n_layers - 1:
                    for j in range(n_out):
                        out[b, a, j] = acc[j]
                elif relu:
                    for j in range(n_out):
                        h[j] = acc[j] if acc[j] > 0.0 else 0.0
                else:
                    for j in range(n_out):
                        h[j] = _tanh(acc[j])
                n_in = n_out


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
            ws.append(np.ascontiguousarray(w, dtype=np.float32))
            bs.append(np.ascontiguousarray(b[:, 0, :], dtype=np.float64))
            k += 2
            if nodes[k].op_type in ("Tanh", "Relu"):
                acts.append(nodes[k].op_type)
                k += 1
        if len(acts) != len(ws) - 1 or len(set(acts)) > 1:
            raise ValueError("not an exported DCAG MLP graph (activations)")
        for prev, nxt in itertools.pairwise(ws):
            if prev.shape[2] != nxt.shape[1] or prev.shape[0] != nxt.shape[0]:
                raise ValueError("not an exported DCAG MLP graph (layer shapes)")
        self.weights = tuple(ws)
        self.biases = tuple(bs)
        self.relu = acts[:1] == ["Relu"]
        self.n_uavs, self.n_features = ws[0].shape[0], ws[0].shape[1]
        self.n_outputs = ws[-1].shape[2]
        self.width = max([self.n_features] + [w.shape[2] for w in ws])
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
        mlp_forward(x, self.weights, self.biases, self.relu, self.width, out)
        return out
