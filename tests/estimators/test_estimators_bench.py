"""The estimator benchmark runs (quick sizes) and reports sane figures."""

import json

import numpy as np

from aoaswarm.estimators.bench import bench_estimators


def test_quick_bench_reports_sane_figures():
    out = bench_estimators(quick=True)
    json.dumps(out)  # JSON-able
    for key in ("ml_iter_s", "ml_full_iter_s", "ekf_updates_per_s"):
        assert np.isfinite(out[key]) and out[key] > 0
    assert out["ml_success"] == 1.0
    eff = out["ml_efficiency"]
    assert set(eff) >= {"triangle", "paper-first-step"}
    assert all(0.5 < v["full"] < 2.0 for v in eff.values())
    ps = out["paper_start"]
    assert ps["full_ekf"]["frac_over_5km"] == 0.0
