"""``aoaswarm bench sim``: registered, returns its metrics."""

import pytest

from aoaswarm.experiments.bench import BENCHMARKS, QUICK, resolve
from aoaswarm.sim.bench import bench_sim


def test_bench_sim_small_run():
    out = bench_sim(runs=5, steps=6, trace_memory=True)
    assert (out["runs"], out["steps"], out["uavs"]) == (5, 6, 3)
    assert out["planner"] == "straight" and out["estimator"] == "ekf"
    assert out["wall_s"] > 0 and out["peak_rss_mb"] > 0 and out["peak_traced_mb"] > 0
    assert out["us_per_run_step"] == pytest.approx(1e6 * out["wall_s"] / 30)
    with pytest.raises(ValueError, match="uavs"):
        bench_sim(uavs=4)


def test_bench_sim_is_registered():
    assert BENCHMARKS["sim"] == "aoaswarm.sim.bench:bench_sim"
    assert resolve("sim") is bench_sim and QUICK["sim"]["runs"] <= 50
