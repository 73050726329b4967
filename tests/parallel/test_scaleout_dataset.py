"""Chunked DCAG dataset (``aoaswarm dataset --workers/--scheduler/--resume``): serial == Dask,
and an interrupted job resumed writes the same file as an uninterrupted one.

"Same file" is compared as table contents: every column bit for bit, and the metadata except
``label_seconds`` (a measured time).
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time

import numpy as np
import pyarrow.parquet as pq
import pytest

from aoaswarm.cli.main import main
from aoaswarm.experiments.scaleout import dataset_parallel
from aoaswarm.learning.dataset import PARQUET_KEY, DatasetConfig, generate_dataset
from aoaswarm.parallel import ChunkStore

pytestmark = pytest.mark.timeout(300)

CONFIG = DatasetConfig(n_uavs=3, n_samples=90, seed=5, chunk_size=15, spot_check=2)


def assert_same_table(a, b):
    assert a.column_names == b.column_names and a.num_rows == b.num_rows
    for name in a.column_names:
        x, y = a[name].to_numpy(), b[name].to_numpy()
        assert x.dtype == y.dtype, name
        np.testing.assert_array_equal(x, y, err_msg=name)
    meta_a, meta_b = (json.loads(t.schema.metadata[PARQUET_KEY]) for t in (a, b))
    meta_a.pop("label_seconds"), meta_b.pop("label_seconds")
    assert meta_a == meta_b


@pytest.fixture(scope="module")
def serial():
    return generate_dataset(CONFIG).to_table()


def test_chunked_in_process_with_store_equals_serial(serial, tmp_path):
    ds = dataset_parallel(CONFIG, store_dir=tmp_path / "s", progress=False)
    assert_same_table(serial, ds.to_table())
    assert ChunkStore(tmp_path / "s").finished() == list(range(6))  # kept: no out_path


def test_dask_workers_equal_serial(serial, scheduler):
    ds = dataset_parallel(CONFIG, scheduler=scheduler, progress=False)
    assert_same_table(serial, ds.to_table())


def _dataset_argv(out, samples, chunk):
    argv = ["dataset", "--uavs", "3", "--samples", str(samples), "--chunk-size", str(chunk)]
    return [*argv, "--seed", "5", "--spot-check", "2", "--out", str(out), "--json", "--quiet"]


def test_cli_on_dask_writes_the_serial_file(tmp_path, capsys, scheduler):
    # (--workers 2 starts a LocalCluster through the same code as simulate's CLI test)
    assert main([*_dataset_argv(tmp_path / "a.parquet", 90, 15), "--scheduler", scheduler]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert main(_dataset_argv(tmp_path / "b.parquet", 90, 15)) == 0
    assert json.loads(capsys.readouterr().out)["data_hash"] == summary["data_hash"]
    assert_same_table(pq.read_table(tmp_path / "b.parquet"), pq.read_table(tmp_path / "a.parquet"))
    assert not (tmp_path / "a.parquet.chunks").exists()  # the store goes once the file is written


@pytest.mark.slow
def test_interrupted_dataset_resumed_gives_the_uninterrupted_file(tmp_path, capsys):
    want_path = tmp_path / "whole.parquet"
    assert main(_dataset_argv(want_path, 1200, 10)) == 0
    capsys.readouterr()

    out = tmp_path / "part.parquet"
    store = tmp_path / "part.parquet.chunks"
    argv = _dataset_argv(out, 1200, 10)
    proc = subprocess.Popen(
        [sys.executable, "-m", "aoaswarm.cli.main", *argv],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + 120
    while len(list(store.glob("chunk-*"))) < 3 and time.monotonic() < deadline:
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.01)
    proc.send_signal(signal.SIGINT)  # Ctrl-C
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130, stderr
    assert "run the same command with --resume to continue" in stderr and stdout == ""
    assert not out.exists()
    kept = {p.name: p.stat().st_mtime_ns for p in store.glob("chunk-*")}
    assert 3 <= len(kept) < 120

    assert main(argv) == 2  # a leftover store without --resume is refused, untouched
    assert "pass --resume to continue it" in capsys.readouterr().err
    assert {p.name: p.stat().st_mtime_ns for p in store.glob("chunk-*")} == kept

    assert main([*argv, "--resume"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert_same_table(pq.read_table(want_path), pq.read_table(out))
    assert summary["configs"] == 1200 and not store.exists()
