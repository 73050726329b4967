"""CLI: crlb, geometry, map, demo (DESIGN section 10)."""

import json
import subprocess
import sys

import numpy as np
import pytest

from aoaswarm.cli.main import main
from aoaswarm.core import fisher, geometry
from aoaswarm.core.noise import RangeDependentNoise

UAVS = ["-9600,-5000", "-10000,-5000", "-10000,-5400"]


def run_json(capsys, argv):
    assert main(argv) == 0
    out, _ = capsys.readouterr()
    assert out.count("\n") == 1, out  # exactly one JSON object, nothing else
    return json.loads(out)


def test_crlb_json_matches_the_library(capsys):
    got = run_json(
        capsys, ["crlb", "--sensors", *UAVS, "--emitter", "0,0", "--samples", "50", "--json"]
    )
    assert set(got) == {"fim", "crlb", "trace", "det_fim", "singular", "why"}
    assert got["singular"] is False and got["why"] is None
    s = np.array([[-9600, -5000], [-10000, -5000], [-10000, -5400]], float)
    noise = RangeDependentNoise()
    np.testing.assert_allclose(got["fim"], fisher.fim(s, [0, 0], noise, samples=50), rtol=1e-15)
    np.testing.assert_allclose(got["crlb"], fisher.crlb(s, [0, 0], noise, samples=50), rtol=1e-12)
    assert got["trace"] == pytest.approx(fisher.trace_crlb(s, [0, 0], noise, samples=50), 1e-12)
    assert got["det_fim"] == pytest.approx(fisher.det_fim(s, [0, 0], noise, samples=50), 1e-12)


def test_crlb_options_change_the_result(capsys):
    base = run_json(capsys, ["crlb", "--sensors", *UAVS, "--emitter", "0,0", "--json"])
    nv = run_json(
        capsys, ["crlb", "--sensors", *UAVS, "--emitter", "0,0", "--json", "--no-variance-term"]
    )
    hi = run_json(
        capsys,
        [
            "crlb",
            "--sensors",
            *UAVS,
            "--emitter",
            "0,0",
            "--json",
            "--snr0",
            "100",
            "--a",
            "0.01",
            "--r0",
            "500",
        ],
    )
    assert nv["trace"] > base["trace"]
    s = np.array([[-9600, -5000], [-10000, -5000], [-10000, -5400]], float)
    want = fisher.trace_crlb(s, [0, 0], RangeDependentNoise(a=0.01, snr0=100.0, r0=500.0))
    assert hi["trace"] == pytest.approx(want, rel=1e-12)


def test_crlb_singular_geometry_gives_null_trace(capsys):
    got = run_json(
        capsys,
        [
            "crlb",
            "--sensors",
            "1000,0",
            "2000,0",
            "--emitter",
            "0,0",
            "--no-variance-term",
            "--json",
        ],
    )
    assert got["trace"] is None and got["det_fim"] == 0.0


def test_crlb_human_output(capsys):
    assert main(["crlb", "--sensors", *UAVS, "--emitter", "0,0", "--samples", "50"]) == 0
    out = capsys.readouterr().out
    assert "tr CRLB = 513347 m^2" in out and "RMSE bound 716.48" in out


def test_geometry_json(capsys):
    got = run_json(capsys, ["geometry", "--ranges", "5000,5200,5400", "--json"])
    assert set(got) == {"angles_deg", "det_fim", "tight", "case"}
    res = geometry.optimal_angles([5000, 5200, 5400], RangeDependentNoise())
    np.testing.assert_allclose(got["angles_deg"], res.angles_deg, rtol=1e-15)
    assert got["det_fim"] == res.det and got["tight"] is True and got["case"] == "triangle"
    got = run_json(capsys, ["geometry", "--ranges", "2000,9000", "--json"])
    assert got["tight"] is False and got["case"] == "pair"
    assert abs(got["angles_deg"][1]) == pytest.approx(90.0)
    nv = run_json(capsys, ["geometry", "--ranges", "2000,9000", "--json", "--no-variance-term"])
    assert nv["det_fim"] < got["det_fim"]


def test_geometry_human_output(capsys):
    assert main(["geometry", "--ranges", "3000,3000,3000,3000"]) == 0
    out = capsys.readouterr().out
    assert "tight frame (Z = 0): yes" in out and "case: tight_frame" in out


def test_map_writes_an_image_and_reports(capsys, tmp_path):
    target = tmp_path / "sub" / "map.png"
    got = run_json(
        capsys,
        [
            "map",
            "--sensors",
            *UAVS,
            "--out",
            str(target),
            "--resolution",
            "30",
            "--extent",
            "-12000,2000,-7000,3000",
            "--samples",
            "50",
            "--emitter",
            "0,0",
            "--json",
        ],
    )
    assert target.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert got["extent"] == [-12000.0, 2000.0, -7000.0, 3000.0]
    assert got["bound_min"] < got["bound_max"]
    assert (
        main(["map", "--sensors", *UAVS, "--out", str(tmp_path / "m.svg"), "--resolution", "10"])
        == 0
    )
    assert "wrote" in capsys.readouterr().out
    assert (tmp_path / "m.svg").read_text().lstrip().startswith("<?xml")


BAD = [
    (["crlb", "--sensors", "1,2,3", "--emitter", "0,0"], "--sensors"),
    (["crlb", "--sensors", "1,x", "--emitter", "0,0"], "--sensors"),
    (["crlb", "--sensors", "1,2", "--emitter", "1,2"], "--emitter"),
    (["crlb", "--sensors", "1,2", "--emitter", "nan,0"], "--emitter"),
    (["crlb", "--sensors", "1,2", "--emitter", "0,0", "--samples", "0"], "--samples"),
    (["crlb", "--sensors", "1,2", "--emitter", "0,0", "--samples", "2.5"], "--samples"),
    (["crlb", "--sensors", "1,2", "--emitter", "0,0", "--a", "-1"], "--a"),
    (["crlb", "--sensors", "1,2", "--emitter", "0,0", "--snr0", "inf"], "--snr0"),
    (["crlb", "--sensors", "1,2", "--emitter", "0,0", "--r0", "zero"], "--r0"),
    (["crlb", "--emitter", "0,0"], "--sensors"),
    (["geometry", "--ranges", "1000,-5"], "--ranges"),
    (["geometry", "--ranges", "1000,,5"], "--ranges"),
    (["geometry"], "--ranges"),
    (["map", "--sensors", "1,2", "--out", "x.bmpx"], "--out"),
    (["map", "--sensors", "1,2", "--out", "x.png", "--extent", "0,1,2"], "--extent"),
    (["map", "--sensors", "1,2", "--out", "x.png", "--extent", "1,0,0,1"], "--extent"),
    (["map", "--sensors", "1,2", "--out", "x.png", "--resolution", "1"], "--resolution"),
    (["map", "--sensors", "1,2", "--out", "x.png", "--emitter", "1"], "--emitter"),
]


def exit_code(argv):
    """Status of ``main(argv)``; argparse usage errors exit through SystemExit."""
    try:
        return main(argv)
    except SystemExit as exc:
        return exc.code


@pytest.mark.parametrize(("argv", "option"), BAD)
def test_bad_input_exits_2_with_one_line_naming_the_option(capsys, argv, option):
    assert exit_code(argv) == 2
    out, err = capsys.readouterr()
    assert out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and option in lines[0] and "Traceback" not in err


def test_bad_input_via_subprocess_no_traceback(tmp_path):
    for argv, option in [
        (["crlb", "--sensors", "0,0", "--emitter", "0,0"], "--emitter"),
        (["geometry", "--ranges", "abc"], "--ranges"),
        (
            ["map", "--sensors", "1,2", "--out", str(tmp_path / "x.png"), "--resolution", "-3"],
            "--resolution",
        ),
    ]:
        p = subprocess.run(
            [sys.executable, "-m", "aoaswarm.cli.main", *argv],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert p.returncode == 2, p.stderr
        assert p.stdout == ""
        assert len(p.stderr.strip().splitlines()) == 1 and option in p.stderr
        assert "Traceback" not in p.stderr


def test_help_on_each_command(capsys):
    for cmd in ("crlb", "geometry", "map", "demo"):
        with pytest.raises(SystemExit) as exc:
            main([cmd, "--help"])
        assert exc.value.code == 0
        assert "usage: aoaswarm " + cmd in capsys.readouterr().out


def test_demo_writes_figures_and_prints_the_paper_start_crlb(tmp_path, capsys):
    assert main(["demo", "--out", str(tmp_path / "out"), "--no-sim"]) == 0
    out = capsys.readouterr().out
    assert "RMSE bound sqrt(tr CRLB) = 716.48 m" in out
    for name in ("fig2_det_m2.png", "fig3_det_m3.png", "crlb_map.png"):
        assert (tmp_path / "out" / name).read_bytes()[:4] == b"\x89PNG"
