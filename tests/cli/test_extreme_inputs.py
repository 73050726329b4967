"""Extreme but valid-looking inputs (issue 17 items 3 and 6): one line naming the field.

The corpus (``test_bad_input_corpus.py``) generates values that are invalid by type or sign;
these are well-formed numbers a user may type that are physically out of range (a microscopic
noise, a sub-millimetre range, results that cannot fit in memory), and tiny steps that must
run without NaN.
"""

import io
import json
import math
from contextlib import redirect_stderr, redirect_stdout

import pytest

from aoaswarm.cli.main import main
from aoaswarm.core.noise import ConstantNoise, RangeDependentNoise
from aoaswarm.errors import InputError

CRLB = ["crlb", "--sensors", "0,0", "1000,0", "--emitter", "500,5000"]
SIM = ["simulate", "--preset", "paper-3uav", "--quiet", "--no-plots"]


def _run(argv):
    out, err = io.StringIO(), io.StringIO()
    with redirect_stdout(out), redirect_stderr(err):
        try:
            code = main(argv)
        except SystemExit as exc:
            code = exc.code
    return code, out.getvalue(), err.getvalue()


@pytest.mark.parametrize(
    ("argv", "name"),
    [
        ([*CRLB, "--a", "1e-300"], "`a`"),
        ([*CRLB, "--a", "1e-12", "--snr0", "1e12"], "`a`"),
        ([*CRLB, "--r0", "1e-300"], "`r0`"),
        (["geometry", "--ranges", "1e-300,1000"], "--ranges"),
        ([*SIM, "--set", "noise.a=1e-300"], "noise.a"),
        ([*SIM, "--set", "noise.model=constant", "--set", "noise.sigma=100"], "noise.sigma"),
        ([*SIM, "--set", "noise.r0=1e-300"], "noise.r0"),
        ([*SIM, "--set", "steps=10000000"], "steps"),
        ([*SIM, "--runs", "3000000", "--steps", "200"], "runs"),
    ],
)
def test_out_of_range_numbers_are_one_line_naming_the_field(argv, name, tmp_path):
    code, out, err = _run([*argv, "--out", str(tmp_path)] if argv[0] == "simulate" else argv)
    assert "Traceback" not in err and code == 2, (code, err)
    assert err.count("\n") == 1 and name in err, err
    assert "nan" not in out.lower()


@pytest.mark.parametrize("sets", [["swarm.dt=1e-9"], ["swarm.dt=1e-300"], ["noise.samples=1"]])
def test_tiny_steps_run_without_nan(sets, tmp_path):
    argv = [*SIM, "--runs", "2", "--steps", "3", "--json", "--out", str(tmp_path)]
    for s in sets:
        argv += ["--set", s]
    code, out, err = _run(argv)
    assert code == 0, err
    obj = json.loads(out)
    assert all(math.isfinite(v) for v in obj["rmse"]) and "nan" not in out.lower()


def test_noise_models_refuse_unphysical_standard_deviations():
    RangeDependentNoise(a=1e-17, snr0=10.0)  # 1e-9 rad: the edge is accepted
    with pytest.raises(InputError, match=r"`a` = 1e-19 .* 1e-10 rad"):
        RangeDependentNoise(a=1e-19, snr0=10.0)
    with pytest.raises(InputError, match="`r0`"):
        RangeDependentNoise(r0=1e10)
    ConstantNoise(sigma=math.pi)
    with pytest.raises(InputError, match="`sigma`"):
        ConstantNoise(sigma=4.0)


@pytest.mark.parametrize(
    ("field", "value", "unit"),
    [
        ("swarm.speed", "-1", "[m/s]"),
        ("swarm.u_max_deg", "200", "[deg]"),
        ("constraints.r_low", "-5", "[m]"),
        ("constraints.c_high", "-1", "[m]"),
    ],
)
def test_scenario_range_errors_carry_the_unit(field, value, unit, tmp_path):
    code, _, err = _run([*SIM, "--set", f"{field}={value}", "--out", str(tmp_path)])
    assert code == 2 and err.count("\n") == 1
    assert f"{field}: " in err and unit in err, err
