"""Closed loop on the paper preset (slow): DCAG against undelayed and delayed CRTO, and an
untrained network (the paper's Figs. 11a and 13c).

All planners see the same measurement noise (per-run streams of one seed), so the
comparisons are paired.
"""

import numpy as np
import pytest

from aoaswarm.learning.base import MLPWeights, PolicySpec
from aoaswarm.learning.export import build_metadata, save_policy
from aoaswarm.planners.crto import CRTOPlanner
from aoaswarm.planners.dcag import DCAGPlanner
from aoaswarm.sim import preset, run_simulation

RUNS, STEPS = 200, 100
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def scenario():
    return preset("paper-2uav").with_updates(runs=RUNS, steps=STEPS)


@pytest.fixture(scope="module")
def results(scenario):
    out = {"dcag": run_simulation(scenario, planner=DCAGPlanner(), seed=0)}
    out["crto"] = run_simulation(scenario, planner=CRTOPlanner(), seed=0)
    return out


def test_dcag_final_rmse_within_25_percent_of_undelayed_crto(results):
    """Measured ratio (200 runs, 100 steps, seed 0): printed, and recorded in BENCHMARKS.md.
    The target is <= 1.0 (DESIGN); the assertion allows 1.25."""
    dcag, crto = results["dcag"].final_rmse, results["crto"].final_rmse
    ratio = dcag / crto
    print(f"DCAG/CRTO final RMSE: {dcag:.3g} / {crto:.3g} = {ratio:.3f}")
    assert np.isfinite(ratio) and ratio <= 1.25
    # DCAG localizes: the error falls by more than an order of magnitude along the run, and
    # the swarm spreads to about the optimal right angle (DESIGN section 5)
    assert results["dcag"].rmse[-1] < 0.1 * results["dcag"].rmse[9]
    assert np.rad2deg(results["dcag"].subtended[-1, 0]) > 60.0


def test_a_5_s_crto_delay_is_worse_than_none(scenario, results):
    delayed = run_simulation(scenario, planner=CRTOPlanner(compute_delay_s=5.0), seed=0)
    print(
        f"CRTO final RMSE: no delay {results['crto'].final_rmse:.3g}, 5 s {delayed.final_rmse:.3g}"
    )
    assert delayed.final_rmse > results["crto"].final_rmse
    assert delayed.crlb_bound[-1] > results["crto"].crlb_bound[-1]


def test_an_untrained_network_does_not_localize(scenario, results, tmp_path):
    spec = PolicySpec.from_context(2, scenario.planning_context())
    path = save_policy(
        tmp_path / "untrained.onnx",
        MLPWeights.init(spec, np.random.default_rng(0)),
        spec,
        build_metadata(spec),
    )
    sc = scenario.with_updates(runs=50)
    res = run_simulation(sc, planner=DCAGPlanner(path), seed=0)
    trained = results["dcag"]
    print(f"untrained final RMSE {res.final_rmse:.3g} m, trained {trained.final_rmse:.3g} m")
    # measured over 4 random initializations: 6-10x worse RMSE and bound, subtended angle
    # 0-20 deg, UAVs still 6-13 km out (the trained swarm: ~90 deg at 1-2 km)
    assert res.final_rmse > 4.0 * trained.final_rmse
    assert res.crlb_bound[-1] > 4.0 * trained.crlb_bound[-1]
    assert np.rad2deg(res.subtended[-1, 0]) < 30.0
