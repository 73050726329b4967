"""Regroup after a lost UAV (issue 13): phase keeping on the standoff orbit.

Unit tests of :mod:`aoaswarm.planners.regroup` (phase steps in closed form, slots and roles
on constructed geometries, the choice rules), and the issue's criterion in closed loop:
``paper-3uav`` with UAV 2 lost at step 60, the remaining two within 15 deg of the two-UAV
optimum (``optimal_angles`` for their ranges: 90 deg) at step 150 in >= 80 % of runs, for CRTO
and DCAG, with no violation on the true paths; with ``regroup=False`` (the negative control)
it fails; without a loss the planners fly bit for bit as with the layer off.
"""

import numpy as np
import pytest

from aoaswarm.core.angles import wrap_pi
from aoaswarm.core.geometry import optimal_angles
from aoaswarm.planners import regroup as rg
from aoaswarm.planners.crto import CRTOPlanner
from aoaswarm.planners.crto.active import regroup_solution
from aoaswarm.planners.dcag import DCAGPlanner
from aoaswarm.sim import preset, run_simulation
from aoaswarm.sim.results import subtended_angles

V, T, RL = 100.0, 1.0, 1000.0
OMEGA = V * T / RL


def _ctx():
    return preset("paper-3uav").planning_context()


def _on_orbit(phases_deg, ranges=RL, direction=1.0):
    """Positions on circles around the origin and the tangential headings of ``direction``."""
    phi = np.deg2rad(np.asarray(phases_deg, dtype=float))
    r = np.broadcast_to(np.asarray(ranges, dtype=float), phi.shape)
    pos = np.stack([r * np.cos(phi), r * np.sin(phi)], axis=-1)
    return pos, phi + direction * np.pi / 2


def _roles(pos, head, active=None):
    """:func:`roles` of one run around the origin (the paper's R_l, turn radius 383 m)."""
    dphi, _ = rg.phase_steps(pos, head, np.zeros(2), speed=V, dt=T)
    act = np.ones((1, pos.shape[0]), bool) if active is None else np.asarray([active])
    return rg.roles(
        pos[None],
        dphi[None],
        np.zeros((1, 2)),
        act,
        r_low=RL,
        r_on=RL + 383.0,
        tau=6.0,
        rate=OMEGA,
    )


# -- geometry ---------------------------------------------------------------------------
def test_phase_steps_match_the_closed_form():
    pos, head = _on_orbit([30.0, 200.0], ranges=[RL, 2500.0])
    dphi, dr = rg.phase_steps(pos, head, np.zeros(2), speed=V, dt=T)
    r = np.array([RL, 2500.0])
    np.testing.assert_allclose(dphi, np.arctan(V * T / r), rtol=1e-12)  # tangential
    np.testing.assert_allclose(dr, np.hypot(r, V * T) - r, rtol=1e-12)
    dphi, dr = rg.phase_steps(pos, head - np.pi / 2, np.zeros(2), speed=V, dt=T)  # radial out
    np.testing.assert_allclose(dphi, 0.0, atol=1e-12)
    np.testing.assert_allclose(dr, V * T, rtol=1e-12)
    np.testing.assert_allclose(rg.projected_rate(0.0, V * T, 1.0, RL), -OMEGA)


def test_tau_is_the_quarter_turn_time():
    assert rg.tau_steps(np.deg2rad(15.0)) == 6
    assert rg.tau_steps(np.deg2rad(10.0)) == 9


@pytest.mark.parametrize("direction", [1.0, -1.0])
@pytest.mark.parametrize("gap", [117.0, 60.0])
def test_the_uav_ahead_of_its_slot_yields_by_its_phase_error(gap, direction):
    # UAV 0 at phase 10, UAV 1 `gap` further along the orbit direction, both on R_l
    pos, head = _on_orbit([10.0, 10.0 + direction * gap], direction=direction)
    out = _roles(pos, head)
    assert out.direction[0] == direction
    lead_yields = gap > 90.0  # too wide: the leader loses phase; too narrow: the rear does
    want = np.array([not lead_yields, lead_yields])
    np.testing.assert_array_equal(out.yielding[0], want)
    assert out.reference[0] == (0 if lead_yields else 1)
    e = np.deg2rad(abs(gap - 90.0))
    np.testing.assert_allclose(out.error[0], np.where(want, e, 0.0), atol=1e-12)
    np.testing.assert_allclose(out.bound[0][want], OMEGA - e / 6.0, rtol=1e-12)


def test_the_projected_phase_counts_the_phase_lost_on_the_way_back():
    # the leader 117 deg ahead but 470 m out: returning costs it 0.47 rad ~ 27 deg
    out_r = RL + RL * np.deg2rad(27.0)
    pos, head = _on_orbit([0.0, 117.0], ranges=[RL, out_r])
    out = _roles(pos, head)
    np.testing.assert_allclose(out.error[0], 0.0, atol=1e-9)
    assert not out.yielding.any()


def test_lost_uavs_are_left_out_and_three_take_the_fan():
    # three active at 0 / 70 / 150 deg (slots 0 / 60 / 120); a lost one anywhere
    pos, head = _on_orbit([0.0, 70.0, 150.0, 100.0])
    out = _roles(pos, head, [True, True, True, False])
    np.testing.assert_allclose(np.rad2deg(out.error[0]), [0.0, 10.0, 30.0, 0.0], atol=1e-9)
    np.testing.assert_array_equal(out.yielding[0], [False, True, True, False])


def test_nothing_yields_before_a_uav_reaches_the_orbit_or_with_one_left():
    pos, head = _on_orbit([0.0, 130.0], ranges=[RL + 400.0, 3000.0])
    assert not _roles(pos, head).yielding.any()
    pos, head = _on_orbit([0.0, 130.0])
    assert _roles(pos, head).yielding.any()
    assert not _roles(pos, head, [True, False]).yielding.any()


def test_the_planners_regroup_a_pair_only():
    ctx = _ctx()
    for phases, want in (([0.0, 117.0], True), ([0.0, 40.0, 150.0, 260.0], False)):
        pos, head = _on_orbit(phases, ranges=RL + 20.0)
        act = np.ones((1, len(phases)), bool)
        got = rg.context_roles(pos[None], head[None], np.zeros((1, 2)), act, ctx).yielding
        assert got.any() == want
    assert rg.MAX_ACTIVE == 2


def test_choose_nearest_keeps_a_compliant_proposal_else_the_nearest_or_the_least():
    cand = np.array([[0.0, 0.1, 0.2, 0.3]] * 3)
    prop = np.array([0.25, 0.25, 0.25])
    x = np.array(
        [
            [-1.0, 1.0, 1.0, 1.0, 1.0],  # the proposal meets its bound: kept
            [1.0, -1.0, -1.0, 1.0, 1.0],  # candidates 0.0 and 0.1 do: the nearer, 0.1
            [1.0, 3.0, 2.0, 0.5, 4.0],  # none does: the least excess, 0.2
        ]
    )
    np.testing.assert_allclose(rg.choose_nearest(prop, cand, x), [0.25, 0.1, 0.2])


@pytest.mark.parametrize("gap", [95.0, 117.0])
def test_crto_regroup_meets_the_bound_and_is_no_less_safe(gap):
    ctx = _ctx()
    pos, head = _on_orbit([0.0, gap], ranges=[RL + 20.0, RL + 20.0])
    pos, head, est = pos[None], head[None], np.zeros((1, 2))
    pl = CRTOPlanner()
    pl.reset(batch=1, n_uavs=2, context=ctx)
    sol = pl.solve(pos, head, est, ctx)
    out = regroup_solution(pl, sol, pos, head, est, ctx, info=None, cov=None, forecast=None)
    roles = rg.context_roles(pos, sol.headings, est, np.ones((1, 2), bool), ctx)
    assert roles.yielding[0, 1] and not roles.yielding[0, 0]
    assert rg.excess(pos, sol.headings, est, roles, ctx)[0, 1] > 0.0  # CRTO alone breaks it
    got = rg.excess(pos, out.headings, est, roles, ctx)[0, 1]
    cand = head[0, 1] + np.linspace(-ctx.constraints.u_max, ctx.constraints.u_max, 31)
    trial = np.repeat(out.headings[:, None], 31, axis=1)
    trial[0, :, 1] = cand
    every = rg.excess(pos, trial, est, roles, ctx)[0, :, 1]
    if gap == 95.0:  # 5 deg: a turn outward loses enough phase
        assert got <= 0.0
    else:  # 27 deg asks for more than one step's turn gives: the candidate that loses most
        assert every.min() > 0.0 and got == every.min()
    assert out.headings[0, 0] == sol.headings[0, 0]  # the reference flies CRTO's choice
    assert out.violation[0] <= sol.violation[0] and out.feasible[0]


def test_crto_regroup_returns_a_solution_on_its_slots_unchanged():
    ctx = _ctx()
    pl = CRTOPlanner()
    pl.reset(batch=1, n_uavs=2, context=ctx)
    pos, head = _on_orbit([0.0, 90.0], ranges=[RL + 20.0, RL + 20.0])
    est = np.zeros((1, 2))
    sol = pl.solve(pos[None], head[None], est, ctx)
    kw = dict(info=None, cov=None, forecast=None)
    assert regroup_solution(pl, sol, pos[None], head[None], est, ctx, **kw) is sol


# -- closed loop ------------------------------------------------------------------------
RUNS, SEED = 30, 4711


def _lost(planner, regroup, steps=150):
    sc = preset("paper-3uav").with_updates(
        {"runs": RUNS, "steps": steps, "faults.lost": [{"uav": 2, "step": 60}]}
    )
    make = CRTOPlanner if planner == "crto" else DCAGPlanner
    return run_simulation(sc, planner=make(regroup=regroup), seed=SEED)


def _within(res, t=150):
    pos = res.positions[:, t][:, [0, 2]]
    ang = subtended_angles(pos, res.emitter[:, t])[:, 0]
    r = np.hypot(*(pos - res.emitter[:, t, None, :]).transpose(2, 0, 1))
    noise = res.scenario.noise_model()
    opt = np.array([abs(wrap_pi(optimal_angles(rr, noise).angles[1])) for rr in r])
    return np.abs(np.rad2deg(ang - opt)) <= 15.0


@pytest.mark.slow
@pytest.mark.parametrize("planner", ["crto", "dcag"])
def test_lost_uav_the_remaining_pair_regroups_to_the_optimum(planner):
    res = _lost(planner, True)
    share = _within(res).mean()
    assert share >= 0.8, share  # measured 1.00 (CRTO) / 0.93 (DCAG), seed 4711
    s = res.safety.summary()
    assert s["violating_runs"] == 0, s
    off = _lost(planner, False)
    assert _within(off).mean() < 0.8  # negative control: the locked angle (measured 0.00)
    # before the loss nothing differs
    np.testing.assert_array_equal(res.positions[:, :61], off.positions[:, :61])


@pytest.mark.slow
@pytest.mark.parametrize("planner", ["crto", "dcag"])
def test_without_a_loss_the_layer_changes_nothing(planner):
    sc = preset("paper-3uav").with_updates(runs=4, steps=130)
    make = CRTOPlanner if planner == "crto" else DCAGPlanner
    a = run_simulation(sc, planner=make(regroup=True), seed=3)
    b = run_simulation(sc, planner=make(regroup=False), seed=3)
    np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(a.estimates, b.estimates)
