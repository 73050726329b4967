"""``aoaswarm bench``: run registered benchmarks (see :mod:`aoaswarm.experiments.bench`).

aoaswarm bench fisher --json     ->  {"fisher": {"receiver_evals_per_s": ..., ...}}
aoaswarm bench all               (every registered benchmark, human-readable)
"""

from __future__ import annotations

import sys

from ._common import emit_json


def register(subparsers) -> None:
    from ..experiments.bench import BENCHMARKS

    names = [*BENCHMARKS, "all"]
    p = subparsers.add_parser(
        "bench",
        help="performance benchmarks (" + ", ".join(names) + ")",
        description="Run benchmarks and print their figures; --json prints one object "
        "keyed by benchmark name. Progress goes to stderr.",
    )
    p.add_argument("names", nargs="+", choices=names, metavar="NAME", help=", ".join(names))
    p.add_argument("--quick", action="store_true", help="small sizes (a smoke test)")
    p.add_argument(
        "--uavs",
        metavar="RANGE",
        help="swarm sizes for the benchmarks that sweep M (crto, dcag), e.g. 2..8 or 2,3,8",
    )
    p.add_argument(
        "--plot",
        metavar="PATH",
        help="also draw the scaling tables (bench scaling, fisher) as log-log plots (PNG/PDF/SVG)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    p.set_defaults(func=run)


def _fmt(value) -> str:
    if isinstance(value, float):
        return f"{value:.4g}"
    if isinstance(value, list | tuple) and len(value) > 6:
        return f"[{len(value)} entries]"
    return str(value)


def run(args) -> int:
    from ..experiments.bench import BENCHMARKS, run_benchmarks

    names = list(BENCHMARKS) if "all" in args.names else list(dict.fromkeys(args.names))
    if args.uavs is not None:
        from ..planners.crto.bench import parse_uavs

        parse_uavs(args.uavs)  # fail before any benchmark runs
    results = {}
    for name in names:
        if not args.quiet:
            sys.stderr.write(f"bench {name}{' (quick)' if args.quick else ''} ...\n")
        options = {"uavs": args.uavs} if args.uavs else None
        results.update(run_benchmarks([name], quick=args.quick, options=options))
    if args.plot:
        from ..plots.bench import plot_scaling

        sys.stderr.write(f"bench: wrote {plot_scaling(results, args.plot)}\n")
    if args.json:
        emit_json(results)
        return 0
    for name, figures in results.items():
        sys.stdout.write(f"{name}:\n")
        items = figures.items() if isinstance(figures, dict) else [("result", figures)]
        for key, value in items:
            sys.stdout.write(f"  {key}: {_fmt(value)}\n")
    return 0
