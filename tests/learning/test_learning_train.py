"""Training: Adam and CMA-ES lower the deviation, checkpoints, exact Adam resume, baselines."""

import numpy as np
import pytest

pytest.importorskip("torch")
pytest.importorskip("cma")

from aoaswarm.learning.base import PolicySpec
from aoaswarm.learning.dataset import DatasetConfig, default_context, generate_dataset
from aoaswarm.learning.export import load_weights
from aoaswarm.learning.train import TrainConfig, baselines, evaluate, train

CTX = default_context()


@pytest.fixture(scope="module")
def ds():
    cfg = DatasetConfig(n_uavs=2, n_samples=500, seed=11, chunk_size=256, spot_check=0)
    return generate_dataset(cfg, CTX)


def _curve(res, split="test"):
    g = sorted({h["generation"] for h in res.history})
    return np.array([[h[f"{split}_deg"] for h in res.history if h["generation"] == k] for k in g])


def test_adam_lowers_the_deviation_and_logs_every_generation(ds):
    spec = PolicySpec.from_context(2, CTX, hidden=(32, 32))
    res = train(ds, spec, TrainConfig(generations=8, batch_size=64, lr=1e-2))
    curve = _curve(res)
    assert curve.shape == (9, 2)  # generations 0..8, two UAVs
    assert np.all(curve[-1] < 0.6 * curve[0])
    # the recorded deviation is the one of the returned weights
    _, test = ds.split(0.2, 0)
    np.testing.assert_allclose(evaluate(res.weights, spec, test), curve[-1], atol=1e-9)


def test_cmaes_lowers_the_deviation_over_generations():
    """The paper's setting (its Fig. 10): paper-mode networks (2 layers of 4 units for M = 2)
    trained by evolution on paper-style labels; the paper's deviation falls."""
    cfg = DatasetConfig(n_uavs=2, n_samples=300, seed=12, chunk_size=300, turn_limited=False)
    data = generate_dataset(cfg, CTX)
    spec = PolicySpec.from_context(2, CTX, mode="paper")
    state = np.random.get_state()  # noqa: NPY002
    cfg = TrainConfig(optimizer="cmaes", generations=60, sigma0=0.5, cma_diagonal=True)
    res = train(data, spec, cfg)
    after = np.random.get_state()  # noqa: NPY002
    assert np.array_equal(state[1], after[1])  # cma's use of the global RNG is undone
    g = sorted({h["generation"] for h in res.history})
    curve = np.array(
        [[h["train_paper_deg"] for h in res.history if h["generation"] == k] for k in g]
    )
    assert curve.shape == (61, 2)
    # first vs last ten generations: the evolution lowers the mean deviation of both UAVs
    assert np.all(curve[-10:].mean(0) < curve[:10].mean(0) - 3.0)


def test_checkpoints_and_exact_adam_resume(ds, tmp_path):
    spec = PolicySpec.from_context(2, CTX, hidden=(16,))
    cfg = TrainConfig(generations=4, batch_size=128, checkpoints=(0, 2, 4))
    full = train(ds, spec, cfg, checkpoint_stem=tmp_path / "a.onnx")
    assert [p.split("/")[-1] for p in full.checkpoints] == [
        "a.gen0.onnx",
        "a.gen2.onnx",
        "a.gen4.onnx",
    ]
    _, _, meta = load_weights(tmp_path / "a.gen2.onnx")
    assert meta["training"]["generation"] == 2 and meta["data_hash"] == ds.data_hash()
    resumed = train(
        ds, spec, cfg.__class__(generations=4, batch_size=128), resume=tmp_path / "a.gen2.onnx"
    )
    assert resumed.generation == 4
    for a, b in zip(resumed.weights.weights, full.weights.weights, strict=True):
        # the checkpoint stores float32 weights; Adam moments are restored from the npz
        np.testing.assert_allclose(a, b, atol=1e-5)
    assert [h["generation"] for h in resumed.history][::2] == [0, 1, 2, 3, 4]


def test_resume_refuses_other_data_or_optimizer(ds, tmp_path):
    spec = PolicySpec.from_context(2, CTX, hidden=(4,))
    train(ds, spec, TrainConfig(generations=1, checkpoints=(1,)), checkpoint_stem=tmp_path / "b")
    ckpt = tmp_path / "b.gen1.onnx"
    with pytest.raises(ValueError, match="other data"):
        train(ds.subset(np.arange(100)), spec, TrainConfig(generations=2), resume=ckpt)
    with pytest.raises(ValueError, match="trained with 'adam'"):
        train(ds, spec, TrainConfig(optimizer="cmaes", generations=2), resume=ckpt)


def test_cmaes_resume_continues_the_generation_count(ds, tmp_path):
    spec = PolicySpec.from_context(2, CTX, mode="paper")
    cfg = TrainConfig(optimizer="cmaes", generations=3, checkpoints=(3,), popsize=8)
    train(ds, spec, cfg, checkpoint_stem=tmp_path / "c")
    res = train(
        ds,
        spec,
        TrainConfig(optimizer="cmaes", generations=5, popsize=8),
        resume=tmp_path / "c.gen3.onnx",
    )
    gens = sorted({h["generation"] for h in res.history})
    assert gens == [0, 1, 2, 3, 4, 5] and "test_paper_deg" in res.history[-1]


def test_baselines_are_the_keep_and_toward_emitter_rules(ds):
    spec = PolicySpec.from_context(2, CTX)
    b = baselines(spec, ds)
    turn = np.rad2deg(np.abs(np.angle(np.exp(1j * (ds.labels - ds.headings)))))
    np.testing.assert_allclose(b["keep_heading"], turn.mean(0))
    # CRTO mostly turns toward the emitter at the limit: that baseline is much closer
    assert np.all(np.array(b["toward_emitter"]) < 0.6 * np.array(b["keep_heading"]))


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"optimizer": "sgd"}, "optimizer"),
        ({"generations": -1}, "generations"),
        ({"batch_size": 0}, "batch_size"),
        ({"popsize": 1}, "popsize"),
    ],
)
def test_config_validation(kw, match):
    with pytest.raises(ValueError, match=match):
        TrainConfig(**kw)
