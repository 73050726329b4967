"""``aoaswarm locate``: emitter position from bearings (PLE, BC-PLE, WIV or ML)."""

from __future__ import annotations

import math
import sys

import numpy as np

from ._common import (
    UsageError,
    add_noise_options,
    emit_json,
    noise_from_args,
    parse_floats,
    parse_points,
    parse_positive,
)

METHODS = ("ple", "bc_ple", "wiv", "ml")


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "locate",
        help="estimate the emitter position from bearings",
        description=(
            "Estimate the emitter position from one bearing per sensor (mean of --samples "
            "samples each). Bearings are radians counter-clockwise from +x unless "
            "--bearings-deg. Noise: the paper's range-dependent model (--a, --snr0, --r0)."
        ),
    )
    p.add_argument(
        "--sensors", nargs="+", required=True, metavar="X,Y", help="sensor positions [m]"
    )
    p.add_argument("--bearings", required=True, metavar="B1,B2,...", help="one per sensor")
    p.add_argument("--bearings-deg", action="store_true", help="bearings are in degrees")
    p.add_argument("--method", choices=METHODS, default="ml", help="estimator (default ml)")
    p.add_argument("--samples", default="1", metavar="N", help="samples per bearing (default 1)")
    add_noise_options(p, variance_term=False)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def run(args) -> int:
    from ..estimators import bc_ple, ml, ple, wiv

    sensors = parse_points(args.sensors, option="--sensors")
    bearings = parse_floats(args.bearings, option="--bearings")
    if bearings.shape[0] != sensors.shape[0]:
        raise UsageError(
            f"--bearings: got {bearings.shape[0]} bearings for {sensors.shape[0]} sensors"
        )
    if args.bearings_deg:
        bearings = np.deg2rad(bearings)
    n = parse_positive(args.samples, "--samples", integer=True)
    noise = noise_from_args(args)
    if args.method == "ple":
        res = ple(sensors, bearings, noise=noise, samples=n)
    elif args.method == "bc_ple":
        res = bc_ple(sensors, bearings, noise=noise, samples=n)
    elif args.method == "wiv":
        res = wiv(sensors, bearings, noise=noise, samples=n)
    else:
        res = ml(sensors, bearings, noise=noise, samples=n)
    out = {
        "x": res.x,
        "cov": res.cov,
        "success": bool(res.success),
        "method": args.method,
        "n_iter": int(res.n_iter),
    }
    why = degenerate_why(sensors, bearings, res)
    out["degenerate"], out["why"] = why is not None, why
    if args.json:
        emit_json(out)
        return 0
    x = res.x
    sd = np.sqrt(np.diag(res.cov)) if np.all(np.isfinite(res.cov)) else (math.inf, math.inf)
    sys.stdout.write(
        f"method {args.method}: x = ({x[0]:.3f}, {x[1]:.3f}) m, "
        f"std = ({sd[0]:.3f}, {sd[1]:.3f}) m, success {bool(res.success)} ({res.message}), "
        f"{int(res.n_iter)} iterations\n"
    )
    if why is not None:
        sys.stderr.write(f"aoaswarm locate: degenerate geometry: {why}\n")
    return 0


def degenerate_why(sensors, bearings, res) -> str | None:
    """Why the bearings cannot fix the emitter (None when they can)."""
    from ..estimators._common import DEGENERATE

    if np.unique(sensors, axis=0).shape[0] == 1:
        return "one sensor position: a single line of bearing does not fix the range along it"
    if np.all(np.abs(np.sin(bearings - bearings[0])) <= 1e-9):
        return (
            "every line of bearing is parallel (collinear sensors and emitter): the position "
            "along the lines is not determined"
        )
    if int(np.max(res.status)) == DEGENERATE or not np.all(np.isfinite(res.x)):
        return f"the estimator reports a singular or degenerate geometry ({res.message})"
    return None
