"""Log-log plots of the scaling tables (``aoaswarm bench ... --plot PATH``, issue 15).

Input: the JSON object of ``aoaswarm bench`` (benchmark name -> figures). Panels are drawn for
what is there: ``scaling.decision`` (decision time vs M), ``scaling.monte_carlo`` (simulation
time vs runs), and the Fisher rate vs batch size from ``scaling.fisher`` or
``fisher.scaling``.
"""

from __future__ import annotations

from pathlib import Path


def scaling_panels(results: dict) -> list[str]:
    """Names of the panels that ``results`` has data for."""
    sc = results.get("scaling") or {}
    panels = [k for k in ("decision", "monte_carlo") if sc.get(k)]
    if sc.get("fisher") or (results.get("fisher") or {}).get("scaling"):
        panels.append("fisher")
    return panels


def plot_scaling(results: dict, path) -> Path:
    """Draw the scaling panels of ``results`` into ``path`` (PNG/PDF/SVG by suffix).

    Raises :class:`~aoaswarm.errors.InputError` when ``results`` holds no scaling table.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..errors import InputError

    panels = scaling_panels(results)
    if not panels:
        raise InputError(
            "--plot: these benchmarks give no scaling table (run `bench scaling` or `bench fisher`)"
        )
    sc = results.get("scaling") or {}
    fig, axes = plt.subplots(1, len(panels), figsize=(4.6 * len(panels), 3.8), squeeze=False)
    for ax, name in zip(axes[0], panels, strict=True):
        if name == "decision":
            rows = sc["decision"]
            m = [r["uavs"] for r in rows]
            ax.loglog(m, [r["crto_fast_s"] for r in rows], "o-", label="CRTO fast")
            dc = [r for r in rows if r.get("dcag_s") is not None]
            if dc:
                ax.loglog([r["uavs"] for r in dc], [r["dcag_s"] for r in dc], "s-", label="DCAG")
            ax.set_xlabel("swarm size M")
            ax.set_ylabel("one swarm decision [s]")
            ax.set_xticks(m)
            ax.set_xticklabels([str(v) if v in (2, 4, 8, 16) else "" for v in m])
        elif name == "monte_carlo":
            rows = sc["monte_carlo"]
            n = [r["runs"] for r in rows]
            ax.loglog(n, [r["wall_s"] for r in rows], "o-", label="wall")
            ax.loglog(n, [r["cpu_s"] for r in rows], "^--", label="CPU")
            ax.set_xlabel(f"Monte Carlo runs ({rows[0]['steps']} steps, M = 3)")
            ax.set_ylabel("simulation time [s]")
        else:
            rows = sc.get("fisher") or results["fisher"]["scaling"]
            b = [r["configs"] for r in rows]
            for key, style in (
                ("public", "o-"),
                ("numpy", "v:"),
                ("chunked", "^--"),
                ("compiled", "s-"),
            ):
                ax.loglog(b, [r[key] for r in rows], style, label=key)
            ax.set_xlabel("batch size (configurations, M = 8)")
            ax.set_ylabel("receiver evaluations / CPU-s")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    out = Path(path)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
