"""aoaswarm.stonesoup platforms and sensor manager: our kinematics, CRTO's choice, Stone Soup's
own brute-force manager with our reward agreeing with it, and the example end to end."""

from __future__ import annotations

import json
import subprocess
import sys
from datetime import datetime, timedelta
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stonesoup")

from stonesoup.sensormanager import BruteForceSensorManager
from stonesoup.types.array import CovarianceMatrix, StateVector
from stonesoup.types.state import GaussianState
from stonesoup.types.track import Track

from aoaswarm.planners.base import SwarmView
from aoaswarm.planners.crto import CRTOPlanner
from aoaswarm.sim import preset
from aoaswarm.stonesoup import CRLBReward, CRTOSensorManager, swarm_platforms

T0 = datetime(2020, 1, 1)
EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "stonesoup_emitter.py"


def _platforms(positions, headings, ctx):
    return swarm_platforms(positions, headings, ctx, timestamp=T0, rng=np.random.default_rng(0))


def test_heading_movable_flies_eq_38_within_the_turn_limit():
    ctx = preset("paper-2uav").planning_context()
    (pl,) = _platforms([[0.0, 0.0]], [0.0], ctx)
    (gen,) = pl.actions(T0 + timedelta(seconds=1))
    cand = [a.target_value for a in gen]
    assert len(cand) == 31
    np.testing.assert_allclose(
        [min(cand), max(cand)], [-ctx.constraints.u_max, ctx.constraints.u_max]
    )
    act = gen.action_from_value(1.0)  # beyond the limit: clipped
    assert act.target_value == pytest.approx(ctx.constraints.u_max) and act in gen
    assert gen.action_from_value(2.0).target_value not in [1.0]
    pl.add_actions([act])
    pl.act(T0 + timedelta(seconds=1))
    u = ctx.constraints.u_max
    np.testing.assert_allclose(
        np.ravel(pl.position), [100 * np.cos(u), 100 * np.sin(u)], rtol=1e-15
    )
    pl.act(T0 + timedelta(seconds=3))  # no action: straight on, 2 s
    np.testing.assert_allclose(
        np.ravel(pl.position), [300 * np.cos(u), 300 * np.sin(u)], rtol=1e-14
    )


def _track(x, P):
    return Track([GaussianState(StateVector(x), CovarianceMatrix(P), T0)])


def test_manager_returns_crto_headings_and_brute_force_with_our_reward_agrees():
    sc = preset("paper-2uav").with_updates({"swarm.n_headings": 5})
    ctx = sc.planning_context()
    pos = np.array([[-6000.0, -4000.0], [-5000.0, -6500.0]])
    head = np.array([0.3, 1.2])
    est, P = np.array([150.0, -80.0]), np.diag([400.0**2, 250.0**2])
    t1 = T0 + timedelta(seconds=1)
    plats = _platforms(pos, head, ctx)
    opts = {"solver": "exhaustive"}
    mgr = CRTOSensorManager(platforms=plats, context=ctx, planner_options=opts)
    (config,) = mgr.choose_actions({_track(est, P)}, t1)
    got = np.array([config[p][0].target_value for p in plats])
    # the same CRTO on the same view, outside Stone Soup
    pl = CRTOPlanner(**opts)
    pl.reset(batch=1, n_uavs=2, context=ctx)
    view = SwarmView(pos[None], head[None], est[None], np.linalg.inv(P)[None])
    np.testing.assert_array_equal(got, pl.plan(view, ctx, np.random.default_rng(0))[0])
    # Stone Soup's brute-force manager over the same 5 x 5 candidates with the CRLB reward
    bf = BruteForceSensorManager(platforms=set(plats), reward_function=CRLBReward(context=ctx))
    (best,) = bf.choose_actions({_track(est, P)}, t1)
    np.testing.assert_allclose([best[p][0].target_value for p in plats], got, rtol=0, atol=1e-15)


def test_example_tracks_the_emitter_in_stonesoup():
    proc = subprocess.run(
        [sys.executable, str(EXAMPLE), "--steps", "90", "--json"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = json.loads(proc.stdout)
    err, bound = np.array(out["error_m"]), np.array(out["crlb_bound_m"])
    assert err.shape == bound.shape == (91,)
    # CRTO flew the swarm into a geometry where the Stone Soup track converged
    assert err[-1] < 0.1 * err[0] and err[-1] < 10 * bound[-1] and np.all(np.diff(bound) <= 0)
    paths = np.array(out["paths"])  # (M, K+1, 2): 100 m per step
    steps = np.hypot(*np.diff(paths, axis=1).transpose(2, 0, 1))
    np.testing.assert_allclose(steps, 100.0, rtol=1e-12)
    assert proc.stderr == ""
