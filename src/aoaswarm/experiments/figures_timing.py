"""Timing figures: Fig. 13(d) (decision time per step vs M, DCAG and CRTO) and the CRTO solver
comparison (decision time and optimality gap), from the packages' own benchmarks
:func:`aoaswarm.learning.bench.bench_dcag` and :func:`aoaswarm.planners.crto.bench.bench_crto`.
"""

from __future__ import annotations

import numpy as np

from .figures_base import Record, claim
from .figures_common import figure, fmt, fmt_range, save_png, write_csv
from .verdicts import AtLeast, AtMost, Measurement, NotComparable

#: the paper's Fig. 13(d) ranges for M = 2..8 on an Intel i7-6500U [s]
PAPER_DCAG_S = (2.64e-3, 1.65e-2)
PAPER_CRTO_S = (1.28, 29.12)


def crto_bench(run) -> dict:
    """:func:`bench_crto` for this run's swarm sizes (cached)."""

    def make():
        from ..planners.crto.bench import bench_crto

        s = run.settings
        full = s.profile == "full"
        run.log(f"  bench CRTO solvers, M = {list(s.timing_uavs)}")
        return bench_crto(
            uavs=s.timing_uavs,
            states=s.solver_states,
            exhaustive_states=max(1, min(3, s.solver_states)),
            repeats=max(1, min(3, s.timing_repeats)),
            max_joint=30_000_000 if full else 31**4,
            seed=s.seed,
            progress=(lambda msg: run.log(f"    {msg}")) if run.progress else None,
        )

    return run.cached("crto_bench", make)


def dcag_bench(run) -> dict:
    def make():
        from ..learning.bench import bench_dcag

        s = run.settings
        run.log(f"  bench DCAG decisions, M = {list(s.timing_uavs)}")
        return bench_dcag(
            sizes=s.timing_uavs,
            batches=(64,) if s.profile == "tiny" else (256, 1024),
            repeats=max(3, 10 * s.timing_repeats),
            label_configs=16,
        )

    return run.cached("dcag_bench", make)


def fig13d(run) -> list[Record]:
    from ..plots.crto import plot_decision_times

    cb, db = crto_bench(run), dcag_bench(run)
    fig, ax = figure(size=(7.0, 4.8))
    plot_decision_times(cb, ax=ax)
    rows = sorted(db["dcag"] if isinstance(db, dict) else db, key=lambda r: r["uavs"])
    m = np.array([r["uavs"] for r in rows])
    t_dc = np.array([r["decision_time_s"] for r in rows])
    ax.plot(m, t_dc, "D-", color="tab:green", label="DCAG (ours, one swarm decision)")
    ax.legend(fontsize="x-small")
    ax.set_title("(d) decision time per step vs number of UAVs")
    img = save_png(run, fig, "fig13d.png")
    cr = cb["crto"]
    cols = {"uavs": [], "method": [], "decision_time_s": [], "gap": [], "model": []}
    for r in cr:
        for k, v in (
            ("uavs", r["uavs"]),
            ("method", f"crto_{r['solver']}"),
            ("decision_time_s", r["decision_time_s"]),
            ("gap", r["gap"]),
            ("model", ""),
        ):
            cols[k].append(v)
    for r in rows:
        for k, v in (
            ("uavs", r["uavs"]),
            ("method", "dcag"),
            ("decision_time_s", r["decision_time_s"]),
            ("gap", float("nan")),
            ("model", r.get("model", "")),
        ):
            cols[k].append(v)
    data = write_csv(run, "fig13d.csv", cols)

    def times(solver):
        return np.array([r["decision_time_s"] for r in cr if r["solver"] == solver])

    ga, fa = times("evolutionary"), times("fast")
    ratio = float(np.median(ga) / np.median(t_dc)) if ga.size else float("nan")
    return [
        Record(
            key="fig13d",
            title="Fig. 13(d): decision time per step vs M",
            caption=(
                "Performance comparison of average computing time based on DCAG and CRTO method "
                "(Processor: Intel i7-6500U, 2.50GHz)."
            ),
            image=img,
            data=data,
            params={
                "uavs": [int(v) for v in m],
                "crto_states": run.settings.solver_states,
                "dcag_models": sorted({r.get("model", "") for r in rows}),
            },
            notes=[
                "Times are wall times of one swarm decision on this machine (median of repeats); "
                "DCAG sizes without a bundled model time an untrained network of the same shape "
                "(the time depends on the shape only)."
            ],
            claims=[
                claim(
                    f"DCAG, M = {m.min()}..{m.max()}",
                    f"{PAPER_DCAG_S[0]:.2e} .. {PAPER_DCAG_S[1]:.2e} s",
                    fmt_range(t_dc, unit="s"),
                    NotComparable(
                        "absolute times of another machine (i7-6500U) and implementation "
                        "(TensorFlow); the ratio below is compared"
                    ),
                    t_dc,
                ),
                claim(
                    "CRTO (evolutionary, the paper's heuristic search)",
                    f"{PAPER_CRTO_S[0]} .. {PAPER_CRTO_S[1]} s",
                    fmt_range(ga, unit="s") if ga.size else "not run",
                    NotComparable(
                        "absolute times of another machine and of a search whose population "
                        "and generations the paper does not give"
                    ),
                    ga,
                ),
                claim(
                    "CRTO (fast coordinate descent, ours)",
                    "-",
                    fmt_range(fa, unit="s") if fa.size else "not run",
                    Measurement(),
                    fa,
                ),
                claim(
                    "DCAG faster than CRTO",
                    "by 2-3 orders of magnitude",
                    f"evolutionary / DCAG = {fmt(ratio)} x (median over M)",
                    AtLeast(100.0, partly=10.0, quantity="median over M of CRTO / DCAG time"),
                    ratio,
                ),
            ],
        )
    ]


def solvers(run) -> list[Record]:
    """Extra: decision time and gap of the exhaustive, evolutionary and fast CRTO solvers."""
    cb = crto_bench(run)["crto"]
    fig, axes = figure(1, 2, size=(11.0, 4.2))
    from ..plots.crto import plot_decision_times

    plot_decision_times(cb, ax=axes[0], paper=False)
    axes[0].set_title("decision time")
    for solver, style in (("exhaustive", "s-"), ("evolutionary", "^-"), ("fast", "o-")):
        pts = sorted((r["uavs"], r["gap"]) for r in cb if r["solver"] == solver)
        if pts:
            mm, gg = np.array(pts, dtype=float).T
            axes[1].plot(mm, np.maximum(gg, 1e-12), style, label=solver)
    axes[1].set_yscale("log")
    axes[1].set_xlabel("number of UAVs M")
    axes[1].set_ylabel("mean relative gap f/f* - 1 (floor 1e-12)")
    axes[1].set_title("optimality gap")
    axes[1].legend(fontsize="small")
    img = save_png(run, fig, "extra_solvers.png")
    keys = ("uavs", "solver", "decision_time_s", "gap", "gap_max", "reference", "states")
    data = write_csv(run, "extra_solvers.csv", {k: [r[k] for r in cb] for k in keys})
    fast = [r for r in cb if r["solver"] == "fast"]
    exact = [r for r in fast if r["reference"] == "exhaustive"]
    gmax = max((r["gap_max"] for r in fast), default=float("nan"))
    return [
        Record(
            key="solvers",
            title="Extra: CRTO solver comparison",
            group="extra",
            caption="Exhaustive enumeration (exact on the heading grid), the evolutionary search "
            "(the paper's heuristic) and our fast coordinate descent, on seeded paper-like states.",
            image=img,
            data=data,
            params={"states": run.settings.solver_states, "uavs": list(run.settings.timing_uavs)},
            claims=[
                claim(
                    "fast solver: worst relative gap (our own check)",
                    "- (ours: the fast solver is near-exact)",
                    f"{fmt(gmax)} (exact reference for "
                    f"M = {', '.join(str(r['uavs']) for r in exact)})",
                    AtMost(1e-3, partly=1e-2, quantity="worst relative gap f/f* - 1"),
                    gmax,
                ),
                claim(
                    "decision time, fast vs evolutionary",
                    "-",
                    "; ".join(f"M={r['uavs']}: {fmt(r['decision_time_s'])} s" for r in fast),
                    Measurement(),
                    [r["decision_time_s"] for r in fast],
                ),
            ],
        )
    ]
