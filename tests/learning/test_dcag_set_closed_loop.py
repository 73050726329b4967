"""Closed loop (slow) of the bundled size-independent DCAG model against CRTO (issue 13).

Full size (100 runs x 150 steps, M = 2, 3, 5, 8 and two unseen start geometries) is measured
once and recorded in BENCHMARKS.md (section dcag, "size-independent"); here a smaller paired
run (same seeds: the same measurement noise for both planners) on a swarm size the per-M
networks do not cover and on a start geometry and emitter that are not in the training data
(the training configurations are emitter-centred snapshots, not closed-loop paths).
"""

import numpy as np
import pytest

from aoaswarm.planners.crto import CRTOPlanner
from aoaswarm.planners.dcag import DCAGPlanner
from aoaswarm.planners.dcag.setpolicy import bundled_set_path
from aoaswarm.sim import preset, run_simulation

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(bundled_set_path() is None, reason="no bundled size-independent model"),
]
RUNS, STEPS = 40, 90


def _swarm(m, x0, y0):
    return [[x0 - 400.0 * (k % 3), y0 - 400.0 * (k // 3)] for k in range(m)]


def _ratio(scenario):
    """Geometric-mean RMSE ratio set-DCAG / CRTO over steps 40..STEPS."""
    dc = run_simulation(scenario, planner=DCAGPlanner("set"), seed=3)
    cr = run_simulation(scenario, planner=CRTOPlanner(), seed=3)
    sl = slice(39, None)  # rmse[i]: after step i + 1
    return float(np.exp(np.mean(np.log(dc.rmse[sl])) - np.mean(np.log(cr.rmse[sl]))))


@pytest.mark.parametrize(
    ("m", "start", "emitter", "heading"),
    [
        (5, (-9600.0, -5000.0), (0.0, 0.0), 90.0),  # the paper's start area, 5 UAVs
        (3, (8000.0, 9000.0), (1500.0, -2000.0), 200.0),  # unseen start and emitter
    ],
)
def test_size_independent_dcag_is_within_15_percent_of_crto(m, start, emitter, heading):
    """Measured at full size (100 x 150) with the safe planners and the safe-CRTO-labelled
    model: ratios 0.99-1.04 at M = 2, 3, 5, 8 (one-step planners before: 1.03-1.07;
    BENCHMARKS.md). At 40 runs the
    geometric mean over 50 steps of paired runs varies by a few percent; 1.15 leaves room
    for that while an untrained or mis-fed network (ratios > 2, see the per-M closed-loop
    test's untrained case) fails."""
    sc = preset("paper-3uav").with_updates(
        {
            "swarm.start": _swarm(m, *start),
            "swarm.headings_deg": [heading],
            "emitter.position": list(emitter),
            "runs": RUNS,
            "steps": STEPS,
        }
    )
    ratio = _ratio(sc)
    print(f"M = {m}: set-DCAG / CRTO geometric-mean RMSE (steps 40-{STEPS}) = {ratio:.3f}")
    assert ratio <= 1.15
