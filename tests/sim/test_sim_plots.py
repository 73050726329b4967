"""Plots hold the result's data (Agg backend)."""

import matplotlib.pyplot as plt
import numpy as np

from aoaswarm.plots.sim import plot_paths, plot_rmse, plot_subtended, save_simulation_plots
from aoaswarm.sim import run_simulation


def test_plots_show_the_data(tmp_path, small3):
    res = run_simulation(small3)
    fig, axes = plt.subplots(1, 3)
    ax = plot_paths(res, run=1, ax=axes[0])
    assert ax is axes[0]
    lines = {ln.get_label(): ln for ln in ax.get_lines()}
    np.testing.assert_array_equal(lines["UAV 2"].get_xdata(), res.positions[1, :, 1, 0])
    np.testing.assert_array_equal(lines["UAV 3"].get_ydata(), res.positions[1, :, 2, 1])
    circle = lines["$R_l$ = 1000 m"]
    np.testing.assert_allclose(np.hypot(circle.get_xdata(), circle.get_ydata()), 1000.0)
    assert "emitter" in lines
    ax = plot_rmse(res, ax=axes[1])
    assert ax.get_yscale() == "log"
    data = {ln.get_label(): ln.get_ydata() for ln in ax.get_lines()}
    np.testing.assert_array_equal(data["RMSE straight"], res.rmse)
    np.testing.assert_array_equal(data["CRLB straight"], res.crlb_bound)
    ax = plot_subtended(res, ax=axes[2])
    ys = [ln.get_ydata() for ln in ax.get_lines()][:3]
    np.testing.assert_allclose(np.stack(ys, -1), np.rad2deg(res.subtended))
    plt.close(fig)
    paths = save_simulation_plots(res, tmp_path, prefix="x_")
    assert sorted(p.name for p in paths) == ["x_paths.png", "x_rmse.png", "x_subtended.png"]
