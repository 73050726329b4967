"""``run_chunks``: apply a chunk function to every chunk, in-process or on a Dask cluster.

``results[i] = fn(chunk_args[i])``, returned in chunk order whatever order the workers finish
in. Three back-ends, one result:

- ``workers=1`` (default), no ``scheduler``: a plain loop in this process; Dask is not imported.
- ``workers=N > 1``: a ``dask.distributed.LocalCluster`` of N single-threaded worker processes,
  started and closed by the call.
- ``scheduler="tcp://host:8786"``: a client of an existing Dask cluster (any number of
  machines; see ``docs/scale-out.md``).

With a :class:`~aoaswarm.parallel.store.ChunkStore`, each finished chunk is written to disk as
soon as it arrives (by this process, so workers need no shared file system) and chunks already
on disk are not recomputed: an interrupted job called again with the same store continues, and
returns exactly what an uninterrupted job returns.
"""

from __future__ import annotations

import contextlib
import sys
import zipfile
from collections.abc import Iterator, Sequence
from typing import Any

from ..core._validate import positive_int
from ..errors import InputError
from .base import ChunkFn, JobSignature, function_name
from .store import ChunkStore


def run_chunks(
    fn: ChunkFn,
    chunk_args: Sequence,
    *,
    workers: int = 1,
    scheduler: str | None = None,
    progress: bool = True,
    store: ChunkStore | None = None,
    retries: int = 2,
    desc: str = "",
    seed: int | None = None,
) -> list[Any]:
    """Compute ``[fn(a) for a in chunk_args]`` serially or on Dask workers, in chunk order.

    Parameters
    ----------
    fn : callable
        An importable top-level function (or a :func:`functools.partial` of one) of one
        argument. Workers import it by reference, so it must live in an installed module.
        It must be deterministic given its argument (derive randomness from a seed inside the
        argument, e.g. with :func:`~aoaswarm.parallel.chunking.child_seed`).
    chunk_args : sequence
        One argument per chunk; hashed into the job signature when ``store`` is given.
    workers : int
        1: run in this process. N > 1: a local cluster of N worker processes.
    scheduler : str, optional
        Address of an existing ``dask.distributed`` scheduler; exclusive with ``workers > 1``.
    progress : bool
        One tqdm bar on stderr, counting finished chunks across all workers.
    store : ChunkStore, optional
        Keep finished chunks on disk and skip those already there (resume).
    retries : int
        Times a chunk is re-run after its worker died or it raised (Dask back-ends only; in
        this process an exception propagates at once). Finished chunks stay in ``store``.
    desc : str
        Label of the progress bar and of the Dask task keys.
    seed : int, optional
        The job's root seed, recorded in the store's manifest (so a resume with another seed
        is refused naming it). The chunk arguments should carry it too.

    Returns
    -------
    list
        ``fn(chunk_args[i])`` for every ``i``; with ``store``, each result as read back from
        disk (so a resumed and an uninterrupted job return identical values).

    Raises
    ------
    ValueError
        Bad arguments, a non-importable ``fn``, a store of a different job, a scheduler that
        cannot be reached, or Dask missing when ``workers > 1``.
    """
    name = function_name(fn)
    chunk_args = list(chunk_args)
    workers = positive_int("workers", workers)
    if retries is None or isinstance(retries, bool) or int(retries) != retries or retries < 0:
        raise InputError(f"`retries` must be a non-negative integer, got {retries!r}")
    if scheduler is not None:
        if not isinstance(scheduler, str) or not scheduler.strip():
            raise InputError(
                f"`scheduler` must be an address like tcp://host:8786, got {scheduler!r}"
            )
        if workers != 1:
            raise InputError("`workers` and `scheduler` are exclusive: give one of them")
    if store is not None:
        if not isinstance(store, ChunkStore):
            raise InputError(f"`store` must be a ChunkStore, got {type(store).__name__}")
        store.bind(JobSignature.of(fn, chunk_args, seed=seed))

    results: list[Any] = [None] * len(chunk_args)
    done: set[int] = set()
    for i in store.finished() if store is not None else ():
        if i >= len(chunk_args):
            continue
        try:
            results[i] = store.load(i)
        except (OSError, ValueError, KeyError, zipfile.BadZipFile) as exc:
            # unreadable (damaged outside our atomic writes): computed again, overwritten
            sys.stderr.write(f"aoaswarm: chunk {i} in {store.directory} unreadable ({exc})\n")
            continue
        done.add(i)
    todo = [(i, a) for i, a in enumerate(chunk_args) if i not in done]

    def finish(i: int, value: Any) -> None:
        if store is not None:
            store.save(i, value)
            value = store.load(i)
        results[i] = value

    bar = _progress_bar(progress, total=len(chunk_args), initial=len(done), desc=desc or name)
    try:
        if not todo:
            pass
        elif scheduler is None and workers == 1:
            for i, a in todo:
                finish(i, fn(a))
                bar.update(1)
        else:
            from . import _dask

            _dask.run(
                fn,
                todo,
                workers=workers,
                scheduler=scheduler,
                retries=int(retries),
                key_prefix=desc or name.rsplit(":", 1)[-1],
                on_result=lambda i, v: (finish(i, v), bar.update(1)),
            )
    finally:
        bar.close()
    return results


@contextlib.contextmanager
def local_cluster(workers: int, *, retries: int = 2) -> Iterator[str]:
    """A ``dask.distributed.LocalCluster`` of ``workers`` processes kept open for several jobs.

    ``run_chunks(workers=N)`` starts and closes a cluster per call (1.5-6 s on a small
    machine); to run many jobs on one cluster, pass the address this yields as ``scheduler``::

        with local_cluster(2) as address:
            a = run_chunks(fn, args_a, scheduler=address)
            b = run_chunks(fn, args_b, scheduler=address)

    ``retries`` sets how many worker deaths a task survives on the scheduler side.
    """
    workers = positive_int("workers", workers)
    from . import _dask

    with _dask.local_cluster(workers, retries=int(retries)) as address:
        yield address


def _progress_bar(enabled: bool, *, total: int, initial: int, desc: str):
    from .._progress import progress_bar as tqdm  # live on a terminal, slow in a log

    return tqdm(
        total=total,
        initial=initial,
        desc=desc,
        unit="chunk",
        file=sys.stderr,
        disable=not enabled,
        dynamic_ncols=True,
    )
