"""The Dask back-end of :func:`~aoaswarm.parallel.runner.run_chunks` (the only Dask import).

Failure model: a task that raises is re-run by Dask up to ``retries`` times (``submit(...,
retries=)``). A task whose worker *dies* (segfault, OOM kill, ``os._exit``, lost machine) is
rescheduled by the scheduler until ``distributed.scheduler.allowed-failures`` deaths, after which
the task errs with ``KilledWorker``; we then resubmit it ourselves, up to ``retries`` more
times, so a dying worker costs its chunk a re-run, never the job. For the clusters we start,
``allowed-failures`` is set to ``retries``.
"""

from __future__ import annotations

import contextlib
import logging
import uuid
from collections.abc import Callable, Iterator
from typing import Any

from ..errors import InputError


def _import():
    try:
        import dask
        import distributed
    except ImportError:  # pragma: no cover - dask is in the [dask] extra
        raise InputError(
            "`workers` > 1 or `scheduler` needs dask.distributed: pip install 'aoaswarm[dask]'"
        ) from None
    return dask, distributed


def run(
    fn: Callable,
    todo: list[tuple[int, Any]],
    *,
    workers: int,
    scheduler: str | None,
    retries: int,
    key_prefix: str,
    on_result: Callable[[int, Any], None],
) -> None:
    """Run ``fn(a)`` for every ``(i, a)`` of ``todo``; call ``on_result(i, value)`` on arrival."""
    dask, distributed = _import()
    if scheduler is not None:
        try:
            client = distributed.Client(scheduler, set_as_default=False)
        except (OSError, TimeoutError) as exc:
            raise InputError(f"`scheduler`: cannot connect to {scheduler!r} ({exc})") from None
        with client:
            _submit_all(distributed, client, fn, todo, retries, key_prefix, on_result)
        return
    with _local_cluster(dask, distributed, workers, retries) as cluster:
        with distributed.Client(cluster, set_as_default=False) as client:
            _submit_all(distributed, client, fn, todo, retries, key_prefix, on_result)


def _local_cluster(dask, distributed, workers: int, retries: int):
    """A LocalCluster of ``workers`` single-threaded processes, no dashboard, quiet logs.

    Two Dask defaults cost our NumPy-heavy chunks CPU, so they are off in the clusters we
    start (measured on one chunk of 250 CRTO runs x 60 steps, 2-core VM, 2026-12-13):
    ``MALLOC_TRIM_THRESHOLD_=65536`` in the workers' environment fixes glibc's mmap threshold,
    so every large temporary array is mmapped and faulted in afresh (4x the page faults,
    +30-50 % CPU); the statistical profiler samples the task thread every 10 ms (~+25 %).
    """
    environ = dict(dask.config.get("distributed.nanny.pre-spawn-environ", default={}) or {})
    environ.pop("MALLOC_TRIM_THRESHOLD_", None)
    config = {
        "distributed.scheduler.allowed-failures": max(retries, 1),
        "distributed.nanny.pre-spawn-environ": environ,
        "distributed.worker.profile.enabled": False,
    }
    with dask.config.set(config):
        return distributed.LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=True,
            dashboard_address=":0",
            silence_logs=logging.ERROR,
        )


@contextlib.contextmanager
def local_cluster(workers: int, *, retries: int = 2) -> Iterator[str]:
    """Start a local cluster for several jobs; yields its scheduler address (see runner)."""
    dask, distributed = _import()
    with _local_cluster(dask, distributed, workers, retries) as cluster:
        yield cluster.scheduler_address


def _submit_all(distributed, client, fn, todo, retries, key_prefix, on_result) -> None:
    token = uuid.uuid4().hex[:8]
    args = dict(todo)
    attempts = dict.fromkeys(args, 0)
    index_of: dict[str, int] = {}

    def submit(i: int):
        key = f"{key_prefix}-{token}-{i}-{attempts[i]}"
        index_of[key] = i
        return client.submit(fn, args[i], key=key, retries=retries, pure=False)

    futures = [submit(i) for i in args]
    pending = distributed.as_completed(futures, loop=client.loop)
    try:
        for fut in pending:
            i = index_of[fut.key]
            if fut.status == "error":
                exc = fut.exception()
                if isinstance(exc, distributed.KilledWorker) and attempts[i] < retries:
                    attempts[i] += 1
                    pending.add(submit(i))
                    continue
                fut.result()  # re-raises the task's exception with its traceback
            on_result(i, fut.result())
            fut.release()
    finally:
        for fut in futures:
            if not fut.done():
                fut.cancel()
        pending.clear()
