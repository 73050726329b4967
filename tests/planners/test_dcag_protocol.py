"""DCAG's priority protocol keeps the agents' fallbacks jointly safe (planners.dcag.protocol).

Closed loops of the bare protocol with exact kinematics (no noise, the estimate at the
emitter) and adversarial proposals: every agent asks to turn at its nearest neighbour, so
two agents deviate toward each other at once at every step. With the priority protocol the
flown paths never come closer than c_l, and at every step the chosen fallbacks, rolled out
by brute force, are pairwise safe; the unsound independent check (each agent against the
others' continuations only) collides on the same states, so the test can fail.
"""

from __future__ import annotations

import numpy as np
import pytest

from aoaswarm.core.angles import wrap_pi
from aoaswarm.core.noise import RangeDependentNoise
from aoaswarm.dynamics.constraints import Constraints
from aoaswarm.planners import safety as S
from aoaswarm.planners.base import PlanningContext
from aoaswarm.planners.dcag.protocol import priority_filter
from aoaswarm.planners.dcag.protocol import select as select_fallbacks

C = Constraints()
CTX = PlanningContext(speed=100.0, dt=1.0, constraints=C, noise=RangeDependentNoise(), samples=50)
STEP = 100.0


def _calm_or_still_air(kind, B, M):
    if kind == "orbit":
        return None
    return S.WindForecast(np.zeros((B, M, 2)), 0.0, 0.0, 1, np.zeros((B, M)))


def _start(rng, B, M):
    """UAVs 3-4 km from the emitter at the origin, 400-700 m apart, random headings."""
    centre = np.stack([np.full(B, -3500.0), rng.uniform(-500, 500, B)], -1)
    ang = rng.uniform(0, 2 * np.pi, B)[:, None] + np.arange(M) * 2 * np.pi / M
    rad = rng.uniform(250.0, 400.0, (B, 1))
    pos = centre[:, None] + rad[..., None] * np.stack([np.cos(ang), np.sin(ang)], -1)
    return pos, rng.uniform(-np.pi, np.pi, (B, M))


def _at_nearest(pos, head):
    """Each agent's proposal: the heading at its nearest neighbour (within the turn limit)."""
    d = pos[:, None, :, :] - pos[:, :, None, :]
    dist = np.hypot(d[..., 0], d[..., 1]) + np.eye(pos.shape[1]) * 1e9
    j = np.argmin(dist, axis=-1)
    dj = np.take_along_axis(d, j[..., None, None], axis=2)[:, :, 0]
    want = np.arctan2(dj[..., 1], dj[..., 0])
    return head + np.clip(wrap_pi(want - head), -C.u_max, C.u_max)


def _min_pair(a, b):
    """Least distance along the segments a -> b of every pair, ``(B,)``."""
    M = a.shape[1]
    i, k = np.triu_indices(M, 1)
    return S.segment_distance(a[:, i] - a[:, k], b[:, i] - b[:, k]).min(axis=-1)


def _fly(kind, protocol, seed, B=24, M=3, steps=40):
    rng = np.random.default_rng(seed)
    pos, head = _start(rng, B, M)
    est = np.zeros((B, M, 2))
    committed, worst_fallback, flown = None, np.inf, np.full(B, np.inf)
    flags = []
    for k in range(steps):
        prop = _at_nearest(pos, head)
        fc = _calm_or_still_air(kind, B, M)
        u, unsafe, committed = priority_filter(
            prop, pos, head, est, CTX, forecast=fc, committed=committed, protocol=protocol
        )
        flags.append(unsafe)
        assert np.all(np.abs(wrap_pi(u - head)) <= C.u_max + 1e-9)
        if k > 2:  # the chosen fallbacks, rolled out by brute force, of the runs deemed safe
            roll = _rolled_out_pair_min(kind, pos, u, committed)[~unsafe]
            worst_fallback = min(worst_fallback, roll.min(initial=np.inf))
        nxt = pos + STEP * np.stack([np.cos(u), np.sin(u)], -1)
        flown = np.minimum(flown, _min_pair(pos, nxt))
        pos, head = nxt, u
    return flown, worst_fallback, np.array(flags)


def _rolled_out_pair_min(kind, pos, u, direction, horizon=48):
    """Least pair distance (B,) along the fallbacks of the chosen headings, flown out."""
    p, h = pos.copy(), u.copy()
    best = np.full(u.shape[0], np.inf)
    for j in range(horizon):
        if j > 0:
            if kind == "orbit":
                h = h + direction * C.u_max
            else:  # outbound from the emitter at the origin, on the grid
                turn = np.clip(wrap_pi(np.arctan2(p[..., 1], p[..., 0]) - h), -C.u_max, C.u_max)
                g = 2 * C.u_max / (CTX.n_headings - 1)
                h = h + np.round(turn / g) * g
        q = p + STEP * np.stack([np.cos(h), np.sin(h)], -1)
        best = np.minimum(best, _min_pair(p, q))
        p = q
    return best


@pytest.mark.parametrize("kind", ["orbit", "outbound"])
def test_two_agents_deviating_at_once_stay_safe_with_the_priority_protocol(kind):
    flown, fallback, flags = _fly(kind, "priority", seed=7)
    # once a run has made a safe decision, a safe choice exists at every later one
    first_safe = np.argmin(flags, axis=0)
    assert np.all(~flags[first_safe[None] < np.arange(len(flags))[:, None]])
    assert flags[:3].any(axis=0).sum() < flags.shape[1] // 2  # most starts are safe at once
    assert flown.min() >= C.c_low, flown.min()
    # the closed-form checks keep SLACK_M; the brute-force chords lose at most the sag
    assert fallback >= C.c_low, fallback


@pytest.mark.parametrize("kind", ["orbit", "outbound"])
def test_the_independent_check_is_unsound_on_the_same_states(kind):
    flown, fallback, _ = _fly(kind, "independent", seed=7)
    assert flown.min() < C.c_low or fallback < C.c_low - 20.0, (flown.min(), fallback)


def test_a_lost_uav_is_out_of_the_checks():
    rng = np.random.default_rng(3)
    B, M = 16, 3
    pos, head = _start(rng, B, M)
    est = np.zeros((B, M, 2))
    prop = _at_nearest(pos, head)
    active = np.ones((B, M), dtype=bool)
    active[:, 1] = False
    u, unsafe, _ = priority_filter(prop, pos, head, est, CTX, active=active)
    keep = [0, 2]
    u2, unsafe2, _ = priority_filter(prop[:, keep], pos[:, keep], head[:, keep], est[:, keep], CTX)
    np.testing.assert_array_equal(u[:, keep], u2)
    np.testing.assert_array_equal(unsafe, unsafe2)


def test_select_takes_one_candidate_per_uav():
    rng = np.random.default_rng(0)
    pos, head = _start(rng, 4, 3)
    off = np.linspace(-C.u_max, C.u_max, 5)
    cand = head[..., None] + off
    fa = S.fallbacks(pos, cand, off, np.zeros((4, 2)), speed=100.0, dt=1.0, constraints=C)
    idx = rng.integers(0, 5, (4, 3))
    sel = select_fallbacks(fa, idx)
    b, m = np.indices(idx.shape)
    np.testing.assert_array_equal(sel.centre[:, :, 0], fa.centre[b, m, idx])
    np.testing.assert_array_equal(sel.unary[:, :, 0], fa.unary[b, m, idx])
    with pytest.raises(ValueError, match="protocol"):
        priority_filter(head, pos, head, np.zeros((4, 3, 2)), CTX, protocol="x")


@pytest.mark.parametrize("m", [2, 3, 5, 8])
def test_compiled_orbit_protocol_equals_the_numpy_reference_batched_and_looped(m):
    rng = np.random.default_rng(40 + m)
    B = 200
    pos, head = _start(rng, B, m)
    pos *= 1.0 + rng.uniform(0.0, 2.0, (B, 1, 1))  # 3.5-10 km from the emitter
    est = rng.normal(0.0, 300.0, (B, m, 2)) + np.array([1500.0, 0.0])
    A = rng.normal(size=(B, 2, 2)) * 30.0
    cov = A @ A.transpose(0, 2, 1)
    cov[::7] = np.nan  # no usable covariance: the capped margin
    prop = head + rng.uniform(-0.4, 0.4, (B, m))
    kw = {
        "cov": cov,
        "committed": np.where(rng.random((B, m)) < 0.5, 1.0, -1.0),
        "active": rng.random((B, m)) > 0.1,
    }
    info = np.linalg.inv(np.where(np.isnan(cov), 100.0 * np.eye(2), cov))
    info[::5] = 0.0  # singular: the capped margin
    opts_all = ({}, kw, {**kw, "protocol": "independent"}, {**kw, "cov": None, "info": info})
    for opts in opts_all:
        ref = priority_filter(prop, pos, head, est, CTX, **opts)
        fast = priority_filter(prop, pos, head, est, CTX, impl="numba", **opts)
        for r, f in zip(ref, fast, strict=True):
            np.testing.assert_array_equal(f, r)
        assert 0.0 < ref[1].mean() < 1.0 or m == 2  # both safe and unsafe runs are covered
        for b in range(0, B, 23):  # one run at a time
            one = {k: (v[b : b + 1] if isinstance(v, np.ndarray) else v) for k, v in opts.items()}
            f1 = priority_filter(prop[b : b + 1], pos[b : b + 1], head[b : b + 1],
                                 est[b : b + 1], CTX, impl="numba", **one)  # fmt: skip
            for r, f in zip(fast, f1, strict=True):
                np.testing.assert_array_equal(f[0], r[b])
