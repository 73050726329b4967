"""Plots hold the result's data (Agg backend)."""

import matplotlib.pyplot as plt
import numpy as np

from aoaswarm.plots.sim import (
    plot_paths,
    plot_rmse,
    plot_safety,
    plot_subtended,
    save_simulation_plots,
)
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
    names = ["x_paths.png", "x_rmse.png", "x_safety.png", "x_subtended.png"]
    assert sorted(p.name for p in paths) == names


def test_safety_plot_shows_the_true_path_extremes(small3):
    res = run_simulation(small3)
    fig, ax = plt.subplots()
    assert plot_safety(res, ax=ax) is ax
    lines = {ln.get_label(): ln for ln in ax.get_lines()}
    k = np.arange(res.steps + 1)
    pos, emit = res.positions, res.emitter
    # at the steps the plotted minima are at most the point values, and along the segments
    # the closest approach: check against dense sampling of every segment
    s = np.linspace(0.0, 1.0, 401)[:, None, None, None, None]
    path = pos[:, :-1] + s * (pos[:, 1:] - pos[:, :-1])  # (S, B, K, M, 2)
    rng = np.linalg.norm(path - emit[:, :-1, None, :], axis=-1).min(axis=(0, 3))  # (B, K)
    d = np.linalg.norm(path[..., [0, 0, 1], :] - path[..., [1, 2, 2], :], axis=-1)
    pair = d.min(axis=(0, 3))
    for name, dense, first in (
        ("true range", rng, np.linalg.norm(pos[:, 0] - emit[:, 0, None], axis=-1).min(-1)),
        (
            "pair distance",
            pair,
            np.linalg.norm(pos[:, 0, [0, 0, 1]] - pos[:, 0, [1, 2, 2]], axis=-1).min(-1),
        ),
    ):
        want = np.concatenate([first[:, None], dense], axis=1)
        lo, med = lines[f"min {name} (min over runs)"], lines[f"min {name} (median)"]
        np.testing.assert_array_equal(lo.get_xdata(), k)
        np.testing.assert_allclose(lo.get_ydata(), want.min(0), rtol=0, atol=0.01)
        np.testing.assert_allclose(med.get_ydata(), np.median(want, 0), rtol=0, atol=0.01)
    assert lines["$c_l$ = 200 m"].get_ydata()[0] == 200.0
    assert lines["$R_l$ = 1000 m"].get_ydata()[0] == 1000.0
    assert ax.get_yscale() == "log"
    plt.close(fig)
