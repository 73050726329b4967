"""Train a small policy on aoaswarm.env and compare it with the baselines (numpy only).

The policy: one linear map per agent, shared by all (its observation is in its own frame),
``turn = u_max tanh(w . obs + b)`` (:class:`aoaswarm.env.LinearTurnPolicy`, 4M + 4
numbers). The search: the cross-entropy method with common random numbers -- every candidate
of every iteration flies the same training runs (one batched
:class:`aoaswarm.env.SwarmBatch` holds the whole population), and the best candidate so far
is re-evaluated in each population, so the best training return never decreases. Then the
learned policy, straight flight, CRTO and DCAG fly the same held-out runs (another seed).

    python examples/train_env_policy.py                  # paper-2uav, a few minutes
    python examples/train_env_policy.py --iterations 2 --population 4 --runs 2 --steps 10 \
        --test-runs 2 --json                             # tiny (the test)

Reports, per policy, the mean team return (summed rewards: ln of the CRLB-trace drop minus
the safety penalty), the final RMSE over the held-out runs, and the run-steps with a
constraint violation on the true paths.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

import aoaswarm.env as ae


def evaluate(batch_args: dict, params: np.ndarray, runs: int, seed: int) -> np.ndarray:
    """Mean team return of each parameter vector ``params (P, d)`` over ``runs`` runs."""
    P = params.shape[0]
    batch = ae.SwarmBatch(runs=np.tile(np.arange(runs), P), action="turn", **batch_args)
    ep = ae.run_episode(batch, ae.LinearTurnPolicy(np.repeat(params, runs, axis=0)), seed)
    return ep.returns.reshape(P, runs).mean(axis=1)


def cem(batch_args, *, n_uavs, iterations, population, elite, runs, seed, init_std=0.5):
    """Cross-entropy method; returns the best parameters and the best return per iteration."""
    rng = np.random.default_rng(seed)
    d = ae.LinearTurnPolicy.size(n_uavs)
    mean, std = np.zeros(d), np.full(d, init_std)
    best = mean.copy()
    best_score = float(evaluate(batch_args, best[None], runs, seed)[0])
    history = [best_score]
    for _ in range(iterations):
        pop = mean + std * rng.standard_normal((population, d))
        pop[0] = best
        scores = evaluate(batch_args, pop, runs, seed)
        order = np.argsort(scores)[::-1]
        top = pop[order[:elite]]
        mean, std = top.mean(axis=0), top.std(axis=0) + 0.02
        if scores[order[0]] >= best_score:
            best, best_score = pop[order[0]].copy(), float(scores[order[0]])
        history.append(best_score)
    return best, history


def compare(batch_args, params, runs: int, seed: int) -> dict:
    """Every policy on the same held-out runs."""
    policies = {
        "learned": ae.LinearTurnPolicy(params),
        "keep_heading": ae.LinearTurnPolicy(np.zeros_like(params)),
    }
    policies.update({name: ae.baseline(name) for name in ae.BASELINES})
    out = {}
    for name, policy in policies.items():
        batch = ae.SwarmBatch(runs=runs, action="turn", **batch_args)
        t0 = time.perf_counter()
        ep = ae.run_episode(batch, policy, seed)
        v = ep.result.violations
        bad = (v.range_true.sum(-1) + v.pair.sum(-1)) > 1.0
        out[name] = {
            "mean_return": float(ep.returns.mean()),
            "final_rmse_m": float(ep.result.final_rmse),
            "violating_run_steps": float(bad.mean()),
            "seconds": round(time.perf_counter() - t0, 2),
        }
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="paper-2uav", help="preset name or TOML path")
    ap.add_argument("--steps", type=int, default=120)
    ap.add_argument("--iterations", type=int, default=30)
    ap.add_argument("--population", type=int, default=24)
    ap.add_argument("--elite", type=int, default=6)
    ap.add_argument("--runs", type=int, default=6, help="training runs per candidate")
    ap.add_argument("--test-runs", type=int, default=20)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args(argv)
    for name in ("steps", "iterations", "population", "elite", "runs", "test_runs"):
        if getattr(args, name) < 1:
            ap.error(f"--{name.replace('_', '-')} must be >= 1")
    if args.elite > args.population:
        ap.error("--elite must not exceed --population")
    sc = ae.as_scenario(args.scenario)
    batch_args = {"scenario": sc, "steps": args.steps}
    t0 = time.perf_counter()
    params, history = cem(
        batch_args,
        n_uavs=sc.n_uavs,
        iterations=args.iterations,
        population=args.population,
        elite=args.elite,
        runs=args.runs,
        seed=args.seed,
    )
    train_s = time.perf_counter() - t0
    result = {
        "scenario": sc.name,
        "steps": args.steps,
        "train_seconds": round(train_s, 1),
        "train_best_return": history,
        "params": params.tolist(),
        "held_out_seed": args.seed + 1000,
        "held_out": compare(batch_args, params, args.test_runs, args.seed + 1000),
    }
    if args.json:
        json.dump(result, sys.stdout)
        sys.stdout.write("\n")
    else:
        print(
            f"trained {args.iterations} CEM iterations in {train_s:.0f} s; best training "
            f"return {history[0]:.2f} -> {history[-1]:.2f}"
        )
        for name, row in result["held_out"].items():
            print(
                f"{name:>13}: return {row['mean_return']:7.2f}  final RMSE "
                f"{row['final_rmse_m']:9.1f} m  violating run-steps "
                f"{100 * row['violating_run_steps']:5.1f} %"
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
