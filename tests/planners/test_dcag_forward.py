"""Compiled DCAG forward pass (issue 15): onnxruntime's outputs bit for bit; float64 reference."""

from pathlib import Path

import numpy as np
import pytest

from aoaswarm.planners.dcag import DCAGPlanner, _tiles, forward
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
    got = cf(x)
    ort = policy._session.run([policy._out], {policy._in: x})[0]
    # onnxruntime's float32 arithmetic (GEMM order, MLAS tanh): the same bits
    np.testing.assert_array_equal(got, ort)
    # both float32: against the float64 reference within float32 accumulation error
    # (measured 4.2e-6 relative for the 64x64 nets, outputs up to 26)
    ref = numpy_reference(cf, x)
    scale = np.maximum(1.0, np.abs(ref))
    assert np.max(np.abs(got - ref) / scale) <= 1e-5
    assert np.max(np.abs(got - ref) / scale) > 0  # float32, not float64: two things compared
    # onnxruntime on one run (its matrix-vector path) is ~1e-6 off its own batched outputs;
    # the compiled pass gives a run the batched bits alone
    single = np.concatenate([policy._session.run([policy._out], {policy._in: x[i : i + 1]})[0]
                             for i in range(300)])  # fmt: skip
    np.testing.assert_array_equal(cf(x[:1]), got[:1])
    assert np.max(np.abs(single - got[:300]) / scale[:300]) <= 1e-5
    if policy.spec.head == "classes":
        assert (np.argmax(got, axis=-1) == np.argmax(ort, axis=-1)).all()


def test_tanh32_is_onnxruntime_tanh_bit_for_bit():
    import numba
    import onnxruntime as ort
    from onnx import TensorProto, helper

    x = helper.make_tensor_value_info("x", TensorProto.FLOAT, [None])
    y = helper.make_tensor_value_info("y", TensorProto.FLOAT, [None])
    g = helper.make_graph([helper.make_node("Tanh", ["x"], ["y"])], "g", [x], [y])
    model = helper.make_model(g, opset_imports=[helper.make_opsetid("", 17)])
    sess = ort.InferenceSession(model.SerializeToString(), providers=["CPUExecutionProvider"])
    rng = np.random.default_rng(5)
    v = np.concatenate([np.linspace(-12, 12, 200_001), rng.normal(0, 3, 200_000)])
    v = np.concatenate([v, [0.0, -0.0, 9.0, -9.0, 1e-30, np.inf, -np.inf]]).astype(np.float32)

    @numba.njit(fastmath={"contract"})  # inlined: the caller's flags (mlp_forward's) apply
    def apply(a, out):
        for i in range(a.size):
            out[i] = _tiles.tanh32(a[i])

    got = np.empty_like(v)
    apply(v, got)
    np.testing.assert_array_equal(got, sess.run(None, {"x": v})[0])
    assert np.max(np.abs(got.astype(np.float64) - np.tanh(v.astype(np.float64)))) < 3e-7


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
    np.testing.assert_array_equal(cf(x), want)
    np.testing.assert_allclose(cf(x), numpy_reference(cf, x), rtol=1e-5, atol=1e-5)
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


def test_default_is_auto_and_a_runs_decisions_do_not_depend_on_the_batch():
    from aoaswarm.learning.bench import _state

    assert forward.DEFAULT_FORWARD == "auto"
    for m in (2, 3):
        pol = DCAGPolicy.load(MODELS[[p.stem for p in MODELS].index(f"dcag_m{m}")])
        assert pol.forward == "auto"
        view = _state(1000, m, np.random.default_rng(m))
        lp, lh, le = view.local_positions, view.local_headings, view.local_estimates
        rows = 1000 * m * pol.compiled_for(1).macs_per_row
        assert rows > forward.COMPILED_MAX_MACS  # the whole batch runs on onnxruntime
        assert pol.compiled_for(1000 * m) is None and pol.compiled_for(m) is not None
        whole = pol.decide(lp, lh, le)
        for b in (1, 2, 17, 64):  # alone and in small batches: the compiled pass
            np.testing.assert_array_equal(pol.decide(lp[:b], lh[:b], le[:b]), whole[:b])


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
    for b in (2, 4, 300):  # onnxruntime's batched path (one run: see the test above)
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
def test_paper_mode_continuous_heads_compiled_equal_onnxruntime(m):
    # the paper-mode models decode a continuous heading (the "dual" head): the same
    # network bits give the same headings (before the onnxruntime arithmetic was matched,
    # they differed by up to 8.9e-7 rad and the flown paths parted after a few steps)
    from aoaswarm.planners.dcag.features import full_view

    path = Path(forward.__file__).parents[2] / "models" / f"dcag_paper_m{m}.onnx"
    comp, ort = DCAGPolicy.load(path), DCAGPolicy.load(path)
    comp.forward, ort.forward = "compiled", "onnxruntime"
    rng = np.random.default_rng(m)
    B = 20_000  # random swarms 1-15 km from the emitter, random headings
    pos = rng.uniform(-15000.0, 15000.0, (B, 1, 2)) + rng.normal(0.0, 500.0, (B, m, 2))
    lp, lh, le = full_view(pos, rng.uniform(-np.pi, np.pi, (B, m)), rng.normal(0, 300, (B, 2)))
    np.testing.assert_array_equal(comp.decide(lp, lh, le), ort.decide(lp, lh, le))
    assert comp._compiled
