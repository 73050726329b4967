"""``aoaswarm reproduce``: every figure and table of the paper, and ``report.html``.

    aoaswarm reproduce --quick --out out          # a few minutes on two cores (<= 10)
    aoaswarm reproduce --out full                 # the paper's 1000 Monte Carlo runs
    aoaswarm reproduce --tiny --out t --only fig2,fig12    # test-sized, selected figures

Progress goes to stderr. Ctrl-C (or SIGTERM) keeps the finished figures, writes the report
with them and exits with status 130. A task that fails is reported (on stderr and in the
report) and the others still run; the exit status is then 1.
"""

from __future__ import annotations

import sys

from ._common import UsageError, add_scaleout_options, emit_json


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "reproduce",
        help="reproduce every figure and table of the paper + report.html",
        description="Regenerate the paper's Figs. 2, 3, 10-14 and Table 1 (one PNG and one "
        "data file per panel) and our extras, and write DIR/report.html with the paper's "
        "claims beside our measured values. Without --quick/--tiny: the paper's sizes (1000 "
        "runs, 10000 training generations; ~27 min measured on 2 cores).",
    )
    size = p.add_mutually_exclusive_group()
    size.add_argument(
        "--quick",
        action="store_true",
        help="at most 10 min on 2 cores (1.5-4 min measured): 100 runs, small training set, "
        "checkpoints 0/100/1000, bundled models",
    )
    size.add_argument(
        "--tiny",
        action="store_true",
        help="test-sized run of every task (4 runs x 40 steps, a few generations)",
    )
    p.add_argument("--out", metavar="DIR", help="output folder (required)")
    p.add_argument("--runs", type=int, help="Monte Carlo runs per closed-loop figure")
    p.add_argument("--steps", type=int, help="decisions per run (default: the scenario's)")
    p.add_argument("--seed", type=int, help="root seed (default 2019)")
    p.add_argument(
        "--generations",
        metavar="G1,G2,...",
        help="checkpoints of the paper-mode CMA-ES training flown in Fig. 11 (the last is "
        "its length)",
    )
    p.add_argument(
        "--optimizer",
        choices=("adam", "cmaes"),
        help="training of the improved-mode network (Fig. 10)",
    )
    p.add_argument("--only", metavar="KEY,...", help="run only these tasks (see --list)")
    p.add_argument("--list", action="store_true", help="list the tasks and exit")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="override a scenario field of every closed-loop figure, dotted "
        "(e.g. noise.snr0=20); repeatable",
    )
    p.add_argument(
        "--localization",
        choices=("paper", "preset"),
        default="paper",
        help="estimator of the closed-loop figures: the paper's ML on mean bearings (default) "
        "or the presets' EKF that also uses the scatter of the samples (ours)",
    )
    add_scaleout_options(p)
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    p.add_argument(
        "--json",
        action="store_true",
        help="print one JSON object (report path, tasks, claims) on stdout",
    )
    p.set_defaults(func=run)


def _int_list(text: str, option: str) -> tuple[int, ...]:
    try:
        vals = tuple(int(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise UsageError(f"{option}: expected integers like 0,100,1000, got {text!r}") from None
    if not vals or min(vals) < 0:
        raise UsageError(f"{option}: expected non-negative integers, got {text!r}")
    return vals


def settings_from_args(args):
    """The :class:`~aoaswarm.experiments.reproduce.Settings` the arguments select."""
    from ..experiments.reproduce import FIGURES, settings_for
    from .simulate import _pairs, _value

    profile = "tiny" if args.tiny else ("quick" if args.quick else "full")
    for name in ("runs", "steps", "workers"):
        v = getattr(args, name)
        if v is not None and v < 1:
            raise UsageError(f"--{name}: must be >= 1, got {v}")
    if args.seed is not None and args.seed < 0:
        raise UsageError(f"--seed: must be >= 0, got {args.seed}")
    only = None
    if args.only:
        only = tuple(k.strip() for k in args.only.split(",") if k.strip())
        bad = [k for k in only if k not in FIGURES]
        if bad:
            raise UsageError(f"--only: unknown task {bad[0]!r}; valid: {', '.join(FIGURES)}")
    overrides = tuple((k, _value(v)) for k, v in _pairs(args.set, option="--set").items())
    if overrides:
        from ..sim import preset

        try:
            preset("paper-3uav").with_updates(dict(overrides))
        except ValueError as exc:
            raise UsageError(f"--set: {exc}") from None
    return settings_for(
        profile,
        runs=args.runs,
        steps=args.steps,
        seed=args.seed,
        workers=args.workers,
        scheduler=args.scheduler,
        checkpoints=_int_list(args.generations, "--generations") if args.generations else None,
        optimizer=args.optimizer,
        overrides=overrides or None,
        localization=args.localization,
        only=only,
    )


def run(args) -> int:
    from ..experiments.reproduce import FIGURES, reproduce

    if args.list:
        for key, (desc, _) in FIGURES.items():
            sys.stdout.write(f"{key:<11} {desc}\n")
        return 0
    if not args.out:
        raise UsageError("--out: an output folder is required (e.g. --out out)")
    settings = settings_from_args(args)
    manifest = reproduce(settings, args.out, progress=not args.quiet)
    failed = [t["key"] for t in manifest["tasks"] if t["status"] == "failed"]
    status = 0
    if manifest["interrupted"]:
        status = 130
    elif failed:
        status = 1
    if failed:
        sys.stderr.write(
            f"aoaswarm reproduce: failed tasks: {', '.join(failed)} (see the report)\n"
        )
    if args.json:
        emit_json(
            {
                "report": f"{args.out}/report.html",
                "manifest": f"{args.out}/manifest.json",
                "seconds": manifest["seconds"],
                "tasks": {t["key"]: t["status"] for t in manifest["tasks"]},
                "claims": [
                    {"figure": r["key"], **c} for r in manifest["records"] for c in r["claims"]
                ],
            }
        )
    return status
