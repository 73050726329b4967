"""ONNX export and the onnxruntime policy: equality with torch, metadata, bad files."""

import subprocess
import sys

import numpy as np
import onnx
import pytest

from aoaswarm.learning.base import MLPWeights, PolicySpec, mlp_forward
from aoaswarm.learning.dataset import default_context
from aoaswarm.learning.export import build_metadata, load_weights, save_policy, to_onnx
from aoaswarm.planners.dcag.policy import DCAGPolicy

CTX = default_context()


def _policy(tmp_path, spec, seed=0, **meta):
    w = MLPWeights.init(spec, np.random.default_rng(seed))
    # non-zero biases so that they are tested too
    w = MLPWeights(w.weights, tuple(b + 0.1 * (i + 1) for i, b in enumerate(w.biases)))
    path = save_policy(tmp_path / "p.onnx", w, spec, build_metadata(spec, **meta))
    return w, path


@pytest.mark.parametrize(
    "spec",
    [
        PolicySpec(n_uavs=2),
        PolicySpec(n_uavs=3, head="sincos", hidden=(16, 8, 4), activation="relu"),
        PolicySpec.from_context(2, CTX, mode="paper"),
    ],
)
def test_onnx_equals_torch_and_numpy(tmp_path, spec):
    torch = pytest.importorskip("torch")
    from aoaswarm.learning.model import StackedMLP

    w, path = _policy(tmp_path, spec)
    x = np.random.default_rng(1).normal(size=(64, spec.n_uavs, spec.n_features))
    onnx_out = DCAGPolicy.load(path).outputs(x)
    with torch.no_grad():
        torch_out = StackedMLP(w)(torch.tensor(x, dtype=torch.float32)).numpy()
    np.testing.assert_allclose(onnx_out, torch_out, rtol=0, atol=1e-5)
    np.testing.assert_allclose(onnx_out, mlp_forward(w, x), rtol=0, atol=1e-4)


def test_each_uav_output_depends_on_its_own_row_only(tmp_path):
    spec = PolicySpec(n_uavs=3)
    _, path = _policy(tmp_path, spec)
    pol = DCAGPolicy.load(path)
    x = np.random.default_rng(2).normal(size=(5, 3, spec.n_features))
    y = x.copy()
    y[:, 1] += 1.0
    a, b = pol.outputs(x), pol.outputs(y)
    np.testing.assert_array_equal(a[:, [0, 2]], b[:, [0, 2]])
    assert np.abs(a[:, 1] - b[:, 1]).max() > 1e-3


def test_metadata_round_trip(tmp_path):
    spec = PolicySpec(n_uavs=2)
    w, path = _policy(tmp_path, spec, data_hash="abc123")
    pol = DCAGPolicy.load(path)
    assert pol.spec == spec and pol.metadata["n_uavs"] == 2
    assert pol.metadata["data_hash"] == "abc123"
    assert pol.metadata["features"]["n_features"] == spec.n_features
    assert pol.metadata["package_version"]
    assert (tmp_path / "p.json").is_file()
    w2, spec2, meta = load_weights(path)
    assert spec2 == spec and meta["data_hash"] == "abc123"
    for a, b in zip(w.weights + w.biases, w2.weights + w2.biases, strict=True):
        np.testing.assert_allclose(a, b, atol=1e-7)  # float32 storage


def test_swarm_mismatch_is_a_clear_error(tmp_path):
    _, path = _policy(tmp_path, PolicySpec(n_uavs=2))
    pol = DCAGPolicy.load(path)
    pol.check(2, CTX)
    with pytest.raises(ValueError, match="n_uavs: model 2, scenario 3"):
        pol.check(3, CTX)
    from dataclasses import replace

    other = replace(CTX, constraints=replace(CTX.constraints, u_max=np.deg2rad(20.0)))
    with pytest.raises(ValueError, match="u_max"):
        pol.check(2, other)
    with pytest.raises(ValueError, match="features"):
        pol.outputs(np.zeros((1, 2, 3)))


def test_corrupt_missing_and_foreign_files_are_value_errors(tmp_path):
    spec = PolicySpec(n_uavs=2)
    _, path = _policy(tmp_path, spec)
    data = path.read_bytes()
    (tmp_path / "cut.onnx").write_bytes(data[: len(data) // 2])
    with pytest.raises(ValueError, match="cannot load DCAG model"):
        DCAGPolicy.load(tmp_path / "cut.onnx")
    (tmp_path / "junk.onnx").write_bytes(b"\x00garbage" * 10)
    with pytest.raises(ValueError, match="DCAG model"):
        DCAGPolicy.load(tmp_path / "junk.onnx")
    with pytest.raises(ValueError, match="cannot read DCAG model"):
        DCAGPolicy.load(tmp_path / "missing.onnx")
    # a valid ONNX file without our metadata
    model = to_onnx(MLPWeights.init(spec, np.random.default_rng(0)), spec, build_metadata(spec))
    del model.metadata_props[:]
    onnx.save(model, tmp_path / "foreign.onnx")
    with pytest.raises(ValueError, match="not an aoaswarm DCAG model"):
        DCAGPolicy.load(tmp_path / "foreign.onnx")
    with pytest.raises(ValueError, match="not an aoaswarm DCAG model"):
        load_weights(tmp_path / "foreign.onnx")


def test_export_refuses_weights_of_another_shape():
    w = MLPWeights.init(PolicySpec(n_uavs=2), np.random.default_rng(0))
    with pytest.raises(ValueError, match="do not fit"):
        to_onnx(w, PolicySpec(n_uavs=3), {})


def test_running_a_policy_does_not_import_torch(tmp_path):
    _, path = _policy(tmp_path, PolicySpec(n_uavs=2))
    code = (
        "import sys, numpy as np\n"
        "from aoaswarm.planners.dcag import DCAGPlanner\n"
        "from aoaswarm.planners.dcag.features import full_view\n"
        "from aoaswarm.planners.base import SwarmView\n"
        "import aoaswarm.learning\n"
        f"pl = DCAGPlanner({str(path)!r})\n"
        "p = np.array([[[-9600.0, -5000.0], [-10000.0, -5000.0]]])\n"
        "lp, lh, le = full_view(p, np.full((1, 2), 1.5), np.zeros((1, 2)))\n"
        "v = SwarmView(p, np.full((1, 2), 1.5), np.zeros((1, 2)), np.eye(2)[None], 0, lp, lh, le)\n"
        "from aoaswarm.learning.dataset import default_context\n"
        "u = pl.plan(v, default_context(), np.random.default_rng(0))\n"
        "assert u.shape == (1, 2)\n"
        "print('torch' in sys.modules, 'cma' in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "False"]
