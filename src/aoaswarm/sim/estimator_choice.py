r"""Closed-loop estimator choice: every in-loop estimator on the paper's presets and planners.

For each preset, planner and estimator, one batched simulation of ``runs`` x ``steps`` and
the figures that decide the preset's estimator (BENCHMARKS.md, "closed-loop estimator
choice"):

- ``final_rmse_m`` / ``final_bound_m``: RMSE over runs at the last step and the CRLB bound
  :math:`(\frac1B\sum_b \operatorname{tr} J_{acc,b}^{-1})^{1/2}` along the true paths
  (``ratio`` their quotient; the RMSE of ``B`` runs of an efficient estimator has a
  relative standard error of about :math:`1/\sqrt{2B}`), and the same at step 50;
- ``estimator_bound_50_m`` / ``estimator_final_bound_m``: the bound the estimator flown can
  reach (without the variance term for the mean-bearing estimators, DESIGN section 4;
  :func:`~aoaswarm.sim.bound.estimator_bound`), ``estimator_variance_term`` which one;
- ``diverged``: fraction of runs whose final error exceeds ``diverged_m`` (1 km, some
  2000 final bounds) and ``max_error_m``: the largest error of any run and step;
- ``anees``: run-averaged position NEES averaged over steps 10..K (2 for a consistent
  estimator; a 95 % interval for one step is :math:`\chi^2_{2B}/B` at 2.5 and 97.5 %),
  ``anees_final`` at the last step;
- ``cpu_s`` / ``wall_s``: process CPU and wall time of the simulation.

Estimators (scenario updates): ``ekf-bearings`` (EKF on mean bearings, start without the
scatter), ``ekf`` and ``plkf`` (with the scatter: start and every update), ``ml`` (ML over
the whole history, ``model="full"``), ``ml-bearing`` (ML on mean bearings).

``python -m aoaswarm.sim.estimator_choice --runs 200 --steps 200`` prints one JSON object
``{"estimator_choice": [rows]}`` (progress lines on stderr).
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

from ..errors import InputError
from .bound import estimator_bound

#: estimator name -> scenario updates
ESTIMATORS: dict[str, dict] = {
    "ekf-bearings": {"estimator.kind": "ekf", "estimator.scatter": False},
    "ekf": {"estimator.kind": "ekf", "estimator.scatter": True},
    "plkf": {"estimator.kind": "plkf", "estimator.scatter": True},
    "ml": {"estimator.kind": "ml", "estimator.scatter": True},
    "ml-bearing": {"estimator.kind": "ml", "estimator.scatter": False},
}
#: planner name -> (registry name, options)
PLANNERS: dict[str, tuple[str, dict | None]] = {
    "straight": ("straight", None),
    "crto": ("crto", {"solver": "fast"}),
}


def evaluate(result, *, diverged_m: float = 1000.0, skip: int = 10) -> dict:
    """The figures of one :class:`~aoaswarm.sim.SimulationResult` (module docstring)."""
    e = result.estimates[..., :2] - result.emitter
    err = np.hypot(e[..., 0], e[..., 1])
    rmse, bound, nees = result.rmse, result.crlb_bound, result.nees
    own, own_vt = estimator_bound(result)
    k50 = min(49, rmse.size - 1)
    return {
        "final_rmse_m": float(rmse[-1]),
        "final_bound_m": float(bound[-1]),
        "ratio": float(rmse[-1] / bound[-1]),
        "rmse_50_m": float(rmse[k50]),
        "bound_50_m": float(bound[k50]),
        "estimator_bound_50_m": float(own[k50]),
        "estimator_final_bound_m": float(own[-1]),
        "estimator_variance_term": bool(own_vt),
        "diverged": float(np.mean(err[:, -1] > diverged_m)),
        "max_error_m": float(err.max()),
        "anees": float(np.mean(nees[min(skip, nees.size - 1) :])),
        "anees_final": float(nees[-1]),
    }


def estimator_choice(
    *,
    presets=("paper-2uav", "paper-3uav"),
    planners=("straight", "crto"),
    estimators=("ekf-bearings", "ekf", "plkf", "ml"),
    runs: int = 100,
    steps: int = 200,
    seed: int = 2019,
    log=None,
) -> dict:
    """One row per (preset, planner, estimator); see the module docstring.

    Parameters
    ----------
    presets, planners, estimators : iterable of str
        Names from :data:`~aoaswarm.sim.PRESETS`, :data:`PLANNERS`, :data:`ESTIMATORS`.
    runs, steps, seed : int
        Monte Carlo size and root seed of every simulation.
    log : callable, optional
        Called with one line after each simulation.

    Returns
    -------
    dict
        ``{"estimator_choice": [row, ...]}``.
    """
    from .engine import run_simulation
    from .presets import preset

    for name, table in (("planners", PLANNERS), ("estimators", ESTIMATORS)):
        vals = planners if name == "planners" else estimators
        for v in vals:
            if v not in table:
                raise InputError(f"`{name}` entries must be among {tuple(table)}, got {v!r}")
    rows = []
    for pre in presets:
        base = preset(pre).with_updates(runs=runs, steps=steps, seed=seed)
        for pl in planners:
            pl_name, pl_opts = PLANNERS[pl]
            for est in estimators:
                sc = base.with_updates(ESTIMATORS[est])
                t0, c0 = time.perf_counter(), time.process_time()
                res = run_simulation(sc, planner=pl_name, planner_options=pl_opts)
                wall, cpu = time.perf_counter() - t0, time.process_time() - c0
                row = {"preset": pre, "planner": pl, "estimator": est, "runs": runs}
                row.update(steps=steps, **evaluate(res), cpu_s=cpu, wall_s=wall)
                rows.append(row)
                if log is not None:
                    log(
                        f"{pre} {pl} {est}: final {row['final_rmse_m']:.3g} m "
                        f"(bound {row['final_bound_m']:.3g}), diverged {row['diverged']:.0%}, "
                        f"ANEES {row['anees']:.3g}, cpu {cpu:.1f} s"
                    )
    return {"estimator_choice": rows}


def main(argv=None) -> int:  # pragma: no cover - exercised by hand (BENCHMARKS.md)
    p = argparse.ArgumentParser(prog="python -m aoaswarm.sim.estimator_choice")
    p.add_argument("--presets", default="paper-2uav,paper-3uav")
    p.add_argument("--planners", default="straight,crto")
    p.add_argument("--estimators", default="ekf-bearings,ekf,plkf,ml")
    p.add_argument("--runs", type=int, default=100)
    p.add_argument("--steps", type=int, default=200)
    p.add_argument("--seed", type=int, default=2019)
    a = p.parse_args(argv)
    out = estimator_choice(
        presets=a.presets.split(","),
        planners=a.planners.split(","),
        estimators=a.estimators.split(","),
        runs=a.runs,
        steps=a.steps,
        seed=a.seed,
        log=lambda line: print(line, file=sys.stderr, flush=True),
    )
    print(json.dumps(out))
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
