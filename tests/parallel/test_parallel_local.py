"""Scale-out layer without Dask: chunking, seeding, job signatures, the chunk store, serial runs."""

from __future__ import annotations

import dataclasses
import functools
import json
import subprocess
import sys
from pathlib import Path

import _toy_chunks as toy
import numpy as np
import pytest

from aoaswarm.parallel import (
    ChunkStore,
    JobSignature,
    args_hash,
    child_rngs,
    child_seed,
    chunk_size_for,
    dataclass_from_arrays,
    dataclass_to_arrays,
    function_name,
    run_chunks,
    split_runs,
)

HERE = Path(__file__).parent


# -- chunking and seeding ---------------------------------------------------------------------
@pytest.mark.parametrize(("n", "c"), [(1, 1), (10, 3), (10, 10), (10, 25), (1000, 50)])
def test_split_runs_covers_every_index_once_in_order(n, c):
    chunks = split_runs(n, c)
    assert [i for r in chunks for i in r] == list(range(n))
    assert all(len(r) == c for r in chunks[:-1])
    assert 1 <= len(chunks[-1]) <= c


@pytest.mark.parametrize(
    ("n", "c", "name"), [(0, 5, "n_runs"), (5, 0, "chunk_size"), (5, 1.5, "chunk_size")]
)
def test_split_runs_rejects_bad_sizes_naming_them(n, c, name):
    with pytest.raises(ValueError, match=f"`{name}`"):
        split_runs(n, c)


def test_chunk_size_for_targets_the_minimum_work_and_clips():
    assert chunk_size_for(1000, seconds_per_item=0.02) == 50  # 1 s / 20 ms
    assert chunk_size_for(1000, seconds_per_item=0.02, min_chunk_seconds=2.0) == 100
    assert chunk_size_for(1000, seconds_per_item=5.0) == 1  # one item is already > 1 s
    assert chunk_size_for(30, seconds_per_item=1e-4) == 30  # never more than the job
    with pytest.raises(ValueError, match="`seconds_per_item`"):
        chunk_size_for(10, seconds_per_item=float("nan"))


def test_child_seed_equals_spawn_for_any_batch_size():
    spawned = np.random.SeedSequence(2024).spawn(40)
    for b in (0, 1, 17, 39):
        want = np.random.default_rng(spawned[b]).random(5)
        got = np.random.default_rng(child_seed(2024, b)).random(5)
        np.testing.assert_array_equal(got, want)
    got = [g.random() for g in child_rngs(2024, range(3, 6))]
    want = [np.random.default_rng(s).random() for s in spawned[3:6]]
    assert got == want
    with pytest.raises(ValueError, match="`seed`"):
        child_seed(-1, 0)
    with pytest.raises(ValueError, match="`index`"):
        child_seed(1, -2)


# -- function names and signatures -----------------------------------------------------------
def test_function_name_accepts_top_level_and_partial_rejects_the_rest():
    assert function_name(toy.seeded_chunk) == "_toy_chunks:seeded_chunk"
    assert function_name(functools.partial(toy.seeded_chunk)) == "_toy_chunks:seeded_chunk"

    def nested(a):
        return a

    for bad in (nested, lambda a: a, 3):
        with pytest.raises(ValueError, match="`fn`"):
            function_name(bad)


def test_args_hash_is_canonical_and_sensitive():
    a = {"seed": 1, "runs": range(0, 5), "x": np.arange(3.0), "p": (1.5, "s", None)}
    b = {"p": (1.5, "s", None), "x": np.arange(3.0), "runs": range(0, 5), "seed": 1}
    assert args_hash(a) == args_hash(b)  # key order does not matter
    for change in ({"seed": 2}, {"runs": range(0, 6)}, {"x": np.arange(3.0) + 1}):
        assert args_hash({**a, **change}) != args_hash(a)
    assert args_hash(np.arange(3.0)) != args_hash(np.arange(3))  # dtype enters the hash
    assert len({args_hash(1), args_hash(1.0), args_hash("1"), args_hash(True)}) == 4
    with pytest.raises(ValueError, match="`chunk_args`"):
        args_hash(object())


def test_args_hash_is_stable_across_processes():
    code = (
        "import numpy as np; from aoaswarm.parallel import args_hash; "
        "print(args_hash({'a': (1, 2.5, 'x'), 'b': np.arange(4.0), 'r': range(3)}))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == args_hash({"a": (1, 2.5, "x"), "b": np.arange(4.0), "r": range(3)})


# -- chunk store ------------------------------------------------------------------------------
def _sig(**kw):
    base = {"function": "m:f", "args_hash": "0" * 64, "seed": 1, "n_chunks": 3}
    return JobSignature(**{**base, **kw})


def test_store_round_trips_npz_exactly_without_pickle(tmp_path):
    store = ChunkStore(tmp_path / "s")
    store.bind(_sig())
    arrays = {
        "x": np.random.default_rng(0).normal(size=(4, 3, 2)),
        "i": np.arange(5, dtype=np.int32),
        "ok": np.array([True, False]),
        "name": np.array(["a", "bc"]),
        "scalar": np.array(2.5),
        "file": np.zeros(1),  # a name np.savez reserves
    }
    path = store.save(0, arrays)
    assert path.suffix == ".npz" and store.finished() == [0] and store.has(0)
    back = store.load(0)
    assert list(back) == list(arrays)
    for k, v in arrays.items():
        assert back[k].dtype == v.dtype and back[k].shape == v.shape
        np.testing.assert_array_equal(back[k], v)
    with np.load(path, allow_pickle=False) as z:  # a plain numpy archive
        assert sorted(z.files) == sorted(arrays)
    assert not [p for p in (tmp_path / "s").iterdir() if "tmp" in p.name]


def test_store_formats_parquet_json(tmp_path):
    import pyarrow as pa

    store = ChunkStore(tmp_path)
    store.bind(_sig(n_chunks=4))
    table = pa.table({"r": [1.0, 2.0], "m": [0, 1]}).replace_schema_metadata({"seed": "3"})
    assert store.save(0, table).suffix == ".parquet"
    assert store.save(2, {"a": [1, 2], "b": "x"}).suffix == ".json"
    assert store.load(0).equals(table) and store.load(0).schema.metadata == table.schema.metadata
    assert store.load(2) == {"a": [1, 2], "b": "x"}
    assert store.finished() == [0, 2]


@pytest.mark.parametrize(
    "bad", [{"x": np.array([None, 1])}, object(), {"x": float("nan")}, {1: np.zeros(2)}]
)
def test_store_refuses_what_it_cannot_write_safely(tmp_path, bad):
    store = ChunkStore(tmp_path)
    store.bind(_sig())
    with pytest.raises(ValueError, match="chunk result"):
        store.save(0, bad)
    assert store.finished() == []


def test_store_refuses_a_different_job_naming_the_field(tmp_path):
    store = ChunkStore(tmp_path / "job")
    store.bind(_sig())
    ChunkStore(tmp_path / "job").bind(_sig())  # the same job: fine
    for field, value in [
        ("seed", 2),
        ("function", "m:g"),
        ("args_hash", "1" * 64),
        ("n_chunks", 4),
    ]:
        with pytest.raises(ValueError, match=f"different job \\({field}: stored"):
            ChunkStore(tmp_path / "job").bind(_sig(**{field: value}))
    manifest = json.loads((tmp_path / "job" / "manifest.json").read_text())
    assert manifest["job"] == _sig().to_json()


# -- serial runs ------------------------------------------------------------------------------
def test_serial_results_do_not_depend_on_the_chunk_size():
    parts = [
        run_chunks(toy.seeded_chunk, [(5, r) for r in split_runs(23, c)], progress=False)
        for c in (1, 4, 23)
    ]
    stacked = [np.concatenate([p["x"] for p in part]) for part in parts]
    np.testing.assert_array_equal(stacked[0], stacked[1])
    np.testing.assert_array_equal(stacked[0], stacked[2])
    other = run_chunks(toy.seeded_chunk, [(6, range(23))], progress=False)[0]["x"]
    assert not np.array_equal(other, stacked[0])  # the seed matters


def test_interrupted_serial_job_resumes_without_recomputing(tmp_path):
    ctl = tmp_path / "ctl"
    ctl.mkdir()
    args = [(11, r, str(ctl)) for r in split_runs(40, 5)]
    want = run_chunks(toy.seeded_chunk, [(11, r) for r in split_runs(40, 5)], progress=False)

    (ctl / "stop-at").write_text("20")  # the 5th chunk raises: an interruption
    with pytest.raises(RuntimeError, match="stopped at chunk starting 20"):
        run_chunks(
            toy.logged_chunk, args, store=ChunkStore(tmp_path / "s"), seed=11, progress=False
        )
    assert ChunkStore(tmp_path / "s").finished() == [0, 1, 2, 3]

    (ctl / "stop-at").unlink()
    got = run_chunks(
        toy.logged_chunk, args, store=ChunkStore(tmp_path / "s"), seed=11, progress=False
    )
    calls = [int(x) for x in (ctl / "calls.log").read_text().split()]
    assert sorted(calls) == [r.start for r in split_runs(40, 5)]  # each chunk computed once
    for g, w in zip(got, want, strict=True):
        np.testing.assert_array_equal(g["x"], w["x"])
        np.testing.assert_array_equal(g["runs"], w["runs"])

    with pytest.raises(ValueError, match="seed: stored 11, this job 12"):
        run_chunks(
            toy.logged_chunk, args, store=ChunkStore(tmp_path / "s"), seed=12, progress=False
        )
    changed = [(11, r, str(ctl)) for r in split_runs(40, 8)]
    with pytest.raises(ValueError, match="different job"):
        run_chunks(
            toy.logged_chunk, changed, store=ChunkStore(tmp_path / "s"), seed=11, progress=False
        )


def test_a_damaged_chunk_file_is_computed_again(tmp_path, capsys):
    args = [(4, r) for r in split_runs(12, 4)]
    want = run_chunks(toy.seeded_chunk, args, store=ChunkStore(tmp_path), seed=4, progress=False)
    (tmp_path / "chunk-000001.npz").write_bytes(b"not a zip file")
    got = run_chunks(toy.seeded_chunk, args, store=ChunkStore(tmp_path), seed=4, progress=False)
    assert "chunk 1" in capsys.readouterr().err
    for g, w in zip(got, want, strict=True):
        np.testing.assert_array_equal(g["x"], w["x"])
    np.testing.assert_array_equal(ChunkStore(tmp_path).load(1)["x"], want[1]["x"])


@pytest.mark.parametrize(
    ("kw", "name"),
    [
        ({"workers": 0}, "workers"),
        ({"retries": -1}, "retries"),
        ({"scheduler": ""}, "scheduler"),
        ({"workers": 2, "scheduler": "tcp://x:1"}, "workers"),
        ({"store": "dir"}, "store"),
    ],
)
def test_run_chunks_validates_its_options(kw, name):
    with pytest.raises(ValueError, match=f"`{name}`"):
        run_chunks(toy.seeded_chunk, [(1, range(2))], progress=False, **kw)


def test_serial_runs_never_import_dask():
    code = (
        f"import sys; sys.path.insert(0, {str(HERE)!r}); import _toy_chunks as t; "
        "from aoaswarm.parallel import run_chunks, split_runs; "
        "run_chunks(t.seeded_chunk, [(1, r) for r in split_runs(6, 2)], progress=False); "
        "print(sorted(m for m in sys.modules if m.split('.')[0] in ('dask', 'distributed')))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


# -- codecs -----------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class _Chunk:
    index: int
    x: np.ndarray
    ok: np.ndarray
    share: float = 0.5
    name: str = "c"
    flag: bool = True
    missing: np.ndarray | None = None


def test_dataclass_codec_round_trips_through_the_store(tmp_path):
    chunk = _Chunk(3, np.random.default_rng(1).normal(size=(5, 2)), np.array([True, False]))
    store = ChunkStore(
        tmp_path,
        encode=dataclass_to_arrays,
        decode=functools.partial(dataclass_from_arrays, _Chunk),
    )
    store.bind(_sig())
    assert store.save(0, chunk).suffix == ".npz"
    back = store.load(0)
    assert type(back) is _Chunk and back.missing is None
    assert (back.index, back.share, back.name, back.flag) == (3, 0.5, "c", True)
    assert type(back.index) is int and type(back.flag) is bool
    np.testing.assert_array_equal(back.x, chunk.x)
    np.testing.assert_array_equal(back.ok, chunk.ok)
    with pytest.raises(ValueError, match="field 'x'"):
        dataclass_to_arrays(_Chunk(1, [1.0], np.array([True])))


def test_xarray_dataset_round_trips_exactly(tmp_path):
    import xarray as xr

    rng = np.random.default_rng(2)
    ds = xr.Dataset(
        {
            "pos": (("run", "step", "xy"), rng.normal(size=(3, 4, 2)), {"units": "m"}),
            "n": ("run", np.arange(3, dtype=np.int32)),
        },
        coords={
            "run": np.array([4, 7, 9]),
            "pair": ("pair", np.array(["1-2", "1-3"], dtype=object)),
        },
        attrs={"seed": 3, "scenario": '{"a": 1}', "interrupted": 0},
    )
    store = ChunkStore(tmp_path)
    store.bind(_sig())
    assert store.save(1, ds).name == "chunk-000001.xr.npz"
    assert store.finished() == [1]
    back = store.load(1)
    xr.testing.assert_identical(back, ds.assign_coords(pair=ds.pair.astype(str)))
    assert back["n"].dtype == np.int32 and back.attrs == ds.attrs
    store.clear()
    assert not tmp_path.exists() or not any(tmp_path.iterdir())
