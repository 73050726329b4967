"""``aoaswarm dataset`` and ``aoaswarm train`` end to end (small)."""

import json

import pytest

from aoaswarm.cli.main import main
from aoaswarm.learning.dataset import HeadingDataset
from aoaswarm.planners.dcag.policy import DCAGPolicy


def _json(capsys):
    out = capsys.readouterr().out.strip().splitlines()
    assert len(out) == 1
    return json.loads(out[0])


def test_dataset_then_train_then_load(tmp_path, capsys):
    pytest.importorskip("torch")
    data = tmp_path / "d.parquet"
    args = ["dataset", "--uavs", "2", "--samples", "300", "--out", str(data), "--seed", "4"]
    assert main([*args, "--chunk-size", "128", "--json", "--quiet"]) == 0
    summary = _json(capsys)
    assert summary["configs"] == 300 and summary["rows"] == 600
    assert summary["spot_check"]["n"] > 0 and summary["spot_check"]["agreement"] >= 0.9
    ds = HeadingDataset.load(data)
    assert ds.data_hash() == summary["data_hash"]

    model = tmp_path / "m.onnx"
    targs = ["train", str(data), "--out", str(model), "--generations", "2"]
    assert main([*targs, "--checkpoints", "0,2", "--hidden", "16", "--json", "--quiet"]) == 0
    res = _json(capsys)
    assert res["generations"] == 2 and len(res["test_deg"]) == 2
    assert set(res["baselines_test_deg"]) == {"keep_heading", "toward_emitter"}
    assert (tmp_path / "m.history.csv").read_text().splitlines()[0].startswith("generation,uav")
    assert (tmp_path / "m.fig10.png").stat().st_size > 1000
    assert [p.rsplit("/", 1)[-1] for p in res["checkpoints"]] == ["m.gen0.onnx", "m.gen2.onnx"]
    pol = DCAGPolicy.load(model)
    assert pol.metadata["data_hash"] == ds.data_hash() and pol.spec.hidden == (16,)


@pytest.mark.parametrize(
    ("argv", "match"),
    [
        (["dataset", "--uavs", "1", "--samples", "5", "--out", "x.parquet"], "--uavs"),
        (["dataset", "--uavs", "2", "--samples", "0", "--out", "x.parquet"], "--samples"),
        (
            ["dataset", "--uavs", "2", "--samples", "5", "--out", "x", "--solver", "magic"],
            "--solver",
        ),
        (["train", "missing.parquet", "--out", "m.onnx"], "cannot read dataset"),
        (["train", "d.parquet", "--out", "m.onnx", "--optimizer", "sgd"], "--optimizer"),
        (["train", "d.parquet", "--out", "m.txt"], "--out"),
    ],
)
def test_bad_input_is_one_line_and_status_2(argv, match, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and match in err[0]


def test_dataset_labels_with_the_safe_crto_unless_told(tmp_path, capsys):
    from aoaswarm.planners.dcag.envelope import NO_LABEL_SAFETY, SAFE_LABELS

    got = {}
    for flag in ([], ["--unsafe-labels"]):
        data = tmp_path / f"d{len(flag)}.parquet"
        args = ["dataset", "--uavs", "2", "--samples", "40", "--out", str(data), "--seed", "4"]
        assert main([*args, *flag, "--spot-check", "0", "--quiet"]) == 0
        capsys.readouterr()
        got[bool(flag)] = HeadingDataset.load(data).metadata
    assert got[False]["label_safety"] == SAFE_LABELS and got[False]["config"]["safety"]
    assert got[True]["label_safety"] == NO_LABEL_SAFETY and not got[True]["config"]["safety"]
