"""Safe planners in the closed loop: zero violations on the true paths, and the controls.

Measured on the true paths at every step and along the segments between steps (DESIGN
section 12). The negative controls (``safety=off``) are the same runs with the one-step
feasibility of the paper: they must find violations, so these tests can fail.
"""

from __future__ import annotations

import numpy as np
import pytest

from aoaswarm.planners.safety import segment_distance

sim = pytest.importorskip("aoaswarm.sim")

pytestmark = pytest.mark.slow


def _true_minima(res):
    """Per run: least true range and least pair distance along the flown segments."""
    P, E = res.positions, res.emitter
    rmin = segment_distance(P[:, :-1] - E[:, :-1, None], P[:, 1:] - E[:, 1:, None]).min(axis=(1, 2))
    I, K = np.triu_indices(P.shape[2], 1)
    d = P[:, :, I] - P[:, :, K]
    dmin = segment_distance(d[:, :-1], d[:, 1:]).min(axis=(1, 2))
    return rmin, dmin


def _run(name, planner, runs, steps, **opts):
    sc = sim.preset(name)
    return sc, sim.run_simulation(sc, planner, runs=runs, steps=steps, planner_options=opts)


@pytest.mark.parametrize("planner", ["crto", "straight"])
def test_calm_paper_3uav_has_no_violation_and_the_control_has_some(planner):
    sc, safe = _run("paper-3uav", planner, 20, 150)
    c = sc.constraints
    rmin, dmin = _true_minima(safe)
    assert rmin.min() >= c.r_low - 1.0 and dmin.min() >= c.c_low - 1.0
    _, off = _run("paper-3uav", planner, 20, 150, safety="off")
    rmin0, _ = _true_minima(off)
    # measured: every run dives below R_l (worst 713-783 m) with safety off
    assert np.mean(rmin0 < c.r_low - 50.0) > 0.5
    assert off.violations.unsafe is None and safe.violations.unsafe is not None
    # what safety costs in accuracy: the RMSE at step 100 within 50 % (measured: equal)
    assert safe.rmse[99] < 1.5 * off.rmse[99] + 5.0


def test_wind_paper_3uav_crto_keeps_the_constraints():
    """Paper wind (outbound fallback, mean wind known, gust margin): measured 0 violating
    run-steps in 20 x 150 (worst pair 240 m, worst range 1019 m); safety off: every run
    below R_l, 16/20 runs with a pair below c_l (worst 25 m)."""
    sc, safe = _run("paper-3uav-wind", "crto", 10, 120)
    c = sc.constraints
    rmin, dmin = _true_minima(safe)
    assert rmin.min() >= c.r_low - 1.0 and dmin.min() >= c.c_low - 1.0


def test_unsafe_start_is_reported_then_safe():
    """Heading straight at the emitter 1.2 km away: no fallback can keep R_l (the turn circle
    of 383 m reaches 877 m); the planner flags those first steps, never raises, and the
    true path is safe from the step it is out again."""
    sc = sim.preset("paper-2uav").with_updates(
        {"swarm.start": [[-1200.0, 0.0], [-1200.0, -600.0]], "swarm.headings_deg": [0.0]}
    )
    for planner in ("crto", "straight"):
        res = sim.run_simulation(sc, planner, runs=4, steps=60)
        flags = res.violations.unsafe
        assert flags[:, 0].all()  # the first decision cannot be saved
        first_ok = np.argmax(~flags, axis=1)
        assert np.all(first_ok > 0) and np.all(first_ok < 15)
        assert not flags[:, 20:].any()  # safe from then on
        P, E = res.positions, res.emitter
        r = np.hypot(*np.moveaxis(P - E[:, :, None], -1, 0))
        assert (r[:, :10] < sc.constraints.r_low).any()  # it really was unsafe
        assert np.all(r[:, 20:] >= sc.constraints.r_low - 1.0)


def test_dcag_fallback_filter_keeps_two_uavs_safe_and_the_control_does_not():
    """DCAG agents with the fallback filter, paper-2uav calm: measured 0 violating run-steps
    (worst range 1011 m) vs the unfiltered network diving below R_l in every run."""
    sc, safe = _run("paper-2uav", "dcag", 20, 150)
    c = sc.constraints
    rmin, dmin = _true_minima(safe)
    assert rmin.min() >= c.r_low - 1.0 and dmin.min() >= c.c_low - 1.0
    _, off = _run("paper-2uav", "dcag", 20, 150, safety="off")
    rmin0, _ = _true_minima(off)
    assert np.mean(rmin0 < c.r_low - 50.0) > 0.5
