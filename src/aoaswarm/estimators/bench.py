"""Estimator benchmark (issue 3): batched ML cost, EKF throughput, ML efficiency, EKF vs PLKF.

``bench_estimators()`` returns a JSON-able dict (``aoaswarm bench estimators --json``):

- ``ml_iter_s``: wall time of one batched ML iteration on 1000 runs x 600 bearings (3 UAVs
  x 200 steps stacked), ``model="bearing"``; ``ml_full_iter_s`` the same for ``"full"``;
- ``ekf_updates_per_s``: scalar sensor updates per second of the batched EKF (static
  emitter, 10000 runs x 3 sensors; target >= 1e6 on one core), with CPU-time and
  constant-velocity variants;
- ``ml_efficiency``: per geometry, RMSE / sqrt(tr CRLB) of ML over 4000 trials,
  ``"bearing"`` (bound without the variance term) and ``"full"`` (with it);
- ``ekf_rmse_m`` / ``plkf_rmse_m``: final RMSE of the two filters on the same 500 runs x
  200 steps (static emitter, three sensors circling at 4 km), with the accumulated CRLB;
- ``paper_start``: EKF, iterated EKF and PLKF started by ``initial_estimate`` at the
  paper's near-collinear 3-UAV start, with and without the scatter.

Times are wall clock (``time.perf_counter``) and CPU (``time.process_time``) of this
process; on a shared machine compare CPU times.
"""

from __future__ import annotations

import time

import numpy as np

TARGET_UPDATES_PER_S = 1e6


def stacked_paths(starts, headings, steps, speed=100.0):
    """Sensors of ``steps`` steps of UAVs flying straight from ``starts`` (M, 2) at
    ``headings`` (M,) [rad], stacked along the sensor axis: ``(steps * M, 2)``."""
    t = np.arange(steps)[:, None, None] * speed
    u = np.stack([np.cos(headings), np.sin(headings)], -1)[None]
    return (np.asarray(starts, dtype=np.float64)[None] + t * u).reshape(-1, 2)


PAPER_START = np.array([[-9600.0, -5000.0], [-10000.0, -5000.0], [-10000.0, -5400.0]])

#: geometries of the ML efficiency checks (emitter at the origin); the tests use them too
EFFICIENCY_GEOMETRIES = {
    # three sensors around the emitter at ~5 km
    "triangle": np.array([[-4000.0, -3000.0], [3000.0, -4000.0], [500.0, 4500.0]]) + 200.0,
    # the paper's optimal two-UAV geometry (90 degrees) at 3 km
    "orthogonal": np.array([[-3000.0, 0.0], [0.0, -3000.0]]),
    # three UAVs over 10 steps, fanning out at 4-5 km
    "fan-10-steps": stacked_paths(
        [[-4000.0, -2000.0], [-4200.0, 0.0], [-4000.0, 2000.0]], np.array([-1.2, 0.0, 1.2]), 10
    ),
    # the paper's start: 3 UAVs within 400 m, 11 km away, bearings within 2 degrees
    "paper-first-step": PAPER_START,
    "paper-10-steps": stacked_paths(
        PAPER_START, np.array([np.pi / 2, 3 * np.pi / 4, -np.pi / 4]), 10
    ),
    # narrow aperture: 4 sensors over 2 km at 8 km, 5 steps
    "narrow-5-steps": stacked_paths(
        [[-8000.0, y] for y in (-1000.0, -300.0, 300.0, 1000.0)], np.full(4, 0.927), 5
    ),
}
#: where the bearing-only ML is in its asymptotic regime at N = 50
BEARING_GEOMETRIES = ("triangle", "orthogonal", "fan-10-steps")


def ml_efficiencies(*, trials: int = 4000, seed: int = 1) -> dict:
    """RMSE / sqrt(tr CRLB) of ML per geometry: ``"bearing"`` against the CRLB without the
    variance term, ``"full"`` against the CRLB with it (N = 50, paper noise). Also the
    sampling standard error of each figure under efficiency (see the tests)."""
    from ..core import fisher
    from ..core.noise import RangeDependentNoise
    from .measurement import measure
    from .ml import ml

    noise, n, x = RangeDependentNoise(), 50, np.zeros(2)
    out = {}
    for name, s in EFFICIENCY_GEOMETRIES.items():
        m = measure(
            np.broadcast_to(s, (trials, *s.shape)),
            x,
            noise,
            samples=n,
            rng=np.random.default_rng(seed),
        )
        row = {}
        for model, vt in (("bearing", False), ("full", True)):
            if model == "bearing" and name not in BEARING_GEOMETRIES:
                continue
            r = ml(s, m.mean, noise=noise, samples=n, model=model, scatter=m.scatter)
            C = fisher.crlb(s, x, noise, samples=n, variance_term=vt)
            mse = np.mean(np.sum((r.x - x) ** 2, -1))
            se = np.sqrt(2 * np.trace(C @ C) / trials) / np.trace(C) / 2
            row[model] = float(np.sqrt(mse / np.trace(C)))
            row[f"{model}_se"] = float(se)
        row["bound_m_without_variance_term"] = float(
            np.sqrt(fisher.trace_crlb(s, x, noise, samples=n, variance_term=False))
        )
        row["bound_m_with_variance_term"] = float(
            np.sqrt(fisher.trace_crlb(s, x, noise, samples=n, variance_term=True))
        )
        out[name] = row
    return out


def _timed(fn, repeats=1):
    best_w, best_c, out = np.inf, np.inf, None
    for _ in range(repeats):
        w0, c0 = time.perf_counter(), time.process_time()
        out = fn()
        best_w = min(best_w, time.perf_counter() - w0)
        best_c = min(best_c, time.process_time() - c0)
    return out, best_w, best_c


def _trajectories(rng, runs, uavs, steps):
    """``(runs, uavs*steps, 2)``: UAVs circling 4-8 km from the emitter at 100 m/s."""
    r = rng.uniform(4000.0, 8000.0, size=(runs, uavs, 1))
    a0 = rng.uniform(0, 2 * np.pi, size=(runs, uavs, 1))
    a = a0 + (100.0 / r) * np.arange(steps)
    pos = r[..., None] * np.stack([np.cos(a), np.sin(a)], -1)  # (runs, uavs, steps, 2)
    return pos.transpose(0, 2, 1, 3).reshape(runs, uavs * steps, 2)


def bench_estimators(*, runs: int = 1000, steps: int = 200, seed: int = 0, quick=False) -> dict:
    """Run the estimator benchmark; ``quick`` shrinks every size tenfold (smoke test)."""
    from ..core import fisher
    from ..core.noise import RangeDependentNoise
    from .ekf import EKF, PLKF, nees
    from .measurement import measure
    from .ml import ml

    noise = RangeDependentNoise()
    n = 50
    rng = np.random.default_rng(seed)
    if quick:
        runs, steps = max(runs // 10, 10), max(steps // 10, 10)
    out: dict = {"runs": runs, "bearings": 3 * steps, "samples": n}

    # -- batched ML: 1000 runs x 600 bearings -------------------------------------------
    s = _trajectories(rng, runs, 3, steps)
    x = np.zeros(2)
    m = measure(s, x, noise, samples=n, rng=rng)
    x0 = x + rng.normal(size=(runs, 2)) * 200.0
    for model, key in (("bearing", "ml"), ("full", "ml_full")):
        res, w, c = _timed(
            lambda model=model: ml(
                s, m.mean, noise=noise, samples=n, x0=x0, model=model, scatter=m.scatter
            )
        )
        iters = int(res.n_iter.max()) + 1  # the loop's last pass only tests convergence
        out[f"{key}_iter_s"] = w / iters
        out[f"{key}_iter_cpu_s"] = c / iters
        out[f"{key}_total_s"] = w
        out[f"{key}_mean_iter"] = float(res.n_iter.mean())
        out[f"{key}_success"] = float(res.success.mean())
    _, w, _ = _timed(lambda: ml(s, m.mean, noise=noise, samples=n))
    out["ml_default_start_total_s"] = w

    # -- EKF throughput ------------------------------------------------------------------
    for motion, B in (("static", 10 * runs), ("static", runs), ("cv", 10 * runs)):
        f = EKF(motion)
        st = f.initialize(
            np.zeros((B, f.dim)) + np.r_[100.0, -50.0, 0.0, 0.0][: f.dim],
            np.eye(f.dim) * np.r_[1e5, 1e5, 25.0, 25.0][: f.dim],
        )
        S = _trajectories(rng, B, 3, 1)
        z = measure(S, x, noise, samples=n, rng=rng).mean
        reps = 3 if quick else 10

        def run(f=f, st=st, S=S, z=z, reps=reps):
            for _ in range(reps):
                f.update(st, S, z, noise, samples=n)

        _, w, c = _timed(run, repeats=3)
        tag = "" if (motion, B) == ("static", 10 * runs) else f"_{motion}_{B}"
        out[f"ekf_updates_per_s{tag}"] = 3 * B * reps / w
        out[f"ekf_updates_per_cpu_s{tag}"] = 3 * B * reps / c
    out["ekf_target_updates_per_s"] = TARGET_UPDATES_PER_S
    out["ekf_within_target"] = out["ekf_updates_per_s"] >= TARGET_UPDATES_PER_S

    # -- ML efficiency per geometry (4000 trials each) ---------------------------------------
    out["ml_efficiency"] = ml_efficiencies(trials=400 if quick else 4000)

    # -- EKF vs PLKF on the same runs ----------------------------------------------------------
    R, K = (50, 50) if quick else (500, 200)
    xt = np.array([300.0, -200.0])
    P0 = np.eye(2) * 200.0**2
    starts = xt + rng.multivariate_normal([0, 0], P0, size=R)
    seed_track = int(rng.integers(2**31))
    J = np.zeros((2, 2)) + np.linalg.inv(P0)
    for cls in (EKF, PLKF):
        r_ = np.random.default_rng(seed_track)
        f = cls()
        st = f.initialize(starts, P0)
        ne = []
        for k in range(K):
            a = np.array([0.0, 2.1, 4.2]) + 0.02 * k
            S = 4000.0 * np.stack([np.cos(a), np.sin(a)], -1)
            z = measure(np.broadcast_to(S, (R, 3, 2)), xt, noise, samples=n, rng=r_).mean
            st = f.update(st, S, z, noise, samples=n)
            ne.append(nees(st, xt).mean())
            if cls is EKF:
                J = J + fisher.fim(S, xt, noise, samples=n, variance_term=False)
        name = cls.__name__.lower()
        out[f"{name}_rmse_m"] = float(np.sqrt(np.mean(np.sum((st.x - xt) ** 2, -1))))
        out[f"{name}_anees_after_10"] = float(np.mean(ne[10:]))
    out["track_crlb_m"] = float(np.sqrt(np.trace(np.linalg.inv(J))))
    out["paper_start"] = _paper_start(R, 15 if quick else 150, rng)
    return out


def _paper_start(runs, steps, rng) -> dict:
    """Filters started by ``initial_estimate`` at the paper's 3-UAV start (bearings within
    2 degrees), UAVs then flying straight (headings 90, 135, -45 deg): RMSE [m] after
    ``steps`` steps, fraction of runs more than 5 km off, ANEES; with and without the
    scatter (``"full"`` initialization)."""
    from ..core.noise import RangeDependentNoise
    from .ekf import EKF, PLKF, nees
    from .initial import initial_estimate
    from .measurement import measure

    noise, n = RangeDependentNoise(), 50
    paper = np.array([[-9600.0, -5000.0], [-10000.0, -5000.0], [-10000.0, -5400.0]])
    heads = np.array([np.pi / 2, 3 * np.pi / 4, -np.pi / 4])
    step = 100.0 * np.stack([np.cos(heads), np.sin(heads)], -1)
    s0 = np.broadcast_to(paper, (runs, 3, 2)).copy()
    m = measure(s0, np.zeros(2), noise, samples=n, rng=rng)
    seed = int(rng.integers(2**31))
    out = {"runs": runs, "steps": steps}
    for init, sc in (("bearings", None), ("full", m.scatter)):
        x0, P0 = initial_estimate(s0, m.mean, noise, samples=n, scatter=sc)
        for name, f in (("ekf", EKF()), ("iekf6", EKF(iterations=6)), ("plkf", PLKF())):
            r_ = np.random.default_rng(seed)
            s, st = s0.copy(), f.initialize(x0, P0)
            for _ in range(steps):
                s = s + step
                z = measure(s, np.zeros(2), noise, samples=n, rng=r_).mean
                st = f.update(st, s, z, noise, samples=n)
            e = np.linalg.norm(st.x, axis=-1)
            out[f"{init}_{name}"] = {
                "rmse_m": float(np.sqrt(np.mean(e**2))),
                "median_m": float(np.median(e)),
                "frac_over_5km": float(np.mean(e > 5000.0)),
                "anees": float(np.mean(nees(st, np.zeros(2)))),
            }
    return out
