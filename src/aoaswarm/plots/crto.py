"""CRTO decision time against the swarm size (the paper's Fig. 13d, and our solvers).

Data come from :func:`aoaswarm.planners.crto.bench.bench_crto`. The paper's CRTO and DCAG
times are drawn for reference, at the only two swarm sizes it states (M = 2 and 8), and
labelled as measured on its hardware (an Intel i7-6500U).
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError
from ..planners.crto.bench import PAPER_TIMES_S

_STYLE = {
    "exhaustive": {"marker": "s", "color": "tab:red"},
    "evolutionary": {"marker": "^", "color": "tab:orange"},
    "fast": {"marker": "o", "color": "tab:blue"},
}
_PAPER_STYLE = {
    "crto": {"marker": "X", "color": "black", "label": "paper CRTO, i7-6500U"},
    "dcag": {"marker": "D", "color": "tab:green", "label": "paper DCAG, i7-6500U"},
}


def _rows(bench) -> list[dict]:
    rows = bench["crto"] if isinstance(bench, dict) else bench
    rows = list(rows)
    for r in rows:
        if not {"uavs", "solver", "decision_time_s"} <= set(r):
            raise InputError(
                f"`bench` rows need 'uavs', 'solver' and 'decision_time_s', got {sorted(r)}"
            )
    return rows


def plot_decision_times(bench, *, ax=None, paper: bool = True):
    """Decision time per swarm decision against M, one line per solver, log y axis.

    Parameters
    ----------
    bench : dict or list of dict
        ``bench_crto(...)`` (``{"crto": rows}``) or its rows (``uavs``, ``solver``,
        ``decision_time_s``).
    ax : matplotlib.axes.Axes, optional
    paper : bool
        Mark the paper's CRTO (1.28 s, 29.12 s) and DCAG (2.64e-3 s, 1.65e-2 s) times at
        M = 2 and 8.

    Returns
    -------
    matplotlib.axes.Axes
    """
    rows = _rows(bench)
    if ax is None:
        import matplotlib.pyplot as plt

        _, ax = plt.subplots()
    solvers = [s for s in _STYLE if any(r["solver"] == s for r in rows)]
    solvers += sorted({r["solver"] for r in rows} - set(solvers))
    for s in solvers:
        pts = sorted((r["uavs"], r["decision_time_s"]) for r in rows if r["solver"] == s)
        m, t = np.array(pts, dtype=float).T
        ax.plot(m, t, label=f"{s} (ours)", **_STYLE.get(s, {"marker": "."}))
    if paper:
        for key, times in PAPER_TIMES_S.items():
            m = np.array(sorted(times), dtype=float)
            ax.plot(
                m, [times[int(k)] for k in m], linestyle="none", markersize=9, **_PAPER_STYLE[key]
            )
    ax.set_yscale("log")
    ax.set_xlabel("number of UAVs M")
    ax.set_ylabel("decision time per step [s]")
    ax.legend(fontsize="small")
    ax.grid(True, which="both", alpha=0.3)
    return ax
