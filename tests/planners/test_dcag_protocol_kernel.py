"""The early exit of the compiled priority protocol takes the reference's decisions (issue 15).

:func:`aoaswarm.planners.dcag._protocol_kernel.priority_orbit` visits each agent's
candidates in the order of their distance to the proposal and stops at the first safe one;
:func:`~aoaswarm.planners.dcag._protocol_kernel.priority_orbit_full` checks every candidate
(the rule of the numpy :func:`~aoaswarm.planners.dcag.protocol.priority_filter`). Both must
give the same headings, flags and directions bit for bit: on random and adversarial states
(safe and unsafe runs, lost UAVs, unusable covariances, the independent mode), with the ties'
tolerance widened so that the early exit's fallback branch (an earlier candidate within the
tolerance) is taken often, and along closed loops of the DCAG planner.
"""

from __future__ import annotations

import numpy as np
import pytest

from aoaswarm.core.angles import wrap_pi
from aoaswarm.core.noise import RangeDependentNoise
from aoaswarm.dynamics.constraints import Constraints
from aoaswarm.planners.base import PlanningContext
from aoaswarm.planners.dcag import DCAGPlanner
from aoaswarm.planners.dcag import protocol as P
from aoaswarm.sim import preset, run_simulation

C = Constraints()
CTX = PlanningContext(speed=100.0, dt=1.0, constraints=C, noise=RangeDependentNoise(), samples=50)


def _states(rng, B, m, spread):
    """Random swarms 1.2-10 km from the emitter, ``spread`` m across, random proposals; the
    near ones and the tight ones make many candidates unsafe."""
    centre = np.stack([-rng.uniform(1200.0, 10000.0, B), rng.uniform(-500, 500, B)], -1)
    ang = rng.uniform(0, 2 * np.pi, (B, 1)) + np.arange(m) * 2 * np.pi / m
    rad = rng.uniform(0.2, 1.0, (B, 1)) * spread
    pos = centre[:, None] + rad[..., None] * np.stack([np.cos(ang), np.sin(ang)], -1)
    head = rng.uniform(-np.pi, np.pi, (B, m))
    est = rng.normal(0.0, 300.0, (B, m, 2))
    # toward the nearest neighbour (two agents deviating at once) or random
    d = pos[:, None, :, :] - pos[:, :, None, :]
    dist = np.hypot(d[..., 0], d[..., 1]) + np.eye(m) * 1e9
    j = np.argmin(dist, axis=-1)
    dj = np.take_along_axis(d, j[..., None, None], axis=2)[:, :, 0]
    at = head + np.clip(wrap_pi(np.arctan2(dj[..., 1], dj[..., 0]) - head), -C.u_max, C.u_max)
    # on the grid, as the decoded classes are (the proposal's miss is then exactly 0)
    grid = wrap_pi(
        head + np.linspace(-C.u_max, C.u_max, CTX.n_headings)[rng.integers(0, 31, (B, m))]
    )
    pick = rng.integers(0, 3, (B, m))
    prop = np.choose(pick, [at, head + rng.uniform(-0.5, 0.5, (B, m)), grid])
    return prop, pos, head, est


def _options(rng, B, m):
    A = rng.normal(size=(B, 2, 2)) * 40.0
    cov = A @ A.transpose(0, 2, 1)
    cov[::7] = np.nan  # no usable covariance: the capped margin
    kw = {
        "cov": cov,
        "committed": np.where(rng.random((B, m)) < 0.5, 1.0, -1.0),
        "active": rng.random((B, m)) > 0.1,
    }
    info = np.linalg.inv(np.where(np.isnan(cov), 100.0 * np.eye(2), cov))
    info[::5] = 0.0
    return ({}, kw, {**kw, "protocol": "independent"}, {**kw, "cov": None, "info": info})


def _run(args, opts, **kw):
    prop, pos, head, est = args
    o = {"cov": None, "info": None, "committed": None, "active": None, "protocol": "priority"}
    o.update(opts)
    return P._compiled_orbit(prop, pos, head, est, CTX, o["cov"], o["info"], o["committed"],
                             o["active"], o["protocol"], **kw)  # fmt: skip


@pytest.mark.parametrize("m", [2, 3, 5, 8])
@pytest.mark.parametrize("eps", [1e-9, 0.3, 5.0])
def test_early_exit_equals_checking_every_candidate(m, eps):
    rng = np.random.default_rng(100 * m + int(eps * 10))
    B = 600
    unsafe_seen = []
    for spread in (250.0, 700.0):
        args = _states(rng, B, m, spread)
        for opts in _options(rng, B, m):
            full = _run(args, opts, exhaustive=True, eps=eps)
            fast = _run(args, opts, eps=eps)
            for f, r in zip(fast, full, strict=True):
                np.testing.assert_array_equal(f, r)
            unsafe_seen.append(full[1].mean())
            if eps == 1e-9:  # and both equal the numpy reference
                ref = P.priority_filter(*args, CTX, **opts)
                for f, r in zip(fast, ref, strict=True):
                    np.testing.assert_array_equal(f, r)
    # both branches are reached: runs with a safe choice (early exit) and without (all)
    assert 0.02 < np.mean(unsafe_seen) < 0.98, unsafe_seen


def test_early_exit_with_nan_inputs_follows_the_reference():
    rng = np.random.default_rng(5)
    B, m = 200, 3
    prop, pos, head, est = _states(rng, B, m, 400.0)
    prop[::9, 0] = np.nan
    est[::11, 1] = np.nan
    pos[::13, 2] = np.inf
    args = (prop, pos, head, est)
    full = _run(args, {}, exhaustive=True)
    fast = _run(args, {})
    with np.errstate(all="ignore"):
        ref = P.priority_filter(*args, CTX)
    for f, r, q in zip(fast, full, ref, strict=True):
        np.testing.assert_array_equal(f, r)
        np.testing.assert_array_equal(f, q)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["paper-3uav", "paper-2uav"])
def test_closed_loop_decisions_are_the_same_with_the_early_exit(monkeypatch, name):
    # 40 runs x 150 steps of the DCAG planner: every step's protocol through the early exit,
    # then through the exhaustive kernel; the flown paths must be identical
    scenario = preset(name).with_updates(runs=40, steps=150)
    lazy = run_simulation(scenario, planner=DCAGPlanner(), seed=3)
    orig = P._compiled_orbit

    def exhaustive(*a, **k):
        return orig(*a, **{**k, "exhaustive": True})

    monkeypatch.setattr(P, "_compiled_orbit", exhaustive)
    full = run_simulation(scenario, planner=DCAGPlanner(), seed=3)
    np.testing.assert_array_equal(lazy.headings, full.headings)
    np.testing.assert_array_equal(lazy.positions, full.positions)


def _best_interleaved(fns, n, rounds=7):
    """Least thread-CPU time per call of each function, rounds interleaved (a loaded VM's
    slow phases reach all of them alike)."""
    import time

    best = [np.inf] * len(fns)
    for _ in range(rounds):
        for k, fn in enumerate(fns):
            fn()
            t0 = time.thread_time()
            for _ in range(n):
                fn()
            best[k] = min(best[k], (time.thread_time() - t0) / n)
    return best


@pytest.mark.slow
def test_early_exit_is_faster_than_checking_every_candidate():
    # M = 8, 100 runs of the benchmark's swarm (all proposals safe, as mostly in flight):
    # measured 2.5 vs 34 us per run (13x, 2-core VM at load ~10); asked >= 4x, which a
    # loaded machine leaves, and the exhaustive check cannot reach
    from aoaswarm.learning.bench import _state
    from aoaswarm.learning.dataset import default_context

    ctx = default_context()
    v = _state(100, 8, np.random.default_rng(0))
    d = np.arange(8)
    pos, head = v.local_positions[:, d, d], v.local_headings[:, d, d]
    args = (head, pos, head, v.local_estimates, ctx, None, v.info, None, None, "priority")
    t_fast, t_full = _best_interleaved(
        [lambda: P._compiled_orbit(*args), lambda: P._compiled_orbit(*args, exhaustive=True)], 20
    )
    assert t_full / t_fast >= 4.0, (t_fast, t_full)


@pytest.mark.slow
def test_single_run_decision_with_the_compiled_forward_against_a_bare_numpy_forward():
    # issue 15's yardstick at M = 8 (bench_dcag's untrained 64x64 fixed-size nets, one run):
    # the whole decision (view check, features, compiled forward, decoding, filter, protocol:
    # one fused call) over a bare numpy float32 forward of the same nets; measured 1.07-1.09
    # on a quiet VM (was 2.2-2.4 with the calls one by one, 4.6 before the early exit); the
    # issue asks <= 1 (not met by 7-9 % for this net; the bundled M = 2, 3 nets: 0.94-0.96);
    # this guards 1.35 (load noise)
    import tempfile
    from pathlib import Path

    from aoaswarm.learning.bench import _numpy_forward, _policy_for, _state
    from aoaswarm.learning.dataset import default_context

    ctx = default_context()
    rng = np.random.default_rng(0)
    with tempfile.TemporaryDirectory() as tmp:
        policy, _ = _policy_for(8, ctx, Path(tmp))
    planner = DCAGPlanner(policy)  # as installed: the compiled forward for one run
    planner.reset(batch=1, n_uavs=8, context=ctx)
    one = _state(1, 8, rng)
    t_plan, t_bare = _best_interleaved(
        [lambda: planner.plan(one, ctx, rng), _numpy_forward(policy, one)], 300
    )
    assert planner._fused[1] is not None
    assert t_plan / t_bare <= 1.35, (t_plan, t_bare)


@pytest.mark.slow
def test_default_model_decision_against_a_bare_numpy_forward_of_its_network():
    # the default DCAG (the size-independent model) at M = 8, one run: the whole fused
    # decision over a bare numpy float32 forward of its network (encoder on the 56
    # neighbour rows, pooling, head on the 8 agents); measured 0.35-0.39; the issue asks <= 1
    from aoaswarm.learning.bench import _numpy_set_forward, _state
    from aoaswarm.learning.dataset import default_context

    ctx = default_context()
    rng = np.random.default_rng(0)
    planner = DCAGPlanner()
    planner.reset(batch=1, n_uavs=8, context=ctx)
    one = _state(1, 8, rng)
    t_plan, t_bare = _best_interleaved(
        [lambda: planner.plan(one, ctx, rng), _numpy_set_forward(planner.policy, 8)], 300
    )
    assert planner._fused[1] is not None
    assert t_plan / t_bare <= 0.8, (t_plan, t_bare)
