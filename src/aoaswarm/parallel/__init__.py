"""Scale-out: run chunks of Monte Carlo runs or dataset rows serially or on Dask, resumably.

The only package that imports Dask (lazily, when ``workers > 1`` or a ``scheduler`` is given).
It knows nothing of simulators or datasets: callers hand it an importable chunk function and
one argument per chunk.

    from aoaswarm.parallel import ChunkStore, run_chunks, split_runs
    chunks = split_runs(1000, 50)                      # [range(0, 50), ..., range(950, 1000)]
    parts = run_chunks(my_chunk_fn, chunks, workers=2, store=ChunkStore("out/job"), seed=7)
"""

from .base import ChunkFn, JobSignature, args_hash, function_name
from .chunking import DEFAULT_CHUNK_SECONDS, child_rngs, child_seed, chunk_size_for, split_runs
from .codecs import (
    arrays_to_xarray,
    dataclass_from_arrays,
    dataclass_to_arrays,
    xarray_to_arrays,
)
from .runner import local_cluster, run_chunks
from .store import ChunkStore

__all__ = [
    "DEFAULT_CHUNK_SECONDS",
    "ChunkFn",
    "ChunkStore",
    "JobSignature",
    "args_hash",
    "arrays_to_xarray",
    "child_rngs",
    "child_seed",
    "chunk_size_for",
    "dataclass_from_arrays",
    "dataclass_to_arrays",
    "function_name",
    "local_cluster",
    "run_chunks",
    "split_runs",
    "xarray_to_arrays",
]
