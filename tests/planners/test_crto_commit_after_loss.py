"""CRTO keeps its committed fallbacks after a loss (issue 12 recursive feasibility, issue 13).

A swarm that lost a UAV is planned per pattern of active UAVs (``planners.crto.active``).
The orbit direction of each chosen candidate's fallback must still be remembered, so that
the next decision has the committed continuation as a candidate (the recursive-feasibility
argument of ``planners.safety``); before this, the directions were dropped after a loss and
a safe choice rested on the solver's search alone.
"""

import numpy as np

from aoaswarm.core.angles import wrap_pi
from aoaswarm.planners import safety as _safety
from aoaswarm.planners.base import SwarmView
from aoaswarm.planners.crto import CRTOPlanner
from aoaswarm.sim import preset


def _view(active):
    # three UAVs ~1.2 km from the emitter at the origin, flying the tangent (counter-clockwise)
    phi = np.deg2rad([[0.0, 50.0, 110.0], [20.0, 80.0, 150.0]])
    r = np.array([[1200.0, 1250.0, 1300.0], [1150.0, 1400.0, 1250.0]])
    pos = np.stack([r * np.cos(phi), r * np.sin(phi)], axis=-1)
    head = phi + np.pi / 2
    est = np.array([[5.0, -3.0], [-2.0, 4.0]])
    info = np.broadcast_to(np.eye(2) * 1e-2, (2, 2, 2)).copy()
    return SwarmView(pos, head, est, info, 10, active=np.asarray(active))


def test_after_a_loss_the_chosen_fallbacks_are_committed():
    ctx = preset("paper-3uav").planning_context()
    view = _view([[True, False, True], [True, True, True]])  # one run lost UAV 2
    pl = CRTOPlanner()
    pl.reset(batch=2, n_uavs=3, context=ctx)
    u = pl.plan(view, ctx, np.random.default_rng(0))
    cont = pl.continuation(view.positions, u, view.estimate, ctx, calm=True)
    assert cont is not None and cont.shape == (2, 3)
    n, um = ctx.n_headings, ctx.constraints.u_max
    off = wrap_pi(u - view.headings)
    s = _safety.fallback_directions(
        view.positions,
        u[..., None],
        off[..., None],
        np.broadcast_to(view.estimate[:, None], view.positions.shape),
        um,
    )[..., 0]
    flying = np.asarray(view.active)
    np.testing.assert_array_equal(cont[flying], np.where(s > 0, n - 1, 0)[flying])


def test_the_next_decision_after_a_loss_has_a_safe_choice():
    ctx = preset("paper-3uav").planning_context()
    view = _view([[True, False, True], [True, False, True]])
    pl = CRTOPlanner()
    pl.reset(batch=2, n_uavs=3, context=ctx)
    rng = np.random.default_rng(0)
    for step in range(5):  # fly the chosen headings and decide again
        u = pl.plan(view, ctx, rng)
        assert not pl.last_unsafe.any(), step
        moving = np.asarray(view.active)
        u = np.where(moving, u, view.headings)
        step_xy = ctx.speed * ctx.dt * np.stack([np.cos(u), np.sin(u)], axis=-1)
        pos = view.positions + np.where(moving[..., None], step_xy, 0.0)
        view = SwarmView(pos, u, view.estimate, view.info, view.step + 1, active=view.active)
