"""Compiled DCAG forward pass against onnxruntime and a float64 numpy reference (issue 15)."""

from pathlib import Path

import numpy as np
import pytest

from aoaswarm.planners.dcag import DCAGPlanner, forward
from aoaswarm.planners.dcag.forward import CompiledForward
from aoaswarm.planners.dcag.policy import DCAGPolicy
from aoaswarm.sim import preset, run_simulation

# the per-M (fixed-size) models; dcag_set.onnx is the size-independent kind (setpolicy.py)
MODELS = sorted(
    p
    for p in Path(forward.__file__).parents[2].joinpath("models").glob("dcag*.onnx")
    if p.stem != "dcag_set"
)


def numpy_reference(cf: CompiledForward, x):
    """The same MLPs in float64 numpy (np.tanh), agent-batched."""
    z = x.astype(np.float64).transpose(1, 0, 2)
    for k, (w, b) in enumerate(zip(cf.weights, cf.biases, strict=True)):
        z = np.matmul(z, w) + b[:, None, :]
        if k < len(cf.weights) - 1:
            z = np.maximum(z, 0.0) if cf.relu else np.tanh(z)
    return z.transpose(1, 0, 2)


def test_bundled_models_are_all_covered():
    assert {p.stem for p in MODELS} >= {"dcag_m2", "dcag_m3", "dcag_paper_m2", "dcag_paper_m3"}


@pytest.mark.parametrize("path", MODELS, ids=[p.stem for p in MODELS])
def test_compiled_forward_equals_onnxruntime_on_1e5_rows(path):
    policy = DCAGPolicy.load(path)
    cf = CompiledForward(path.read_bytes())
    assert (cf.n_uavs, cf.n_features) == (policy.spec.n_uavs, policy.spec.n_features)
    rng = np.random.default_rng(11)
    # 10^5 feature rows (runs x agents), features of the trained range and beyond it
    x = rng.normal(0.0, 1.5, (100_000 // cf.n_uavs, cf.n_uavs, cf.n_features))
    x = x.astype(np.float32)
    got = cf(x).astype(np.float64)
    ort = policy._session.run([policy._out], {policy._in: x})[0].astype(np.float64)
    ref = numpy_reference(cf, x)
    scale = np.maximum(1.0, np.abs(ref))
    # float64 inside, rounded to float32 at the end: within 1e-6 of the float64 reference
    assert np.max(np.abs(got - ref) / scale) <= 1e-6
    # onnxruntime itself is float32 throughout (its error against the float64 reference is
    # up to ~1e-5 for the 64x64 nets); the two agree to its rounding
    assert np.max(np.abs(got - ort) / scale) <= 1e-5
    assert np.max(np.abs(ort - ref) / scale) <= 1e-5
    if policy.spec.head == "classes":  # same decisions wherever the top two are not tied
        top2 = np.sort(ort, axis=-1)[..., -2:]
        clear = (top2[..., 1] - top2[..., 0]) > 1e-4 * np.maximum(1.0, np.abs(top2[..., 1]))
        assert clear.mean() > 0.99
        same = np.argmax(got, axis=-1) == np.argmax(ort, axis=-1)
        assert same[clear].all()


def test_relu_graph_and_foreign_graphs():
    from aoaswarm.learning.base import MLPWeights, PolicySpec
    from aoaswarm.learning.dataset import default_context
    from aoaswarm.learning.export import build_metadata, to_onnx

    spec = PolicySpec.from_context(3, default_context(), activation="relu", hidden=(16, 8))
    weights = MLPWeights.init(spec, np.random.default_rng(3))
    model = to_onnx(weights, spec, build_metadata(spec)).SerializeToString()
    cf = CompiledForward(model)
    assert cf.relu
    x = np.random.default_rng(4).normal(size=(50, 3, spec.n_features)).astype(np.float32)
    ort = DCAGPolicy(model)
    want = ort._session.run([ort._out], {ort._in: x})[0]
    np.testing.assert_allclose(cf(x), want, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(cf(x), numpy_reference(cf, x), rtol=1e-6, atol=1e-6)
    with pytest.raises(ValueError, match="not an exported DCAG MLP"):
        CompiledForward(_identity_model())
    with pytest.raises(ValueError, match=r"`features` must have shape"):
        cf(x[:, :2])


def _identity_model() -> bytes:
    from onnx import TensorProto, helper

    x = helper.make_tensor_value_info("x", TensorProto.FLOAT, [None, 2, 3])
    y = helper.make_tensor_value_info("y", TensorProto.FLOAT, [None, 2, 3])
    g = helper.make_graph([helper.make_node("Identity", ["x"], ["y"])], "g", [x], [y])
    return helper.make_model(g).SerializeToString()


def test_default_is_onnxruntime_so_decisions_do_not_depend_on_the_batch():
    assert forward.DEFAULT_FORWARD == "onnxruntime"
    assert DCAGPolicy.load(MODELS[0]).forward == "onnxruntime"


@pytest.mark.parametrize("m", [2, 3])
def test_policy_auto_uses_compiled_for_small_batches_with_the_same_decisions(m):
    from aoaswarm.learning.bench import _state

    planner = DCAGPlanner("improved")  # the per-M nets run the compiled forward pass
    planner.reset(batch=1, n_uavs=m, context=_context())
    pol = planner.policy
    pol.forward = "auto"
    ort = DCAGPolicy(pol._model)
    ort.forward = "onnxruntime"
    rng = np.random.default_rng(m)
    for b in (1, 4, 300):
        view = _state(b, m, rng)
        lp, lh, le = view.local_positions, view.local_headings, view.local_estimates
        np.testing.assert_array_equal(pol.decide(lp, lh, le), ort.decide(lp, lh, le))
    assert pol._compiled  # the small batches above went through it


def _context():
    from aoaswarm.learning.dataset import default_context

    return default_context()


@pytest.mark.slow
@pytest.mark.parametrize("m", [2, 3])
def test_closed_loop_100_runs_same_decisions_compiled_or_onnxruntime(monkeypatch, m):
    # the bundled per-M "classes" models, 100 runs x 200 steps: every step's swarm decision
    # through the compiled forward pass, then through onnxruntime; the flown paths must be
    # identical. The planner is asked for the per-M model by name: the default flies the
    # size-independent model (onnxruntime only), which would compare onnxruntime with itself
    scenario = preset(f"paper-{m}uav").with_updates(runs=100, steps=200)
    monkeypatch.setattr(forward, "DEFAULT_FORWARD", "compiled")
    planner = DCAGPlanner("improved")
    compiled = run_simulation(scenario, planner=planner, seed=0)
    assert isinstance(planner.policy, DCAGPolicy) and planner.policy._compiled
    monkeypatch.setattr(forward, "DEFAULT_FORWARD", "onnxruntime")
    planner = DCAGPlanner("improved")
    ort = run_simulation(scenario, planner=planner, seed=0)
    assert planner.policy._compiled is None  # onnxruntime only
    np.testing.assert_array_equal(compiled.headings, ort.headings)
    np.testing.assert_array_equal(compiled.positions, ort.positions)


@pytest.mark.parametrize("m", [2, 3])
def test_paper_mode_continuous_heads_compiled_within_1e5_rad_of_onnxruntime(m):
    # the paper-mode models decode a continuous heading (the "dual" head): the compiled
    # pass's ~1e-6 difference from onnxruntime's float32 moves a heading by ~1e-7 rad, so
    # flown paths cannot be bit-identical (measured, 100 x 200 paper-2uav: 92 % of the
    # headings differ, the turn-limited dynamics amplify the first ulps); on the same
    # views the decisions agree within 1e-5 rad (measured: 7 % of them differ, by at most
    # 8.9e-7 / 6.0e-7 rad at M = 2 / 3)
    from aoaswarm.planners.dcag.features import full_view

    path = Path(forward.__file__).parents[2] / "models" / f"dcag_paper_m{m}.onnx"
    comp, ort = DCAGPolicy.load(path), DCAGPolicy.load(path)
    comp.forward, ort.forward = "compiled", "onnxruntime"
    rng = np.random.default_rng(m)
    B = 20_000  # random swarms 1-15 km from the emitter, random headings
    pos = rng.uniform(-15000.0, 15000.0, (B, 1, 2)) + rng.normal(0.0, 500.0, (B, m, 2))
    lp, lh, le = full_view(pos, rng.uniform(-np.pi, np.pi, (B, m)), rng.normal(0, 300, (B, 2)))
    u_c, u_o = comp.decide(lp, lh, le), ort.decide(lp, lh, le)
    assert comp._compiled
    diff = np.abs(np.angle(np.exp(1j * (u_c - u_o))))
    assert diff.max() <= 1e-5, diff.max()
    assert (diff > 0).any()  # the two passes do differ: the test compares two things
