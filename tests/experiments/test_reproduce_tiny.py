"""``aoaswarm reproduce --tiny`` end to end: every figure, the table, the report, in a browser."""

from __future__ import annotations

import html
import io
import re

import numpy as np
import pytest
from _browser import open_page

from aoaswarm.experiments.figures_common import fmt

#: every panel of the paper that the issue asks for, and our extras
PAPER_PANELS = (
    ["fig2", "fig3", "table1", "fig10"]
    + [f"fig11{c}" for c in "abcd"]
    + [f"fig12{c}" for c in "abcd"]
    + [f"fig13{c}" for c in "abcd"]
    + ["fig14a", "fig14b"]
)
EXTRAS = ["crlb_map", "efficiency", "solvers", "objective"]
#: the report's sections beyond the figures (issue 14)
SECTIONS = ("summary", "findings", "figures", "safety", "generality", "extras", "errata")


def _png(path):
    from PIL import Image

    with Image.open(path) as im:
        im.load()
        return np.asarray(im.convert("L"))


def test_every_figure_table_and_report_written(tiny_run):
    out, manifest, summary, _ = tiny_run
    assert all(t["status"] == "done" for t in manifest["tasks"]), manifest["tasks"]
    assert not manifest["interrupted"] and manifest["complete"] and manifest["pending"] == []
    by_key = {r["key"]: r for r in manifest["records"]}
    assert set(PAPER_PANELS + EXTRAS) <= set(by_key), sorted(set(PAPER_PANELS) - set(by_key))
    for key in PAPER_PANELS + EXTRAS:
        r = by_key[key]
        img = _png(out / r["image"])
        assert img.shape[0] > 100 and img.shape[1] > 100, key
        assert img.std() > 5, f"{key}: the PNG is blank"
        data = out / r["data"]
        assert data.suffix in (".csv", ".json", ".nc") and data.stat().st_size > 100, key
        assert r["claims"], f"{key} compares nothing with the paper"
    assert (out / "report.html").is_file()
    assert summary["report"].endswith("report.html")
    assert summary["tasks"] == {t["key"]: "done" for t in manifest["tasks"]}


def test_data_files_hold_the_plotted_numbers(tiny_run):
    import csv

    out, manifest, _, _ = tiny_run
    by_key = {r["key"]: r for r in manifest["records"]}
    with open(out / by_key["fig12b"]["data"]) as fh:
        rows = [r for r in csv.DictReader(line for line in fh if not line.startswith("#"))]
    steps = int(manifest["settings"]["steps"])
    assert len(rows) == steps
    phi = np.array([float(r["phi12_deg"]) for r in rows])
    assert np.all((phi >= 0) & (phi <= 180))
    # the claim's final angle is the last row of the data file
    assert f"final {fmt(phi[-1])} deg" in by_key["fig12b"]["claims"][0]["ours"]


def test_every_claim_has_a_criterion_a_verdict_and_a_rerun_command(tiny_run):
    from aoaswarm.experiments.report import rerun_command, verdict_counts
    from aoaswarm.experiments.reproduce import FIGURES
    from aoaswarm.experiments.verdicts import ALL_VERDICTS, INFO

    out, manifest, _, _ = tiny_run
    page = (out / "report.html").read_text()
    for r in manifest["records"]:
        assert r["task"] in FIGURES, r["key"]
        assert html.escape(rerun_command(r["task"], "tiny"), quote=True) in page
        assert r["data"] and (out / r["data"]).is_file(), r["key"]
        for c in r["claims"]:
            assert c["verdict"] in ALL_VERDICTS
            assert c["criterion"] and html.escape(c["criterion"], quote=True) in page
            if c["verdict"] != INFO:
                assert not c["criterion"].startswith("none"), (r["key"], c["what"])
    # the summary line counts the verdicts as they are
    counts = verdict_counts(manifest["records"])
    p = counts["paper"]
    assert (
        f"Paper claims: {p['agrees']} agree, {p['partly']} partly, {p['disagrees']} disagree, "
        f"{p['not comparable']} not comparable." in page
    )
    n = sum(len(r["claims"]) for r in manifest["records"])
    assert sum(p.values()) + sum(counts["own"].values()) + counts["info"] == n
    # the report has its Findings, Safety and Generality sections, each with content
    for sec in ("findings", "safety", "generality"):
        assert f"<h2 id='{sec}'>" in page
    assert "finding-paper_training" in page and "finding-end_geometry" in page
    by_key = {r["key"]: r for r in manifest["records"]}
    assert by_key["safety"]["group"] == "safety" and len(by_key["safety"]["claims"]) >= 10
    assert by_key["generality"]["claims"]


def test_rerun_command_reproduces_one_figure(tiny_run, tmp_path):
    """The command printed beside a claim reruns that figure alone, with the same numbers."""
    import json
    import shlex

    from _reproduce_cli import cli

    from aoaswarm.experiments.report import rerun_command

    _, manifest, _, _ = tiny_run
    cmd = shlex.split(rerun_command("fig2", "tiny"))
    assert cmd[:2] == ["aoaswarm", "reproduce"]
    args = [tmp_path if a == "DIR" else a for a in cmd[1:]]
    proc = cli(*args, "--quiet")
    assert proc.returncode == 0, proc.stderr[-3000:]
    again = json.loads((tmp_path / "manifest.json").read_text())
    assert [r["key"] for r in again["records"]] == ["fig2"]
    first = next(r for r in manifest["records"] if r["key"] == "fig2")
    assert again["records"][0]["claims"] == first["claims"]


def test_progress_goes_to_stderr(tiny_run):
    _, manifest, _, stderr = tiny_run
    n = len(manifest["tasks"])
    assert f"[reproduce] (1/{n}) fig2" in stderr
    assert "[reproduce] report:" in stderr


def test_report_is_self_contained_and_shows_every_measured_value(tiny_run):
    out, manifest, _, _ = tiny_run
    page = (out / "report.html").read_text()
    srcs = re.findall(r"<img src=['\"]([^'\"]+)['\"]", page)
    images = [r for r in manifest["records"] if r.get("image")]
    assert len(srcs) == len(images)
    assert all(s.startswith("data:image/png;base64,") for s in srcs)
    assert not re.search(r"<(script|link|iframe)[^>]+(src|href)=['\"]https?:", page)
    for r in manifest["records"]:
        for c in r["claims"]:
            assert html.escape(c["ours"], quote=True) in page, (r["key"], c["ours"])
    # parameters read from the scenario objects, marked by origin
    assert "noise.snr0" in page and "noise.a" in page
    params = {p["field"]: p for p in manifest["parameters"]}
    assert params["noise.snr0"]["source"] == "ours"
    assert params["noise.a"]["source"] == "paper"
    assert params["wind.scale_length"]["source"] == "ours"
    assert params["noise.samples"]["source"] == "ours" and params["noise.samples"]["value"] == "50"
    assert params["constraints.c_high"]["source"] == "ours"
    # the Monte Carlo size of this run, marked as reduced from the paper's 1000
    assert params["runs"]["value"] == "4" and "preset: 1000" in params["runs"]["source"]
    # errata with their numerical checks, versions and run time
    assert "Errata" in page and manifest["errata"]["1"]["eq13_over_detJ"] == pytest.approx(4.0)
    assert f"{manifest['seconds']:.1f} s" in page
    assert manifest["versions"]["numpy"] in page


def test_report_opens_in_headless_chromium(tiny_run, chromium):
    from PIL import Image

    out, manifest, _, _ = tiny_run
    res = open_page(chromium, out / "report.html")
    assert res.errors == []
    assert set(SECTIONS) <= set(res.sections), res.sections
    # every claim row shows its criterion: the summary table and each figure's table
    n_claims = sum(len(r["claims"]) for r in manifest["records"])
    assert len(res.criteria) == 2 * n_claims
    assert all(len(c) > 10 for c in res.criteria), [c for c in res.criteria if len(c) <= 10]
    n_images = sum(1 for r in manifest["records"] if r.get("image"))
    assert len(res.images) == n_images
    assert all(i["complete"] and i["width"] > 0 and i["height"] > 0 for i in res.images)
    assert res.title == "aoaswarm reproduction report" and res.text_length > 1000
    shot = np.asarray(Image.open(io.BytesIO(res.screenshot)).convert("L"))
    assert shot.shape[0] >= 600 and shot.shape[1] >= 800
    # not blank: real contrast and many grey levels (text, tables, figures)
    assert shot.std() > 10 and np.unique(shot).size > 50


@pytest.mark.slow
def test_workers_give_the_serial_numbers(tiny_run, tmp_path):
    """``--workers 2`` (a local Dask cluster, chunks of runs) reproduces the serial run."""
    import json

    from _reproduce_cli import cli

    pytest.importorskip("distributed")
    _, serial, _, _ = tiny_run
    proc = cli(
        "reproduce", "--tiny", "--only", "objective", "--workers", "2", "--out", tmp_path, "--quiet"
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    par = json.loads((tmp_path / "manifest.json").read_text())

    def values(m):
        return [c["value"] for r in m["records"] if r["key"] == "objective" for c in r["claims"]]

    assert values(par) == values(serial)
