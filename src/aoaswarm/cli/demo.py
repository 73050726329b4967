"""``aoaswarm demo``: the main job on the built-in default scenario (``make demo``).

1. The CRLB of the paper's 3-UAV start (UAVs at (-9600, -5000), (-10000, -5000),
   (-10000, -5400), emitter at the origin, N = 50 bearing samples per UAV) and the figures of
   the static analysis: Fig. 2, Fig. 3 and a CRLB map.
2. The closed-loop Monte Carlo simulation of the ``paper-2uav`` preset with the straight-line
   planner and, where installed, CRTO: ``sim_<planner>.nc`` results, ``sim_<planner>_paths.png``,
   ``_rmse.png``, ``_subtended.png``, ``_safety.png``, and ``sim_rmse.png`` comparing the
   planners. The demo uses ``--runs`` (default 50, ours: the paper's 1000 take minutes) of the
   preset's 200 steps.

Everything is written to ``--out``.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np

from ._common import UsageError, emit_json

PAPER_3UAV = np.array([[-9600.0, -5000.0], [-10000.0, -5000.0], [-10000.0, -5400.0]])
EMITTER = np.zeros(2)
SAMPLES = 50
MAP_EXTENT = (-14000.0, 4000.0, -9000.0, 5000.0)
#: Monte Carlo runs of the demo simulations (ours; the paper's 1000 take minutes)
DEMO_RUNS = 50
SIM_PRESET = "paper-2uav"


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "demo",
        help="CRLB of the paper's 3-UAV start and the static-analysis figures",
        description="Print the CRLB of the paper's 3-UAV starting geometry (N = 50) and "
        "write fig2_det_m2.png, fig3_det_m3.png and crlb_map.png to --out.",
    )
    p.add_argument("--out", default="out", help="output folder (default out)")
    p.add_argument(
        "--runs", type=int, default=DEMO_RUNS, help=f"Monte Carlo runs (default {DEMO_RUNS})"
    )
    p.add_argument("--steps", type=int, help="steps per run (default: the preset's, 200)")
    p.add_argument("--no-sim", action="store_true", help="static analysis only")
    p.add_argument("--quiet", action="store_true", help="no progress bars on stderr")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def _figures(out: Path) -> list[str]:
    from matplotlib.figure import Figure

    from ..core.noise import RangeDependentNoise
    from ..plots import det_figure, plot_crlb_map

    written = []
    for m, name in ((2, "fig2_det_m2.png"), (3, "fig3_det_m3.png")):
        fig = Figure(figsize=(11, 4.5))
        axes = (fig.add_subplot(1, 2, 1, projection="3d"), fig.add_subplot(1, 2, 2))
        det_figure(m, axes=axes)
        fig.suptitle(f"Fig. {m}: det J for M = {m} equal ranges (c0 = 2, d0 = 1)")
        fig.savefig(out / name, dpi=110)
        written.append(str(out / name))
    fig = Figure(figsize=(7, 5.5))
    plot_crlb_map(
        PAPER_3UAV,
        RangeDependentNoise(),
        extent=MAP_EXTENT,
        samples=SAMPLES,
        emitter=EMITTER,
        ax=fig.add_subplot(),
    )
    fig.savefig(out / "crlb_map.png", dpi=110, bbox_inches="tight")
    written.append(str(out / "crlb_map.png"))
    return written


def demo_planners() -> list[str]:
    """The planners the demo simulates: straight line, and CRTO where installed."""
    from importlib.util import find_spec

    names = ["straight"]
    if find_spec("aoaswarm.planners.crto") is not None:
        names.append("crto")
    return names


def _simulations(out: Path, *, runs: int, steps: int | None, progress: bool):
    """Run the 2-UAV preset per planner; write results and plots; return results and files."""
    from matplotlib.figure import Figure

    from ..plots.sim import plot_rmse, save_simulation_plots
    from ..sim import preset, run_simulation

    sc = preset(SIM_PRESET).with_updates(runs=runs, **({"steps": steps} if steps else {}))
    results, files = {}, []
    for name in demo_planners():
        path = out / f"sim_{name}.nc"
        res = run_simulation(sc, planner=name, progress=progress, results_path=path)
        results[name] = (res, path)
        files.append(str(path))
        files += [str(f) for f in save_simulation_plots(res, out, prefix=f"sim_{name}_")]
    fig = Figure(figsize=(6.5, 4.5))
    ax = fig.add_subplot()
    for name, (res, _) in results.items():
        plot_rmse(res, ax=ax, label=name)
    ax.set_title(f"{SIM_PRESET}: RMSE over {runs} runs and CRLB bounds")
    fig.tight_layout()
    fig.savefig(out / "sim_rmse.png", dpi=120)
    files.append(str(out / "sim_rmse.png"))
    return results, files


def run(args) -> int:
    from ..core import fisher
    from ..core.noise import RangeDependentNoise

    if args.runs < 1:
        raise UsageError(f"--runs: must be >= 1, got {args.runs}")
    if args.steps is not None and args.steps < 1:
        raise UsageError(f"--steps: must be >= 1, got {args.steps}")
    out = Path(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"--out: cannot create {str(out)!r}: {exc.strerror or exc}") from None
    J = fisher.fim(PAPER_3UAV, EMITTER, RangeDependentNoise(), samples=SAMPLES)
    P = fisher.crlb_of(J)
    trace = float(fisher.criterion_of(J))
    files = _figures(out)
    sims = {}
    if not args.no_sim:
        sims, sim_files = _simulations(
            out, runs=args.runs, steps=args.steps, progress=not args.quiet
        )
        files += sim_files
    if args.json:
        summaries = {name: res.summary(path) for name, (res, path) in sims.items()}
        emit_json(
            {"fim": J, "crlb": P, "trace": trace, "rmse_bound": math.sqrt(trace), "files": files,
             "simulations": summaries}
        )  # fmt: skip
        return 0
    rows = "\n".join(f"  [{r[0]: .6e}  {r[1]: .6e}]" for r in P)
    sys.stdout.write(
        "Paper 3-UAV start: UAVs at (-9600,-5000), (-10000,-5000), (-10000,-5400) m, "
        f"emitter (0, 0), N = {SAMPLES} samples, a = 0.01, SNR0 = 10, r0 = 1000 m\n"
        f"CRLB [m^2]:\n{rows}\n"
        f"tr CRLB = {trace:.6g} m^2, RMSE bound sqrt(tr CRLB) = {math.sqrt(trace):.2f} m\n"
        + "".join(_sim_line(name, res) for name, (res, _) in sims.items())
        + "".join(f"wrote {f}\n" for f in files)
    )
    return 0


def _sim_line(name: str, res) -> str:
    sub = ", ".join(f"{v:.0f}" for v in np.rad2deg(res.subtended[-1]))
    return (
        f"{SIM_PRESET}, {name}: {res.runs} runs x {res.steps} steps, final RMSE "
        f"{res.final_rmse:.3g} m (CRLB bound {res.crlb_bound[-1]:.3g} m), final subtended "
        f"angle {sub} deg, {res.decision_time_s:.2g} s per decision\n"
    )
