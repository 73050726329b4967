"""The closed-loop figures plot the bound of the estimator flown (DESIGN sections 4 and 14)."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from aoaswarm.core import fisher
from aoaswarm.experiments.figures_base import PAPER_LOCALIZATION
from aoaswarm.sim import preset, simulate_runs
from aoaswarm.sim.bound import bound_along_paths, estimator_bound, estimator_variance_term


@pytest.fixture(scope="module")
def results():
    base = preset("paper-2uav").with_updates(runs=3, steps=12, seed=5)
    return {
        "bearings": simulate_runs(
            base.with_updates(PAPER_LOCALIZATION), np.arange(3), planner="straight"
        ),
        "scatter": simulate_runs(base, np.arange(3), planner="straight"),
    }


def _looped_bound(res, variance_term: bool) -> np.ndarray:
    """sqrt(mean_b tr (sum_{s<=t} J(s))^-1), one fisher.fim call per run and step."""
    sc = res.scenario
    noise, n = sc.noise_model(), sc.noise.samples
    B, K1 = res.positions.shape[:2]
    tr = np.empty((B, K1))
    for b in range(B):
        J = np.zeros((2, 2))
        for t in range(K1):
            J = J + fisher.fim(
                res.positions[b, t],
                res.emitter[b, t],
                noise,
                samples=n,
                variance_term=variance_term,
            )
            tr[b, t] = np.trace(np.linalg.inv(J))
    return np.sqrt(tr.mean(axis=0))


def test_which_estimators_reach_which_bound():
    assert not estimator_variance_term(preset("paper-2uav").with_updates(PAPER_LOCALIZATION))
    assert estimator_variance_term(preset("paper-2uav"))  # EKF with the scatter
    ekf_bearings = preset("paper-2uav").with_updates({"estimator.scatter": False})
    assert not estimator_variance_term(ekf_bearings)


def test_recomputed_bound_is_the_simulators_and_the_looped_one(results):
    for res in results.values():
        assert res.scenario.estimator.prior != "gaussian"  # no prior information here
        got = bound_along_paths(res, variance_term=True)
        np.testing.assert_allclose(got, res.crlb_bound_all(), rtol=1e-12)
        for vt in (True, False):
            np.testing.assert_allclose(
                bound_along_paths(res, variance_term=vt), _looped_bound(res, vt), rtol=1e-9
            )
    # the variance term adds information: its bound is lower, markedly at long range
    res = results["bearings"]
    b0, b1 = (bound_along_paths(res, variance_term=v) for v in (False, True))
    assert np.all(b1 <= b0) and b0[1] > 2 * b1[1]


def test_estimator_bound_picks_the_estimators_information(results):
    b, vt = estimator_bound(results["bearings"])
    assert not vt
    np.testing.assert_allclose(b, _looped_bound(results["bearings"], False)[1:], rtol=1e-9)
    b, vt = estimator_bound(results["scatter"])
    assert vt
    np.testing.assert_allclose(b, _looped_bound(results["scatter"], True)[1:], rtol=1e-9)


class _Run:
    def __init__(self, out):
        self.out = out

    def path(self, name):
        p = self.out / name
        p.parent.mkdir(parents=True, exist_ok=True)
        return p


def test_the_plotted_bound_is_the_estimators_to_1e_9(results, tmp_path):
    """The RMSE panel of the closed-loop figures (Figs. 12d, 13c, 14b) plots and writes the
    bound of each result's own estimator, and its legend says which."""
    from aoaswarm.experiments.figures_sim import _rmse_panel

    run = _Run(tmp_path)
    img, data = _rmse_panel(run, dict(results), "panel", "title")
    assert (tmp_path / img).is_file()
    with open(tmp_path / data) as fh:
        lines = fh.read().splitlines()
    header = [line for line in lines if line.startswith("#")]
    rows = list(csv.DictReader(line for line in lines if not line.startswith("#")))
    for label, vt in (("bearings", False), ("scatter", True)):
        got = np.array([float(r[f"crlb_bound_{label}_m"]) for r in rows])
        np.testing.assert_allclose(got, _looped_bound(results[label], vt)[1:], rtol=1e-9)
        legend = "with" if vt else "without"
        assert any(f"crlb_bound_{label}_m: CRLB {legend} the variance term" in h for h in header)


def test_the_legend_names_the_bound(results, tmp_path, monkeypatch):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from aoaswarm.experiments import figures_sim

    seen = []
    real = figures_sim.save_png

    def spy(run, fig, name):
        seen.extend(t.get_text() for ax in fig.axes for t in ax.get_legend().get_texts())
        return real(run, fig, name)

    monkeypatch.setattr(figures_sim, "save_png", spy)
    figures_sim._rmse_panel(_Run(tmp_path), dict(results), "p2", "t")
    assert any("without the variance term (ML on mean bearings)" in t for t in seen), seen
    assert any("with the variance term (EKF with the scatter)" in t for t in seen), seen
    plt.close("all")
