"""Plots of simulation results: paths, RMSE with the CRLB bound, subtended angles, safety.

Every function takes ``ax=`` (a new figure when None) and returns the axes; matplotlib is
imported lazily. ``result`` is a :class:`~aoaswarm.sim.SimulationResult`.
"""

from __future__ import annotations

import numpy as np


def _axes(ax, figsize=(6.0, 4.5)):
    if ax is not None:
        return ax
    import matplotlib.pyplot as plt

    _, ax = plt.subplots(figsize=figsize)
    return ax


def plot_paths(result, *, run: int = 0, ax=None, show_estimate: bool = True):
    """UAV paths of one run: start (circle) and end (square) marks, emitter, R_l circle.

    Parameters
    ----------
    run : int
        Position of the run in ``result`` (not its global index).
    show_estimate : bool
        Also draw the estimate track (dashed).
    """
    ax = _axes(ax, (6.0, 6.0))
    pos = result.positions[run]  # (K+1, M, 2)
    emitter = result.emitter[run]
    r_low = result.scenario.constraints.r_low
    for i in range(pos.shape[1]):
        (line,) = ax.plot(pos[:, i, 0], pos[:, i, 1], lw=1.5, label=f"UAV {i + 1}")
        ax.plot(*pos[0, i], "o", color=line.get_color(), ms=6)
        ax.plot(*pos[-1, i], "s", color=line.get_color(), ms=6)
    ax.plot(emitter[:, 0], emitter[:, 1], "k-", lw=1)
    ax.plot(*emitter[-1], "k*", ms=12, label="emitter")
    t = np.linspace(0.0, 2.0 * np.pi, 200)
    ax.plot(
        emitter[-1, 0] + r_low * np.cos(t),
        emitter[-1, 1] + r_low * np.sin(t),
        "k:",
        lw=1,
        label=f"$R_l$ = {r_low:g} m",
    )
    if show_estimate:
        est = result.estimates[run, :, :2]
        ax.plot(est[:, 0], est[:, 1], "--", color="0.5", lw=1, label="estimate")
        span = np.concatenate([pos.reshape(-1, 2), emitter])
        lo, hi = span.min(axis=0), span.max(axis=0)
        pad = 0.1 * (hi - lo).max() + r_low
        ax.set_xlim(lo[0] - pad, hi[0] + pad)
        ax.set_ylim(lo[1] - pad, hi[1] + pad)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    b = int(result.run_index[run])
    ax.set_title(f"{result.scenario.name}: {result.planner} paths (run {b})")
    ax.legend(loc="best", fontsize="small")
    return ax


def plot_rmse(result, *, ax=None, label: str | None = None, bound: bool = True):
    """RMSE over runs per step with the CRLB bound, log y axis."""
    ax = _axes(ax)
    k = np.arange(1, result.steps + 1)
    name = label or result.planner
    (line,) = ax.semilogy(k, result.rmse, lw=1.5, label=f"RMSE {name}")
    if bound:
        ax.semilogy(k, result.crlb_bound, "--", color=line.get_color(), lw=1, label=f"CRLB {name}")
    ax.set_xlabel("step k")
    ax.set_ylabel("position error [m]")
    ax.set_title(f"{result.scenario.name}: RMSE over {result.runs} runs")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(loc="best", fontsize="small")
    return ax


def plot_subtended(result, *, ax=None, reference_deg=(90.0,)):
    """Mean subtended angle of every UAV pair per step [deg] (paper Fig. 12b)."""
    from ..sim.results import pair_labels

    ax = _axes(ax)
    k = np.arange(1, result.steps + 1)
    deg = np.rad2deg(result.subtended)
    for p, name in enumerate(pair_labels(result.n_uavs)):
        ax.plot(k, deg[:, p], lw=1.5, label=rf"$\varphi_{{{name.replace('-', '')}}}$")
    for ref in reference_deg or ():
        ax.axhline(ref, color="k", ls=":", lw=1)
    ax.set_xlabel("step k")
    ax.set_ylabel("subtended angle [deg]")
    ax.set_ylim(0.0, 180.0)
    ax.set_title(f"{result.scenario.name}: subtended angles ({result.planner})")
    ax.legend(loc="best", fontsize="small")
    return ax


def plot_safety(result, *, ax=None):
    """Minimum pair distance and minimum true range over each step, on the true paths.

    Per run the extremes of step ``t`` include the segment into ``t``
    (:mod:`aoaswarm.sim.safety`); drawn over runs as the minimum (solid) and the median
    (dashed), with :math:`c_l` and :math:`R_l` (dotted). Log y axis.
    """
    ax = _axes(ax)
    sf = result.safety
    c = result.scenario.constraints
    k = np.arange(result.steps + 1)
    series = [("true range", sf.step_min_range_m, c.r_low, "R_l")]
    if result.n_uavs >= 2:
        series.insert(0, ("pair distance", sf.step_min_pair_distance_m, c.c_low, "c_l"))
    for name, data, bound, sym in series:
        (line,) = ax.semilogy(k, data.min(axis=0), lw=1.5, label=f"min {name} (min over runs)")
        ax.semilogy(
            k,
            np.median(data, axis=0),
            "--",
            lw=1,
            color=line.get_color(),
            label=f"min {name} (median)",
        )
        ax.axhline(bound, color=line.get_color(), ls=":", lw=1, label=f"${sym}$ = {bound:g} m")
    ax.set_xlabel("step k")
    ax.set_ylabel("distance [m]")
    ax.set_title(
        f"{result.scenario.name}: safety of {result.planner} ({sf.violating_runs}/{result.runs} "
        "runs violating)"
    )
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(loc="best", fontsize="small")
    return ax


def save_simulation_plots(result, out_dir, *, prefix: str = "") -> list:
    """Write ``paths.png``, ``rmse.png``, ``subtended.png`` and ``safety.png`` (with
    ``prefix``); return the paths."""
    from pathlib import Path

    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    plots = (
        ("paths", plot_paths),
        ("rmse", plot_rmse),
        ("subtended", plot_subtended),
        ("safety", plot_safety),
    )
    for name, fn in plots:
        if name == "subtended" and result.n_uavs < 2:
            continue
        fig, ax = plt.subplots(figsize=(6.0, 6.0 if name == "paths" else 4.5))
        fn(result, ax=ax)
        fig.tight_layout()
        path = out / f"{prefix}{name}.png"
        fig.savefig(path, dpi=120)
        plt.close(fig)
        written.append(path)
    return written
