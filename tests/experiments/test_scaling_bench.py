"""`aoaswarm bench scaling` and `--plot` (issue 15 item 4)."""

import json

import numpy as np
import pytest

from aoaswarm.cli.main import main
from aoaswarm.experiments import bench, scaling_bench


def test_slope_of_a_power_law():
    x = np.array([1.0, 10.0, 100.0])
    assert scaling_bench._slope(x, 3.0 * x**1.5) == pytest.approx(1.5)
    assert scaling_bench._slope([1.0], [2.0]) is None


def test_monte_carlo_stops_before_a_size_over_the_budget():
    out = scaling_bench.monte_carlo_scaling(runs=(4, 10**7), steps=3, max_seconds=1.0)
    assert [r["runs"] for r in out["rows"]] == [4]
    assert "10000000 runs not timed" in out["stopped"]


def test_quick_scaling_cli_json_and_plot(tmp_path, capsys):
    png = tmp_path / "scaling.png"
    assert main(["bench", "scaling", "--quick", "--json", "--plot", str(png)]) == 0
    got = json.loads(capsys.readouterr().out)["scaling"]
    assert [r["uavs"] for r in got["decision"]] == [2, 3, 4]
    assert all(r["crto_fast_s"] > 0 for r in got["decision"])
    # DCAG only where a bundled model exists
    assert got["decision"][0]["dcag_s"] > 0 and got["decision"][2]["dcag_s"] is None
    assert [r["runs"] for r in got["monte_carlo"]] == [10, 20]
    assert [r["configs"] for r in got["fisher"]] == [1, 100]
    assert set(got["fisher_slope"]) == {"public", "numpy", "chunked", "compiled"}
    assert png.stat().st_size > 10_000 and png.read_bytes()[:4] == b"\x89PNG"
    assert "scaling" in bench.BENCHMARKS


def test_plot_without_a_scaling_table_exits_2(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(bench.QUICK, "sim", {"runs": 2, "steps": 2, "trace_memory": False})
    assert main(["bench", "sim", "--quick", "--plot", str(tmp_path / "x.png")]) == 2
    err = capsys.readouterr().err
    assert "--plot" in err and "Traceback" not in err
