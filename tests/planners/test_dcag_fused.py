"""One compiled call per DCAG decision (planners/dcag/_fused.py) against the step-by-step path.

The fused kernel runs the same compiled functions as the step-by-step path (features,
forward pass, decoding and one-step filter, priority protocol); the decisions, the unsafe
flags and the committed orbit directions must be the same bits, in single steps of close
swarms (where the protocol changes proposals) and over whole closed loops.
"""

import numpy as np
import pytest

from aoaswarm.errors import InputError
from aoaswarm.learning.base import MLPWeights, PolicySpec
from aoaswarm.learning.bench import _state
from aoaswarm.learning.dataset import default_context
from aoaswarm.learning.export import build_metadata, to_onnx
from aoaswarm.planners.base import SwarmView
from aoaswarm.planners.dcag import DCAGPlanner
from aoaswarm.planners.dcag.features import full_view
from aoaswarm.planners.dcag.policy import DCAGPolicy, bundled_model_path
from aoaswarm.sim import preset, run_simulation


def _policy(m, kind="improved"):
    if m in (2, 3):
        return DCAGPolicy.load(bundled_model_path(m, kind=kind))
    spec = PolicySpec.from_context(m, default_context())
    w = MLPWeights.init(spec, np.random.default_rng(m))
    return DCAGPolicy(to_onnx(w, spec, build_metadata(spec)).SerializeToString())


def _pair(policy, **kw):
    """The fused planner and the step-by-step one (its one-call path switched off)."""
    fused, steps = DCAGPlanner(policy, **kw), DCAGPlanner(policy, **kw)
    steps._new_fused = lambda *a: None
    return fused, steps


def _close_swarm(B, m, rng):
    """Swarms 250-700 m apart, 1.5-4 km from the estimate, random headings: the one-step
    filter and the protocol both change proposals here."""
    phase = np.exp(1j * rng.uniform(0, 2 * np.pi, (B, 1, 1)))
    centre = rng.uniform(1500.0, 4000.0, (B, 1, 1)) * phase
    k = np.arange(m)
    z = centre[..., 0] + rng.uniform(250.0, 700.0, (B, 1)) * np.exp(1j * (2 * np.pi * k / m))
    pos = np.stack([z.real, z.imag], axis=-1) + rng.normal(0.0, 30.0, (B, m, 2))
    head = rng.uniform(-np.pi, np.pi, (B, m))
    est = rng.normal(0.0, 50.0, (B, 2))
    lp, lh, le = full_view(pos, head, est)
    info = np.broadcast_to(np.eye(2) * 1e-4, (B, 2, 2))
    return SwarmView(positions=pos, headings=head, estimate=est, info=info,
                     local_positions=lp, local_headings=lh, local_estimates=le)  # fmt: skip


@pytest.mark.parametrize(
    ("m", "kind", "options"),
    [
        (2, "improved", {}),
        (3, "improved", {}),
        (3, "improved", {"safety": False}),
        (3, "improved", {"protocol": "independent"}),
        (2, "paper", {"label_safety": "none"}),
        (3, "paper", {"label_safety": "none"}),
        (5, "improved", {"check": False}),
        (8, "improved", {"check": False}),
    ],
)
def test_fused_step_equals_the_step_by_step_path(m, kind, options):
    policy = _policy(m, kind)
    policy.forward = "compiled"
    _compare(*_pair(policy, **options), policy, m, (1, 7, 40), 10 * m + len(options), options)


@pytest.mark.parametrize(("m", "options"), [(2, {}), (3, {}), (8, {}), (12, {}),
                                            (5, {"safety": False})])  # fmt: skip
def test_fused_set_model_equals_the_step_by_step_path(m, options):
    # the default model (size-independent): features, compiled set network, decoding and
    # filter, protocol in one call against SetPolicy.decide_fast + the protocol wrapper
    fused, steps = _pair("set", **options)
    fused.reset(batch=1, n_uavs=m, context=default_context())  # loads the bundled model
    _compare(fused, steps, fused.policy, m, (1, 9), m, options)


def _compare(fused, steps, policy, m, batches, seed, options):
    """Six steps per batch size (the committed directions carry over): the same headings,
    unsafe flags and committed directions; with safety, the filter or the protocol must have
    changed some of the network's proposals (so the safety part is compared too)."""
    ctx = default_context()
    rng = np.random.default_rng(seed)
    safety = options.get("safety", True)
    changed = 0
    for B in batches:
        fused.reset(batch=B, n_uavs=m, context=ctx)
        steps.reset(batch=B, n_uavs=m, context=ctx)
        for k in range(6):
            view = _close_swarm(B, m, rng) if k % 2 else _state(B, m, rng)
            u_f, u_s = fused.plan(view, ctx, rng), steps.plan(view, ctx, rng)
            assert fused._fused[1] is not None and steps._fused[1] is None
            np.testing.assert_array_equal(u_f, u_s)
            if safety:
                np.testing.assert_array_equal(fused.last_unsafe, steps.last_unsafe)
                np.testing.assert_array_equal(fused._commit, steps._commit)
                lp, lh, le = view.local_positions, view.local_headings, view.local_estimates
                changed += int((u_f != policy.decide(lp, lh, le)).sum())
    assert changed > 0 or not safety


def test_fused_path_is_the_default_and_is_left_where_it_does_not_apply():
    ctx = default_context()
    planner = DCAGPlanner("improved")
    planner.reset(batch=3, n_uavs=3, context=ctx)
    rng = np.random.default_rng(1)
    view = _close_swarm(3, 3, rng)
    planner.plan(view, ctx, rng)
    assert planner._fused[1] is not None  # the default (forward "auto", calm air)
    lost = SwarmView(**{**view.__dict__, "active": np.array([[True, False, True]] * 3)})
    planner.plan(lost, ctx, rng)
    assert planner._fused[1] is not None  # made, but a lost UAV takes the other path
    assert planner._fused_step(planner.policy, lost, ctx) is None
    planner.policy.forward = "onnxruntime"
    planner.plan(view, ctx, rng)
    assert planner._fused[1] is None
    windy = preset("paper-3uav-wind")
    sim_planner = DCAGPlanner("improved")
    run_simulation(windy.with_updates(runs=2, steps=3), planner=sim_planner, seed=0)
    assert sim_planner._fused[1] is None  # wind: the outbound fallback (numpy protocol)


def test_fused_path_takes_readonly_views_and_names_a_bad_field():
    ctx = default_context()
    planner = DCAGPlanner("improved")
    planner.reset(batch=2, n_uavs=2, context=ctx)
    rng = np.random.default_rng(2)
    view = _close_swarm(2, 2, rng)
    want = planner.plan(view, ctx, rng)
    planner.reset(batch=2, n_uavs=2, context=ctx)
    ro = {k: getattr(view, k) for k in ("local_positions", "local_headings", "local_estimates")}
    for a in ro.values():
        a.flags.writeable = False
    np.testing.assert_array_equal(planner.plan(SwarmView(**{**view.__dict__, **ro}), ctx, rng),
                                  want)  # fmt: skip
    with pytest.raises(InputError, match="`info` must have shape"):
        planner.plan(SwarmView(**{**view.__dict__, "info": np.eye(2)}), ctx, rng)
    with pytest.raises(InputError, match="`active` must have shape"):
        planner.plan(SwarmView(**{**view.__dict__, "active": np.ones(2, bool)}), ctx, rng)


@pytest.mark.slow
@pytest.mark.parametrize(("m", "model"), [(2, "improved"), (3, "improved"), (3, None)])
def test_closed_loop_identical_with_and_without_the_fused_call(m, model):
    scenario = preset(f"paper-{m}uav").with_updates(runs=20, steps=200)  # compiled: < 5e5 MACs
    fused, steps = _pair(model if model is None else DCAGPolicy.load(bundled_model_path(m)))
    a = run_simulation(scenario, planner=fused, seed=3)
    b = run_simulation(scenario, planner=steps, seed=3)
    assert fused._fused[1] is not None
    np.testing.assert_array_equal(a.headings, b.headings)
    np.testing.assert_array_equal(a.positions, b.positions)
