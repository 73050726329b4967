"""Scale-out of the two big jobs: Monte Carlo simulation and DCAG dataset labelling.

Both split into chunks that :func:`aoaswarm.parallel.run_chunks` runs in this process, on a
local Dask cluster (``workers > 1``) or on an existing one (``scheduler``), and join the chunks
with the owners' own merge functions, so the result is bit-identical to a serial run:

- **simulation**: chunk = a range of run indices; run ``b`` draws from
  ``SeedSequence(seed).spawn(runs)[b]`` whatever chunk it is in
  (:func:`aoaswarm.sim.simulate_chunk`), and :func:`aoaswarm.sim.merge_results` orders the
  runs back. Any chunk size gives the same numbers; the default is about
  :data:`~aoaswarm.parallel.DEFAULT_CHUNK_SECONDS` of work (:func:`simulation_chunk_runs`).
- **dataset**: chunk ``c`` of ``DatasetConfig.chunk_size`` configurations draws from
  ``SeedSequence(seed).spawn(n)[c]`` (:func:`aoaswarm.learning.dataset.generate_chunk`);
  :func:`~aoaswarm.learning.dataset.assemble_chunks` joins them.

With a ``store_dir``, finished chunks are written there (pickle-free, see
:class:`aoaswarm.parallel.ChunkStore`) as they arrive; an interrupted job run again with
``resume=True`` loads them instead of recomputing and gives the same output. The store is
deleted once the final file is written.

    from aoaswarm.experiments.scaleout import simulate_parallel
    res = simulate_parallel(sc, planner="crto", workers=2, store_dir="out/sim/chunks")
"""

from __future__ import annotations

import functools
import sys
from pathlib import Path

from ..errors import InputError, caused_by_interrupt
from ..parallel import (
    ChunkStore,
    chunk_size_for,
    dataclass_from_arrays,
    dataclass_to_arrays,
    run_chunks,
    split_runs,
)

#: estimated cost of one run-step for M = 3 [s] by estimator, at batches of ~50 runs on the
#: 2-core dev VM (measured 2026-12, see docs/scale-out.md); only used to size chunks, it
#: never depends on a measurement at run time (the split enters the job signature)
ESTIMATOR_SECONDS = {"ekf": 5e-5, "plkf": 5e-5, "ml": 2.5e-4, "ple": 1e-4, "bc_ple": 1e-4}
#: extra cost of the planner's decision per run-step for M = 3 [s]
PLANNER_SECONDS = {"straight": 0.0, "dcag": 2e-5, "crto": 2.5e-4}
#: fewer runs than this per chunk waste the batch-axis vectorization: CPU per run-step of
#: CRTO-fast + EKF (M = 3) at batches of 32 / 128 / 256 / 512 / 1000 runs measured 304 / 211 /
#: 188 / 154 / 151 us, straight line 82 / 33 / 25 / 20 / 19 us (2-core VM, 2026-12-13); 250
#: runs keep the loss near 20 % and still give 1000 runs 4 chunks to balance over workers
MIN_CHUNK_RUNS = 250


class ScaleOutInterrupted(KeyboardInterrupt):
    """Ctrl-C during a chunked job; the finished chunks stay in ``store_dir``."""

    def __init__(self, message: str, store_dir: Path | None):
        super().__init__(message)
        self.message = message
        self.store_dir = store_dir


def open_store(store_dir, *, resume: bool, encode=None, decode=None) -> ChunkStore | None:
    """The chunk store in ``store_dir`` (None: no store).

    Without ``resume``, a directory that already holds chunks of an unfinished job is an
    error (it would be silently recomputed otherwise): pass ``resume=True`` to continue it, or
    delete it. With ``resume``, a different job in it is refused by the store's manifest.
    """
    if store_dir is None:
        return None
    store = ChunkStore(store_dir, encode=encode, decode=decode)
    if not resume and (store.finished() or store.signature is not None):
        raise InputError(
            f"`resume`: {store.directory} holds {len(store.finished())} finished chunks of an "
            "earlier unfinished job; pass --resume to continue it, or delete that folder"
        )
    return store


def _run(fn, chunk_args, *, store, workers, scheduler, progress, desc, seed):
    try:
        return run_chunks(
            fn,
            chunk_args,
            workers=workers,
            scheduler=scheduler,
            progress=progress,
            store=store,
            desc=desc,
            seed=seed,
        )
    except (KeyboardInterrupt, SystemError) as exc:  # numba's SystemError of a Ctrl-C
        if store is None or not caused_by_interrupt(exc):
            raise
        done = len(store.finished())
        raise ScaleOutInterrupted(
            f"interrupted: {done} of {len(chunk_args)} chunks finished and kept in "
            f"{store.directory}; run the same command with --resume to continue",
            store.directory,
        ) from None


# -- simulation ---------------------------------------------------------------------------------
def simulation_chunk_runs(scenario, planner: str | None = None) -> int:
    """Runs per chunk: about 1 s of work or more, and >= :data:`MIN_CHUNK_RUNS` runs.

    From a fixed cost model (estimator, planner, steps, M), never a timing and never the
    number of workers, so a command always splits the same way (and can be resumed).
    """
    name = planner or scenario.planner.name
    per_step = ESTIMATOR_SECONDS.get(scenario.estimator.kind, 2.5e-4)
    per_step += PLANNER_SECONDS.get(name, 2.5e-4)
    per_run = per_step * scenario.steps * scenario.n_uavs / 3.0
    size = chunk_size_for(scenario.runs, seconds_per_item=per_run)
    return min(scenario.runs, max(size, MIN_CHUNK_RUNS))


def simulation_chunks(
    scenario, *, planner=None, planner_options=None, chunk_runs: int | None = None
) -> list[dict]:
    """The specs of :func:`aoaswarm.sim.simulate_chunk`, one per chunk of runs."""
    size = chunk_runs or simulation_chunk_runs(scenario, planner)
    text = scenario.to_json()
    return [
        {
            "scenario": text,
            "runs": list(r),
            "planner": planner,
            "planner_options": dict(planner_options) if planner_options else None,
        }
        for r in split_runs(scenario.runs, size)
    ]


def _encode_simulation(res):
    # a chunk run in this process returns its finished steps on Ctrl-C: that is an
    # interruption, never a finished chunk
    if res.interrupted:
        raise KeyboardInterrupt
    return res.to_dataset()


def _simulation_codec():
    from ..sim import SimulationResult

    return _encode_simulation, SimulationResult.from_dataset


def simulate_parallel(
    scenario,
    *,
    planner=None,
    planner_options: dict | None = None,
    workers: int = 1,
    scheduler: str | None = None,
    store_dir=None,
    resume: bool = False,
    chunk_runs: int | None = None,
    progress: bool = True,
    results_path=None,
):
    """Simulate ``scenario`` in chunks of runs (serial, local cluster or ``scheduler``).

    Parameters
    ----------
    scenario : aoaswarm.sim.Scenario
    planner : str, optional
        A planner name (instances cannot travel to workers); default the scenario's.
    planner_options : dict, optional
    workers, scheduler
        See :func:`aoaswarm.parallel.run_chunks`.
    store_dir : path, optional
        Keep finished chunks there; ``resume=True`` continues an interrupted job.
    chunk_runs : int, optional
        Runs per chunk (default :func:`simulation_chunk_runs`); does not change the result.
    results_path : path, optional
        Write the merged NetCDF results there, then delete the store.

    Returns
    -------
    aoaswarm.sim.SimulationResult
        Equal to ``run_simulation(scenario, planner)`` in every array except the measured
        ``decision_wall_s``.

    Raises
    ------
    ScaleOutInterrupted
        (a KeyboardInterrupt) on Ctrl-C, with the finished chunks kept in ``store_dir``.
    """
    from ..sim import merge_results, simulate_chunk

    if planner is not None and not isinstance(planner, str):
        raise ValueError("`planner` must be a planner name to run on workers")
    encode, decode = _simulation_codec()
    store = open_store(store_dir, resume=resume, encode=encode, decode=decode)
    chunks = simulation_chunks(
        scenario, planner=planner, planner_options=planner_options, chunk_runs=chunk_runs
    )
    parts = _run(
        simulate_chunk,
        chunks,
        store=store,
        workers=workers,
        scheduler=scheduler,
        progress=progress,
        desc=f"simulate {planner or scenario.planner.name}",
        seed=scenario.seed,
    )
    if any(p.interrupted for p in parts):  # only without a store (see _encode_simulation)
        raise ScaleOutInterrupted("interrupted (no chunks kept: no store)", None)
    res = merge_results(parts)
    if results_path is not None:
        res.save(results_path)
        if store is not None:
            store.clear()
    return res


# -- dataset ------------------------------------------------------------------------------------
def _dataset_codec():
    from ..learning.dataset import DatasetChunk

    return dataclass_to_arrays, functools.partial(dataclass_from_arrays, DatasetChunk)


def dataset_parallel(
    config,
    context=None,
    *,
    workers: int = 1,
    scheduler: str | None = None,
    store_dir=None,
    resume: bool = False,
    progress: bool = True,
    out_path=None,
):
    """Make and label every chunk of a DCAG dataset (serial, local cluster or ``scheduler``).

    Parameters
    ----------
    config : aoaswarm.learning.dataset.DatasetConfig
        Its ``chunk_size`` is the unit of work and part of the seed contract.
    context : PlanningContext, optional
    workers, scheduler, store_dir, resume, progress
        As :func:`simulate_parallel`.
    out_path : path, optional
        Write the Parquet file there, then delete the store.

    Returns
    -------
    aoaswarm.learning.dataset.HeadingDataset
        Equal to ``generate_dataset(config, context)`` (metadata ``label_seconds`` aside,
        a measured time).
    """
    from ..learning.dataset import assemble_chunks, default_context, generate_chunk

    context = context or default_context()
    encode, decode = _dataset_codec()
    store = open_store(store_dir, resume=resume, encode=encode, decode=decode)
    chunks = _run(
        functools.partial(generate_chunk, config=config, context=context),
        list(range(config.n_chunks)),
        store=store,
        workers=workers,
        scheduler=scheduler,
        progress=progress,
        desc=f"dataset M={config.n_uavs}",
        seed=config.seed,
    )
    ds = assemble_chunks(chunks, config, context)
    if out_path is not None:
        ds.save(out_path)
        if store is not None:
            store.clear()
    return ds


def report_interrupt(exc: ScaleOutInterrupted, command: str) -> int:
    """Print the interruption's one line on stderr (CLI helper); returns exit status 130."""
    sys.stderr.write(f"aoaswarm {command}: {exc.message}\n")
    return 130


__all__ = [
    "MIN_CHUNK_RUNS",
    "ScaleOutInterrupted",
    "dataset_parallel",
    "open_store",
    "report_interrupt",
    "simulate_parallel",
    "simulation_chunk_runs",
    "simulation_chunks",
]
