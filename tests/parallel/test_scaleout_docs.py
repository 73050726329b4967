"""docs/scale-out.md: its Python example runs, and its multi-machine recipe (``dask scheduler``
+ ``dask worker`` processes, ``--scheduler ADDRESS``) works, here on one machine."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from aoaswarm.cli.main import main
from aoaswarm.sim import load_results, preset, run_simulation

pytestmark = pytest.mark.timeout(300)

DOC = Path(__file__).resolve().parents[2] / "docs" / "scale-out.md"


def test_python_example_of_the_docs_runs(capsys):
    blocks = re.findall(r"```python\n(.*?)```", DOC.read_text(), flags=re.S)
    assert len(blocks) == 1
    exec(compile(blocks[0], str(DOC), "exec"), {})
    crto, line = (float(v) for v in capsys.readouterr().out.split())
    sc = preset("paper-3uav").with_updates(runs=32, steps=5)
    assert crto == run_simulation(sc, planner="crto").final_rmse
    assert line == run_simulation(sc, planner="straight").final_rmse


def _scheduler_address(path: Path, *, deadline: float) -> str:
    """The address in a dask scheduler file, once the scheduler has written all of it.

    The file appears before its JSON is complete: under load a read right after it exists
    saw an empty file (``json.JSONDecodeError``), so wait until it parses.
    """
    while True:
        try:
            return json.loads(path.read_text())["address"]
        except (FileNotFoundError, json.JSONDecodeError, KeyError):
            if time.monotonic() > deadline:
                raise
            time.sleep(0.05)


@pytest.mark.slow
def test_dask_scheduler_and_worker_cli_serve_aoaswarm_simulate(tmp_path, capsys):
    dask_cli = shutil.which("dask", path=str(Path(sys.executable).parent))
    if dask_cli is None:
        pytest.skip("the `dask` command (dask[distributed]) is not installed")
    sched_file = tmp_path / "sched.json"
    procs = [
        subprocess.Popen(
            [
                dask_cli,
                "scheduler",
                "--port",
                "0",
                "--no-dashboard",
                "--scheduler-file",
                str(sched_file),
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
    ]
    try:
        address = _scheduler_address(sched_file, deadline=time.monotonic() + 60)
        procs.append(
            subprocess.Popen(
                [
                    dask_cli,
                    "worker",
                    "--scheduler-file",
                    str(sched_file),
                    "--nworkers",
                    "2",
                    "--nthreads",
                    "1",
                    "--no-dashboard",
                ],
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
            )
        )
        argv = ["simulate", "--preset", "paper-3uav", "--runs", "24", "--steps", "6"]
        argv += ["--planner", "crto", "--chunk-runs", "6", "--no-plots", "--json", "--quiet"]
        assert main([*argv, "--out", str(tmp_path / "o"), "--scheduler", address]) == 0
        got = load_results(json.loads(capsys.readouterr().out)["results"])
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in procs:
            p.wait(timeout=30)
    want = run_simulation(preset("paper-3uav").with_updates(runs=24, steps=6), planner="crto")
    np.testing.assert_array_equal(got.positions, want.positions)
    np.testing.assert_array_equal(got.estimates, want.estimates)
    np.testing.assert_array_equal(got.rmse, want.rmse)
