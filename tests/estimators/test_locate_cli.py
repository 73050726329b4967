"""``aoaswarm locate``: JSON contract, methods, degrees, one-line errors with exit status 2."""

import json

import numpy as np
import pytest

import aoaswarm as aw
from aoaswarm.cli.main import main
from aoaswarm.estimators import bc_ple, ml, ple, wiv

SENSORS = np.array([[-4000.0, -3000.0], [3000.0, -4000.0], [500.0, 4500.0]])
EMITTER = np.array([600.0, -100.0])
NOISE = aw.RangeDependentNoise()


def _args(bearings, *extra):
    pts = [f"{x:g},{y:g}" for x, y in SENSORS]
    return [
        "locate",
        "--sensors",
        *pts,
        "--bearings",
        ",".join(repr(float(b)) for b in bearings),
        *extra,
    ]


def _run(argv, capsys):
    rc = main(argv)
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


@pytest.mark.parametrize("method", ["ple", "bc_ple", "wiv", "ml"])
def test_json_output_matches_library(method, capsys):
    z = aw.angles.bearing(SENSORS, EMITTER) + np.array([0.01, -0.02, 0.015])
    rc, out, err = _run(_args(z, "--method", method, "--samples", "50", "--json"), capsys)
    assert rc == 0 and err == ""
    obj = json.loads(out)
    assert set(obj) == {"x", "cov", "success", "method", "n_iter", "degenerate", "why"}
    assert obj["degenerate"] is False and obj["why"] is None
    assert obj["method"] == method and obj["success"] is True
    assert isinstance(obj["n_iter"], int)
    f = {"ple": ple, "bc_ple": bc_ple, "wiv": wiv, "ml": ml}[method]
    ref = f(SENSORS, z, noise=NOISE, samples=50)
    np.testing.assert_allclose(obj["x"], ref.x, rtol=1e-9)
    np.testing.assert_allclose(obj["cov"], ref.cov, rtol=1e-9)
    assert len(out.strip().splitlines()) == 1


def test_degrees_and_text_output(capsys):
    z = np.rad2deg(aw.angles.bearing(SENSORS, EMITTER))
    rc, out, _ = _run(_args(z, "--bearings-deg"), capsys)
    assert rc == 0
    assert out.startswith("method ml: x = (600.000, -100.000) m")


def test_degenerate_input_is_reported_not_an_error(capsys):
    rc, out, _ = _run(["locate", "--sensors", "0,0", "--bearings", "1", "--json"], capsys)
    assert rc == 0
    obj = json.loads(out)
    assert obj["success"] is False and obj["cov"] == [[None, None], [None, None]]


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["locate", "--sensors", "0,0", "1000,0", "--bearings", "1,2,3"], "--bearings"),
        (["locate", "--sensors", "0,0", "1000,0", "--bearings", "1,x"], "--bearings"),
        (["locate", "--sensors", "0,0", "1000,0", "--bearings", "1,nan"], "--bearings"),
        (["locate", "--sensors", "0;0", "--bearings", "1"], "--sensors"),
        (["locate", "--sensors", "0,0", "1,0", "--bearings", "1,2", "--samples", "0"], "--samples"),
        (["locate", "--sensors", "0,0", "1,0", "--bearings", "1,2", "--method", "ls"], "--method"),
        (["locate", "--sensors", "0,0", "1,0", "--bearings", "1,2", "--snr0", "-3"], "--snr0"),
        (["locate", "--bearings", "1,2"], "--sensors"),
    ],
)
def test_bad_input_exits_2_with_one_line(argv, needle, capsys):
    try:  # argparse errors exit from the parser, library errors return from main
        rc = main(argv)
    except SystemExit as exc:
        rc = exc.code
    cap = capsys.readouterr()
    assert rc == 2
    assert cap.out == ""
    assert len(cap.err.strip().splitlines()) == 1 and needle in cap.err


def test_negative_coordinates_are_values(capsys):
    rc, out, _ = _run(
        [
            "locate",
            "--sensors",
            "-4000,-3000",
            "3000,-4000",
            "500,4500",
            "--bearings",
            "-0.3,2.4,-1.5",
            "--json",
        ],
        capsys,
    )
    assert rc == 0 and json.loads(out)["method"] == "ml"
