"""``aoaswarm demo``: the main job on the built-in default scenario (``make demo``).

For now: the CRLB of the paper's 3-UAV start (UAVs at (-9600, -5000), (-10000, -5000),
(-10000, -5400), emitter at the origin, N = 50 bearing samples per UAV) and the figures of the
static analysis: Fig. 2, Fig. 3 and a CRLB map, written to ``--out``.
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


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "demo",
        help="CRLB of the paper's 3-UAV start and the static-analysis figures",
        description="Print the CRLB of the paper's 3-UAV starting geometry (N = 50) and "
        "write fig2_det_m2.png, fig3_det_m3.png and crlb_map.png to --out.",
    )
    p.add_argument("--out", default="out", help="output folder (default out)")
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


def run(args) -> int:
    from ..core import fisher
    from ..core.noise import RangeDependentNoise

    out = Path(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"--out: cannot create {str(out)!r}: {exc.strerror or exc}") from None
    J = fisher.fim(PAPER_3UAV, EMITTER, RangeDependentNoise(), samples=SAMPLES)
    P = fisher.crlb_of(J)
    trace = float(fisher.criterion_of(J))
    files = _figures(out)
    if args.json:
        emit_json(
            {"fim": J, "crlb": P, "trace": trace, "rmse_bound": math.sqrt(trace), "files": files}
        )
        return 0
    rows = "\n".join(f"  [{r[0]: .6e}  {r[1]: .6e}]" for r in P)
    sys.stdout.write(
        "Paper 3-UAV start: UAVs at (-9600,-5000), (-10000,-5000), (-10000,-5400) m, "
        f"emitter (0, 0), N = {SAMPLES} samples, a = 0.01, SNR0 = 10, r0 = 1000 m\n"
        f"CRLB [m^2]:\n{rows}\n"
        f"tr CRLB = {trace:.6g} m^2, RMSE bound sqrt(tr CRLB) = {math.sqrt(trace):.2f} m\n"
        + "".join(f"wrote {f}\n" for f in files)
    )
    return 0
