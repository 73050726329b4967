"""Fig. 10 plot: the lines carry the history's numbers."""

import matplotlib

matplotlib.use("Agg")

import numpy as np
import pytest

from aoaswarm.plots.learning import plot_training, plot_training_history

HISTORY = [
    {"generation": g, "uav": a, "train_deg": 90.0 / (1 + g) + a, "test_deg": 91.0 / (1 + g) + a}
    for g in range(0, 201, 50)
    for a in range(2)
]


def test_lines_hold_the_deviation_per_generation():
    ax = plot_training_history(HISTORY, uav=1, baselines={"keep_heading": [14.0, 15.0]})
    train, test, keep = ax.get_lines()[:3]
    np.testing.assert_array_equal(train.get_xdata(), [0, 50, 100, 150, 200])
    np.testing.assert_allclose(test.get_ydata(), [91.0 / (1 + g) + 1 for g in range(0, 201, 50)])
    np.testing.assert_allclose(keep.get_ydata(), [15.0, 15.0])
    assert ax.get_xscale() == "symlog" and ax.get_xlim()[0] == 0.0


def test_one_panel_per_uav_and_bad_input():
    axes = plot_training(HISTORY)
    assert len(axes) == 2 and axes[1].get_title() == "UAV 2"
    with pytest.raises(ValueError, match="paper mode only"):
        plot_training_history(HISTORY, metric="paper")
    with pytest.raises(ValueError, match="no rows for UAV index 5"):
        plot_training_history(HISTORY, uav=5)
