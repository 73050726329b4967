"""The report's Findings: every cited test exists, and the straight-line finding holds."""

from __future__ import annotations

import ast
from pathlib import Path

import numpy as np
import pytest

from aoaswarm.experiments.findings import findings

ROOT = Path(__file__).resolve().parents[2]


def _test_names(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    return {n.name for n in tree.body if isinstance(n, ast.FunctionDef)}


def test_every_finding_cites_tests_that_exist():
    fs = findings({"records": [], "errata": {}})
    assert {f.key for f in fs} >= {
        "errata",
        "end_geometry",
        "paper_training",
        "straight_line",
        "dcag_vs_crto",
    }
    for f in fs:
        assert f.numbers and f.tests, f.key
        for node in f.tests:
            file, name = node.split("::")
            assert name in _test_names(ROOT / file), node


def test_findings_take_this_runs_numbers():
    manifest = {
        "errata": {"1": {"eq13_over_detJ": 4.0, "eq15_over_trace": 1.0}},
        "records": [
            {
                "key": "fig13c",
                "claims": [
                    {
                        "what": "DCAG lower RMSE than CRTO (undelayed)",
                        "ours": "X1",
                        "verdict": "partly",
                    }
                ],
            }
        ],
    }
    fs = {f.key: f for f in findings(manifest)}
    assert "eq. 13 / det J = 4" in fs["errata"].numbers[0]
    assert fs["dcag_vs_crto"].this_run == ["this run (fig13c): X1 [partly]"]


def _errors(res):
    e = res.estimates[..., :2] - res.emitter
    return np.hypot(e[..., 0], e[..., 1])


@pytest.mark.slow
def test_straight_line_nearly_ties_crto_with_a_scatter_aware_estimator():
    """paper-2uav, 40 paired runs x 110 steps, the presets' EKF with the scatter of the N
    samples: CRTO is better than the straight line in the time-averaged log error over steps
    60-110 in about half the runs (measured 23/40 before; under mean bearings >= 36/40,
    ``tests/planners/test_crto_closed_loop.py``). With no difference the count is
    Binomial(40, 1/2): P(X >= 33) = 2e-5, so >= 33 would be a real advantage; the median
    error at step 90 is within a factor 3 (mean bearings: > 10 x)."""
    from aoaswarm.sim import preset, run_simulation

    sc = preset("paper-2uav").with_updates(runs=40, steps=110)
    crto = run_simulation(sc, planner="crto", seed=0)
    straight = run_simulation(sc, planner="straight", seed=0)
    lc, ls = (np.log(_errors(r)[:, 60:110]).mean(axis=1) for r in (crto, straight))
    better = int((lc < ls).sum())
    print(f"CRTO better in {better} of 40 paired runs")
    assert better < 33, better
    ratio = np.median(_errors(straight)[:, 90]) / np.median(_errors(crto)[:, 90])
    assert ratio < 3.0, ratio


def test_table1_angle_columns_are_not_one_angle_wrapped():
    """Erratum 8: in most printed rows of the paper's Table 1, phi[0, 2pi] is not
    phi[-pi, pi] wrapped to [0, 2pi) (row 1: 1.53 vs 0.96), so the table is not data."""
    from aoaswarm.core.angles import wrap_2pi
    from aoaswarm.experiments.figures_learning import PAPER_TABLE1

    t = np.array(PAPER_TABLE1, dtype=float)
    phi_pi, phi_2pi = t[:, [1, 6]], t[:, [2, 7]]
    d = np.abs(np.asarray(wrap_2pi(phi_pi)) - phi_2pi)
    d = np.minimum(d, 2 * np.pi - d)
    assert d[0, 0] == pytest.approx(0.57, abs=1e-9)
    assert np.count_nonzero(d < 0.02) <= 5, d  # at most a quarter of the 20 angles agree
