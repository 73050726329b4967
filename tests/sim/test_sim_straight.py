"""Straight-line planner: turn toward the estimate at the turn limit, circle at R_l."""

import numpy as np
import pytest

from aoaswarm.core.angles import wrap_pi
from aoaswarm.planners.base import SwarmView
from aoaswarm.planners.registry import PLANNERS, available_planners, make_planner
from aoaswarm.planners.straight import StraightLinePlanner
from aoaswarm.sim import preset, run_simulation


def _ctx():
    return preset("paper-2uav").planning_context()


def _view(pos, head, est):
    pos, head, est = (np.asarray(a, float) for a in (pos, head, est))
    return SwarmView(positions=pos, headings=head, estimate=est, info=np.zeros((len(pos), 2, 2)))


def test_turns_toward_the_estimate_at_the_turn_limit():
    ctx = _ctx()
    u_max = ctx.constraints.u_max
    # estimate behind-left: full left turn; ahead: straight at it; small offset: exact
    pos = [[[0.0, 0.0], [0.0, 5000.0]]]
    for est, want in (([-10000.0, 2000.0], u_max), ([10000.0, 0.0], 0.0)):
        u = StraightLinePlanner().plan(_view(pos, [[0.0, 0.0]], [est]), ctx, None)
        assert u[0, 0] == pytest.approx(want)
    est = np.array([10000.0, 1000.0])
    u = StraightLinePlanner().plan(_view(pos, [[0.0, 0.0]], [est]), ctx, None)
    assert u[0, 0] == pytest.approx(np.arctan2(1000.0, 10000.0))


def test_circles_at_r_low():
    # one UAV, nearly noise-free bearings: the estimate is ~ the truth after a few steps
    sc = preset("paper-2uav").with_updates(
        {
            "swarm.start": [[-6000.0, -2000.0]],
            "steps": 150,
            "runs": 1,
            "noise.model": "constant",
            "noise.sigma": 1e-4,
            "estimator.prior": "gaussian",
            "estimator.prior_mean": [-1000.0, 2000.0],
        }
    )
    res = run_simulation(sc)
    c = sc.constraint_set()
    r = np.hypot(*(res.positions[0, 1:, 0] - res.estimates[0, :-1, :2]).T)
    late = slice(90, None)
    # reached the R_l circle, kept every later position outside it, and stays close
    assert np.all(r[late] >= c.r_low - 1e-6)
    assert np.all(r[late] < c.r_low + sc.swarm.speed * 2.5)
    assert np.all(res.violations.range[0, late] == 0.0)
    # and circles: the bearing from the emitter keeps turning one way
    ang = np.unwrap(np.arctan2(res.positions[0, late, 0, 1], res.positions[0, late, 0, 0]))
    assert abs(ang[-1] - ang[0]) > np.pi
    assert np.all(np.abs(wrap_pi(np.diff(res.headings[0], axis=0))) <= c.u_max + 1e-12)


def test_registry():
    assert set(PLANNERS) == {"straight", "crto", "dcag"}
    assert isinstance(make_planner("straight", n_headings=9), StraightLinePlanner)
    assert "straight" in available_planners()
    with pytest.raises(ValueError, match="valid planners: straight, crto, dcag"):
        make_planner("astar")
    with pytest.raises(ValueError, match="planner 'straight'"):
        make_planner("straight", wings=2)
    with pytest.raises(ValueError, match="n_headings"):
        make_planner("straight", n_headings=0)
