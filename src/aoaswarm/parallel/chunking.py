"""Splitting a job into chunks, and the per-item random streams that make chunking invisible.

Run ``b`` of a Monte Carlo job of ``n_runs`` runs with root seed ``seed`` draws from

.. math:: \\mathrm{rng}_b = \\mathrm{Generator}(\\mathrm{PCG64}(
          \\mathrm{SeedSequence}(\\mathit{seed}).\\mathrm{spawn}(n_\\mathrm{runs})[b]))

whichever chunk (and worker) it lands in, so any chunk size and any number of workers give the
same numbers. :func:`child_seed` builds the ``b``-th child directly (``spawn_key=(b,)``),
without spawning the ``b - 1`` before it.

The chunk size itself is chosen from a fixed *estimate* of the work per item
(:func:`chunk_size_for`), never from a timing or the number of workers: it enters the job
signature, and a resumed job must split exactly as the interrupted one did.
"""

from __future__ import annotations

import math

import numpy as np

from ..core._validate import positive_int, positive_scalar
from ..errors import InputError

#: default minimum work per chunk, seconds: dask's per-task overhead is ~1 ms, so >= 1 s
#: keeps it below 0.1 %, while 1000 runs still make tens of chunks to balance across workers
DEFAULT_CHUNK_SECONDS = 1.0


def split_runs(n_runs: int, chunk_size: int) -> list[range]:
    """Split ``range(n_runs)`` into consecutive ranges of ``chunk_size`` (the last may be shorter).

    Parameters
    ----------
    n_runs : int
        Number of items (runs, configurations), >= 1.
    chunk_size : int
        Items per chunk, >= 1 (larger than ``n_runs`` gives one chunk).

    Returns
    -------
    list of range
        ``[range(0, c), range(c, 2c), ..., range(k c, n_runs)]``.
    """
    n = positive_int("n_runs", n_runs)
    c = positive_int("chunk_size", chunk_size)
    return [range(start, min(start + c, n)) for start in range(0, n, c)]


def chunk_size_for(
    n_items: int,
    *,
    seconds_per_item: float,
    min_chunk_seconds: float = DEFAULT_CHUNK_SECONDS,
) -> int:
    """Items per chunk so that one chunk is about ``min_chunk_seconds`` of work or more.

    ``chunk = clip(ceil(min_chunk_seconds / seconds_per_item), 1, n_items)``.

    Parameters
    ----------
    n_items : int
        Number of items in the job.
    seconds_per_item : float
        A fixed estimate of one item's cost (a constant of the caller's cost model, not a
        measurement, so the split is the same on every machine and under any load).
    min_chunk_seconds : float
        Target minimum work per chunk (default :data:`DEFAULT_CHUNK_SECONDS`).

    Returns
    -------
    int
        The chunk size; independent of the number of workers.
    """
    n = positive_int("n_items", n_items)
    per = positive_scalar("seconds_per_item", seconds_per_item)
    target = positive_scalar("min_chunk_seconds", min_chunk_seconds)
    return int(min(n, max(1, math.ceil(target / per))))


def child_seed(seed: int | np.random.SeedSequence, index: int) -> np.random.SeedSequence:
    """The ``index``-th child of ``SeedSequence(seed)``, equal to ``.spawn(n)[index]`` for any n.

    Parameters
    ----------
    seed : int or numpy.random.SeedSequence
        Root seed (a non-negative int) or a root sequence that has not spawned yet.
    index : int
        Child index, >= 0.
    """
    if isinstance(index, bool) or not isinstance(index, int | np.integer) or index < 0:
        raise InputError(f"`index` must be a non-negative integer, got {index!r}")
    root = seed if isinstance(seed, np.random.SeedSequence) else _root(seed)
    return np.random.SeedSequence(
        root.entropy, spawn_key=(*root.spawn_key, int(index)), pool_size=root.pool_size
    )


def child_rngs(seed: int | np.random.SeedSequence, indices) -> list[np.random.Generator]:
    """Generators for items ``indices`` of a job with root ``seed`` (see :func:`child_seed`)."""
    return [np.random.default_rng(child_seed(seed, int(i))) for i in indices]


def _root(seed) -> np.random.SeedSequence:
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise InputError(f"`seed` must be a non-negative integer, got {seed!r}")
    return np.random.SeedSequence(int(seed))
