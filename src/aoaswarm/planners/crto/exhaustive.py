r"""Exhaustive CRTO solver: every one of the :math:`n^M` joint candidates (exact on the grid).

Joint candidates are enumerated in mixed radix (UAV 1 the most significant digit) and
evaluated for all states at once in chunks of bounded memory; each state keeps its running
lexicographic best of (violation, criterion). Ties go to the first joint candidate.
"""

from __future__ import annotations

import numpy as np

from .base import HeadingProblem, lex_argmin, lex_better

#: default largest joint space the exhaustive solver accepts (31 headings: M <= 4)
MAX_JOINT = 1_000_000

#: float64 elements per working array of one chunk (about 16 MiB)
_CHUNK_ELEMENTS = 1 << 21


def joint_size(n_headings: int, n_uavs: int) -> int:
    """Number of joint candidates :math:`n^M` (exact integer)."""
    return int(n_headings) ** int(n_uavs)


def check_joint(n_headings: int, n_uavs: int, max_joint: int) -> int:
    """Return :math:`n^M`, or raise ``ValueError`` when it exceeds ``max_joint``."""
    size = joint_size(n_headings, n_uavs)
    if size > max_joint:
        raise ValueError(
            f"exhaustive CRTO refuses {n_headings}^{n_uavs} = {size:,} joint candidates "
            f"(> `max_joint` = {max_joint:,}); use solver='fast' or 'evolutionary', fewer "
            "`n_headings`, or raise `max_joint`"
        )
    return size


def solve_exhaustive(
    problem: HeadingProblem, *, max_joint: int = MAX_JOINT
) -> tuple[np.ndarray, int]:
    """Exact lexicographic optimum over all joint candidates.

    Returns
    -------
    index : ndarray of int, shape (B, M)
    n_evaluations : int
        :math:`n^M` joint candidates per state.
    """
    B, M, n = problem.shape
    size = check_joint(n, M, max_joint)
    chunk = max(1, min(size, _CHUNK_ELEMENTS // max(B * M, 1)))
    radix = n ** np.arange(M - 1, -1, -1, dtype=np.int64)
    best_idx = np.zeros((B, M), dtype=np.int64)
    best_v = np.full(B, np.inf)
    best_f = np.full(B, np.inf)
    rows = np.arange(B)
    for start in range(0, size, chunk):
        flat = np.arange(start, min(start + chunk, size), dtype=np.int64)
        joint = (flat[:, None] // radix) % n  # (K, M)
        index = np.broadcast_to(joint, (B, *joint.shape))
        v, f = problem.evaluate(index)  # (B, K)
        j = lex_argmin(v, f, axis=-1)
        v_j, f_j = v[rows, j], f[rows, j]
        take = lex_better(v_j, f_j, best_v, best_f) | (start == 0)
        best_v = np.where(take, v_j, best_v)
        best_f = np.where(take, f_j, best_f)
        best_idx = np.where(take[:, None], joint[j], best_idx)
    return best_idx, size
