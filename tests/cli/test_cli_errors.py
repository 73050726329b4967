"""Error mapping of the command line: input errors exit 2 with one line, bugs exit 1 with a
traceback (issue 17 item 1)."""

from __future__ import annotations

import pytest

import aoaswarm
from aoaswarm.cli.main import BUG_LINE, main
from aoaswarm.errors import InputError

CRLB = ["crlb", "--sensors", "-9600,-5000", "-10000,-5400", "--emitter", "0,0"]


def test_input_error_is_a_value_error_exported_at_top_level():
    assert aoaswarm.InputError is InputError
    assert issubclass(InputError, ValueError)


def test_bad_input_exits_2_with_one_line_naming_the_option(capsys):
    assert main([*CRLB, "--samples", "zero"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--samples" in err and "Traceback" not in err


def test_library_input_error_exits_2(capsys, monkeypatch):
    from aoaswarm.core import fisher

    def refuse(*a, **k):
        raise InputError("`noise` must be a NoiseModel, got int")

    monkeypatch.setattr(fisher, "fim", refuse)
    assert main(CRLB) == 2
    err = capsys.readouterr().err
    assert err == "aoaswarm crlb: error: `noise` must be a NoiseModel, got int\n"


@pytest.mark.parametrize("exc", [ValueError("internal shape mismatch"), ZeroDivisionError()])
def test_internal_error_exits_1_with_traceback(capsys, monkeypatch, exc):
    from aoaswarm.core import fisher

    def broken(*a, **k):
        raise exc

    monkeypatch.setattr(fisher, "fim", broken)
    assert main(CRLB) == 1
    err = capsys.readouterr().err
    assert "Traceback (most recent call last)" in err
    assert type(exc).__name__ in err and "broken" in err  # the frame that raised
    assert err.rstrip().endswith(BUG_LINE)


def test_pydantic_error_outside_the_loader_names_the_field(capsys, monkeypatch):
    from aoaswarm.cli import simulate
    from aoaswarm.sim.scenario import Scenario

    def bad_load(args):
        return Scenario.model_validate({"swarm": {"start": ((-5000.0, 0.0),)}, "runs": "many"})

    monkeypatch.setattr(simulate, "load", bad_load)
    assert main(["simulate", "--runs", "1", "--steps", "1"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "runs" in err and "Traceback" not in err


def test_interrupt_wrapped_by_a_compiled_call_exits_130(capsys, monkeypatch):
    # numba reports a Ctrl-C landing in its Python callbacks as a SystemError caused by the
    # KeyboardInterrupt (seen once in a full run: an interrupted `dataset` exited 1 as a "bug")
    from aoaswarm.core import fisher

    def interrupted(*a, **k):
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt as ki:
            raise SystemError("CPUDispatcher returned a result with an exception set") from ki

    monkeypatch.setattr(fisher, "fim", interrupted)
    assert main(CRLB) == 130
    assert capsys.readouterr().err.strip().endswith("interrupted")


def test_system_error_without_an_interrupt_is_still_a_bug(capsys, monkeypatch):
    from aoaswarm.core import fisher

    def broken(*a, **k):
        raise SystemError("returned a result with an exception set")

    monkeypatch.setattr(fisher, "fim", broken)
    assert main(CRLB) == 1
    assert capsys.readouterr().err.rstrip().endswith(BUG_LINE)
