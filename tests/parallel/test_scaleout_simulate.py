"""Chunked Monte Carlo (``aoaswarm simulate --workers/--scheduler/--resume``): serial == Dask.

Every array of the merged result must equal the one-batch serial simulation bit for bit,
except ``decision_wall_s`` (a measured wall time).
"""

from __future__ import annotations

import dataclasses
import json
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from aoaswarm.cli.main import main
from aoaswarm.experiments.scaleout import (
    MIN_CHUNK_RUNS,
    simulate_parallel,
    simulation_chunk_runs,
    simulation_chunks,
)
from aoaswarm.parallel import ChunkStore
from aoaswarm.sim import load_results, preset, run_simulation

pytestmark = pytest.mark.timeout(300)

SETS = ["--set", "estimator.kind=ekf"]


def _scenario(runs=24, steps=8):
    return preset("paper-3uav").with_updates(
        {"runs": runs, "steps": steps, "estimator.kind": "ekf"}
    )


def assert_same_simulation(a, b):
    for f in dataclasses.fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if f.name == "decision_wall_s":  # measured wall time
            assert x.shape == y.shape
        elif f.name == "violations":
            for g in dataclasses.fields(x):
                np.testing.assert_array_equal(getattr(x, g.name), getattr(y, g.name))
        elif isinstance(x, np.ndarray):
            assert x.dtype == y.dtype, f.name
            np.testing.assert_array_equal(x, y, err_msg=f.name)
        else:
            assert x == y, f.name


@pytest.fixture(scope="module")
def serial():
    return run_simulation(_scenario(), planner="crto")


def test_chunk_size_is_about_a_second_of_work_and_independent_of_workers():
    sc = preset("paper-3uav").with_updates({"runs": 1000, "steps": 200, "estimator.kind": "ekf"})
    assert simulation_chunk_runs(sc, "straight") == simulation_chunk_runs(sc, "crto") == 250
    many = sc.with_updates(runs=100_000, steps=2)  # tiny runs: 1 s of work is more runs
    assert simulation_chunk_runs(many, "straight") > MIN_CHUNK_RUNS
    assert simulation_chunk_runs(sc.with_updates(runs=10), "crto") == 10
    chunks = simulation_chunks(sc, planner="crto")
    assert [i for c in chunks for i in c["runs"]] == list(range(1000))


def test_chunked_in_process_equals_one_batch(serial, tmp_path):
    got = simulate_parallel(
        _scenario(), planner="crto", chunk_runs=5, store_dir=tmp_path / "s", progress=False
    )
    assert_same_simulation(serial, got)
    assert ChunkStore(tmp_path / "s").finished() == list(range(5))  # kept: no results_path


def test_dask_workers_equal_serial(serial, scheduler):
    got = simulate_parallel(
        _scenario(), planner="crto", chunk_runs=6, scheduler=scheduler, progress=False
    )
    assert_same_simulation(serial, got)


def _simulate_cli(out, *extra):
    argv = ["simulate", "--preset", "paper-3uav", "--runs", "24", "--steps", "8", "--planner"]
    argv += ["crto", *SETS, "--out", str(out), "--no-plots", "--json", "--quiet", *extra]
    return main(argv)


def test_cli_resume_recomputes_only_the_missing_chunks(serial, tmp_path, capsys):
    out = tmp_path / "o"
    store = out / "chunks"
    simulate_parallel(_scenario(), planner="crto", chunk_runs=4, store_dir=store, progress=False)
    lost = [store / "chunk-000001.xr.npz", store / "chunk-000004.xr.npz"]
    for p in lost:  # the state an interrupted job leaves: some chunks never finished
        p.unlink()
    kept = {p.name: p.stat().st_mtime_ns for p in store.glob("chunk-*")}

    assert _simulate_cli(out, "--chunk-runs", "4") == 2  # without --resume: refused
    assert "pass --resume to continue it" in capsys.readouterr().err
    assert {p.name: p.stat().st_mtime_ns for p in store.glob("chunk-*")} == kept

    assert _simulate_cli(out, "--chunk-runs", "5", "--resume") == 2  # another split: refused
    assert "holds a different job" in capsys.readouterr().err

    assert _simulate_cli(out, "--chunk-runs", "4", "--resume") == 0
    obj = json.loads(capsys.readouterr().out)
    assert_same_simulation(serial, load_results(obj["results"]))
    np.testing.assert_array_equal(obj["rmse"], serial.rmse)
    assert not store.exists()  # the store is removed once results.nc is written


def test_cli_workers_2_gives_the_serial_json(serial, tmp_path, capsys):
    assert _simulate_cli(tmp_path / "a", "--workers", "2") == 0
    par = json.loads(capsys.readouterr().out)
    assert par["runs"] == 24 and par["steps"] == 8
    np.testing.assert_array_equal(par["rmse"], serial.rmse)
    np.testing.assert_array_equal(par["crlb_bound"], serial.crlb_bound)
    np.testing.assert_array_equal(par["subtended_deg"], np.rad2deg(serial.subtended))
    assert_same_simulation(serial, load_results(par["results"]))


@pytest.mark.parametrize(
    ("extra", "msg"),
    [
        (["--chunk-runs", "0"], "--chunk-runs"),
        (["--workers", "2", "--scheduler", "tcp://127.0.0.1:9"], "exclusive"),
    ],
)
def test_cli_scale_out_usage_errors(tmp_path, capsys, extra, msg):
    assert _simulate_cli(tmp_path, *extra) == 2
    err = capsys.readouterr().err
    assert msg in err and len(err.strip().splitlines()) == 1


@pytest.mark.slow
def test_cli_sigint_keeps_finished_chunks_and_resume_completes_identically(tmp_path, capsys):
    out = tmp_path / "sig"
    argv = ["simulate", "--preset", "paper-3uav", "--runs", "40", "--steps", "6", "--planner"]
    argv += ["crto", *SETS, "--out", str(out), "--no-plots", "--json", "--quiet"]
    argv += ["--chunk-runs", "2"]
    proc = subprocess.Popen(
        [sys.executable, "-m", "aoaswarm.cli.main", *argv, "--resume"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + 120
    while len(list((out / "chunks").glob("chunk-*"))) < 3 and time.monotonic() < deadline:
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.02)
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130, stderr
    assert "run the same command with --resume to continue" in stderr
    assert stdout == ""
    kept = ChunkStore(out / "chunks").finished()
    assert 3 <= len(kept) < 20

    assert main([*argv, "--resume"]) == 0
    got = load_results(json.loads(capsys.readouterr().out)["results"])
    want = run_simulation(_scenario(runs=40, steps=6), planner="crto")
    assert_same_simulation(want, got)
