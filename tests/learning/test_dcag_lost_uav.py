"""Lost UAV (issue 13, slow): paper-3uav with UAV 2 lost at step 60 (``[faults] lost``).

What holds and is asserted: the lost UAV stays frozen, the remaining two keep flying and
localizing (the RMSE keeps falling after the loss), with both DCAG (the default picks the
size-independent model, which leaves a lost UAV out) and CRTO (plans the active UAVs only).
Issue 13's criterion - the remaining pair within 15 deg of the two-UAV optimum
(``optimal_angles``: 90 deg) at step 150 in >= 80 % of runs - is asserted in
``tests/sim/test_lost_uav_regroup.py``: the planners' ``regroup`` layer (on by default,
:mod:`aoaswarm.planners.regroup`) meets it. Without it (``regroup=False``), measured with the
safe planners and the safe-CRTO-labelled models (30 runs, seed 11, 2026-12-17): within
15 deg at step 150 in 0.10 (DCAG) / 0.00 (CRTO) of runs, though every run passes within
15 deg (median first step 101 / 99); the angle keeps opening, median 74 / 77 deg at step 100
and 113 / 117 deg at step 150 (CRTO: 116-119 deg for the 10th-90th percentile of runs, a
settled state, not a swing), with both UAVs riding the range limit (64 / 70 % of steps
100-150 within 30 m of R_l). No violations on the true paths (BENCHMARKS.md, "Lost UAV").
"""

import numpy as np
import pytest

from aoaswarm.planners.crto import CRTOPlanner
from aoaswarm.planners.dcag import DCAGPlanner
from aoaswarm.planners.dcag.setpolicy import SetPolicy, bundled_set_path
from aoaswarm.sim import preset, run_simulation

pytestmark = pytest.mark.slow
RUNS, STEPS = 12, 120


@pytest.mark.parametrize("planner", ["dcag", "crto"])
def test_the_remaining_two_keep_flying_and_localizing(planner):
    sc = preset("paper-3uav").with_updates(
        {"runs": RUNS, "steps": STEPS, "faults.lost": [{"uav": 2, "step": 60}]}
    )
    pl = DCAGPlanner() if planner == "dcag" else CRTOPlanner()
    res = run_simulation(sc, planner=pl, seed=11)
    pos = res.positions
    assert np.all(pos[:, 60:, 1] == pos[:, 60:61, 1])  # UAV 2 frozen from the loss on
    moved = np.hypot(*(pos[:, -1, [0, 2]] - pos[:, 60, [0, 2]]).transpose(2, 0, 1))
    assert np.all(moved > 1000.0)  # UAVs 1 and 3 fly on
    assert res.rmse[-1] < 0.5 * res.rmse[59]  # and keep localizing after the loss
    if planner == "dcag" and bundled_set_path() is not None:
        assert isinstance(pl.policy, SetPolicy)  # the size-independent model flew the loss


def test_without_a_loss_the_planners_are_unchanged():
    sc = preset("paper-3uav").with_updates(runs=4, steps=30)
    for make in (DCAGPlanner, CRTOPlanner):
        a = run_simulation(sc, planner=make(), seed=1)
        b = run_simulation(sc.with_updates({"faults.lost": []}), planner=make(), seed=1)
        np.testing.assert_array_equal(a.positions, b.positions)
