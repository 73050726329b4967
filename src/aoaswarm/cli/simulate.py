"""``aoaswarm simulate``: run a Monte Carlo closed-loop simulation, write results and plots.

    aoaswarm simulate --preset paper-2uav --runs 100 --steps 150 --out out/sim --json
    aoaswarm simulate my.toml --planner crto --planner-option solver=exhaustive

Writes ``results.nc`` (NetCDF, :func:`aoaswarm.sim.load_results`) and ``paths.png``,
``rmse.png``, ``subtended.png``, ``safety.png`` to ``--out``. Ctrl-C stops after the current
step, keeps the finished steps in ``results.nc`` and exits with status 130.
"""

from __future__ import annotations

import json
import signal
import sys
from pathlib import Path

from ._common import UsageError, add_scaleout_options, emit_json

DEFAULT_PRESET = "paper-2uav"


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "simulate",
        help="Monte Carlo simulation of the closed loop (results + plots)",
        description="Run the measure -> estimate -> plan -> move loop for many Monte Carlo "
        "runs; write results.nc and plots to --out.",
    )
    p.add_argument("scenario", nargs="?", metavar="SCENARIO.toml", help="scenario file")
    p.add_argument(
        "--preset",
        help=f"built-in scenario (paper-2uav, paper-3uav, paper-3uav-wind); default "
        f"{DEFAULT_PRESET} when no file is given",
    )
    p.add_argument("--planner", help="straight, crto or dcag (default: the scenario's)")
    p.add_argument(
        "--planner-option",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="planner option (repeatable), e.g. solver=exhaustive, objective=accumulated",
    )
    p.add_argument("--runs", type=int, help="Monte Carlo runs")
    p.add_argument("--steps", type=int, help="decisions per run")
    p.add_argument("--seed", type=int, help="root seed")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="override a scenario field, dotted (e.g. wind.enabled=true); repeatable",
    )
    p.add_argument("--out", default="out/simulate", help="output folder (default out/simulate)")
    p.add_argument("--no-plots", action="store_true", help="write results only")
    p.add_argument(
        "--print-scenario",
        action="store_true",
        help="print the scenario as TOML (a starting point for your own file) and exit",
    )
    add_scaleout_options(
        p, resume_help="continue an interrupted chunked run from the chunks kept in OUT/chunks"
    )
    p.add_argument("--chunk-runs", type=int, help="runs per chunk (default: ~1 s of work each)")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def _value(text: str):
    """Option value from the command line: JSON/TOML-like literals, else the string."""
    low = text.strip().lower()
    if low in ("true", "false"):
        return low == "true"
    try:
        return json.loads(text)
    except ValueError:
        return text


def _pairs(items, *, option: str) -> dict:
    out = {}
    for item in items:
        key, sep, val = item.partition("=")
        if not sep or not key.strip():
            raise UsageError(f"{option}: expected KEY=VALUE, got {item!r}")
        out[key.strip()] = val
    return out


#: ranges of --runs, --steps, --seed (the scenario's own limits)
_LIMITS = {"runs": (1, 10_000_000), "steps": (1, 1_000_000), "seed": (0, 2**63 - 1)}


def load(args):
    """The scenario selected by the arguments, with the overrides applied."""
    from ..sim import load_scenario, preset

    if args.scenario and args.preset:
        raise UsageError("give a SCENARIO.toml file or --preset, not both")
    sc = load_scenario(args.scenario) if args.scenario else preset(args.preset or DEFAULT_PRESET)
    updates = {k: _value(v) for k, v in _pairs(args.set, option="--set").items()}
    for name, (lo, hi) in _LIMITS.items():
        val = getattr(args, name)
        if val is not None:
            if not lo <= val <= hi:
                raise UsageError(f"--{name}: must be in {lo}..{hi:g}, got {val}")
            updates[name] = val
    return sc.with_updates(updates) if updates else sc


def run(args) -> int:
    from ..sim import SimulationInterrupted, run_simulation

    if args.workers is None or args.workers < 1:
        raise UsageError(f"--workers: must be >= 1, got {args.workers}")
    if args.chunk_runs is not None and args.chunk_runs < 1:
        raise UsageError(f"--chunk-runs: must be >= 1, got {args.chunk_runs}")
    # chunked (scale-out) whenever asked, or when OUT/chunks holds an unfinished chunked run
    chunked = args.workers > 1 or bool(args.scheduler) or args.resume
    sc = load(args)
    if args.print_scenario:
        sys.stdout.write(sc.to_toml())
        return 0
    options = _pairs(args.planner_option, option="--planner-option")
    from ..sim.results import check_memory

    check_memory(sc, sc.runs)  # the merged results of a chunked run too
    out = Path(args.out)
    results = out / "results.nc"
    chunked = chunked or (out / "chunks").exists()
    # SIGTERM stops like Ctrl-C (the finished steps are kept)
    prev = signal.getsignal(signal.SIGTERM)
    signal.signal(signal.SIGTERM, _raise_interrupt)
    try:
        if chunked:  # scale-out: chunks of runs, finished chunks kept in OUT/chunks
            from ..experiments.scaleout import (
                ScaleOutInterrupted,
                report_interrupt,
                simulate_parallel,
            )

            try:
                res = simulate_parallel(
                    sc,
                    planner=args.planner,
                    planner_options=options or None,
                    workers=args.workers,
                    scheduler=args.scheduler,
                    store_dir=out / "chunks",
                    resume=args.resume,
                    chunk_runs=args.chunk_runs,
                    progress=not args.quiet,
                    results_path=results,
                )
            except ScaleOutInterrupted as exc:
                return report_interrupt(exc, "simulate")
        else:
            res = run_simulation(
                sc,
                planner=args.planner,
                planner_options=options or None,
                progress=not args.quiet,
                results_path=results,
            )
        status = 0
    except SimulationInterrupted as exc:
        res, status = exc.result, 130
        sys.stderr.write(
            f"aoaswarm simulate: interrupted after {res.steps} of {sc.steps} steps; "
            f"finished steps kept in {results}\n"
        )
    finally:
        signal.signal(signal.SIGTERM, prev)
    if not args.no_plots and res.steps >= 1:
        from ..plots.sim import save_simulation_plots

        save_simulation_plots(res, out)
    if args.json:
        emit_json(res.summary(results))
    else:
        _report(res, results)
    return status


def _raise_interrupt(signum, frame):  # pragma: no cover - signal handler
    raise KeyboardInterrupt


def _report(res, results) -> None:
    import numpy as np

    sub = np.rad2deg(res.subtended[-1]) if res.steps else []
    lines = [
        f"scenario {res.scenario.name}: planner {res.planner}, {res.runs} runs x {res.steps} steps",
        f"final RMSE {res.final_rmse:.3g} m (CRLB bound {res.crlb_bound[-1]:.3g} m)"
        if res.steps
        else "no finished steps",
        "final subtended angles [deg]: " + ", ".join(f"{v:.1f}" for v in sub),
        f"decision time {res.decision_time_s:.3g} s per swarm decision",
        f"constraint violations: {res.violations.count} decisions",
        res.safety.line(),
    ]
    if res.outliers is not None:
        lines.append(res.outliers.sentence())
    lines.append(f"results: {results}")
    sys.stdout.write("\n".join(lines) + "\n")
