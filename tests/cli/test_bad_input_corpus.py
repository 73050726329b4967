"""Bad-input corpus (issue 17 item 6): hypothesis-generated command lines and TOML scenarios.

Every generated case is invalid by construction (wrong type, NaN, inf, huge, negative or zero
where a positive number is needed, unknown options / keys, empty or binary files). Each must
exit with status 2 and exactly one line on stderr that names the offending option or field:
never a traceback, never NaN on stdout. The CLI runs in-process (``main(argv)`` with captured
streams), so :data:`N_CASES` cases per command cost seconds, not one interpreter each.
"""

from __future__ import annotations

import functools
import io
import tomllib
from contextlib import redirect_stderr, redirect_stdout

import pytest
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

from aoaswarm.cli.main import build_parser, main

pytestmark = pytest.mark.slow

#: generated cases per command that must reach the CLI (the issue asks for >= 300 in CI);
#: the explicit settings below hold under any hypothesis profile (CI=true loads "ci", which
#: does not change max_examples)
N_CASES = 300

SETTINGS = settings(
    max_examples=N_CASES + N_CASES // 5,  # a few draws (known-option prefixes) are skipped
    deadline=None,
    derandomize=True,
    database=None,
    phases=(Phase.explicit, Phase.generate),  # no shrinking: the failing case is printed as is
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much],
)


@functools.cache
def _parser():
    return build_parser()


@pytest.fixture(autouse=True)
def _one_parser(monkeypatch):
    # argparse parsers are reusable; building one (all commands) costs ~13 ms, a case ~1 ms
    monkeypatch.setattr("aoaswarm.cli.main.build_parser", _parser)


def run_cli(argv):
    out, err = io.StringIO(), io.StringIO()
    with redirect_stdout(out), redirect_stderr(err):
        try:
            code = main(argv)
        except SystemExit as exc:  # argparse
            code = exc.code
    return code, out.getvalue(), err.getvalue()


def check_refused(argv, *names):
    code, out, err = run_cli(argv)
    assert "Traceback" not in err, (argv, err)
    assert code == 2, (argv, code, err)
    assert err.endswith("\n") and err.count("\n") == 1, (argv, err)
    names = (*names, *(n.lstrip("-") for n in names if n.startswith("--")))
    assert any(n in err for n in names), (argv, names, err)
    assert "nan" not in out.lower(), (argv, out)
    return err


# -- bad values ------------------------------------------------------------------------
_TEXT = st.text(
    st.characters(blacklist_categories=("Cs",), blacklist_characters="\x00"), max_size=8
)
_SPECIAL = st.sampled_from(
    ["nan", "NaN", "-nan", "inf", "-inf", "Infinity", "1e999", "-1e999", "", " ", "1e", "--",
     "None", "true", "[]", "0x10", "1,,2", "1e13", "1e300", "-1e300", "9" * 40, "-0"]
)  # fmt: skip


def _float(t):
    try:
        return float(t)
    except ValueError:
        return None


def _int(t):
    try:
        return int(t)
    except ValueError:
        return None


def _pos_float_ok(t):
    v = _float(t)
    return v is not None and 0 < v <= 1e12


def _pos_int_ok(t, cap=10**9):
    v = _int(t)
    return v is not None and 1 <= v <= cap


def bad(ok, *extra):
    """Values that ``ok`` rejects: junk text, special tokens, numbers out of range."""
    nums = st.one_of(
        st.floats(allow_nan=True, allow_infinity=True).map(repr),
        st.integers(-(10**40), 10**40).map(str),
        st.floats(-1e3, 1e3).map(lambda x: f"{x:.3g}"),
    )
    return st.one_of(_TEXT, _SPECIAL, nums, *extra).filter(lambda t: not ok(t))


POS_FLOAT = bad(_pos_float_ok)
POS_INT = bad(_pos_int_ok)


def _point_ok(t):
    parts = t.split(",")
    vals = [_float(p) for p in parts]
    return len(parts) == 2 and all(v is not None and abs(v) <= 1e9 for v in vals)


POINT = bad(
    _point_ok,
    st.tuples(st.floats(allow_nan=True, allow_infinity=True), st.floats()).map(
        lambda p: f"{p[0]!r},{p[1]!r}"
    ),
    st.lists(st.floats(-1e3, 1e3), max_size=4).map(lambda v: ",".join(map(str, v))),
)


def _floats_ok(t, lo=0.0, hi=1e9):
    vals = [_float(p) for p in t.split(",")]
    return all(v is not None and lo < v <= hi for v in vals)


RANGES = bad(
    _floats_ok,
    st.lists(st.sampled_from(["nan", "-1", "0", "inf", "5e3"]), min_size=1, max_size=4).map(
        ",".join
    ),
)
UNKNOWN = st.from_regex(r"--[a-z][a-z0-9-]{2,12}", fullmatch=True)


def mutate(base: list[str], options: dict):
    """One option of ``base`` replaced by a bad value, or an unknown option added."""
    opt = st.sampled_from(sorted(options))
    return st.one_of(
        opt.flatmap(lambda o: options[o].map(lambda v, o=o: (o, v))),
        UNKNOWN.map(lambda u: (u, None)),
    )


def _argv(base: list[str], opt: str, value):
    if value is None:  # unknown option
        return [*base, opt], opt
    out, skip = [], False
    for i, a in enumerate(base):
        if skip:
            if a.startswith("--"):
                skip = False
            else:
                continue
        if a == opt:
            skip = True
            continue
        out.append(a)
        del i
    return [*out, f"{opt}={value}"], opt


SENS = ["--sensors", "-9600,-5000", "-10000,-5000", "--emitter", "0,0"]
NOISE = {"--a": POS_FLOAT, "--snr0": POS_FLOAT, "--r0": POS_FLOAT}


@functools.cache
def _known_options(argv0):
    sub = _parser()._subparsers._group_actions[0].choices[argv0]
    return {o for a in sub._actions for o in a.option_strings}


def _unknown_ok(opt, argv0):
    return opt not in _known_options(argv0) and not any(
        k.startswith(opt) for k in _known_options(argv0)
    )


# -- the commands ----------------------------------------------------------------------
def _bearings_ok(t):
    vals = [_float(p) for p in t.split(",")]
    return len(vals) == 2 and all(v is not None and abs(v) < 1e6 for v in vals)


CASES = {
    "crlb": (
        ["crlb", *SENS, "--json"],
        {"--sensors": POINT, "--emitter": POINT, "--samples": POS_INT, **NOISE},
    ),
    "geometry": (["geometry", "--ranges", "5000,5200", "--json"], {"--ranges": RANGES, **NOISE}),
    "locate": (
        ["locate", "--sensors", "-9600,-5000", "-10000,-5000", "--bearings", "0.48,0.46", "--json"],
        {"--sensors": POINT, "--samples": POS_INT, "--bearings": bad(_bearings_ok), **NOISE},
    ),
    "map": (
        ["map", "--sensors", "-9600,-5000", "-10000,-5000", "--out", "/nonexistent-dir/m.png"],
        {
            "--sensors": POINT,
            "--resolution": bad(lambda t: _pos_int_ok(t, 4000)),
            "--samples": POS_INT,
            "--emitter": POINT,
            **NOISE,
        },
    ),
}


@pytest.mark.parametrize("command", sorted(CASES))
def test_corpus_command_line(command, tmp_path):
    base, options = CASES[command]
    calls = []

    @SETTINGS
    @given(mutate(base, options))
    def case(mut):
        opt, value = mut
        if value is None and not _unknown_ok(opt, command):
            return
        argv, name = _argv(base, opt, value)
        if command == "map":
            argv = [a.replace("/nonexistent-dir", str(tmp_path)) for a in argv]
        calls.append(argv)
        check_refused(argv, name)

    case()
    assert len(calls) >= N_CASES, len(calls)


# -- commands whose valid input would start long work: only surely-bad values ------------
_JUNK_INT = st.one_of(_TEXT, _SPECIAL, st.floats(allow_nan=True).map(repr)).filter(
    lambda t: _int(t) is None
)
NONPOS_INT = st.one_of(_JUNK_INT, st.integers(-(10**30), 0).map(str))
NEG_INT = st.one_of(_JUNK_INT, st.integers(-(10**30), -1).map(str))
HUGE_INT = st.integers(10**13, 10**40).map(str)
BOGUS = st.from_regex(r"[a-z]{1,6}-bogus[0-9]{0,3}", fullmatch=True)


def _not_unit_fraction(t):
    v = _float(t)
    return v is None or not (0.0 <= v <= 1.0)


FRACTION = st.one_of(_SPECIAL, _TEXT, st.floats(allow_nan=True).map(repr)).filter(
    _not_unit_fraction
)
LONG = {
    "simulate": (
        ["simulate", "--preset", "paper-2uav", "--runs", "1", "--steps", "1", "--print-scenario"],
        {
            "--runs": st.one_of(NONPOS_INT, HUGE_INT),
            "--steps": st.one_of(NONPOS_INT, HUGE_INT),
            "--seed": st.one_of(NEG_INT, st.integers(2**63, 10**40).map(str)),
            "--preset": BOGUS,
            "--workers": NONPOS_INT,
            "--chunk-runs": NONPOS_INT,
            "--set": st.one_of(
                BOGUS.map(lambda b: f"swarm.{b}=1"),
                st.sampled_from(
                    [
                        "swarm.speed=abc",
                        "noise.a=nan",
                        "swarm.speed=inf",
                        "noise.samples=-3",
                        "nofield",
                        "swarm.u_max_deg=1e300",
                        "comms.loss_prob=1.5",
                        "wind.mean=-1",
                        "faults.lost=3",
                        "=",
                        "seed=1e400",
                        # valid-looking numbers over a cap (the error names the field;
                        # steps / runs over their caps: --steps / --runs, which win here)
                        "noise.samples=10000000",
                        "noise.a=1e-300",
                        "noise.r0=1e-300",
                        "swarm.dt=1e13",
                        "comms.latency_steps=10000000",
                    ]
                ),
            ),
        },
    ),
    "dataset": (
        ["dataset", "--uavs", "2", "--samples", "4", "--out", "DIR/ds.parquet", "--quiet"],
        {
            "--uavs": st.one_of(NONPOS_INT, st.just("1"), HUGE_INT),
            "--samples": st.one_of(NONPOS_INT, HUGE_INT),
            "--seed": NEG_INT,
            "--chunk-size": st.one_of(NONPOS_INT, HUGE_INT),
            "--range-law": BOGUS,
            "--cluster-fraction": FRACTION,
            "--spot-check": NEG_INT,
            "--solver": BOGUS,
            "--preset": BOGUS,
            "--workers": NONPOS_INT,
        },
    ),
    "train": (
        ["train", "DIR/missing.parquet", "--out", "DIR/m.onnx", "--quiet"],
        {
            "--optimizer": BOGUS,
            "--mode": BOGUS,
            "--head": BOGUS,
            "--hidden": st.one_of(BOGUS, st.sampled_from(["0", "-4", "64,0", "nan", ""])),
            "--generations": NEG_INT,
            "--lr": FRACTION.filter(lambda t: _float(t) is None or _float(t) <= 0),
            "--test-fraction": FRACTION,
            "--batch-size": NONPOS_INT,
            "--checkpoints": st.sampled_from(["-1", "a,b", "1,,2", "nan"]),
            "--out": st.sampled_from(["DIR/m.txt", "DIR/m"]),
        },
    ),
    "bench": (
        ["bench", "crto", "--quick"],
        {"--uavs": st.one_of(BOGUS, st.sampled_from(["9..2", "0", "-1", "1..", "a..b", ""]))},
    ),
    "reproduce": (
        ["reproduce", "--tiny", "--out", "DIR/rep", "--quiet"],
        {
            "--runs": NONPOS_INT,
            "--steps": NONPOS_INT,
            "--seed": NEG_INT,
            "--only": BOGUS,
            "--workers": NONPOS_INT,
        },
    ),
    "demo": (
        ["demo", "--out", "DIR/demo", "--quiet"],
        {"--runs": NONPOS_INT, "--steps": NONPOS_INT},
    ),
}


@pytest.mark.parametrize("command", sorted(LONG))
def test_corpus_long_commands(command, tmp_path):
    base, options = LONG[command]
    calls = []

    @SETTINGS
    @given(mutate(base, options))
    def case(mut):
        opt, value = mut
        if value is None and not _unknown_ok(opt, command):
            return
        d = tmp_path / str(len(calls))  # a fresh folder per case: no case sees another's files
        value = None if value is None else value.replace("DIR", str(d))
        argv, name = _argv([a.replace("DIR", str(d)) for a in base], opt, value)
        calls.append(argv)
        names = (name, "--set", "missing.parquet") if command in ("simulate", "train") else (name,)
        if opt == "--set" and value and value.split("=")[0] and "=" in value:
            names = (value.split("=")[0],)  # the field, not --set
        check_refused(argv, *names)

    case()
    assert len(calls) >= N_CASES, len(calls)


# -- TOML scenarios ----------------------------------------------------------------------
def _base_scenario() -> dict:
    from aoaswarm.sim import preset

    return tomllib.loads(preset("paper-2uav").with_updates(runs=1, steps=2).to_toml())


def _leaves(d, prefix=()):
    for k, v in d.items():
        if isinstance(v, dict):
            yield from _leaves(v, (*prefix, k))
        else:
            yield (*prefix, k), v


#: number fields whose negative values are invalid
_POSITIVE = {
    "speed", "dt", "u_max_deg", "n_headings", "a", "snr0", "r0", "sigma", "samples", "r_low",
    "r_high", "c_low", "c_high", "steps", "runs", "seed", "latency_steps", "loss_prob",
    "leader", "mean", "gain", "scale_length", "prior_std", "prior_velocity_std", "window",
}  # fmt: skip
_LITERAL = {"motion", "model", "kind", "prior"}


def _bad_leaf(path, value):
    key = path[-1]
    wrong = [st.just("x"), st.just([]), st.just({"k": 1})]
    if isinstance(value, bool):
        return st.one_of(*wrong[:2], st.integers(-3, 3), st.just(float("nan")))
    if isinstance(value, int | float):
        out = [
            *wrong,
            st.just(True),
            st.sampled_from([float("nan"), float("inf"), float("-inf"), 1e300, -1e300]),
            st.integers(10**13, 2**62),
        ]
        if key in _POSITIVE:
            out.append(st.integers(-(2**40), -1))
            out.append(st.floats(-1e9, -1e-9))
        if isinstance(value, int):
            out.append(st.floats(0.1, 1e6).filter(lambda x: not x.is_integer()))
        return st.one_of(*out)
    if isinstance(value, list):
        return st.one_of(
            st.just("x"),
            st.just([["a", "b"]]),
            st.just([[float("nan"), 0.0]]),
            st.just([[1e300, 0.0]]),
            st.just([1.0, 2.0, 3.0]) if key != "headings_deg" else st.just(["x"]),
        )
    if key in _LITERAL:
        return st.one_of(BOGUS, st.integers(0, 9), st.just([]))
    return st.one_of(st.integers(0, 9), st.just([]), st.just({"k": 1}))


def _toml(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return {float("inf"): "inf", float("-inf"): "-inf"}.get(v, "nan" if v != v else repr(v))
    if isinstance(v, int):
        return str(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, list):
        return "[" + ", ".join(_toml(x) for x in v) + "]"
    return "{" + ", ".join(f"{k} = {_toml(x)}" for k, x in v.items()) + "}"


def _dump(d) -> str:
    top = [f"{k} = {_toml(v)}" for k, v in d.items() if not isinstance(v, dict)]
    tables = [
        f"[{k}]\n" + "\n".join(f"{kk} = {_toml(vv)}" for kk, vv in v.items())
        for k, v in d.items()
        if isinstance(v, dict)
    ]
    return "\n".join(top) + "\n\n" + "\n\n".join(tables) + "\n"


@st.composite
def bad_scenario(draw, base):
    kind = draw(st.sampled_from(["leaf"] * 6 + ["unknown", "unknown_top", "empty", "binary"]))
    if kind == "empty":
        return draw(st.sampled_from([b"", b"\n", b"# nothing\n"])), ("swarm",)
    if kind == "binary":
        raw = draw(st.binary(min_size=1, max_size=64))
        return b"\x00\xff" + raw, ("TOML",)
    d = {k: dict(v) if isinstance(v, dict) else v for k, v in base.items()}
    if kind in ("unknown", "unknown_top"):
        key = draw(BOGUS).replace("-", "_")
        if kind == "unknown":
            table = draw(st.sampled_from(sorted(k for k, v in d.items() if isinstance(v, dict))))
            d[table][key] = 1
        else:
            d[key] = 1
        return _dump(d).encode(), (key,)
    leaves = sorted(p for p, _ in _leaves(base) if p[-1] != "name" and p[0] != "planner")
    path = draw(st.sampled_from(leaves))
    value = dict(_leaves(base))[path]
    new = draw(_bad_leaf(path, value))
    tgt = d
    for k in path[:-1]:
        tgt = tgt[k]
    tgt[path[-1]] = new
    return _dump(d).encode(), (path[-1], "TOML")


def test_corpus_toml_scenarios(tmp_path):
    base = _base_scenario()
    calls = []

    @SETTINGS
    @given(bad_scenario(base))
    def case(drawn):
        data, names = drawn
        p = tmp_path / "bad.toml"
        p.write_bytes(data)
        calls.append(data)
        err = check_refused(["simulate", str(p), "--print-scenario"], *names)
        assert "bad.toml" in err

    case()
    assert len(calls) >= N_CASES, len(calls)
