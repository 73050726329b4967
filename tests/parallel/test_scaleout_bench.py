"""``aoaswarm bench scaleout --quick``: registered, runs, reports identical results."""

from __future__ import annotations

import json

import pytest

from aoaswarm.cli.main import main
from aoaswarm.experiments.bench import BENCHMARKS, QUICK

pytestmark = pytest.mark.timeout(300)


@pytest.mark.slow
def test_quick_scaleout_bench_json(capsys):
    assert BENCHMARKS["scaleout"] == "aoaswarm.experiments.scaleout_bench:bench_scaleout"
    assert main(["bench", "scaleout", "--quick", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)["scaleout"]
    sim, data = out["simulation"], out["dataset"]
    assert sim["runs"] == QUICK["scaleout"]["runs"] and sim["uavs"] == 3
    (par,) = sim["parallel"]
    assert par["workers"] == 2 and par["identical_to_serial"] is True
    assert par["speedup"] == pytest.approx(sim["serial_s"] / par["wall_s"])
    assert par["workers_cpu_s"] > 0 and sim["serial_cpu_s"] > 0  # the workers' CPU is counted
    (dpar,) = data["parallel"]
    assert dpar["configs_per_s"] == pytest.approx(data["configs"] / dpar["wall_s"])
    assert data["serial_configs_per_s"] > 0
