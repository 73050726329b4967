"""examples/train_env_policy.py runs end to end at tiny size and reports every policy."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "train_env_policy.py"


def test_training_example_tiny():
    args = ["--iterations", "2", "--population", "4", "--elite", "2", "--runs", "2"]
    args += ["--steps", "10", "--test-runs", "2", "--json"]
    proc = subprocess.run(
        [sys.executable, str(EXAMPLE), *args], capture_output=True, text=True, timeout=600
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = json.loads(proc.stdout)
    hist = np.array(out["train_best_return"])
    # common random numbers and the best re-evaluated in every population: never worse
    assert hist.shape == (3,) and np.all(np.diff(hist) >= 0) and np.all(np.isfinite(hist))
    assert set(out["held_out"]) == {"learned", "keep_heading", "straight", "crto", "dcag"}
    for row in out["held_out"].values():
        assert np.isfinite(row["mean_return"]) and row["final_rmse_m"] > 0
        assert 0.0 <= row["violating_run_steps"] <= 1.0
    assert len(out["params"]) == 4 * 2 + 4  # paper-2uav: 4M + 3 features and a bias


def test_training_example_rejects_bad_sizes():
    proc = subprocess.run(
        [sys.executable, str(EXAMPLE), "--population", "2", "--elite", "3"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2 and "--elite" in proc.stderr
