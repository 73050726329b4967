r"""One compiled call per DCAG swarm decision (issue 15): features, networks, filter, protocol.

:func:`fixed_decision` runs, for a fixed-size (per-M) model in calm air and without a lost
UAV, the four steps of :meth:`~.planner.DCAGPlanner.plan` that otherwise cross from Python
into numba one by one (:func:`set_decision` the same for the size-independent model, with its
features and network: :mod:`._set_kernel`, :mod:`._set_forward`):

1. the features (:func:`._kernels.encode_improved` or :func:`._kernels.encode_paper`);
2. the networks (:func:`.forward.mlp_forward`, onnxruntime's float32 arithmetic bit for bit);
3. the decoding and the one-step safety filter (:func:`._kernels.decide`);
4. the priority protocol with the orbit fallback (:func:`._protocol_kernel.priority_orbit`),
   each agent's own position, heading and estimate taken from the diagonal of its view.

The functions are the same compiled functions the step-by-step path calls, on the same
arguments, so the decisions, the unsafe flags and the committed orbit directions are the
same bits (``tests/planners/test_dcag_fused.py``); what the fusion removes is the Python
between them: argument checks, array allocation and seven dispatches (measured at M = 8,
one run: the fixed-size decision 43 -> 19-23 us with the faster forward pass, the default
model's 131 -> 33 us; BENCHMARKS.md, dcag). :class:`FusedStep` holds the constants of one
``(B, M)``, policy and context.

numba's disk cache keys a cached function on its own module's source only: after an edit of
one of the modules this kernel calls, clear ``__pycache__`` (a fresh install has no cache).
"""

from __future__ import annotations

import numba
import numpy as np

from ...errors import InputError
from ._kernels import cis_into, decide, encode_improved, encode_paper
from ._protocol_kernel import priority_orbit
from ._set_forward import set_forward_into
from ._set_kernel import set_features_into
from .forward import mlp_forward

#: ``lay`` of the kernels: flags, then (offset, length) of each packed parameter, then the
#: number of network outputs
_PAPER, _PROTOCOL, _PRIORITY, _FPRM, _DPRM, _GRID, _PPRM, _EPS, _NOUT = 0, 1, 2, 3, 5, 7, 9, 11, 12


@numba.njit(cache=True, error_model="numpy")
def fixed_decision(lp, lh, le, info, has_info, committed, has_commit, active, flat, layout, prm,
                   lay, out_u, out_unsafe, out_dir):  # fmt: skip
    """One swarm decision of a fixed-size policy into ``out_u (B, M)``.

    ``lp (B, M, M, 2)``, ``lh (B, M, M)``, ``le (B, M, E)`` validated float64 views;
    ``flat``, ``layout``: :class:`.forward.CompiledForward`'s weights; ``prm``: the packed
    float64 parameters of the feature kernel, the decoding (:func:`._kernels.decide_params`),
    the protocol's candidate grid and constants and the ties' tolerance, at the offsets of
    ``lay`` (int64), which also flags the paper mode, the protocol (safety on) and the
    priority order. With the protocol, ``info``, ``committed``, ``active`` as
    :func:`._protocol_kernel.priority_orbit` takes them, into ``out_unsafe (B,)`` and
    ``out_dir (B, M)``; without it ``out_u`` is the filtered decoding.
    """
    b_n, m = lp.shape[0], lp.shape[1]
    fprm = prm[lay[_FPRM] : lay[_FPRM] + lay[_FPRM + 1]]
    feats = np.empty((b_n, m, layout[5]), dtype=np.float32)  # layer 0: n_in
    cs = np.empty((2, b_n, m, m))
    nn_out = np.empty((b_n, m, layout[2]), dtype=np.float32)
    if lay[_PAPER]:
        encode_paper(lp, le, fprm, feats)
        cis_into(lh.reshape(-1), cs[0].reshape(-1), cs[1].reshape(-1))
    else:
        encode_improved(lp, lh, le, fprm, feats, cs)
    mlp_forward(feats, flat, layout, nn_out)
    _decide_and_protocol(nn_out, lp, lh, le, cs, info, has_info, committed, has_commit, active,
                         prm, lay, out_u, out_unsafe, out_dir)  # fmt: skip


@numba.njit(cache=True, error_model="numpy")
def set_decision(lp, lh, le, info, has_info, committed, has_commit, active, enc, head, pool,
                 width, prm, lay, out_u, out_unsafe, out_dir):  # fmt: skip
    """:func:`fixed_decision` for the size-independent model: its features
    (:func:`._set_kernel.set_features_into`, every other UAV heard), its network
    (:func:`._set_forward.set_forward_into` with ``enc``, ``head``, ``pool``, ``width`` of
    :class:`._set_forward.SetCompiledForward`), then the same decoding, filter and protocol."""
    b_n, m = lp.shape[0], lp.shape[1]
    k = max(m - 1, 0)
    f32 = np.float32
    own = np.empty((b_n, m, 5), dtype=f32)
    nbr = np.empty((b_n, m, k, 7), dtype=f32)
    mask = np.empty((b_n, m, k), dtype=f32)
    fprm = prm[lay[_FPRM] : lay[_FPRM] + lay[_FPRM + 1]]
    set_features_into(lp, lh, le, np.ones((1, 1, 1), dtype=np.bool_), False, fprm, own, nbr,
                      mask)  # fmt: skip
    logits = np.empty((b_n, m, lay[_NOUT]), dtype=f32)
    set_forward_into(own, nbr, mask, enc, head, pool, width, logits)
    cs = np.empty((2, b_n, m, m))
    cis_into(lh.reshape(-1), cs[0].reshape(-1), cs[1].reshape(-1))
    _decide_and_protocol(logits, lp, lh, le, cs, info, has_info, committed, has_commit, active,
                         prm, lay, out_u, out_unsafe, out_dir)  # fmt: skip


@numba.njit(cache=True, error_model="numpy")
def _decide_and_protocol(nn_out, lp, lh, le, cs, info, has_info, committed, has_commit, active,
                         prm, lay, out_u, out_unsafe, out_dir):  # fmt: skip
    """Decoding and one-step filter (:func:`._kernels.decide`), then (flagged) the priority
    protocol from each agent's own position, heading and estimate (its view's diagonal)."""
    b_n, m = lp.shape[0], lp.shape[1]
    dprm = prm[lay[_DPRM] : lay[_DPRM] + lay[_DPRM + 1]]
    if not lay[_PROTOCOL]:
        decide(nn_out, lp, lh, le, cs, dprm, out_u)
        return
    u = np.empty((b_n, m))
    decide(nn_out, lp, lh, le, cs, dprm, u)
    pos = np.empty((b_n, m, 2))
    cur = np.empty((b_n, m))
    est = np.empty((b_n, m, 2))
    for b in range(b_n):
        for a in range(m):
            pos[b, a, 0], pos[b, a, 1] = lp[b, a, a, 0], lp[b, a, a, 1]
            cur[b, a] = lh[b, a, a]
            est[b, a, 0], est[b, a, 1] = le[b, a, 0], le[b, a, 1]
    grid = prm[lay[_GRID] : lay[_GRID] + lay[_GRID + 1]]
    pprm = prm[lay[_PPRM] : lay[_PPRM] + lay[_PPRM + 1]]
    eps = prm[lay[_EPS]]
    priority_orbit(u, pos, cur, est, info, False, info, has_info, committed, has_commit,
                   active, grid, pprm, lay[_PRIORITY] != 0, out_u, out_unsafe, out_dir,
                   eps)  # fmt: skip


_ZERO22 = np.zeros((1, 2, 2))


class FusedStep:
    """One of the kernels above for one ``(B, M)``, policy, forward pass and context, with
    every constant packed once, so that a decision costs one call.

    Parameters
    ----------
    policy : DCAGPolicy or SetPolicy
        The policy: :func:`fixed_decision` for a fixed-size one, :func:`set_decision` for
        the size-independent one.
    compiled : CompiledForward or SetCompiledForward
        Its compiled forward pass (``policy.compiled_for``).
    batch, n_uavs : int
        The decision's shape.
    dprm : ndarray
        :func:`._kernels.decide_params` (with or without the one-step filter).
    grid, pprm : ndarray or None
        The protocol's candidate turns and constants (:func:`.protocol._constants`);
        ``None``: no protocol (safety off).
    priority : bool
        The priority protocol (false: the unsound independent check, a negative control).
    """

    def __init__(self, policy, compiled, batch, n_uavs, dprm, grid, pprm, priority):
        self.shape = (batch, n_uavs)
        self.protocol = grid is not None
        fixed = hasattr(compiled, "layout")
        if fixed:
            self._kernel, self._net = fixed_decision, (compiled.flat, compiled.layout)
            fprm, paper = policy._prm, policy.spec.mode != "improved"
        else:
            self._kernel = set_decision
            self._net = (compiled.enc, compiled.head, compiled.pool, compiled.width)
            fprm, paper = policy._kprm, False
        parts = [fprm, dprm]
        if self.protocol:
            parts += [grid, pprm]
        parts.append(np.array([1e-9]))  # the ties' tolerance of priority_filter
        lay, off = [int(paper), int(self.protocol), int(priority)], 0
        for q in parts:
            lay += [off, q.size]
            off += q.size
        if not self.protocol:
            lay[_GRID:_GRID] = [0, 0, 0, 0]  # no grid, no pprm
        self._prm = np.concatenate([np.ravel(q) for q in parts]).astype(np.float64)
        self._lay = np.array([*lay[: _EPS + 1], compiled.n_outputs], dtype=np.int64)
        self._zero = np.zeros((batch, n_uavs))
        self._ones = np.ones((batch, n_uavs), dtype=bool)
        # the overload's entry point, called without the dispatcher's type resolution: every
        # argument but the views is made here with a fixed type, and check_view makes the
        # views C-contiguous float64 of fixed dimensions
        self._entry = None

    def __call__(self, lp, lh, le, info, committed, active):
        """``(u, unsafe, direction)`` of validated views ``lp, lh, le``
        (:func:`~.features.check_view`: C-contiguous float64); ``info (B, 2, 2)`` or None,
        ``committed (B, M)`` (a ``direction`` this step returned) or None, ``active (B, M)``
        or None."""
        out_u = np.empty(self.shape)
        out_unsafe = np.empty(self.shape[0], dtype=bool)
        out_dir = np.empty(self.shape)
        has_info = info is not None
        info = np.ascontiguousarray(info, dtype=np.float64) if has_info else _ZERO22
        active = self._ones if active is None else np.ascontiguousarray(active, dtype=bool)
        if has_info and info.shape != (self.shape[0], 2, 2):
            raise InputError(f"the view's `info` must have shape (B, 2, 2), got {info.shape}")
        if active.shape != self.shape:
            raise InputError(f"the view's `active` must have shape (B, M), got {active.shape}")
        has_commit = committed is not None
        if not has_commit:
            committed = self._zero
        args = (lp, lh, le, info, has_info, committed, has_commit, active, *self._net,
                self._prm, self._lay, out_u, out_unsafe, out_dir)  # fmt: skip
        if self._entry is not None:
            self._entry(*args)
        else:
            self._kernel(*args)
            if self._entry is None:  # the compiled overload of these argument types
                sig = tuple(numba.typeof(a) for a in args)
                self._entry = self._kernel.get_overload(sig)
        if not self.protocol:
            return out_u, None, None
        return out_u, out_unsafe, out_dir
