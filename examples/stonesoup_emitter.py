"""Track the paper's emitter in Stone Soup, with aoaswarm's CRTO steering the platforms.

The paper's scenario (DESIGN section 7): three UAVs start at (-9600, -5000), (-10000, -5000),
(-10000, -5400) heading north at 100 m/s (turn limit 15 deg per 1 s step); a stationary
emitter at the origin. Everything tracking-side is Stone Soup: ``FixedPlatform`` s moved by
:class:`aoaswarm.stonesoup.HeadingMovable`, each carrying a
:class:`~aoaswarm.stonesoup.RangeDependentBearingSensor` (the mean of N = 50 bearings), a
``GroundTruthPath``, ``ExtendedKalmanPredictor`` and
:class:`~aoaswarm.stonesoup.RangeDependentEKFUpdater` (sequential bearing updates), a
``Track``. Each step :class:`~aoaswarm.stonesoup.CRTOSensorManager` chooses the headings from
the track, the platforms act, the sensors measure, the track is updated.

    python examples/stonesoup_emitter.py                 # 150 steps, ~1 s per 10 steps
    python examples/stonesoup_emitter.py --steps 20 --json

Prints the position error and the CRLB bound of mean bearings along the flown paths
(sqrt tr J_acc^-1, without the variance term: the EKF here sees mean bearings only).
"""

from __future__ import annotations

import argparse
import json
import sys
from datetime import datetime, timedelta

import numpy as np
from stonesoup.models.transition.linear import CombinedLinearGaussianTransitionModel, RandomWalk
from stonesoup.predictor.kalman import ExtendedKalmanPredictor
from stonesoup.types.array import CovarianceMatrix, StateVector
from stonesoup.types.groundtruth import GroundTruthPath, GroundTruthState
from stonesoup.types.hypothesis import SingleHypothesis
from stonesoup.types.state import GaussianState
from stonesoup.types.track import Track

import aoaswarm as aw
from aoaswarm.sim import preset
from aoaswarm.stonesoup import CRTOSensorManager, RangeDependentEKFUpdater, swarm_platforms

T0 = datetime(2019, 1, 1)


def run(steps: int = 150, seed: int = 2019, scenario_name: str = "paper-3uav") -> dict:
    sc = preset(scenario_name)
    rng = np.random.default_rng(seed)
    ctx = sc.planning_context()
    platforms = swarm_platforms(sc.swarm.positions, sc.swarm.headings, ctx, timestamp=T0, rng=rng)
    truth = GroundTruthPath([GroundTruthState(StateVector(sc.emitter.position), timestamp=T0)])

    # start: a Gaussian along the mean first bearing from the swarm's centre, at half the
    # largest allowed range R_h, std R_h / 4 along the bearing and 2 deg across (ours)
    first = [next(iter(p.sensors[0].measure({truth[-1]}))) for p in platforms]
    sensors0 = np.array([np.asarray(p.position, float).ravel()[:2] for p in platforms])
    z0 = np.array([float(np.ravel(d.state_vector)[0]) for d in first])
    phi = float(np.angle(np.exp(1j * z0).sum()))
    r_h = ctx.constraints.r_high
    e = np.array([np.cos(phi), np.sin(phi)])
    n = np.array([-e[1], e[0]])
    x0 = sensors0.mean(axis=0) + 0.5 * r_h * e
    P0 = (0.25 * r_h) ** 2 * np.outer(e, e) + (0.5 * r_h * np.deg2rad(2.0)) ** 2 * np.outer(n, n)
    track = Track([GaussianState(StateVector(x0), CovarianceMatrix(P0), T0)])
    predictor = ExtendedKalmanPredictor(
        CombinedLinearGaussianTransitionModel([RandomWalk(0.0), RandomWalk(0.0)])
    )
    updater = RangeDependentEKFUpdater(measurement_model=None)
    manager = CRTOSensorManager(platforms=platforms, context=ctx)
    for d in first:
        pred = predictor.predict(track[-1], timestamp=T0)
        track[-1] = updater.update(SingleHypothesis(pred, d))

    # the bound of an estimator of mean bearings: no variance term (DESIGN sections 4, 14)
    info = {"noise": ctx.noise, "samples": ctx.samples, "variance_term": False}
    J_acc = aw.fisher.fim(sensors0, sc.emitter.position, **info)
    err, bound = [float(np.hypot(*(np.ravel(track[-1].state_vector) - sc.emitter.position)))], []
    bound.append(float(np.sqrt(np.trace(np.linalg.inv(J_acc)))))
    for k in range(1, steps + 1):
        t = T0 + timedelta(seconds=k * ctx.dt)
        (config,) = manager.choose_actions({track}, t)
        for platform, actions in config.items():
            platform.add_actions(actions)
            platform.act(t)
        truth.append(GroundTruthState(truth[-1].state_vector, timestamp=t))
        state = track[-1]
        for platform in platforms:
            (det,) = platform.sensors[0].measure({truth[-1]})
            pred = predictor.predict(state, timestamp=t)
            state = updater.update(SingleHypothesis(pred, det))
        track.append(state)
        pos = np.array([np.asarray(p.position, float).ravel()[:2] for p in platforms])
        J_acc = J_acc + aw.fisher.fim(pos, sc.emitter.position, **info)
        err.append(float(np.hypot(*(np.ravel(state.state_vector) - sc.emitter.position))))
        bound.append(float(np.sqrt(np.trace(np.linalg.inv(J_acc)))))
    paths = np.array(
        [
            [np.asarray(s.state_vector, float).ravel()[:2] for s in p.movement_controller.states]
            for p in platforms
        ]
    )
    return {
        "steps": steps,
        "seed": seed,
        "error_m": err,
        "crlb_bound_m": bound,
        "final_error_m": err[-1],
        "paths": paths.tolist(),
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=150)
    ap.add_argument("--seed", type=int, default=2019)
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args(argv)
    if args.steps < 1:
        ap.error("--steps must be >= 1")
    out = run(args.steps, args.seed)
    if args.json:
        json.dump(out, sys.stdout)
        sys.stdout.write("\n")
    else:
        for k in range(0, args.steps + 1, max(1, args.steps // 10)):
            e, b = out["error_m"][k], out["crlb_bound_m"][k]
            print(f"step {k:4d}: error {e:9.1f} m   bound {b:8.1f} m")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
