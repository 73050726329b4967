"""DCAGPlanner: locality, turn limit, safety filter, batching, bundled models."""

from dataclasses import replace

import numpy as np
import pytest
from _learning_ref import safety_loop

from aoaswarm.core.angles import wrap_pi
from aoaswarm.learning.base import MLPWeights, PolicySpec
from aoaswarm.learning.dataset import default_context
from aoaswarm.learning.export import build_metadata, save_policy
from aoaswarm.planners.base import SwarmView
from aoaswarm.planners.dcag import DCAGPlanner, safety_filter
from aoaswarm.planners.dcag.features import full_view

CTX = default_context()


def _view(rng, b, m, *, jitter=300.0):
    """Distinct local views: each agent's beliefs of the others are noisy copies."""
    pos = rng.uniform(-9000.0, 9000.0, (b, m, 2))
    head = rng.uniform(-np.pi, np.pi, (b, m))
    est = rng.normal(0.0, 300.0, (b, 2))
    lp, lh, le = (np.array(a) for a in full_view(pos, head, est))
    eye = np.eye(m, dtype=bool)[None, :, :, None]
    lp = lp + np.where(eye, 0.0, rng.normal(0.0, jitter, lp.shape))
    lh = lh + np.where(eye[..., 0], 0.0, rng.normal(0.0, 0.2, lh.shape))
    le = le + rng.normal(0.0, 200.0, le.shape)
    return SwarmView(pos, head, est, np.broadcast_to(np.eye(2), (b, 2, 2)), 0, lp, lh, le)


@pytest.fixture(scope="module", params=[(2, "numba"), (3, "numba"), (2, "numpy"), (3, "numpy")])
def planner(request):
    m, impl = request.param
    pl = DCAGPlanner(impl=impl)  # the bundled model; compiled kernels or the numpy reference
    pl.reset(batch=1, n_uavs=m, context=CTX)
    return m, pl


def test_bundled_planner_respects_the_turn_limit(planner):
    m, pl = planner
    v = _view(np.random.default_rng(0), 64, m)
    u = pl.plan(v, CTX, np.random.default_rng(0))
    assert u.shape == (64, m) and np.all(np.isfinite(u))
    turn = np.abs(wrap_pi(u - v.headings))
    assert turn.max() <= CTX.constraints.u_max + 1e-9


def test_locality_perturbing_one_agent_changes_no_other_decision(planner):
    """No agent reads another's private state (nor the central fields).

    With the safety protocol (planners.dcag.protocol) agents exchange messages: each sends
    its own position, heading, estimate and its decision, and agent ``a`` decides after the
    agents ``j < a``. So agent ``a``'s private beliefs of the others (never sent) may change
    only its own decision and, through its decision message, those of ``j > a``; the agents
    ``j < a`` must not move. (The covariance margin reads the leader's ``info``: the view has
    no per-agent covariance, so it is not perturbed here.)
    """
    m, pl = planner
    rng = np.random.default_rng(1)
    v = _view(rng, 200, m)

    def plan(view):  # a first decision each time (the protocol remembers commitments)
        pl.reset(batch=200, n_uavs=m, context=CTX)
        return pl.plan(view, CTX, rng)

    u0 = plan(v)
    for a in range(m):
        # agent a's private beliefs of the others, and the shared/central fields, which a
        # distributed planner must not read
        lp, lh, le = v.local_positions.copy(), v.local_headings.copy(), v.local_estimates.copy()
        others = np.arange(m) != a
        lp[:, a, others] += rng.normal(0.0, 2000.0, lp[:, a, others].shape)
        lh[:, a, others] += 1.0
        pos = v.positions + rng.normal(0.0, 2000.0, v.positions.shape)
        w = SwarmView(pos, v.headings + 1.0, v.estimate + 5000.0, v.info, 3, lp, lh, le)
        u1 = plan(w)
        np.testing.assert_array_equal(u1[:, :a], u0[:, :a])
        assert np.mean(u1[:, a] != u0[:, a]) > 0.05  # the perturbation itself matters
    # the central fields alone change nothing
    w = SwarmView(
        v.positions + 900.0,
        v.headings - 1.0,
        v.estimate + 5000.0,
        v.info,
        3,
        v.local_positions,
        v.local_headings,
        v.local_estimates,
    )
    np.testing.assert_array_equal(plan(w), u0)


def test_batched_equals_one_run_at_a_time(planner):
    m, pl = planner
    v = _view(np.random.default_rng(2), 20, m)
    u = pl.plan(v, CTX, None)
    for b in range(20):
        vb = SwarmView(*(x[b : b + 1] for x in (v.positions, v.headings, v.estimate, v.info)), 0,
                       v.local_positions[b : b + 1], v.local_headings[b : b + 1],
                       v.local_estimates[b : b + 1])  # fmt: skip
        np.testing.assert_array_equal(pl.plan(vb, CTX, None), u[b : b + 1])


def test_a_view_without_local_fields_is_the_shared_view(planner):
    m, pl = planner
    v = _view(np.random.default_rng(3), 10, m, jitter=0.0)
    shared = SwarmView(v.positions, v.headings, v.estimate, v.info)
    lp, lh, le = full_view(v.positions, v.headings, v.estimate)
    full = SwarmView(v.positions, v.headings, v.estimate, v.info, 0, lp, lh, le)
    np.testing.assert_array_equal(pl.plan(shared, CTX, None), pl.plan(full, CTX, None))


def test_safety_filter_matches_the_agent_by_agent_reference():
    rng = np.random.default_rng(4)
    ctx = replace(CTX, constraints=replace(CTX.constraints, c_high=6000.0))
    for m in (2, 3, 4):
        # small formations near R_l: many proposals are infeasible
        base = rng.uniform(900.0, 1400.0, (100, 1, 1)) * np.array([1.0, 0.0])
        pos = base + rng.normal(0.0, 200.0, (100, m, 2))
        head = rng.uniform(-np.pi, np.pi, (100, m))
        lp, lh, le = (np.array(a) for a in full_view(pos, head, np.zeros((100, 2))))
        u = wrap_pi(head + rng.uniform(-1, 1, head.shape) * ctx.constraints.u_max)
        got = safety_filter(u, lp, lh, le, ctx)
        np.testing.assert_allclose(got, safety_loop(u, lp, lh, le, ctx), atol=1e-12)
        assert np.mean(got != u) > 0.1  # the filter acted


def test_safety_filter_keeps_feasible_proposals_and_fixes_range_violations():
    # UAV 1 is 1020 m from the estimate, flying slightly inward: straight on it would end
    # 995 m out (inside R_l = 1000 m); the filter turns it outward just enough
    h1 = np.pi / 2 + 0.3
    lp = np.array([[[[1020.0, 0.0], [-8000.0, 0.0]]] * 2])
    lh = np.array([[[h1, 0.0]] * 2])
    le = np.zeros((1, 2, 2))
    u = np.array([[h1, 0.0]])
    got = safety_filter(u, lp, lh, le, CTX)
    assert got[0, 1] == 0.0  # feasible: unchanged
    step = 2 * CTX.constraints.u_max / (CTX.n_headings - 1)
    p = lp[0, 0, 0] + 100.0 * np.array([np.cos(got[0, 0]), np.sin(got[0, 0])])
    assert np.hypot(*p) >= CTX.constraints.r_low
    turn = wrap_pi(got[0, 0] - h1)
    assert -CTX.constraints.u_max <= turn < 0.0  # outward, within the limit
    p_less = lp[0, 0, 0] + 100.0 * np.array([np.cos(got[0, 0] + step), np.sin(got[0, 0] + step)])
    assert np.hypot(*p_less) < CTX.constraints.r_low  # one candidate less would not do


def test_planner_without_a_model_for_the_swarm_size_is_a_value_error(tmp_path):
    with pytest.raises(ValueError, match="no bundled improved DCAG model for 5 UAVs"):
        DCAGPlanner("improved").reset(batch=1, n_uavs=5, context=CTX)
    from aoaswarm.planners.dcag.setpolicy import SetPolicy

    default = DCAGPlanner()  # no per-M model for 5 UAVs: the size-independent one flies
    default.reset(batch=1, n_uavs=5, context=CTX)
    assert isinstance(default.policy, SetPolicy)
    spec = PolicySpec(n_uavs=4)
    path = save_policy(
        tmp_path / "m4.onnx",
        MLPWeights.init(spec, np.random.default_rng(0)),
        spec,
        build_metadata(spec),
    )
    pl = DCAGPlanner(path)
    pl.reset(batch=1, n_uavs=4, context=CTX)
    with pytest.raises(ValueError, match="is for 4 UAVs, the swarm has 3"):
        pl.reset(batch=1, n_uavs=3, context=CTX)
    with pytest.raises(ValueError, match="model"):
        DCAGPlanner(model=3.5)


def test_paper_mode_bundled_models_load():
    for m in (2, 3):
        pl = DCAGPlanner("paper")
        pl.reset(batch=1, n_uavs=m, context=CTX)
        want = (12,) * 4 if m == 2 else (2 * m,) * m  # the paper's 4 x 12 for M = 2, else M x 2M
        assert pl.policy.spec.mode == "paper" and pl.policy.spec.hidden == want


def test_registry_builds_the_dcag_planner():
    from aoaswarm.planners.registry import make_planner

    pl = make_planner("dcag")
    assert isinstance(pl, DCAGPlanner) and pl.centralized is False


def test_string_options_from_the_command_line():
    pl = DCAGPlanner(safety="false", threads="2", check="true")
    assert pl.safety is False and pl.threads == 2 and pl.check is True
    with pytest.raises(ValueError, match="safety"):
        DCAGPlanner(safety="maybe")
