"""Outlier bearings in the closed loop (issue 17 item 5): the estimators say they are not robust.

A stuck or biased bearing sensor is flagged by the NIS window test of
:mod:`aoaswarm.estimators.consistency`, naming the UAV and the step; an unfaulted run is not,
and its gate exceedances match the gate's quantile.
"""

import numpy as np
import pytest

from aoaswarm.estimators.consistency import GATE_QUANTILE
from aoaswarm.sim import preset, simulate_runs
from aoaswarm.sim.results import load_results, merge_results

RUNS, STEPS = 12, 140


def _run(kind="ekf", runs=RUNS, steps=STEPS, **faults):
    sc = preset("paper-3uav").with_updates(
        {"runs": runs, "steps": steps, "seed": 17, "estimator.kind": kind, "faults": faults}
    )
    return simulate_runs(sc, range(runs), planner="straight")


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["ekf", "ml"])
def test_unfaulted_run_raises_no_flag_and_exceeds_the_gate_at_its_rate(kind):
    res = _run(kind)
    assert res.nis.shape == (RUNS, STEPS + 1, 3)
    assert np.isnan(res.nis[:, 0]).all() and np.isfinite(res.nis[:, 1:]).all()
    rep = res.outliers
    assert not rep.flagged.any()
    n = int(rep.tested.sum())
    p = 1 - GATE_QUANTILE
    rate = rep.exceeded.sum() / n
    # successive innovations are independent: binomial tolerance, 4 sd
    assert abs(rate - p) <= 4 * np.sqrt(p * (1 - p) / n), rate
    out = res.summary()["outliers"]
    assert out["inconsistent_uavs"] == [] and out["runs_flagged"] == 0


@pytest.mark.slow
def test_stuck_sensor_is_flagged_naming_the_uav_after_the_fault():
    res = _run(sensor=[{"uav": 3, "kind": "stuck", "step": 20}])
    rep = res.outliers
    assert rep.flagged.any(axis=1).all()  # every run says its estimate is unreliable
    assert np.mean(rep.culprit == 2) >= 0.7  # measured 18/20 (seed 17, 150 steps)
    assert rep.first_flag[rep.flagged].min() > 20
    out = res.summary()["outliers"]
    assert 3 in out["inconsistent_uavs"]
    u3 = out["uavs"][2]
    assert u3["runs_culprit"] == max(u["runs_culprit"] for u in out["uavs"])
    assert u3["first_step_median"] > 20 and "UAV 3" in rep.sentence()


@pytest.mark.slow
def test_biased_sensor_is_flagged_and_the_ple_says_it_cannot_tell():
    res = _run(sensor=[{"uav": 3, "kind": "bias", "step": 0, "bias_deg": 5.0}])
    assert np.mean(res.outliers.culprit == 2) >= 0.8  # measured 19/20
    ple = _run("ple", runs=3, steps=30, sensor=[{"uav": 3, "kind": "stuck", "step": 5}])
    out = ple.summary()["outliers"]
    assert out["applies"] is False and "ple" in out["why"] and not ple.outliers.flagged.any()


def test_nis_is_saved_loaded_and_merged(tmp_path):
    sc = preset("paper-3uav").with_updates({"runs": 4, "steps": 6, "seed": 3})
    whole = simulate_runs(sc, range(4), planner="straight")
    parts = [
        simulate_runs(sc, [2, 0], planner="straight"),
        simulate_runs(sc, [3, 1], planner="straight"),
    ]
    merged = merge_results(parts)
    np.testing.assert_array_equal(merged.nis, whole.nis)
    back = load_results(whole.save(tmp_path / "r.nc"))
    np.testing.assert_array_equal(back.nis, whole.nis)
    assert back.summary()["outliers"] == whole.summary()["outliers"]
