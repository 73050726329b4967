"""DCAG envelope (DESIGN section 13): every field the labels depend on is checked, and
``model=auto`` trains a policy for the scenario once and reuses it from the cache."""

import json

import pytest

from aoaswarm.cli.main import main
from aoaswarm.learning.dataset import default_context
from aoaswarm.planners.dcag import DCAGPlanner, auto
from aoaswarm.planners.dcag.envelope import Envelope, differences

SIM = ["simulate", "--preset", "paper-2uav", "--planner", "dcag", "--runs", "2", "--steps", "3"]
SIM += ["--no-plots", "--quiet"]

#: envelope field -> the command-line change of the scenario or planner that changes it alone
CHANGES = {
    "u_max": ["--set", "swarm.u_max_deg=20"],
    "n_headings": ["--set", "swarm.n_headings=21"],
    "step": ["--set", "swarm.speed=120"],
    "r_low": ["--set", "constraints.r_low=900"],
    "r_high": ["--set", "constraints.r_high=19000"],
    "c_low": ["--set", "constraints.c_low=150"],
    "c_high": ["--set", "constraints.c_high=15000"],
    "noise": ["--set", "noise.model=constant"],
    "a": ["--set", "noise.a=0.02"],
    "snr0": ["--set", "noise.snr0=3"],
    "r0": ["--set", "noise.r0=800"],
    "samples": ["--set", "noise.samples=40"],
    "variance_term": ["--planner-option", "variance_term=false"],
    "criterion": ["--planner-option", "criterion=det"],
    "objective": ["--planner-option", "objective=accumulated"],
    "safety": ["--planner-option", "label_safety=k3"],
}


def test_every_envelope_field_has_a_change():
    fields = set(Envelope.__dataclass_fields__) - {"n_uavs", "sigma"}  # sigma: via `noise`
    assert fields == set(CHANGES)


@pytest.mark.parametrize("field", sorted(CHANGES))
def test_a_field_changed_alone_is_refused_naming_it(field, tmp_path, capsys):
    rc = main([*SIM, "--out", str(tmp_path), *CHANGES[field]])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1
    assert f" {field}: model " in err[0] and "does not match the scenario" in err[0]
    named = [p.split(":")[0].strip() for p in err[0].split("scenario:", 1)[1].split(";")]
    if field == "noise":  # the constant model has sigma instead of a, SNR0, r0
        assert set(named) == {"noise", "a", "snr0", "r0", "sigma"}
    else:
        assert named == [field]


def test_swarm_size_is_part_of_a_fixed_size_envelope(tmp_path, capsys):
    from aoaswarm.planners.dcag.policy import bundled_model_path

    m2 = str(bundled_model_path(2))
    args = ["simulate", "--preset", "paper-3uav", "--planner", "dcag", "--runs", "1"]
    args += ["--steps", "2", "--no-plots", "--quiet", "--out", str(tmp_path)]
    rc = main([*args, "--planner-option", f"model={m2}"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "n_uavs: model 2, scenario 3" in err[0]


def test_the_default_scenario_flies_the_bundled_model(tmp_path):
    assert main([*SIM, "--out", str(tmp_path)]) == 0


def test_differences_lists_each_field_and_skips_the_size_of_a_size_free_model():
    ctx = default_context()
    a = Envelope.from_context(2, ctx)
    b = Envelope.from_context(3, ctx, criterion="det")
    assert differences(a, b) == [
        "n_uavs: model 2, scenario 3",
        "criterion: model trace, scenario det",
    ]
    assert differences(a.size_independent(), b) == ["criterion: model trace, scenario det"]
    assert a.key() != b.key() and a.key() == Envelope.from_dict(a.to_dict()).key()


def test_cache_folder_follows_the_override_then_xdg(monkeypatch, tmp_path):
    monkeypatch.delenv(auto.CACHE_ENV, raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert auto.cache_dir() == tmp_path / "xdg" / "aoaswarm" / "dcag"
    monkeypatch.setenv(auto.CACHE_ENV, str(tmp_path / "env"))
    assert auto.cache_dir() == tmp_path / "env"
    assert auto.cache_dir(tmp_path / "opt") == tmp_path / "opt"


def test_model_auto_trains_once_then_reuses_the_cache(tmp_path, capsys, monkeypatch):
    pytest.importorskip("torch")
    monkeypatch.setenv(auto.CACHE_ENV, str(tmp_path / "cache"))
    args = [*SIM[:-1], "--json", "--set", "noise.snr0=3", "--planner-option", "model=auto"]
    args += ["--planner-option", "auto_samples=64", "--planner-option", "auto_epochs=1"]
    assert main([*args, "--out", str(tmp_path / "a")]) == 0
    cap = capsys.readouterr()
    first = json.loads(cap.out)
    assert "DCAG model=auto: no model for this envelope yet; training one for M = 2" in cap.err
    assert "labelling" in cap.err  # the estimate's line names its parts
    (model,) = (tmp_path / "cache").glob("*.onnx")
    assert model.with_suffix(".json").is_file()

    def no_training(*a, **k):
        raise AssertionError("the second run must not train")

    monkeypatch.setattr(auto, "_trainer", lambda: no_training)
    assert main([*args, "--out", str(tmp_path / "b")]) == 0
    cap = capsys.readouterr()
    assert "training" not in cap.err
    assert json.loads(cap.out)["rmse"] == first["rmse"]

    pl = DCAGPlanner("auto", cache_dir=tmp_path / "cache", auto_samples=64, auto_epochs=1)
    ctx = default_context()
    pl.reset(batch=1, n_uavs=2, context=ctx)  # the paper's envelope: the bundled model fits
    assert pl.origin == "bundled"
