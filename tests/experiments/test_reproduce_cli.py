"""``aoaswarm reproduce``: options, errors, a changed parameter changes the report, Ctrl-C."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from _reproduce_cli import cli

from aoaswarm import RangeDependentNoise
from aoaswarm.cli.main import main
from aoaswarm.core.fisher import trace_crlb
from aoaswarm.experiments.figures_common import first_step, fmt
from aoaswarm.experiments.reproduce import FIGURES, PROFILES, Settings, settings_for
from aoaswarm.sim import preset


def test_list_names_every_task(capsys):
    assert main(["reproduce", "--list"]) == 0
    out = capsys.readouterr().out
    assert [line.split()[0] for line in out.splitlines()] == list(FIGURES)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--tiny"], "--out"),
        (["--tiny", "--out", "x", "--only", "fig99"], "--only: unknown task 'fig99'"),
        (["--tiny", "--out", "x", "--set", "noise.snr0=-1"], "noise.snr0"),
        (["--tiny", "--out", "x", "--set", "nonsense"], "--set: expected KEY=VALUE"),
        (["--tiny", "--out", "x", "--runs", "0"], "--runs: must be >= 1"),
        (["--tiny", "--out", "x", "--generations", "a,b"], "--generations"),
        (["--tiny", "--out", "x", "--workers", "2", "--scheduler", "tcp://h:1"], "exclusive"),
    ],
)
def test_bad_options_exit_2_with_one_line(args, message, capsys):
    assert main(["reproduce", *args]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1


def test_quick_and_tiny_are_exclusive(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["reproduce", "--quick", "--tiny", "--out", "x"])
    assert exc.value.code == 2


def test_profiles_scale_down_from_the_paper():
    full, quick = settings_for("full"), settings_for("quick")
    assert full.runs == 1000 and full.checkpoints == (0, 100, 1000, 10000)
    assert quick.runs < full.runs and quick.dataset_samples < full.dataset_samples
    assert quick.checkpoints == (0, 100, 1000)
    assert set(PROFILES) == {"full", "quick", "tiny"}
    assert settings_for("quick", runs=7).runs == 7
    with pytest.raises(ValueError, match="`runs`"):
        Settings(runs=0)
    with pytest.raises(ValueError, match="`only`: unknown task"):
        settings_for("tiny", only=("nope",))


def test_number_helpers():
    assert fmt(1000.0) == "1000" and fmt(0.5) == "0.5" and fmt(2.64e-3) == "2.64e-03"
    assert fmt(None) == "n/a" and fmt(float("nan")) == "n/a" and fmt(float("inf")) == "inf"
    assert first_step([False, True, False, True, True]) == 4
    assert first_step([True, True]) == 1 and first_step([True, False]) is None


def _claims(manifest, key):
    return next(r for r in manifest["records"] if r["key"] == key)["claims"]


@pytest.mark.slow
def test_a_changed_parameter_changes_the_report(tmp_path):
    """The same tasks with noise.snr0 = 10 (ours, the default) and 40: the report follows."""
    runs = {}
    for name, extra in (("base", []), ("snr40", ["--set", "noise.snr0=40"])):
        out = tmp_path / name
        proc = cli(
            "reproduce", "--tiny", "--only", "crlb_map,objective", "--out", out, "--quiet", *extra
        )
        assert proc.returncode == 0, proc.stderr
        runs[name] = (
            json.loads((out / "manifest.json").read_text()),
            (out / "report.html").read_text(),
        )
    (m0, page0), (m1, page1) = runs["base"], runs["snr40"]
    p0 = {p["field"]: p for p in m0["parameters"]}
    p1 = {p["field"]: p for p in m1["parameters"]}
    assert p0["noise.snr0"]["value"] == "10.0" and p0["noise.snr0"]["source"] == "ours"
    assert p1["noise.snr0"]["value"] == "40.0" and p1["noise.snr0"]["source"] == "changed by --set"
    assert "40.0" in page1 and "changed by --set" in page1 and "changed by --set" not in page0
    # the one-step CRLB at the start is that of the noise model the run was given
    b0, b1 = (_claims(m, "crlb_map")[0]["value"] for m in (m0, m1))
    start = preset("paper-3uav").swarm.positions
    for b, snr in ((b0, 10.0), (b1, 40.0)):
        want = np.sqrt(trace_crlb(start, np.zeros(2), RangeDependentNoise(snr0=snr), samples=50))
        assert b == pytest.approx(want, rel=1e-9)
    assert b1 < 0.95 * b0
    for m, page in ((m0, page0), (m1, page1)):
        for c in _claims(m, "crlb_map") + _claims(m, "objective"):
            assert c["ours"] in page
    assert _claims(m0, "objective")[0]["ours"] != _claims(m1, "objective")[0]["ours"]


@pytest.mark.slow
def test_ctrl_c_keeps_the_finished_figures(tmp_path):
    out = tmp_path / "int"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "aoaswarm.cli.main",
            "reproduce",
            "--tiny",
            "--out",
            str(out),
            "--only",
            "fig3,efficiency,crlb_map,solvers",
        ],
        stderr=subprocess.PIPE,
        stdout=subprocess.DEVNULL,
        text=True,
    )
    end = time.monotonic() + 120
    seen = ""
    while time.monotonic() < end:
        line = proc.stderr.readline()
        seen += line
        if "fig3 done" in line or not line:
            break
    assert "fig3 done" in seen, seen
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, seen + err
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["interrupted"] is True
    done = [t["key"] for t in manifest["tasks"] if t["status"] == "done"]
    assert done[0] == "fig3" and "solvers" not in done
    assert (out / "fig3.png").is_file() and (out / "fig3.nc").is_file()
    page = (out / "report.html").read_text()
    assert "interrupted" in page and "id='fig3'" in page


def test_report_shows_failed_and_pending_tasks(tmp_path):
    from aoaswarm.experiments.report import render

    manifest = {
        "settings": settings_for("tiny").to_json(),
        "started": "now",
        "seconds": 12.5,
        "interrupted": True,
        "complete": False,
        "pending": ["fig14"],
        "tasks": [{"key": "fig13", "status": "failed", "error": "boom <b>", "traceback": "tb"}],
        "records": [],
        "parameters": [],
        "errata": {},
        "versions": {"numpy": "x"},
        "machine": {"cpu": "cpu", "cores": 2},
    }
    page = render(manifest, tmp_path)
    assert "fig13 failed:</b> boom &lt;b&gt;" in page
    assert "Not done: fig14" in page and "12.5 s" in page


@pytest.mark.slow
def test_fig10_without_torch_keeps_the_paper_mode(tmp_path, monkeypatch):
    """``make demo`` installs no [train] extra: the Adam row is skipped, the rest is drawn."""
    import aoaswarm.experiments.figures_learning as fl
    from aoaswarm.experiments.reproduce import reproduce

    monkeypatch.setattr(fl, "torch_available", lambda: False)
    m = reproduce(settings_for("tiny", optimizer="adam", only=("fig10",)), tmp_path, progress=False)
    assert [t["status"] for t in m["tasks"]] == ["done"]
    rec = m["records"][0]
    assert all(c["what"].startswith("paper mode") for c in rec["claims"])
    assert any("needs torch" in n for n in rec["notes"])


def test_localization_paper_by_default_and_preset_on_request(tmp_path):
    """Closed-loop figures use the paper's ML on mean bearings unless asked for the preset's."""
    from aoaswarm.experiments.figures_base import PAPER_LOCALIZATION, Run

    paper = Run(settings_for("tiny"), tmp_path / "a", progress=False).scenario("paper-2uav")
    assert (paper.estimator.kind, paper.estimator.scatter) == ("ml", False)
    assert PAPER_LOCALIZATION == {"estimator.kind": "ml", "estimator.scatter": False}
    own = Run(settings_for("tiny", localization="preset"), tmp_path / "b", progress=False)
    sc = own.scenario("paper-2uav")
    assert (sc.estimator.kind, sc.estimator.scatter) == (
        preset("paper-2uav").estimator.kind,
        preset("paper-2uav").estimator.scatter,
    )
    with pytest.raises(ValueError, match="localization"):
        settings_for("tiny", localization="ekf")
    out = tmp_path / "c"
    proc = cli("reproduce", "--tiny", "--only", "objective", "--out", out, "--quiet")
    assert proc.returncode == 0, proc.stderr
    rows = {p["field"]: p for p in json.loads((out / "manifest.json").read_text())["parameters"]}
    assert rows["estimator.kind"]["value"] == "ml"
    assert rows["estimator.kind"]["source"].startswith("paper's localization")
