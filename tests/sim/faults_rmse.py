"""Estimators under a stuck / biased bearing sensor vs the unfaulted run (BENCHMARKS.md).

Also the outlier report (``SimulationResult.outliers``): runs in which UAV 3 is named the
culprit, the median step of its first flag, runs with any flag, and the gate exceedances.

Not a test (no ``test_`` prefix): ``python tests/sim/faults_rmse.py RUNS STEPS [KINDS]``.
"""

import sys
import time

import numpy as np

from aoaswarm.sim import preset, simulate_runs

runs, steps = int(sys.argv[1]), int(sys.argv[2])
kinds = sys.argv[3].split(",") if len(sys.argv) > 3 else ["ekf", "plkf", "ml", "ple", "bc_ple"]
base = preset("paper-3uav").with_updates({"runs": runs, "steps": steps, "seed": 17})
faults = {
    "none": {},
    "stuck UAV 3 @ t=20": {"sensor": [{"uav": 3, "kind": "stuck", "step": 20}]},
    "bias UAV 3 +5 deg": {"sensor": [{"uav": 3, "kind": "bias", "step": 0, "bias_deg": 5.0}]},
    "bias UAV 3 +1 deg": {"sensor": [{"uav": 3, "kind": "bias", "step": 0, "bias_deg": 1.0}]},
}
lo = steps // 3
print(f"paper-3uav, straight planner, {runs} runs x {steps} steps, seed 17; RMSE [m]")
head = f"RMSE(k={lo}..K) geo-mean"
print(
    f"{'estimator':8s} {'fault':22s} {head:>26s} {'final':>10s} {'x unfaulted':>12s}"
    "  UAV3 culprit / first flag (median) / runs flagged / gate exceed 1,2,3"
)
for kind in kinds:
    ref = None
    for name, f in faults.items():
        sc = base.with_updates({"estimator.kind": kind, "faults": f})
        t0 = time.perf_counter()
        res = simulate_runs(sc, range(runs), planner="straight")
        r = res.rmse
        o = res.outliers.summary()
        u3 = o["uavs"][2]
        rates = ",".join(f"{u['exceed_rate']:.3f}" for u in o["uavs"])
        det = (
            f"{u3['runs_culprit']}/{runs} / {u3['first_step_median']} / "
            f"{o['runs_flagged']}/{runs} / {rates}"
        )
        g = float(np.exp(np.mean(np.log(r[lo:]))))
        ref = g if ref is None else ref
        dt = time.perf_counter() - t0
        print(f"{kind:8s} {name:22s} {g:26.1f} {r[-1]:10.1f} {g / ref:12.2f}  {det}  ({dt:.1f} s)")
