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
    p.add_argument("--json", action="store_true", help="print one JSON object")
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
    results = {}
    for name in names:
        sys.stderr.write(f"bench {name}{' (quick)' if args.quick else ''} ...\n")
        results.update(run_benchmarks([name], quick=args.quick))
    if args.json:
        emit_json(results)
        return 0
    for name, figures in results.items():
        sys.stdout.write(f"{name}:\n")
        items = figures.items() if isinstance(figures, dict) else [("result", figures)]
        for key, value in items:
            sys.stdout.write(f"  {key}: {_fmt(value)}\n")
    return 0
