"""A dask.distributed LocalCluster of 2 worker processes shared by the scale-out tests.

Start-up costs 1.5-6 s on the shared 2-core VM, so one cluster serves a whole test session
(one per xdist process) through ``scheduler=``; the tests of the ``workers=2`` path start
their own. The scheduler has ``allowed-failures = 0``: the one worker death it sees (in
test_parallel_dask.py) surfaces as ``KilledWorker`` at once and exercises run_chunks' own
resubmission, the path taken on clusters we do not configure.
"""

from __future__ import annotations

import logging

import pytest


@pytest.fixture(scope="session")
def scheduler():
    dask = pytest.importorskip("dask")
    distributed = pytest.importorskip("distributed")
    with dask.config.set({"distributed.scheduler.allowed-failures": 0}):
        cluster = distributed.LocalCluster(
            n_workers=2,
            threads_per_worker=1,
            processes=True,
            dashboard_address=":0",
            silence_logs=logging.CRITICAL,
        )
    with cluster:
        yield cluster.scheduler_address
