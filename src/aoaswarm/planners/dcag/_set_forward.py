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

- ``MatMul``, ``Add``, ``Tanh``: the register tiles of :mod:`._tiles` (fma chains from
  zero in input order, then the bias; MLAS's rational ``tanh``), bit for bit for layers of
  up to :data:`~._tiles.MAX_INPUTS` inputs, so :class:`SetCompiledForward` refuses wider
  ones;
- ``ReduceSum`` over the slots (a 1-row MLAS GEMM with ones): :func:`_masked_sum`'s order;
  ``Mul``, ``Sub``, ``Div``, ``Max``, ``Min`` one rounding each (no contraction).

The encoder runs over the neighbour rows of :data:`CHUNK_ROWS` runs at once, the head over
their agents. A row's result does not depend on the tile it falls in, so a run's logits are
the same alone and inside any batch (as onnxruntime's are).

Compiled on first use and cached on disk (``cache=True``). numba's cache does not notice a
change in another module that a cached function calls: after editing :mod:`._tiles`, clear
``__pycache__``.
"""

from __future__ import annotations

import numba
import numpy as np

from ...errors import InputError
from ._tiles import MAX_INPUTS, dense, padded

#: integer code of each pooling of :data:`.setpolicy.POOLINGS` for :func:`set_forward_into`
POOL_CODES = {"mean": 0, "max": 1, "sum": 2, "mean+max": 3}
#: the exporter's penalty of a masked slot in the max pooling
MASK_NEG = 1.0e4
_F = np.float32
_NEG = _F(MASK_NEG)
_ONE = _F(1.0)
_ZERO = _F(0.0)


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
        self.enc = tuple(padded(w, b) for w, b in enc)
        self.head = tuple(padded(w, b) for w, b in head)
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
