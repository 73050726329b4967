"""Paper-mode training study: the label-quantization floor that keeps the paper's network above
< 1 deg (issue 14 item 5; :mod:`aoaswarm.experiments.paper_training`)."""

from __future__ import annotations

import numpy as np
import pytest

from aoaswarm.core.angles import wrap_pi
from aoaswarm.experiments.paper_training import (
    label_ambiguity,
    label_floor_measured,
    make_dataset,
    quantization_floor,
)


def test_quantization_floor_is_a_quarter_step():
    """Monte Carlo of the floor's derivation: the exact optimum rounded to a full-circle grid
    of n headings offset by a random current heading deviates by Delta/4 on average."""
    assert quantization_floor(73) == pytest.approx(1.25)
    assert quantization_floor(361) == pytest.approx(0.25)
    with pytest.raises(ValueError, match="n_headings"):
        quantization_floor(2)
    rng = np.random.default_rng(3)
    n, N = 73, 200_000
    exact = rng.uniform(-np.pi, np.pi, N)
    current = rng.uniform(-np.pi, np.pi, N)
    grid = np.linspace(-np.pi, np.pi, n)  # offsets from the current heading
    k = np.argmin(np.abs(wrap_pi(current[:, None] + grid[None] - exact[:, None])), axis=1)
    err = np.rad2deg(np.abs(wrap_pi(current + grid[k] - exact)))
    # mean of a uniform [0, 2.5] deg error: 1.25; s.e. 0.72 / sqrt(N) = 0.0016
    assert err.mean() == pytest.approx(quantization_floor(n), abs=0.01)
    assert err.max() <= 360.0 / (n - 1) / 2 + 1e-9


@pytest.mark.slow
def test_a_predictor_of_the_exact_optimum_sits_at_the_quantization_floor():
    """The CRTO labels of the paper-style data set (73 headings over the full circle) against
    a near-exact labelling (721 headings) of the same configurations: the median deviation is
    the floor of a predictor that knows the exact optimum (1.25 deg; 0.125 deg of it is the
    fine grid's own). Median: robust to the near-tied configurations whose optimum jumps."""
    coarse, ctx, _ = make_dataset(200, 73, seed=11)
    fine, _, _ = make_dataset(200, 721, seed=11)
    np.testing.assert_array_equal(coarse.positions, fine.positions)
    d = np.rad2deg(np.abs(wrap_pi(coarse.labels - fine.labels)))
    # 400 labels: the median of a uniform [0, 2.5] deg error has s.e. about 0.06 deg
    assert np.median(d) == pytest.approx(1.25, abs=0.3), np.median(d)
    assert label_floor_measured(coarse, fine) > 1.0  # the mean: the floor plus the near-ties
    amb = label_ambiguity(coarse.subset(np.arange(50)), ctx)
    assert 0.0 <= amb["share_within_0.001"] <= amb["share_within_0.01"] <= 1.0


def test_a_variant_trains_and_reports_both_metrics():
    """A few CMA-ES generations of the paper's 4 x 12 network: both UAVs, both splits, the
    deviations in [0, 180] deg, the criterion regret finite (it can be negative: off-grid
    headings, or headings that break a constraint the labels kept)."""
    from aoaswarm.experiments.paper_training import Variant, train_variant

    ds, _, _ = make_dataset(60, 37, seed=4)
    row = train_variant(ds, Variant("t", fitness_rows=40), generations=3, seed=1)
    for split in ("train", "test"):
        paper, dec = row[f"{split}_paper_deg"], row[f"{split}_decoded_deg"]
        assert len(paper) == len(dec) == 2
        assert all(0 <= p <= 180 for p in paper) and all(0 <= d <= 180 for d in dec)
    assert np.isfinite(row["test_criterion_regret"])
