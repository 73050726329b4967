"""Simulator benchmark: 1000 runs x 200 steps x M = 3, straight-line planner, EKF.

``bench_sim()`` returns a JSON-able dict (``aoaswarm bench sim --json`` -> ``{"sim": {...}}``):
the wall time of one whole simulation (target <= 10 s on one core), the per-step cost, the
peak memory (process peak RSS, and the peak of the memory traced by :mod:`tracemalloc` in a
second, traced run of the same size when ``trace_memory``), and the final RMSE as a sanity
check.
"""

from __future__ import annotations

import resource
import sys
import time
import tracemalloc

from ..errors import InputError

#: target wall time of the default benchmark on one core [s] (issue 4)
TARGET_S = 10.0


def bench_sim(
    *, runs: int = 1000, steps: int = 200, uavs: int = 3, seed: int = 0, trace_memory: bool = True
) -> dict:
    """Time one batched simulation of the ``paper-3uav`` preset (first ``uavs`` UAVs).

    Parameters
    ----------
    runs, steps : int
        Monte Carlo size (default the issue's 1000 x 200).
    uavs : int
        2 or 3 (the paper's start positions).
    trace_memory : bool
        Also run once under ``tracemalloc`` for the peak of traced allocations (numpy arrays
        included); slower, so timed separately.
    """
    from .engine import run_simulation
    from .presets import preset

    if uavs not in (2, 3):
        raise InputError(f"`uavs` must be 2 or 3 (the paper's start positions), got {uavs}")
    sc = preset("paper-3uav" if uavs == 3 else "paper-2uav").with_updates(
        {"runs": runs, "steps": steps, "seed": seed, "estimator.kind": "ekf"}
    )
    rss0 = _peak_rss_mb()
    t0 = time.perf_counter()
    cpu0 = time.process_time()
    res = run_simulation(sc, planner="straight")
    wall = time.perf_counter() - t0
    cpu = time.process_time() - cpu0
    out = {
        "runs": runs,
        "steps": steps,
        "uavs": uavs,
        "planner": "straight",
        "estimator": sc.estimator.kind,
        "wall_s": wall,
        "cpu_s": cpu,
        "target_s": TARGET_S,
        "within_target": wall <= TARGET_S,
        "us_per_run_step": 1e6 * wall / (runs * steps),
        "decision_time_s": res.decision_time_s,
        "peak_rss_mb": _peak_rss_mb(),
        "peak_rss_before_mb": rss0,
        "final_rmse_m": res.final_rmse,
        "median_final_error_m": float(_median_error(res.estimates[:, -1, :2] - res.emitter[:, -1])),
    }
    del res
    if trace_memory:
        tracemalloc.start()
        try:
            run_simulation(sc, planner="straight")
            out["peak_traced_mb"] = tracemalloc.get_traced_memory()[1] / 2**20
        finally:
            tracemalloc.stop()
    return out


def _median_error(e):
    import numpy as np

    return np.median(np.hypot(e[:, 0], e[:, 1]))


def _peak_rss_mb() -> float:
    """Peak resident set size of this process [MiB] (``ru_maxrss`` is KiB on Linux)."""
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return rss / (2**20 if sys.platform == "darwin" else 2**10)


if __name__ == "__main__":  # pragma: no cover
    import json

    print(json.dumps({"sim": bench_sim()}, indent=2))
