"""Compiled forward pass of the size-independent DCAG model against onnxruntime (issue 15)."""

import itertools
import time
from types import SimpleNamespace

import numpy as np
import pytest

from aoaswarm.errors import InputError
from aoaswarm.planners.dcag import DCAGPlanner, setpolicy
from aoaswarm.planners.dcag import _set_forward as SF
from aoaswarm.planners.dcag import _tiles as T
from aoaswarm.planners.dcag.features import check_view, full_view
from aoaswarm.planners.dcag.setpolicy import SetPolicy, SetPolicySpec, bundled_set_path
from aoaswarm.sim import preset, run_simulation

BUNDLED = bundled_set_path()


def numpy_reference(cf: SF.SetCompiledForward, own, nbr, mask):
    """The exported graph in float64 numpy (np.tanh, the exporter's pooling formulas)."""
    h = nbr.astype(np.float64)
    for wb in cf.enc:
        h = np.tanh(h[..., : wb.shape[0] - 1] @ wb[:-1].astype(np.float64) + wb[-1])
    e = (cf.head[0].shape[0] - 1 - cf.n_own) // (2 if cf.pooling == "mean+max" else 1)
    h = h[..., :e]
    m = mask.astype(np.float64)[..., None]
    cnt = m.sum(-2)
    hsum = (h * m).sum(-2)
    hmax = (h + (m - 1.0) * SF.MASK_NEG).max(-2, initial=-np.inf) * np.minimum(cnt, 1.0)
    parts = {
        "mean": [hsum / np.maximum(cnt, 1.0)],
        "max": [hmax],
        "sum": [hsum],
        "mean+max": [hsum / np.maximum(cnt, 1.0), hmax],
    }[cf.pooling]
    x = np.concatenate([own.astype(np.float64), *parts], axis=-1)
    for k, wb in enumerate(cf.head):
        x = x[..., : wb.shape[0] - 1] @ wb[:-1].astype(np.float64) + wb[-1]
        if k < len(cf.head) - 1:
            x = np.tanh(x)
    return x[..., : cf.n_outputs]


def ort_logits(policy: SetPolicy, own, nbr, mask):
    b, m, k = mask.shape
    out = policy._ort(own.reshape(b * m, -1), nbr.reshape(b * m, k, -1), mask.reshape(b * m, k))
    return out.reshape(b, m, -1)


def random_rows(rng, b, m, n_own=5, n_nb=7, scale=1.5):
    """Feature rows of the trained range and beyond; random masks, agent 0 hears nobody."""
    own = rng.normal(0.0, scale, (b, m, n_own)).astype(np.float32)
    nbr = rng.normal(0.0, scale, (b, m, m - 1, n_nb)).astype(np.float32)
    mask = (rng.random((b, m, m - 1)) < rng.random((b, m, 1))).astype(np.float32)
    mask[:, 0] = 0.0
    return own, nbr, mask


def test_bundled_set_model_equals_onnxruntime_on_1e5_rows():
    policy = SetPolicy.load(BUNDLED)
    cf = policy.compiled_forward()
    assert cf is not None and cf.pooling == policy.spec.pooling == "mean+max"
    rng = np.random.default_rng(5)
    got, ort, ref = [], [], []
    for m in setpolicy.SIZES:  # 10^5 agents in all, M = 2..12
        own, nbr, mask = random_rows(rng, 100_000 // (len(setpolicy.SIZES) * m) + 1, m)
        got.append(cf(own, nbr, mask).reshape(-1, cf.n_outputs).astype(np.float64))
        ort.append(ort_logits(policy, own, nbr, mask).reshape(-1, cf.n_outputs))
        ref.append(numpy_reference(cf, own, nbr, mask).reshape(-1, cf.n_outputs))
    got, ort, ref = np.concatenate(got), np.concatenate(ort).astype(np.float64), np.concatenate(ref)
    assert got.shape[0] >= 100_000 and np.isfinite(got).all()
    # onnxruntime's order of operations: the same float32 bits, hence the same distance to
    # the float64 forward (measured 1.5e-5 abs, 9.1e-6 relative for outputs up to 18)
    np.testing.assert_array_equal(got, ort)
    assert np.max(np.abs(got - ref) / np.maximum(1.0, np.abs(ref))) <= 2e-5
    top2 = np.sort(ort, axis=-1)[:, -2:]
    clear = top2[:, 1] - top2[:, 0] > 1e-4
    assert clear.mean() > 0.99
    assert (np.argmax(got, -1) == np.argmax(ort, -1))[clear].all()


class _Linear:
    """Duck-typed stand-in for ``torch.nn.Linear`` (``weight (out, in)``), for the exporter."""

    def __init__(self, rng, n_in, n_out):
        self.weight = _Param(rng.normal(0.0, 1.0 / np.sqrt(n_in), (n_out, n_in)))
        self.bias = _Param(rng.normal(0.0, 0.3, n_out))


class _Param:
    def __init__(self, a):
        self._a = np.asarray(a, dtype=np.float32)

    def detach(self):
        return self

    def numpy(self):
        return self._a


def small_model(pooling, *, encoder=(12, 20), head=(24,), n_headings=11, seed=0) -> bytes:
    """An untrained set model exported by the project's own exporter (no torch)."""
    from aoaswarm.learning.settrain import to_onnx

    spec = SetPolicySpec(encoder=encoder, head=head, pooling=pooling, n_headings=n_headings)
    rng = np.random.default_rng(seed)
    enc = [_Linear(rng, a, b) for a, b in zip((7, *encoder), encoder, strict=False)]
    sizes = (5 + spec.pooled_width, *head, n_headings)
    hd = [_Linear(rng, a, b) for a, b in itertools.pairwise(sizes)]
    meta = {"kind": setpolicy.SET_KIND, "format": setpolicy.SET_FORMAT, "spec": spec.to_dict()}
    return to_onnx(spec, SimpleNamespace(enc=enc, head=hd), meta).SerializeToString()


@pytest.mark.parametrize("pooling", setpolicy.POOLINGS)
def test_every_pooling_equals_onnxruntime_including_empty_masks_and_no_slots(pooling):
    # widths that are not multiples of 8 (padded columns, narrow tiles), 3 encoder layers
    model = small_model(pooling, encoder=(12, 20, 9), head=(24, 13))
    policy = SetPolicy(model)
    cf = policy.compiled_forward()
    assert cf is not None and cf.pooling == pooling and cf.n_outputs == 11
    rng = np.random.default_rng(1)
    for m in (2, 3, 5, 9):
        own, nbr, mask = random_rows(rng, 300, m, scale=2.0)
        got, ort = cf(own, nbr, mask), ort_logits(policy, own, nbr, mask)
        np.testing.assert_array_equal(got, ort)
        ref = numpy_reference(cf, own, nbr, mask)
        np.testing.assert_allclose(got, ref, rtol=1e-5, atol=1e-5)
    # agent 0 hears nobody: its pooled code is zero, so its logits are those of zero codes
    zero = cf(own[:, :1], np.zeros_like(nbr[:, :1]), np.zeros_like(mask[:, :1]))
    np.testing.assert_allclose(got[:, :1], zero, rtol=0, atol=0)
    # no slots at all (K = 0): the graph's max over an empty axis times 0 is nan; the same here
    own1 = own[:, :1]
    got0 = cf(own1, np.zeros((300, 1, 0, 7), np.float32), np.zeros((300, 1, 0), np.float32))
    ort0 = policy._ort(own1[:, 0], np.zeros((300, 0, 7), np.float32), np.zeros((300, 0)))
    assert np.isnan(got0).all() == ("max" in pooling)
    np.testing.assert_array_equal(got0[:, 0], ort0)  # nan where onnxruntime gives nan
    # fractional masks follow the graph's formulas too (the exporter's Mul / Div / Min)
    own, nbr, mask = random_rows(rng, 200, 4)
    mask = rng.random(mask.shape).astype(np.float32)
    np.testing.assert_array_equal(cf(own, nbr, mask), ort_logits(policy, own, nbr, mask))
    # single agents (onnxruntime's 1-row GEMM path) too
    for b in range(5):
        np.testing.assert_array_equal(
            cf(own[b : b + 1, :1], nbr[b : b + 1, :1], mask[b : b + 1, :1])[0],
            policy._ort(own[b, :1], nbr[b, :1], mask[b, :1]),
        )


def test_layers_up_to_256_inputs_are_exact_and_wider_ones_refused():
    # MLAS sums rows of up to 256 inputs in one chain, longer ones in slices (another order)
    rng = np.random.default_rng(6)
    for encoder, head, ok in (((16, 125), (64,), True), ((16, 126), (64,), False)):
        model = small_model("mean+max", encoder=encoder, head=head)  # head inputs 255 / 257
        if not ok:
            with pytest.raises(ValueError, match="257 inputs > 256"):
                SF.SetCompiledForward(model)
            pol = SetPolicy(model)
            pol.forward = "compiled"
            assert pol.compiled_forward() is None  # the policy keeps onnxruntime
            continue
        pol = SetPolicy(model)
        own, nbr, mask = random_rows(rng, 200, 6)
        np.testing.assert_array_equal(
            pol.compiled_forward()(own, nbr, mask), ort_logits(pol, own, nbr, mask)
        )


def test_refuses_graphs_that_are_not_the_exported_set_graph():
    import onnx
    from onnx import numpy_helper

    per_m = BUNDLED.with_name("dcag_m3.onnx").read_bytes()
    with pytest.raises(ValueError, match="not an exported DCAG set graph"):
        SF.SetCompiledForward(per_m)
    with pytest.raises(ValueError, match="not an ONNX model"):
        SF.SetCompiledForward(b"not a model")
    good = onnx.load_from_string(BUNDLED.read_bytes())

    def tampered(edit):
        m = onnx.ModelProto()
        m.CopyFrom(good)
        edit(m.graph)
        return m.SerializeToString()

    def set_init(name, value):
        def edit(g):
            t = next(t for t in g.initializer if t.name == name)
            t.CopyFrom(numpy_helper.from_array(np.asarray(value, dtype=np.float32), name))

        return edit

    def set_op(k, op):
        def edit(g):
            g.node[k].op_type = op

        return edit

    def reduce_axis(g):
        node = next(n for n in g.node if n.op_type == "ReduceMax")
        next(a for a in node.attribute if a.name == "axes").ints[0] = 2

    for edit in (
        set_init("neg", 1.0e3),  # another mask penalty
        set_init("one", 2.0),
        set_op(2, "Relu"),  # another activation
        set_op(11, "Mul"),  # Div -> Mul in the mean
        reduce_axis,
        set_init("encb0", np.zeros(5)),  # a bias of the wrong shape
    ):
        with pytest.raises(ValueError, match="not an exported DCAG set graph"):
            SF.SetCompiledForward(tampered(edit))
    # the policy keeps onnxruntime for a graph the compiled pass refuses
    assert SF.SetCompiledForward(good.SerializeToString()).pooling == "mean+max"


def test_call_validates_shapes():
    cf = SetPolicy.load(BUNDLED).compiled_forward()
    own, nbr, mask = random_rows(np.random.default_rng(2), 3, 4)
    with pytest.raises(InputError, match="`own` must have shape"):
        cf(own[..., :4], nbr, mask)
    with pytest.raises(InputError, match="`nbr` must have shape"):
        cf(own, nbr[..., :6], mask)
    with pytest.raises(InputError, match="`mask` must have shape"):
        cf(own, nbr, mask[..., :2])


@pytest.mark.parametrize("m", [3, 8])
def test_a_runs_logits_are_bit_identical_alone_and_in_a_batch_of_1000(m):
    cf = SetPolicy.load(BUNDLED).compiled_forward()
    own, nbr, mask = random_rows(np.random.default_rng(m), 1000, m)
    batch = cf(own, nbr, mask)
    for b in (0, 1, 17, 500, 998, 999):
        np.testing.assert_array_equal(
            cf(own[b : b + 1], nbr[b : b + 1], mask[b : b + 1]), batch[b : b + 1]
        )
    # any split of the batch into calls gives the same bits
    parts = [cf(own[i : i + 37], nbr[i : i + 37], mask[i : i + 37]) for i in range(0, 1000, 37)]
    np.testing.assert_array_equal(np.concatenate(parts), batch)


def test_tanh32_and_its_vector_form():
    x = np.concatenate(
        [np.linspace(-12.0, 12.0, 200_001), [0.0, -0.0, 1e-30, -1e-30, 9.0, -9.0, 50.0]]
    ).astype(np.float32)
    scalar = np.array([T.tanh32(v) for v in x[::97]], dtype=np.float32)
    np.testing.assert_allclose(scalar, np.tanh(x[::97].astype(np.float64)), rtol=6e-7, atol=3e-7)
    # the register tiles apply the same operations: an identity layer gives tanh32 bit for bit
    n = 16
    rows = np.zeros((-(-x.size // (4 * n)) * 4, n), dtype=np.float32)
    rows.ravel()[: x.size] = x
    out = np.empty_like(rows)
    identity = np.concatenate([np.eye(n), np.zeros((1, n))]).astype(np.float32)
    T.dense(rows, rows.shape[0], identity, True, out)
    vec = out.ravel()[: x.size]
    np.testing.assert_allclose(vec, np.tanh(x.astype(np.float64)), rtol=6e-7, atol=3e-7)
    np.testing.assert_array_equal(vec[::97], scalar)
    assert np.isnan(T.tanh32(np.float32(np.nan)))


@pytest.mark.parametrize("n_rows", [1, 2, 3, 4, 5, 7, 9])
def test_dense_layer_is_one_fma_chain_per_output(n_rows):
    rng = np.random.default_rng(n_rows)
    for n_in, n_out in ((1, 8), (7, 16), (20, 24), (64, 64)):
        pad = -(-n_rows // 4) * 4  # the scratch has whole tiles of 4 rows
        src = rng.normal(size=(pad, max(n_in, 1))).astype(np.float32)
        w = rng.normal(size=(n_in, n_out)).astype(np.float32)
        b = rng.normal(size=n_out).astype(np.float32)
        out = np.full((pad, n_out), np.nan, dtype=np.float32)
        T.dense(src, n_rows, np.concatenate([w, b[None]]), False, out)
        out = out[:n_rows]
        src = src[:n_rows]
        # the same chain in float32 numpy: from 0, fma(x_i, w_ij, acc) for i = 0 .. n_in - 1,
        # then + b_j (onnxruntime's MatMul, then Add); numpy has no fma: the float64 product
        # is exact, its sum with acc rounded once to float64 and once to float32 (a double
        # rounding that differs from the fma's single one about once in 2^29 steps)
        want = np.zeros((n_rows, n_out), dtype=np.float32)
        for i in range(n_in):
            want = (want + src[:, i : i + 1].astype(np.float64) * w[i]).astype(np.float32)
        want = want + b
        np.testing.assert_array_equal(out, want)


def _views(b, m, rng):
    pos = rng.uniform(-15000.0, 15000.0, (b, 1, 2)) + rng.normal(0.0, 500.0, (b, m, 2))
    return check_view(
        *full_view(pos, rng.uniform(-np.pi, np.pi, (b, m)), rng.normal(0.0, 300.0, (b, 2)))
    )


def test_policy_forward_attribute_and_the_same_decisions():
    pol = SetPolicy.load(BUNDLED)
    assert setpolicy.DEFAULT_FORWARD == "compiled" and pol.forward == "compiled"
    with pytest.raises(InputError, match="`forward` must be one of"):
        pol.forward = "torch"
    ort = SetPolicy.load(BUNDLED)
    ort.forward = "onnxruntime"
    rng = np.random.default_rng(3)
    for forward in ("compiled", "auto"):
        pol.forward = forward
        for b, m in ((1, 2), (5, 3), (200, 8)):
            lp, lh, le = _views(b, m, rng)
            heard = rng.random((b, m, m)) < 0.7
            np.testing.assert_array_equal(
                pol.decide_fast(lp, lh, le, heard), ort.decide_fast(lp, lh, le, heard)
            )
            np.testing.assert_array_equal(
                pol.decide_checked(lp, lh, le), ort.decide_checked(lp, lh, le)
            )
    assert pol._compiled


def test_auto_takes_onnxruntime_above_the_threshold(monkeypatch):
    pol = SetPolicy.load(BUNDLED)
    pol.forward = "auto"
    cf = pol.compiled_forward()
    assert cf.macs(12, 2) == 12 * (2 * cf.macs_per_slot + cf.macs_per_agent)
    monkeypatch.setattr(setpolicy, "COMPILED_MAX_MACS", cf.macs(4 * 3, 2))
    calls = []
    ort = pol._ort
    monkeypatch.setattr(pol, "_ort", lambda *a: calls.append(a[0].shape) or ort(*a))
    own, nbr, mask = random_rows(np.random.default_rng(4), 5, 3)
    small, large = pol.network(own[:4], nbr[:4], mask[:4]), pol.network(own, nbr, mask)
    assert calls == [(15, 5)]  # the 5-run call only
    assert pol.compiled_for(12, 2) is cf and pol.compiled_for(15, 2) is None
    pol.forward = "compiled"
    assert pol.compiled_for(10**9, 11) is cf
    pol.forward = "onnxruntime"
    assert pol.compiled_for(1, 1) is None
    np.testing.assert_array_equal(small, cf(own[:4], nbr[:4], mask[:4]))
    np.testing.assert_array_equal(large, cf(own, nbr, mask))


@pytest.mark.slow
def test_closed_loop_100_runs_same_headings_compiled_or_onnxruntime(monkeypatch):
    # DCAGPlanner() flies the bundled size-independent model: 100 runs x 200 steps of
    # paper-3uav through the compiled pass, then through onnxruntime; identical paths
    scenario = preset("paper-3uav").with_updates(runs=100, steps=200)
    monkeypatch.setattr(setpolicy, "DEFAULT_FORWARD", "compiled")
    planner = DCAGPlanner()
    compiled = run_simulation(scenario, planner=planner, seed=0)
    assert isinstance(planner.policy, SetPolicy) and planner.policy.forward == "compiled"
    assert isinstance(planner.policy._compiled, SF.SetCompiledForward)
    monkeypatch.setattr(setpolicy, "DEFAULT_FORWARD", "onnxruntime")
    planner = DCAGPlanner()
    ort = run_simulation(scenario, planner=planner, seed=0)
    assert planner.policy._compiled is None  # onnxruntime only
    np.testing.assert_array_equal(compiled.headings, ort.headings)
    np.testing.assert_array_equal(compiled.positions, ort.positions)


@pytest.mark.slow
def test_compiled_single_run_is_faster_than_onnxruntime_session_run():
    # one swarm of 8 (56 neighbour rows + 8 agent rows), the same process, interleaved rounds
    pol = SetPolicy.load(BUNDLED)
    cf = pol.compiled_forward()
    own, nbr, mask = random_rows(np.random.default_rng(8), 1, 8)
    flat = own[0], nbr[0], mask[0]
    cf(own, nbr, mask), pol._ort(*flat)

    def best(f, reps=200, rounds=15):
        t = []
        for _ in range(rounds):
            t0 = time.thread_time()
            for _ in range(reps):
                f()
            t.append((time.thread_time() - t0) / reps)
        return min(t)

    c, o = [], []
    for _ in range(3):
        c.append(best(lambda: cf(own, nbr, mask)))
        o.append(best(lambda: pol._ort(*flat)))
    # measured 2.5x (20.7 vs 52 us, load 3); 1.8x leaves room for a loaded machine
    assert min(o) / min(c) >= 1.8, (min(o), min(c))


def test_setbench_rows_are_measured_on_equal_outputs():
    from aoaswarm.learning.setbench import bench_set_forward, main

    rows = bench_set_forward(sizes=(3,), batches=(1, 5), rounds=2, macs_per_round=1e5)
    assert [(r["n_uavs"], r["batch"]) for r in rows] == [(3, 1), (3, 5)]
    for r in rows:
        assert r["equal"] and r["ort_s"] > 0 and r["compiled_s"] > 0
        assert r["ratio"] == pytest.approx(r["ort_s"] / r["compiled_s"])
    assert main(["--sizes", "2", "--batches", "1", "--rounds", "1"]) == 0
