"""How the costs grow (``aoaswarm bench scaling``, issue 15 item 4).

Three tables, each with its log-log slope (``np.polyfit`` of log cost on log size):

- ``decision``: one swarm decision against the swarm size M = 2..16: CRTO's ``fast``
  solver (median over ``states`` paper-like states of the best of 2 tries, the states of
  :func:`aoaswarm.planners.crto.bench.bench_states`) and DCAG (:class:`DCAGPlanner`, one run,
  the bundled models only: M without one has no DCAG entry);
- ``monte_carlo``: one batched simulation (``paper-3uav``, straight-line planner, EKF, as
  ``bench sim``) against the number of runs 100..10000 x ``steps`` steps; it stops before
  a size whose predicted time (linear in the runs from the last one) exceeds
  ``max_seconds`` and says so in ``stopped``;
- ``fisher``: tr CRLB receiver evaluations / CPU-second against the batch size
  (:func:`aoaswarm.experiments.bench.fisher_scaling`: the public function and each kernel).

``aoaswarm bench scaling --plot PATH`` draws them (:func:`aoaswarm.plots.bench.plot_scaling`).
"""

from __future__ import annotations

import time

import numpy as np

RUNS = (100, 300, 1000, 3000, 10000)
SIZES = tuple(range(2, 17))


def _slope(x, y) -> float | None:
    x, y = np.asarray(x, float), np.asarray(y, float)
    ok = np.isfinite(y) & (y > 0)
    if ok.sum() < 2:
        return None
    return float(np.polyfit(np.log(x[ok]), np.log(y[ok]), 1)[0])


def decision_scaling(*, uavs=SIZES, states: int = 10, seed: int = 0) -> list[dict]:
    """Rows ``{"uavs", "crto_fast_s", "dcag_s" (or None)}`` (see the module docstring)."""
    from ..learning.dataset import default_context
    from ..planners.base import SwarmView
    from ..planners.crto.bench import bench_context, bench_states
    from ..planners.crto.planner import optimize_headings
    from ..planners.dcag import DCAGPlanner
    from ..planners.dcag.features import full_view
    from ..planners.dcag.policy import bundled_sizes

    ctx = bench_context()
    dcag_ctx = default_context()
    have = set(bundled_sizes())
    rows = []
    for m in uavs:
        pos, head, est = bench_states(np.random.default_rng([seed, m]), states, m)
        times = []
        for i in range(states):
            best = np.inf
            for _ in range(2):
                t0 = time.perf_counter()
                optimize_headings(
                    pos[i : i + 1], head[i : i + 1], est[i : i + 1], ctx, solver="fast"
                )
                best = min(best, time.perf_counter() - t0)
            times.append(best)
        row = {"uavs": m, "crto_fast_s": float(np.median(times)), "dcag_s": None}
        if m in have:
            planner = DCAGPlanner()
            planner.reset(batch=1, n_uavs=m, context=dcag_ctx)
            dt = []
            for i in range(states):
                lp, lh, le = full_view(pos[i : i + 1], head[i : i + 1], est[i : i + 1])
                view = SwarmView(
                    positions=pos[i : i + 1],
                    headings=head[i : i + 1],
                    estimate=est[i : i + 1],
                    info=np.eye(2)[None] * 1e-6,
                    local_positions=np.ascontiguousarray(lp),
                    local_headings=np.ascontiguousarray(lh),
                    local_estimates=np.ascontiguousarray(le),
                )
                rng = np.random.default_rng(i)
                planner.plan(view, dcag_ctx, rng)
                best = np.inf
                for _ in range(20):
                    t0 = time.perf_counter()
                    planner.plan(view, dcag_ctx, rng)
                    best = min(best, time.perf_counter() - t0)
                dt.append(best)
            row["dcag_s"] = float(np.median(dt))
        rows.append(row)
    return rows


def monte_carlo_scaling(*, runs=RUNS, steps: int = 200, max_seconds: float = 120.0) -> dict:
    """``{"rows": [{"runs", "steps", "wall_s", "cpu_s", "us_per_run_step"}], "stopped"}``."""
    from ..sim.engine import run_simulation
    from ..sim.presets import preset

    warm = preset("paper-3uav").with_updates({"runs": 2, "steps": 2, "estimator.kind": "ekf"})
    run_simulation(warm, planner="straight")  # imports and first-call costs, untimed
    rows, stopped = [], None
    for n in runs:
        if rows:
            predicted = rows[-1]["wall_s"] * n / rows[-1]["runs"]
            if predicted > max_seconds:
                stopped = (
                    f"{n} runs not timed: predicted {predicted:.0f} s > max_seconds "
                    f"{max_seconds:.0f} s"
                )
                break
        sc = preset("paper-3uav").with_updates(
            {"runs": int(n), "steps": int(steps), "seed": 0, "estimator.kind": "ekf"}
        )
        t0, c0 = time.perf_counter(), time.process_time()
        run_simulation(sc, planner="straight")
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        rows.append(
            {
                "runs": int(n),
                "steps": int(steps),
                "wall_s": wall,
                "cpu_s": cpu,
                "us_per_run_step": 1e6 * wall / (n * steps),
            }
        )
    return {"rows": rows, "stopped": stopped}


def bench_scaling(
    *,
    uavs=SIZES,
    states: int = 10,
    runs=RUNS,
    steps: int = 200,
    max_seconds: float = 120.0,
    fisher_batches=None,
    quick: bool = False,
) -> dict:
    """The three scaling tables with their log-log slopes (see the module docstring)."""
    from ..planners.crto.bench import parse_uavs
    from .bench import SCALING_BATCHES, fisher_scaling

    if quick:
        uavs, states, runs, steps, fisher_batches = (2, 3, 4), 2, (10, 20), 5, (1, 100)
    sizes = parse_uavs(uavs)
    dec = decision_scaling(uavs=sizes, states=states)
    mc = monte_carlo_scaling(runs=runs, steps=steps, max_seconds=max_seconds)
    fis = fisher_scaling(batches=fisher_batches or SCALING_BATCHES)
    dc = [r for r in dec if r["dcag_s"] is not None]
    return {
        "decision": dec,
        "decision_slope": {
            "crto_fast": _slope([r["uavs"] for r in dec], [r["crto_fast_s"] for r in dec]),
            "dcag": _slope([r["uavs"] for r in dc], [r["dcag_s"] for r in dc]),
        },
        "monte_carlo": mc["rows"],
        "monte_carlo_stopped": mc["stopped"],
        "monte_carlo_slope": _slope(
            [r["runs"] for r in mc["rows"]], [r["wall_s"] for r in mc["rows"]]
        ),
        "fisher": fis,
        "fisher_slope": {
            k: _slope([r["configs"] for r in fis], [r[k] for r in fis])
            for k in ("public", "numpy", "chunked", "compiled")
        },
    }
