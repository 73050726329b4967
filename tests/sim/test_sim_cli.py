"""``aoaswarm simulate``: the --json object of DESIGN section 10, files, options, Ctrl-C."""

import json
import re
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from aoaswarm.cli.main import main
from aoaswarm.sim import load_results

KEYS = {
    "planner",
    "runs",
    "steps",
    "rmse",
    "crlb_bound",
    "final_rmse",
    "subtended_deg",
    "decision_time_s",
    "results",
    "safety",
    "outliers",
}
SAFETY_KEYS = {
    "min_pair_distance_m",
    "min_range_m",
    "max_range_m",
    "violating_runs",
    "violating_run_steps",
    "counts",
}


def test_json_object_and_files(tmp_path, capsys):
    out = tmp_path / "o"
    rc = main(
        [
            "simulate",
            "--preset",
            "paper-3uav",
            "--runs",
            "4",
            "--steps",
            "6",
            "--seed",
            "3",
            "--out",
            str(out),
            "--json",
            "--quiet",
        ]
    )
    assert rc == 0
    cap = capsys.readouterr()
    obj = json.loads(cap.out)  # exactly one JSON object on stdout
    assert set(obj) == KEYS
    assert obj["planner"] == "straight" and obj["runs"] == 4 and obj["steps"] == 6
    assert len(obj["rmse"]) == 6 and len(obj["crlb_bound"]) == 6
    assert obj["final_rmse"] == obj["rmse"][-1]
    assert np.shape(obj["subtended_deg"]) == (6, 3)
    assert all(0 <= a <= 180 for row in obj["subtended_deg"] for a in row)
    res = load_results(obj["results"])
    np.testing.assert_allclose(res.rmse, obj["rmse"])
    np.testing.assert_allclose(np.rad2deg(res.subtended), obj["subtended_deg"])
    assert res.seed == 3
    assert set(obj["safety"]) == SAFETY_KEYS
    assert obj["outliers"] == res.summary()["outliers"]  # the NIS is in the file
    assert obj["outliers"]["inconsistent_uavs"] == [] and len(obj["outliers"]["uavs"]) == 3
    assert set(obj["safety"]["counts"]) == {"collision", "range_low", "range_high", "comms"}
    want = res.safety.summary()
    assert obj["safety"]["counts"] == want["counts"]
    assert obj["safety"]["violating_runs"] == want["violating_runs"]
    assert obj["safety"]["min_pair_distance_m"] == pytest.approx(want["min_pair_distance_m"])
    assert obj["safety"]["min_range_m"] == pytest.approx(res.safety.min_range_m.min())
    for name in ("paths.png", "rmse.png", "subtended.png", "safety.png"):
        assert (out / name).stat().st_size > 1000


def test_planner_options_and_set_pass_through(tmp_path, capsys):
    args = ["simulate", "--preset", "paper-2uav", "--runs", "2", "--steps", "3", "--quiet"]
    args += ["--out", str(tmp_path), "--no-plots", "--json"]
    rc = main([*args, "--planner-option", "n_headings=5", "--set", "wind.enabled=true"])
    assert rc == 0
    res = load_results(json.loads(capsys.readouterr().out)["results"])
    assert res.scenario.planner.options == {"n_headings": "5"}
    assert res.scenario.wind.enabled
    assert main([*args, "--planner-option", "n_headings"]) == 2
    assert "--planner-option: expected KEY=VALUE" in capsys.readouterr().err
    assert main([*args, "--planner-option", "bogus=1"]) == 2
    assert "planner 'straight'" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("argv", "msg"),
    [
        (["--planner", "nope"], "valid planners: straight, crto, dcag"),
        (["--preset", "nope"], "valid presets"),
        (["--runs", "0"], "--runs"),
        (["--workers", "2", "--scheduler", "tcp://x:1"], "exclusive"),
        (["--chunk-runs", "0"], "--chunk-runs"),
        (["x.toml", "--preset", "paper-2uav"], "not both"),
        (["missing.toml"], "cannot read scenario file"),
    ],
)
def test_usage_errors_exit_2(tmp_path, capsys, argv, msg):
    assert main(["simulate", *argv, "--out", str(tmp_path), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert msg in err and len(err.strip().splitlines()) == 1


@pytest.mark.slow
def test_sigint_keeps_the_finished_steps(tmp_path):
    out = tmp_path / "sig"
    cmd = [sys.executable, "-m", "aoaswarm.cli.main", "simulate", "--preset", "paper-2uav"]
    cmd += ["--runs", "4", "--steps", "20000", "--out", str(out), "--no-plots"]
    cmd += ["--set", "estimator.kind=ekf"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    buf = bytearray()

    def pump():
        while chunk := proc.stderr.read1(4096):
            buf.extend(chunk)

    reader = threading.Thread(target=pump, daemon=True)
    reader.start()
    deadline = time.monotonic() + 120
    # wait until the progress bar shows a finished decision (step 0 is the start, so at
    # least 2/20001), then press Ctrl-C
    while not re.search(rb"\| *([2-9]|[1-9]\d+)/20001", bytes(buf)):
        assert proc.poll() is None, bytes(buf).decode(errors="replace")
        assert time.monotonic() < deadline, "no progress within 120 s"
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    rc = proc.wait(timeout=120)
    reader.join(timeout=10)
    text = bytes(buf).decode(errors="replace")
    assert rc == 130, text
    assert "interrupted after" in text
    res = load_results(out / "results.nc")
    assert res.interrupted and 1 <= res.steps < 20000
    assert np.all(np.isfinite(res.positions)) and res.rmse.shape == (res.steps,)
    # the kept steps are those of an uninterrupted run
    from aoaswarm.sim import preset, run_simulation

    sc = preset("paper-2uav").with_updates({"runs": 4, "estimator.kind": "ekf"})
    ref = run_simulation(sc.with_updates(steps=res.steps))
    np.testing.assert_array_equal(ref.positions, res.positions)


def test_print_scenario_round_trips(tmp_path, capsys):
    from aoaswarm.sim import load_scenario, preset

    assert main(["simulate", "--preset", "paper-3uav-wind", "--runs", "7", "--print-scenario"]) == 0
    path = tmp_path / "s.toml"
    path.write_text(capsys.readouterr().out)
    assert load_scenario(path) == preset("paper-3uav-wind").with_updates(runs=7)
