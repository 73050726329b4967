"""Scale-out benchmark (``aoaswarm bench scaleout``): speed-up of Dask workers, identical results.

Two jobs, each timed serially and on local Dask clusters of 2.. workers in the same call:

1. **Monte Carlo**: ``paper-3uav`` (M = 3), CRTO-fast, EKF, ``runs x steps`` (issue 8: 1000 x
   200). Serial = one batch of all runs in this process (:func:`aoaswarm.sim.run_simulation`,
   the fastest serial form); parallel = chunks of runs (:func:`simulate_parallel`) on a
   cluster started beforehand (its start-up is reported separately, and included in
   ``speedup_incl_startup``). The results are checked to be identical.

On a machine shared with other jobs the wall-clock speed-up only shows the share of the cores
we got, so the CPU time is reported too: the serial process's, and the workers' (all of it,
their start-up included, measured once the cluster is closed); ``speedup_cpu = serial CPU /
(workers' CPU / workers)`` is the speed-up on otherwise idle cores when the chunks balance.
2. **Dataset labelling**: configurations labelled by CRTO-fast per second vs workers
   (:func:`dataset_parallel`, chunks of ``DatasetConfig.chunk_size``).

Lives in ``experiments`` (not ``parallel``) because it drives the simulator and the dataset,
which :mod:`aoaswarm.parallel` must not import (DESIGN section 11).
"""

from __future__ import annotations

import os
import time

import numpy as np

from ..parallel import local_cluster
from .scaleout import dataset_parallel, simulate_parallel, simulation_chunk_runs


def _load() -> float | None:
    try:
        return float(os.getloadavg()[0])
    except (OSError, AttributeError):  # pragma: no cover - not on POSIX
        return None


def _children_cpu() -> float:
    """CPU seconds of this process's finished children (the local cluster's workers, counted
    once the cluster has closed them; their start-up included)."""
    import resource

    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


def _identical(a, b) -> bool:
    fields = ("run_index", "positions", "headings", "estimates", "position_cov", "crlb_trace")
    return all(np.array_equal(getattr(a, f), getattr(b, f), equal_nan=True) for f in fields)


def bench_scaleout(
    *,
    runs: int = 1000,
    steps: int = 200,
    workers: tuple[int, ...] = (2,),
    dataset_samples: int = 16384,
    dataset_uavs: int = 3,
    dataset_chunk: int = 1024,
    seed: int = 0,
) -> dict:
    """Speed-up of ``workers`` Dask processes over serial, for the simulation and the dataset.

    Parameters
    ----------
    runs, steps : int
        Monte Carlo size (M = 3, CRTO-fast, EKF).
    workers : tuple of int
        Cluster sizes to time (each against the same serial baseline).
    dataset_samples, dataset_uavs, dataset_chunk : int
        Dataset job: configurations, swarm size, configurations per chunk.

    Returns
    -------
    dict
        ``{"simulation": {...}, "dataset": {...}, "cpu_count": int, "load_1min": [before,
        after]}``; times in seconds, ``speedup = serial_s / parallel_s``.
    """
    from ..learning.dataset import DatasetConfig
    from ..sim import preset, run_simulation

    load0 = _load()
    sc = preset("paper-3uav").with_updates(
        {"runs": runs, "steps": steps, "seed": seed, "estimator.kind": "ekf"}
    )
    t0, c0 = time.perf_counter(), time.process_time()
    serial = run_simulation(sc, planner="crto")
    serial_cpu = time.process_time() - c0
    sim = {
        "runs": runs,
        "steps": steps,
        "uavs": sc.n_uavs,
        "planner": "crto (fast)",
        "estimator": "ekf",
        "chunk_runs": simulation_chunk_runs(sc, "crto"),
        "serial_s": time.perf_counter() - t0,
        "serial_cpu_s": serial_cpu,
        "parallel": [],
    }
    cfg = DatasetConfig(
        n_uavs=dataset_uavs,
        n_samples=dataset_samples,
        seed=seed,
        chunk_size=min(dataset_chunk, dataset_samples),
    )
    t0, c0 = time.perf_counter(), time.process_time()
    dataset_parallel(cfg, progress=False)
    data_serial = time.perf_counter() - t0
    data_serial_cpu = time.process_time() - c0
    data = {
        "uavs": dataset_uavs,
        "configs": dataset_samples,
        "chunk_size": cfg.chunk_size,
        "solver": cfg.solver,
        "serial_s": data_serial,
        "serial_cpu_s": data_serial_cpu,
        "serial_configs_per_s": dataset_samples / data_serial,
        "parallel": [],
    }
    for n in workers:
        t0, c0 = time.perf_counter(), _children_cpu()
        with local_cluster(n) as address:
            startup = time.perf_counter() - t0
            t1 = time.perf_counter()
            par = simulate_parallel(sc, planner="crto", scheduler=address, progress=False)
            wall = time.perf_counter() - t1
        cpu = _children_cpu() - c0
        sim["parallel"].append(
            {
                "workers": n,
                "cluster_startup_s": startup,
                "wall_s": wall,
                "speedup": sim["serial_s"] / wall,
                "speedup_incl_startup": sim["serial_s"] / (wall + startup),
                "workers_cpu_s": cpu,
                "speedup_cpu": sim["serial_cpu_s"] / (cpu / n),
                "identical_to_serial": _identical(serial, par),
            }
        )
        c0 = _children_cpu()
        with local_cluster(n) as address:
            t1 = time.perf_counter()
            dataset_parallel(cfg, scheduler=address, progress=False)
            dwall = time.perf_counter() - t1
        cpu = _children_cpu() - c0
        data["parallel"].append(
            {
                "workers": n,
                "wall_s": dwall,
                "configs_per_s": dataset_samples / dwall,
                "speedup": data_serial / dwall,
                "workers_cpu_s": cpu,
                "speedup_cpu": data["serial_cpu_s"] / (cpu / n),
            }
        )
    return {
        "simulation": sim,
        "dataset": data,
        "cpu_count": os.cpu_count(),
        "load_1min": [load0, _load()],
    }
