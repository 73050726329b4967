"""Plots of DCAG training (the paper's Fig. 10): mean deviation per generation, per UAV.

Functions take ``ax=`` (created when omitted) and return the axes; matplotlib is imported
lazily.
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError


def _history_arrays(history, uav, metric):
    rows = sorted((h for h in history if h["uav"] == uav), key=lambda h: h["generation"])
    suffix = "_paper_deg" if metric == "paper" else "_deg"
    if rows and f"train{suffix}" not in rows[0]:
        raise InputError(f"`history` has no {metric!r} deviation (paper mode only)")
    g = np.array([h["generation"] for h in rows], dtype=float)
    tr = np.array([h[f"train{suffix}"] for h in rows], dtype=float)
    te = np.array([h[f"test{suffix}"] for h in rows], dtype=float)
    return g, tr, te


def plot_training_history(
    history, *, uav: int = 0, baselines: dict | None = None, metric: str = "flown", ax=None
):
    """Train and test mean deviation [deg] of UAV ``uav``'s network against the generation.

    Parameters
    ----------
    history : list of dict
        Rows ``{"generation", "uav", "train_deg", "test_deg"}`` (from training).
    uav : int
        0-based UAV index.
    baselines : dict, optional
        ``{"keep_heading": [...], "toward_emitter": [...]}`` per UAV, drawn as dashed lines.
    metric : {"flown", "paper"}
        ``"flown"``: deviation of the heading the UAV flies (after the turn limit);
        ``"paper"``: the paper's loss, the smaller deviation of the two raw outputs.
    ax : matplotlib Axes, optional
    """
    import matplotlib.pyplot as plt

    if metric not in ("flown", "paper"):
        raise InputError(f"`metric` must be 'flown' or 'paper', got {metric!r}")
    if ax is None:
        _, ax = plt.subplots()
    g, tr, te = _history_arrays(history, uav, metric)
    if g.size == 0:
        raise InputError(f"`history` holds no rows for UAV index {uav}")
    ax.plot(g, tr, label="training set")
    ax.plot(g, te, label="test set")
    if baselines:
        names = {"keep_heading": "keep heading", "toward_emitter": "turn toward emitter"}
        for key, style in (("keep_heading", ":"), ("toward_emitter", "--")):
            if key in baselines:
                ax.axhline(baselines[key][uav], ls=style, color="gray", lw=1, label=names[key])
    if g.max() >= 100:
        ax.set_xscale("symlog", linthresh=1.0)
    ax.set_xlim(0.0, max(g.max(), 1.0))
    ax.set_xlabel("generation")
    ax.set_ylabel("mean deviation [deg]")
    ax.set_title(f"UAV {uav + 1}")
    ax.legend()
    return ax


def plot_training(history, *, baselines: dict | None = None, metric: str = "flown", axes=None):
    """One panel per UAV (the paper's Fig. 10 a, b, ...); returns the array of axes."""
    import matplotlib.pyplot as plt

    uavs = sorted({h["uav"] for h in history})
    if axes is None:
        _, axes = plt.subplots(1, len(uavs), figsize=(4.5 * len(uavs), 3.6), squeeze=False)
        axes = axes[0]
    axes = np.atleast_1d(axes)
    if len(axes) < len(uavs):
        raise InputError(f"`axes` has {len(axes)} panels, the history {len(uavs)} UAVs")
    for a, ax in zip(uavs, axes, strict=False):
        plot_training_history(history, uav=a, baselines=baselines, metric=metric, ax=ax)
    return axes


def save_training_plot(
    history, path, *, baselines: dict | None = None, metric: str = "flown"
) -> None:
    """Write :func:`plot_training` to ``path`` (Agg backend)."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    axes = plot_training(history, baselines=baselines, metric=metric)
    fig = axes[0].figure
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
