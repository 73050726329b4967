"""Singular / degenerate results say so (issue 17 item 2)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from aoaswarm.cli.main import main


def _json(capsys, argv):
    assert main(argv) == 0
    cap = capsys.readouterr()
    return json.loads(cap.out), cap.err


@pytest.mark.parametrize(
    ("sensors", "word"),
    [
        (["0,0"], "one sensor"),
        (["1000,0", "2000,0"], "collinear"),
        (["-5,0", "3000,0"], "collinear"),
    ],
)
def test_crlb_json_singular_says_why(capsys, sensors, word):
    argv = ["crlb", "--sensors", *sensors, "--emitter", "-1000,0", "--no-variance-term", "--json"]
    got, err = _json(capsys, argv)
    assert got["singular"] is True and word in got["why"]
    assert got["trace"] is None and err == ""


def test_crlb_regular_geometry_is_not_singular(capsys):
    got, _ = _json(capsys, ["crlb", "--sensors", "0,0", "1000,0", "--emitter", "0,5000", "--json"])
    assert got["singular"] is False and got["why"] is None and got["trace"] > 0


def test_crlb_text_output_says_singular_on_stderr(capsys):
    assert main(["crlb", "--sensors", "0,0", "--emitter", "-1000,0", "--no-variance-term"]) == 0
    cap = capsys.readouterr()
    assert "singular" in cap.err and "one sensor" in cap.err and cap.err.count("\n") == 1
    assert "tr CRLB" in cap.out


def test_locate_collinear_geometry_is_degenerate(capsys):
    # sensors at (0,0) and (1000,0), emitter at (5000,0): both bearings 0
    argv = ["locate", "--sensors", "0,0", "1000,0", "--bearings", "0,0", "--method", "ple"]
    got, _ = _json(capsys, [*argv, "--json"])
    assert got["degenerate"] is True and "parallel" in got["why"]
    assert main(argv) == 0
    assert "degenerate geometry" in capsys.readouterr().err


def test_locate_regular_geometry(capsys):
    b = f"{np.arctan2(5000, 0)},{np.arctan2(5000, -1000)}"
    got, err = _json(
        capsys,
        ["locate", "--sensors", "0,0", "1000,0", "--bearings", b, "--method", "ml", "--json"],
    )
    assert got["degenerate"] is False and got["why"] is None and err == ""
    np.testing.assert_allclose(got["x"], [0.0, 5000.0], atol=1e-3)
