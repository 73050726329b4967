r"""Exhaustive CRTO solver: every one of the :math:`n^M` joint candidates (exact on the grid).

Joint candidates are enumerated in mixed radix (UAV 1 the most significant digit) and
evaluated for all states at once in chunks of bounded memory; each state keeps its running
lexicographic best of (violation, criterion). Ties go to the first joint candidate. The sums
are additive over UAVs (:mod:`.base`), so a chunk is an outer sum of per-UAV tables: no
joint geometry is ever recomputed.
"""

from __future__ import annotations

import numpy as np

from ...errors import InputError
from .base import HeadingProblem, criterion_of_sums, lex_argmin, lex_better

#: default largest joint space the exhaustive solver accepts (31 headings: M <= 4)
MAX_JOINT = 1_000_000

#: float64 elements per working array of one chunk (about 8 MiB)
_CHUNK_ELEMENTS = 1 << 20


def joint_size(n_headings: int, n_uavs: int) -> int:
    """Number of joint candidates :math:`n^M` (exact integer)."""
    return int(n_headings) ** int(n_uavs)


def check_joint(n_headings: int, n_uavs: int, max_joint: int) -> int:
    """Return :math:`n^M`, or raise ``ValueError`` when it exceeds ``max_joint``."""
    size = joint_size(n_headings, n_uavs)
    if size > max_joint:
        raise InputError(
            f"exhaustive CRTO refuses {n_headings}^{n_uavs} = {size:,} joint candidates "
            f"(> `max_joint` = {max_joint:,}); use solver='fast' or 'evolutionary', fewer "
            "`n_headings`, or raise `max_joint`"
        )
    return size


def solve_exhaustive(
    problem: HeadingProblem, *, max_joint: int = MAX_JOINT
) -> tuple[np.ndarray, int]:
    """Exact lexicographic optimum over all joint candidates.

    The last ``L = min(M, 2)`` UAVs are enumerated by broadcasting (an ``n x n`` block of
    sums per state); the first ``M - L`` UAVs in chunks of explicit index tuples.

    Returns
    -------
    index : ndarray of int, shape (B, M)
    n_evaluations : int
        :math:`n^M` joint candidates per state.
    """
    B, M, n = problem.shape
    size = check_joint(n, M, max_joint)
    L = min(M, 2)
    O = M - L
    tables = (problem.c, problem.x, problem.y)
    inner_shape = (n,) * L
    # inner block: sums and violation of the last L UAVs, shape (B, n[, n])
    if L == 2:
        a, b = O, O + 1
        inner = [t[:, a, :, None] + t[:, b, None, :] for t in tables]
        inner_v = problem.unary[:, a, :, None] + problem.unary[:, b, None, :]
        if problem.pair_active[:, a, b].any():
            inner_v = inner_v + problem.pair[:, a, b]
    else:
        inner = [t[:, 0, :] for t in tables]
        inner_v = problem.unary[:, 0, :]
    n_inner = n**L
    outer_size = n**O
    chunk = max(1, min(outer_size, _CHUNK_ELEMENTS // max(B * n_inner, 1)))
    radix = n ** np.arange(O - 1, -1, -1, dtype=np.int64)
    rows = np.arange(B)
    best_idx = np.zeros((B, M), dtype=np.int64)
    best_v = np.full(B, np.inf)
    best_f = np.full(B, np.inf)
    expand = (slice(None), slice(None)) + (None,) * L  # (B, K) -> (B, K, 1[, 1])
    for start in range(0, outer_size, chunk):
        flat = np.arange(start, min(start + chunk, outer_size), dtype=np.int64)
        oj = (flat[:, None] // radix) % n  # (K, O)
        K = flat.size
        sums = []
        for q, t in enumerate(tables):
            o = problem.prior[:, q, None] + sum(
                (t[:, i, oj[:, i]] for i in range(O)), np.zeros((B, K))
            )
            sums.append(o[expand] + inner[q][:, None])
        v = sum((problem.unary[:, i, oj[:, i]] for i in range(O)), np.zeros((B, K)))
        for i in range(O):
            for k in range(i + 1, O):
                if problem.pair_active[:, i, k].any():
                    v = v + problem.pair[:, i, k][:, oj[:, i], oj[:, k]]
        v = v[expand] + inner_v[:, None]
        for i in range(O):
            for li in range(L):
                k = O + li
                if problem.pair_active[:, i, k].any():
                    g = problem.pair[:, i, k][:, oj[:, i], :]  # (B, K, n)
                    shape = [B, K] + [1] * L
                    shape[2 + li] = n
                    v = v + g.reshape(shape)
        f = criterion_of_sums(*sums, problem.criterion).reshape(B, K * n_inner)
        v = np.broadcast_to(v, (B, K, *inner_shape)).reshape(B, K * n_inner)
        j = lex_argmin(v, f, axis=-1)
        v_j, f_j = v[rows, j], f[rows, j]
        take = lex_better(v_j, f_j, best_v, best_f) | (start == 0)
        best_v = np.where(take, v_j, best_v)
        best_f = np.where(take, f_j, best_f)
        outer_j, inner_j = np.divmod(j, n_inner)
        cand = np.empty((B, M), dtype=np.int64)
        cand[:, :O] = oj[outer_j]
        cand[:, O:] = (inner_j[:, None] // n ** np.arange(L - 1, -1, -1)) % n
        best_idx = np.where(take[:, None], cand, best_idx)
    return best_idx, size
