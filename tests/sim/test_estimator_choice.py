"""The estimator-choice figures compare each estimator with the bound it can reach."""

import numpy as np

from aoaswarm.sim import preset, run_simulation
from aoaswarm.sim.bound import bound_along_paths
from aoaswarm.sim.estimator_choice import ESTIMATORS, evaluate


def _run(estimator: str):
    sc = preset("paper-2uav").with_updates(runs=3, steps=12, seed=5)
    return run_simulation(sc.with_updates(ESTIMATORS[estimator]), planner="straight")


def test_mean_bearing_ml_is_held_to_the_bound_without_the_variance_term():
    res = _run("ml-bearing")
    row = evaluate(res)
    want = bound_along_paths(res, variance_term=False)[1:]
    assert row["estimator_variance_term"] is False
    np.testing.assert_allclose(row["estimator_final_bound_m"], want[-1], rtol=1e-12)
    np.testing.assert_allclose(row["estimator_bound_50_m"], want[-1], rtol=1e-12)
    # the noise model's bound (with the variance term) is the smaller one, out of its reach
    assert row["final_bound_m"] < row["estimator_final_bound_m"]


def test_scatter_ekf_is_held_to_the_bound_with_the_variance_term():
    res = _run("ekf")
    row = evaluate(res)
    assert row["estimator_variance_term"] is True
    np.testing.assert_allclose(row["estimator_final_bound_m"], row["final_bound_m"], rtol=1e-12)
