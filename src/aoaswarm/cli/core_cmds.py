"""``aoaswarm crlb``, ``aoaswarm geometry``, ``aoaswarm map``: the numerical core at the shell.

    aoaswarm crlb --sensors -9600,-5000 -10000,-5000 -10000,-5400 --emitter 0,0 --samples 50
    aoaswarm geometry --ranges 5000,5200,5400 --json
    aoaswarm map --sensors -9600,-5000 -10000,-5000 --out map.png --extent -15000,5000,-1e4,1e4

Noise: the paper's range-dependent model, ``--a`` (paper 0.01), ``--snr0`` and ``--r0`` (our
defaults 10 and 1000 m; the paper gives none). Angles print in degrees.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np

from ._common import (
    MAX_COORDINATE_M,
    UsageError,
    add_noise_options,
    emit_json,
    noise_from_args,
    parse_floats,
    parse_point,
    parse_points,
    parse_positive,
)


def _sensors(args) -> np.ndarray:
    return parse_points(args.sensors, option="--sensors")


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "crlb",
        help="Fisher information and CRLB of one swarm-emitter geometry",
        description="Fisher information matrix, CRLB, tr CRLB (eq. 15) and det FIM of the "
        "emitter position for sensors at --sensors. Positions in metres.",
    )
    p.add_argument("--sensors", nargs="+", required=True, metavar="X,Y", help="sensors [m]")
    p.add_argument("--emitter", required=True, metavar="X,Y", help="emitter [m]")
    p.add_argument("--samples", default="1", metavar="N", help="samples per sensor (default 1)")
    add_noise_options(p)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run_crlb)

    p = subparsers.add_parser(
        "geometry",
        help="optimal bearings for fixed ranges (paper sec. III)",
        description="Bearings maximising det J for receivers at the given ranges "
        "(phi_1 = 0; each angle is defined modulo 180 deg); det FIM for one sample each.",
    )
    p.add_argument("--ranges", required=True, metavar="R1,R2,...", help="ranges [m]")
    add_noise_options(p)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run_geometry)

    p = subparsers.add_parser(
        "map",
        help="map of sqrt(tr CRLB) over emitter positions (PNG/PDF/SVG)",
        description="Write a map of the position error bound sqrt(tr CRLB) [m] over a grid of "
        "emitter positions for a fixed swarm, on a log colour scale.",
    )
    p.add_argument("--sensors", nargs="+", required=True, metavar="X,Y", help="sensors [m]")
    p.add_argument("--out", required=True, metavar="FILE", help="image file (.png, .pdf, .svg)")
    p.add_argument(
        "--extent",
        metavar="XMIN,XMAX,YMIN,YMAX",
        help="grid bounds [m] (default: a square 3x the swarm's span, at least 6 km)",
    )
    p.add_argument("--resolution", default="200", metavar="N", help="grid points (default 200)")
    p.add_argument("--samples", default="1", metavar="N", help="samples per sensor (default 1)")
    p.add_argument("--emitter", metavar="X,Y", help="mark an emitter position")
    add_noise_options(p)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run_map)


def _matrix(m) -> str:
    return "\n".join("  [" + "  ".join(f"{v: .6e}" for v in row) + "]" for row in m)


def run_crlb(args) -> int:
    from ..core import fisher

    sensors = _sensors(args)
    emitter = np.array(parse_point(args.emitter, option="--emitter"))
    samples = parse_positive(args.samples, "--samples", integer=True)
    same = np.flatnonzero(np.all(sensors == emitter, axis=-1))
    if same.size:
        raise UsageError(
            f"--emitter: coincides with --sensors entry {int(same[0]) + 1} "
            "(the bearing is undefined)"
        )
    noise = noise_from_args(args)
    vt = not args.no_variance_term
    J = fisher.fim(sensors, emitter, noise, samples=samples, variance_term=vt)
    P = fisher.crlb_of(J)
    trace = float(fisher.criterion_of(J, "trace"))
    det = float(max(fisher.det_of(J), 0.0))
    why = None if math.isfinite(trace) else singular_why(sensors, emitter)
    if args.json:
        emit_json(
            {
                "fim": J,
                "crlb": P,
                "trace": trace,
                "det_fim": det,
                "singular": why is not None,
                "why": why,
            }
        )
        return 0
    rmse = math.sqrt(trace) if math.isfinite(trace) else math.inf
    sys.stdout.write(
        f"{len(sensors)} sensors, emitter ({emitter[0]:g}, {emitter[1]:g}) m, N = {samples}, "
        f"variance term {'on' if vt else 'off'}\n"
        f"FIM [1/m^2]:\n{_matrix(J)}\nCRLB [m^2]:\n{_matrix(P)}\n"
        f"tr CRLB = {trace:.6g} m^2 (RMSE bound {rmse:.6g} m)\n"
        f"det FIM = {det:.6g}\n"
    )
    if why is not None:
        sys.stderr.write(f"aoaswarm crlb: singular information matrix: {why}\n")
    return 0


def singular_why(sensors, emitter) -> str:
    """Why the Fisher information of ``sensors`` (M, 2) about ``emitter`` (2,) is singular."""
    d = np.asarray(emitter)[None, :] - sensors
    phi = np.arctan2(d[:, 1], d[:, 0])
    distinct = np.unique(sensors, axis=0).shape[0]
    if distinct == 1:
        return (
            "one sensor position: a single line of bearing does not fix the range along it "
            "(the FIM has rank 1; the CRLB is infinite)"
        )
    if np.all(np.abs(np.sin(phi - phi[0])) <= 1e-9):
        return (
            "the sensors and the emitter are collinear: every line of bearing is the same "
            "line, so the position along it is not observable (the FIM has rank 1)"
        )
    return (
        "the information matrix is numerically singular (det FIM <= 1e-12 (tr FIM)^2 / 4): "
        "the lines of bearing are nearly parallel or the ranges too large"
    )


#: shortest range [m] --ranges accepts (r^4 of the noise model stays a normal float)
MIN_RANGE_M = 1e-3


def run_geometry(args) -> int:
    from ..core import geometry

    ranges = parse_floats(args.ranges, option="--ranges")
    if np.any(ranges < MIN_RANGE_M) or np.any(ranges > MAX_COORDINATE_M):
        raise UsageError(
            f"--ranges: must be in [{MIN_RANGE_M:g}, {MAX_COORDINATE_M:g}] [m], got {args.ranges!r}"
        )
    res = geometry.optimal_angles(
        ranges, noise_from_args(args), variance_term=not args.no_variance_term
    )
    out = {
        "angles_deg": res.angles_deg,
        "det_fim": res.det,
        "tight": res.tight,
        "case": res.case,
    }
    if args.json:
        emit_json(out)
        return 0
    angles = ", ".join(f"{a:.4f}" for a in res.angles_deg)
    sys.stdout.write(
        f"ranges [m]: {', '.join(f'{r:g}' for r in ranges)}\n"
        f"optimal bearings [deg] (phi_1 = 0, each modulo 180): {angles}\n"
        f"max det FIM (one sample each) = {res.det:.6g}\n"
        f"case: {res.case}; tight frame (Z = 0): {'yes' if res.tight else 'no'}"
        + ("" if res.tight else f" (residual |Z| = {res.residual:.6g})")
        + "\n"
    )
    return 0


_FORMATS = (".png", ".pdf", ".svg")


def run_map(args) -> int:
    from ..plots.maps import crlb_map_data, draw_crlb_map

    sensors = _sensors(args)
    out = Path(args.out)
    if out.suffix.lower() not in _FORMATS:
        raise UsageError(f"--out: unsupported image format {out.suffix!r} (use .png, .pdf, .svg)")
    if out.exists() and out.is_dir():
        raise UsageError(f"--out: {str(out)!r} is a directory")
    extent = None
    if args.extent is not None:
        extent = parse_floats(args.extent, option="--extent")
        if (
            extent.shape != (4,)
            or not (extent[0] < extent[1] and extent[2] < extent[3])
            or np.any(np.abs(extent) > MAX_COORDINATE_M)
        ):
            raise UsageError(
                f"--extent: expected XMIN,XMAX,YMIN,YMAX [m] with min < max, within "
                f"+-{MAX_COORDINATE_M:g} m, got {args.extent!r}"
            )
    resolution = parse_positive(args.resolution, "--resolution", integer=True)
    if resolution < 2 or resolution > 4000:
        raise UsageError(f"--resolution: must be in 2..4000, got {args.resolution!r}")
    samples = parse_positive(args.samples, "--samples", integer=True)
    emitter = None if args.emitter is None else parse_point(args.emitter, option="--emitter")
    noise = noise_from_args(args)

    from matplotlib.figure import Figure

    data = crlb_map_data(
        sensors,
        noise,
        extent=extent,
        resolution=resolution,
        samples=samples,
        variance_term=not args.no_variance_term,
    )
    fig = Figure(figsize=(7, 5.5))
    draw_crlb_map(data, emitter=emitter, ax=fig.add_subplot())
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(out, dpi=120, bbox_inches="tight")
    except OSError as exc:
        raise UsageError(f"--out: cannot write {str(out)!r}: {exc.strerror or exc}") from None
    finite = data.bound[np.isfinite(data.bound)]
    summary = {
        "out": str(out),
        "extent": [data.x[0], data.x[-1], data.y[0], data.y[-1]],
        "shape": list(data.bound.shape),
        "bound_min": float(finite.min()) if finite.size else math.inf,
        "bound_max": float(finite.max()) if finite.size else math.inf,
    }
    if args.json:
        emit_json(summary)
    else:
        sys.stdout.write(
            f"wrote {out}: sqrt(tr CRLB) from {summary['bound_min']:.4g} m to "
            f"{summary['bound_max']:.4g} m over the grid\n"
        )
    return 0
