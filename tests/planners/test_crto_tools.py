"""CRTO benchmark output and its plot (Agg backend, assertions on the axes' data)."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import numpy as np
import pytest

from aoaswarm.planners.crto.bench import PAPER_TIMES_S, bench_crto
from aoaswarm.plots.crto import plot_decision_times


@pytest.fixture(scope="module")
def small_bench():
    # exhaustive only at M = 2 (11^2 = 121 <= max_joint = 200), branch and bound at M = 3
    return bench_crto(uavs=[2, 3], n_headings=11, states=2, repeats=1, max_joint=200)


def test_bench_structure(small_bench):
    rows = small_bench["crto"]
    assert set(small_bench) == {"crto"}
    got = {(r["uavs"], r["solver"]) for r in rows}
    assert got == {
        (2, "exhaustive"),
        (2, "evolutionary"),
        (2, "fast"),
        (3, "evolutionary"),
        (3, "fast"),
    }
    for r in rows:
        assert r["decision_time_s"] > 0.0 and np.isfinite(r["decision_time_s"])
        assert 0.0 < r["decision_cpu_s"] < 10.0
        assert 0.0 <= r["gap"] <= r["gap_max"]
        assert (r["worse_violation"] > 0) == np.isinf(r["gap_max"])
        assert r["reference"] == ("exhaustive" if r["uavs"] == 2 else "branch_and_bound")
        assert r["safety"] is False
    ex = next(r for r in rows if r["solver"] == "exhaustive")
    assert ex["gap"] == 0.0


def test_cli_bench_rows_time_both_fast_paths_on_both_problems():
    from aoaswarm.planners.crto.bench import crto_benchmark

    rows = crto_benchmark(uavs="3", n_headings=11, states=2, repeats=1, max_joint=200)
    got = {(r["solver"], r["safety"]) for r in rows}
    assert got == {(s, b) for s in ("evolutionary", "fast", "fast_numpy") for b in (False, True)}
    for r in rows:
        assert r["reference"] == "branch_and_bound"
        assert r["gap"] == 0.0 or r["solver"] == "evolutionary"
        if r["solver"] == "fast_numpy":
            assert r["speedup"] > 0.0 and np.isfinite(r["speedup"])


def test_cli_bench_json_writes_an_infinite_gap_as_the_string_inf():
    import json

    from aoaswarm._jsonutil import jsonable
    from aoaswarm.planners.crto.bench import json_rows

    rows = [
        {"solver": "a", "gap": np.inf, "gap_max": np.inf, "worse_violation": 2},
        {"solver": "b", "gap": 1e-4, "gap_max": np.inf, "worse_violation": 1},
        {"solver": "c", "gap": 1e-4, "gap_max": 2e-4, "worse_violation": 0},
    ]
    out = json.loads(json.dumps(jsonable(json_rows(rows))))
    assert [(r["gap"], r["gap_max"]) for r in out] == [("inf", "inf"), (1e-4, "inf"), (1e-4, 2e-4)]
    assert rows[0]["gap"] == np.inf  # the benchmark's own rows keep the float


def test_bench_rejects_unknown_solver():
    with pytest.raises(ValueError, match=r"`solvers` entries must be among"):
        bench_crto(uavs=[2], solvers=["simplex"])


def test_plot_decision_times(small_bench):
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots()
    out = plot_decision_times(small_bench, ax=ax)
    assert out is ax
    assert ax.get_yscale() == "log"
    lines = {ln.get_label(): ln for ln in ax.get_lines()}
    fast = lines["fast (ours)"]
    np.testing.assert_array_equal(fast.get_xdata(), [2.0, 3.0])
    want = [r["decision_time_s"] for r in small_bench["crto"] if r["solver"] == "fast"]
    np.testing.assert_allclose(fast.get_ydata(), want)
    paper = lines["paper CRTO, i7-6500U"]
    np.testing.assert_array_equal(paper.get_xdata(), [2.0, 8.0])
    np.testing.assert_allclose(paper.get_ydata(), [1.28, 29.12])
    dcag = lines["paper DCAG, i7-6500U"]
    np.testing.assert_allclose(dcag.get_ydata(), [2.64e-3, 1.65e-2])
    assert PAPER_TIMES_S["crto"][8] == 29.12
    plt.close(fig)
    with pytest.raises(ValueError, match=r"rows need 'uavs'"):
        plot_decision_times([{"uavs": 2}])


def test_parse_uavs():
    from aoaswarm.planners.crto.bench import parse_uavs

    assert parse_uavs("2..8") == [2, 3, 4, 5, 6, 7, 8]
    assert parse_uavs("3-4") == [3, 4]
    assert parse_uavs("2,5") == [2, 5]
    assert parse_uavs(range(2, 4)) == [2, 3]
    assert parse_uavs(6) == [6]
    for bad in ("two..8", "8..2", "0", "2,x"):
        with pytest.raises(ValueError, match=r"`uavs`"):
            parse_uavs(bad)


def test_bench_cli_quick_json(capsys):
    import json

    from aoaswarm.cli.main import main

    assert main(["bench", "crto", "--quick", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    rows = out["crto"]
    assert {r["uavs"] for r in rows} == {2, 3, 4}
    assert {r["solver"] for r in rows} == {"exhaustive", "evolutionary", "fast", "fast_numpy"}
    assert {r["safety"] for r in rows} == {False, True}
    assert all(isinstance(r["decision_time_s"], float) for r in rows)
