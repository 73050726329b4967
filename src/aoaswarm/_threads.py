"""Thread limits that the command line and the benchmarks set for themselves (issue 15).

Everything this package computes in its hot paths is small-matrix or elementwise work, run in
one thread per process (parallelism is across processes: :mod:`aoaswarm.parallel`). A BLAS
thread pool then only costs time: on the 2-core VM, CRTO's fast solver at M = 8 took 5.5-6.2
ms per decision as installed against 3.8-4.5 ms with ``OPENBLAS_NUM_THREADS=1`` (issue 15).
So ``aoaswarm`` and :func:`aoaswarm.experiments.bench.run_benchmarks` limit the BLAS pools
(OpenBLAS, MKL, BLIS) to one thread with :mod:`threadpoolctl` and pass
``OPENBLAS_NUM_THREADS=1`` to the processes they start, **unless** the user has set any of
:data:`USER_VARIABLES` (then nothing is changed). onnxruntime sessions are created with one
intra-op thread (:class:`~aoaswarm.learning.policy.DCAGPolicy`) and the numba kernels are
serial, so neither needs a setting here; torch (training) keeps its own threads.
"""

from __future__ import annotations

import os

#: environment variables by which a user chooses thread counts (respected as given)
USER_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS", "BLIS_NUM_THREADS")

_state: dict = {}


def user_chose_threads() -> bool:
    """Whether the environment sets a thread count (then this module leaves them alone)."""
    return any(os.environ.get(v) for v in USER_VARIABLES)


def limit_blas_threads(threads: int = 1) -> dict:
    """Limit the loaded BLAS pools to ``threads`` for the rest of this process.

    Returns what was done: ``{"blas_threads": n, "source": "aoaswarm" | "environment"}``.
    Idempotent; a no-op (source ``"environment"``) when the user set a thread count.
    """
    if user_chose_threads() and not _state:
        return {"blas_threads": os.environ.get("OPENBLAS_NUM_THREADS"), "source": "environment"}
    from threadpoolctl import threadpool_limits

    _state["limits"] = threadpool_limits(limits=threads, user_api="blas")
    os.environ["OPENBLAS_NUM_THREADS"] = str(threads)  # for the processes started from here
    return {"blas_threads": threads, "source": "aoaswarm"}


def thread_settings() -> dict:
    """The BLAS thread counts now in force (for benchmark records)."""
    from threadpoolctl import threadpool_info

    pools = [
        {"api": p.get("internal_api"), "threads": p.get("num_threads")}
        for p in threadpool_info()
        if p.get("user_api") == "blas"
    ]
    return {"source": "aoaswarm" if _state else "environment", "blas": pools}
