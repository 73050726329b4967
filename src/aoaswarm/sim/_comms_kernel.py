"""Compiled comms bookkeeping of :mod:`aoaswarm.sim.comms`, bit for bit its numpy reference.

:func:`in_range` is the range test of :meth:`CommsModel.delivered` (``dx**2 + dy**2 <=
c**2``, numpy's ``**2`` being the exact square); :func:`merge_beliefs` is the update of
:meth:`CommsState.exchange` (each receiver takes a delivered sender's message, keeps its
belief otherwise, and knows itself exactly). Selections and one comparison, so the results
are identical; they save numpy's broadcasting over ``(B, M, M, 2)``.

Everything the kernels call is in this module: numba's disk cache does not notice a change
in another module that a cached function calls.
"""

from __future__ import annotations

import numba


@numba.njit(cache=True)
def in_range(positions, limit2, ok):
    """``ok[b, a, j] &= |p_a - p_j|^2 <= limit2`` for ``positions (B, M, 2)``."""
    B, M = positions.shape[0], positions.shape[1]
    for b in range(B):
        for a in range(M):
            for j in range(M):
                dx = positions[b, a, 0] - positions[b, j, 0]
                dy = positions[b, a, 1] - positions[b, j, 1]
                ok[b, a, j] = ok[b, a, j] and dx * dx + dy * dy <= limit2


@numba.njit(cache=True)
def merge_beliefs(got, pos, head, old_pos, old_head, own_pos, own_head, out_pos, out_head):
    """Beliefs after a delivery: ``got (B, M, M)``, the message ``pos (B, M, 2)``, ``head
    (B, M)``, the old beliefs ``(B, M, M, 2)`` / ``(B, M, M)``; own entries from ``own_*``."""
    B, M = got.shape[0], got.shape[1]
    for b in range(B):
        for a in range(M):
            for j in range(M):
                if a == j:
                    out_pos[b, a, j, 0] = own_pos[b, a, 0]
                    out_pos[b, a, j, 1] = own_pos[b, a, 1]
                    out_head[b, a, j] = own_head[b, a]
                elif got[b, a, j]:
                    out_pos[b, a, j, 0] = pos[b, j, 0]
                    out_pos[b, a, j, 1] = pos[b, j, 1]
                    out_head[b, a, j] = head[b, j]
                else:
                    out_pos[b, a, j, 0] = old_pos[b, a, j, 0]
                    out_pos[b, a, j, 1] = old_pos[b, a, j, 1]
                    out_head[b, a, j] = old_head[b, a, j]
