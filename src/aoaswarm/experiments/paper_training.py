r"""Paper-mode training study (issue 14 item 5): why the paper's 4 x 12 network stays near 12 deg.

The paper's DCAG network for M = 2 (sec. VI-B: inputs r and phi of both UAVs in both angle
ranges, 4 hidden layers of 12 units, outputs the next heading in both ranges, loss the
smaller of the two deviations, weights by an evolutionary algorithm) reaches < 1 deg mean
deviation after 10000 generations in the paper; ours 11.7 / 12.3 deg held-out
(BENCHMARKS.md). This module measures the candidate causes, each within what the paper
describes:

- **label quantization**: the labels are the CRTO optimum on a grid of ``n`` headings over
  the full circle *offset by the current heading* (which the paper's inputs do not hold).
  A predictor of the continuous optimum then has a mean deviation of about
  :math:`\Delta/4` with :math:`\Delta = 2\pi/(n-1)` (the label's rounding error is uniform
  in :math:`\pm\Delta/2`): 1.25 deg for the default 73 headings
  (:func:`quantization_floor`, measured by :func:`label_floor_measured`);
- **label ambiguity** (near-ties): the share of configurations in which a joint candidate
  whose heading of a UAV differs from the label by more than ``spread_deg`` scores within a
  relative ``eps`` of the optimum (:func:`label_ambiguity`, exhaustive joint table);
- **the optimizer**: CMA-ES population size, and the same network and loss trained by Adam
  (a diagnostic of what the 4 x 12 network can represent, not the paper's training);
- **input scaling**: the paper's raw angles (up to 2 pi) against angles divided by pi.

``python -m aoaswarm.experiments.paper_training --generations 1500 --samples 6000`` prints one
JSON object (rows per variant, settings, floors); BENCHMARKS.md holds the measured table.
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
import time
from dataclasses import dataclass

import numpy as np

#: the paper's network for M = 2 (sec. VI-B)
PAPER_HIDDEN = (12, 12, 12, 12)


def quantization_floor(n_headings: int) -> float:
    r"""Mean deviation [deg] of the exact optimum from its grid label, :math:`\Delta / 4`.

    The candidate grid of ``n_headings`` over the full circle has spacing
    :math:`\Delta = 2\pi / (n - 1)` (both ends are the same heading). The grid is offset by
    the current heading, so the label's rounding error is uniform on :math:`[-\Delta/2,
    \Delta/2]`, whose mean absolute value is :math:`\Delta/4`.
    """
    if int(n_headings) < 3:
        raise ValueError(f"`n_headings` must be >= 3, got {n_headings}")
    return 360.0 / (int(n_headings) - 1) / 4.0


def make_dataset(n_samples: int, n_headings: int, *, seed: int, solver: str = "fast", cache=None):
    """Paper-style (full-circle) M = 2 training set on the paper-2uav preset's context.

    ``cache``: a folder; the set is saved there as Parquet and loaded on the next call.
    """
    from pathlib import Path

    from ..learning import DatasetConfig, HeadingDataset, generate_dataset
    from ..sim import preset

    ctx = preset("paper-2uav").planning_context()
    cfg = DatasetConfig(
        n_uavs=2,
        n_samples=int(n_samples),
        seed=int(seed),
        chunk_size=min(1024, int(n_samples)),
        spot_check=8 if n_headings <= 101 else 0,
        turn_limited=False,
        full_circle_headings=int(n_headings),
        solver=solver,
    )
    if cache is not None:
        p = Path(cache) / f"paper_m2_n{n_samples}_h{n_headings}_s{seed}_{solver}.parquet"
        if p.is_file():
            return HeadingDataset.load(p), ctx, cfg
        ds = generate_dataset(cfg, ctx)
        p.parent.mkdir(parents=True, exist_ok=True)
        ds.save(p)
        return ds, ctx, cfg
    return generate_dataset(cfg, ctx), ctx, cfg


def criterion_regret(dataset, headings, context) -> float:
    r"""Mean relative excess :math:`f(\hat u)/f(u^*) - 1` of the one-step criterion
    (tr CRLB of :math:`J(k+1)`, the labels' objective) at the headings ``(N, M)`` against the
    labels' (constraint violations not counted)."""
    from ..core import fisher

    step = context.speed * context.dt

    def f(u):
        nxt = dataset.positions + step * np.stack([np.cos(u), np.sin(u)], -1)
        return fisher.trace_crlb(
            nxt, dataset.estimates, context.noise, samples=context.samples, variance_term=True
        )

    return float(np.mean(f(np.asarray(headings)) / f(dataset.labels) - 1.0))


def label_floor_measured(coarse, fine) -> float:
    """Mean |wrap(label_coarse - label_fine)| [deg] of two labellings of the same configurations."""
    from ..core.angles import wrap_pi

    return float(np.rad2deg(np.abs(wrap_pi(coarse.labels - fine.labels))).mean())


def label_ambiguity(dataset, context, *, eps=(1e-3, 1e-2), spread_deg: float = 10.0) -> dict:
    """Share of configurations with a near-tie far from the label (exhaustive joint table).

    For each configuration the whole ``n x n`` joint table of violation and criterion is
    evaluated; a *near-tie* is a joint candidate of the least violation whose criterion is
    within ``(1 + eps)`` of the best and whose heading of some UAV lies more than
    ``spread_deg`` from the label. Returns ``{eps: share}`` and the median relative gap of the
    best candidate more than ``spread_deg`` away.
    """
    from ..core.angles import wrap_pi
    from ..planners.crto.base import build_problem

    cfg = dataset.metadata["config"]
    lctx = _label_context(context, cfg["full_circle_headings"])
    c = lctx.constraints
    prob = build_problem(
        dataset.positions,
        dataset.headings,
        dataset.estimates,
        speed=lctx.speed,
        dt=lctx.dt,
        constraints=c,
        noise=lctx.noise,
        samples=lctx.samples,
        n_headings=lctx.n_headings,
        criterion="trace",
        variance_term=True,  # the labeller's (optimize_headings default, the paper's model)
    )
    B, M, n = prob.shape
    grid = np.stack(np.meshgrid(np.arange(n), np.arange(n), indexing="ij"), -1).reshape(-1, 2)
    idx = np.broadcast_to(grid, (B, n * n, 2))
    viol, val = prob.evaluate(idx)
    best_v = viol.min(axis=1, keepdims=True)
    ok = viol <= best_v + 1e-9
    val = np.where(ok, val, np.inf)
    best = val.min(axis=1, keepdims=True)
    cand = prob.candidates[np.arange(B)[:, None, None], np.arange(M)[None, None], idx]
    far = np.any(
        np.abs(wrap_pi(cand - dataset.labels[:, None, :])) > np.deg2rad(spread_deg), axis=-1
    )
    rel = np.where(far & ok, val / best - 1.0, np.inf).min(axis=1)
    out = {f"share_within_{e:g}": float(np.mean(rel <= e)) for e in eps}
    out["median_gap_far"] = (
        float(np.median(rel[np.isfinite(rel)])) if np.isfinite(rel).any() else None
    )
    out["configurations"] = int(B)
    out["spread_deg"] = float(spread_deg)
    return out


def _label_context(context, n_headings):
    from dataclasses import replace

    c = replace(context.constraints, u_max=float(np.pi))
    return replace(context, constraints=c, n_headings=int(n_headings))


# -- training variants ------------------------------------------------------------------------
@dataclass(frozen=True)
class Variant:
    """One paper-mode training run: CMA-ES (separable, as the reproduction) unless ``adam``."""

    name: str
    popsize: int | None = None
    angle_scale: float = 1.0
    fitness_rows: int = 4096
    sigma0: float = 0.3
    adam: bool = False


def _features(dataset, spec, angle_scale: float) -> np.ndarray:
    f = np.array(dataset.features(spec), dtype=np.float64)
    f[..., 1::3] /= angle_scale
    f[..., 2::3] /= angle_scale
    return f


def _unflatten(sizes, X):
    ws, bs, i = [], [], 0
    for n_in, n_out in itertools.pairwise(sizes):
        ws.append(X[:, i : i + n_in * n_out].reshape(-1, n_in, n_out))
        i += n_in * n_out
        bs.append(X[:, i : i + n_out])
        i += n_out
    return ws, bs


def _deviation(out, labels) -> tuple[float, float]:
    """(paper's loss: smaller of the two deviations, decoded circular-mean deviation) [deg]."""
    from ..core.angles import dual_decode, dual_deviation, wrap_pi

    paper = float(np.rad2deg(dual_deviation(out, labels)).mean())
    dec = float(np.rad2deg(np.abs(wrap_pi(dual_decode(out) - labels))).mean())
    return paper, dec


def train_variant(
    dataset, variant: Variant, *, generations: int, seed: int, log_every: int = 0
) -> dict:
    """Train both UAVs' paper networks under ``variant``; held-out deviations per UAV.

    ``log_every``: every so many CMA-ES generations, one JSON line on stderr with the
    held-out deviations so far (a run stopped early still reports where it was).
    """
    from ..learning import PolicySpec, targets
    from ..learning.base import MLPWeights, mlp_forward
    from ..sim import preset

    ctx = preset("paper-2uav").planning_context()
    spec = PolicySpec.from_context(2, ctx, mode="paper", hidden=PAPER_HIDDEN)
    tr, te = dataset.split(0.2, seed)
    ftr, fte = _features(tr, spec, variant.angle_scale), _features(te, spec, variant.angle_scale)
    ttr = targets(spec, tr.labels, tr.headings)
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(0,)))
    weights = MLPWeights.init(spec, rng)
    t0 = time.perf_counter()
    if variant.adam:
        weights = _adam(spec, weights, ftr, ttr, generations, seed)
    else:

        def report(g, w):
            out = mlp_forward(w, fte)
            vals = [_deviation(out[:, a], te.labels[:, a])[0] for a in range(2)]
            line = {"variant": variant.name, "generation": g, "test_paper_deg": vals}
            print(json.dumps(line), file=sys.stderr, flush=True)

        weights = _cmaes(
            spec,
            weights,
            ftr,
            ttr,
            variant,
            generations,
            seed,
            report if log_every else None,
            log_every,
        )
    seconds = time.perf_counter() - t0
    rows = {"variant": variant.name, "generations": generations, "seconds": seconds}
    rows["popsize"] = variant.popsize
    rows["fitness_rows"] = None if variant.adam else variant.fitness_rows
    from ..core.angles import dual_decode

    for split, f, ds in (("train", ftr, tr), ("test", fte, te)):
        out = mlp_forward(weights, f)
        vals = [_deviation(out[:, a], ds.labels[:, a]) for a in range(2)]
        rows[f"{split}_paper_deg"] = [v[0] for v in vals]
        rows[f"{split}_decoded_deg"] = [v[1] for v in vals]
    rows["test_criterion_regret"] = criterion_regret(
        te, dual_decode(mlp_forward(weights, fte)), ctx
    )
    return rows


def _cmaes(spec, weights, feats, tgt, variant, generations, seed, report=None, every=0):
    import cma

    from ..learning.base import population_forward
    from ..learning.train import _PrivateGlobalRNG

    sizes = spec.layer_sizes
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(2,)))
    rows = np.sort(rng.permutation(feats.shape[0])[: variant.fitness_rows])
    f, t = feats[rows], tgt[rows]
    es = []
    # cma seeds (from opts["seed"]) and draws from numpy's global generator: keep it private
    with _PrivateGlobalRNG().active():
        for a in range(spec.n_uavs):
            opts = {"seed": seed * 1009 + a + 1, "verbose": -9, "CMA_diagonal": True}
            if variant.popsize:
                opts["popsize"] = int(variant.popsize)
            es.append(cma.CMAEvolutionStrategy(weights.flat(a), variant.sigma0, opts))
        for g in range(1, generations + 1):
            for a in range(spec.n_uavs):
                X = np.asarray(es[a].ask())
                ws, bs = _unflatten(sizes, X)
                out = population_forward(ws, bs, f[:, a], spec.activation)
                d = np.minimum(np.abs(out[..., 0] - t[:, a, 0]), np.abs(out[..., 1] - t[:, a, 1]))
                es[a].tell(list(X), d.mean(axis=1).tolist())
            if report is not None and g % every == 0:
                w = weights
                for a in range(spec.n_uavs):
                    w = w.with_flat(a, es[a].mean)
                report(g, w)
        for a in range(spec.n_uavs):
            weights = weights.with_flat(a, es[a].mean)
    return weights


def _adam(spec, weights, feats, tgt, epochs, seed):
    import torch

    from ..learning.model import StackedMLP, as_tensor, loss_per_uav

    torch.set_num_threads(1)
    torch.manual_seed(seed)
    model = StackedMLP(weights)
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    x, y = as_tensor(spec, feats), as_tensor(spec, tgt)
    gen = np.random.default_rng(seed)
    for g in range(epochs):
        for group in opt.param_groups:
            group["lr"] = 3e-3 * max(0.5 * (1 + np.cos(np.pi * g / max(epochs, 1))), 0.02)
        perm = torch.as_tensor(gen.permutation(x.shape[0]))
        for i in range(0, x.shape[0], 256):
            idx = perm[i : i + 256]
            loss = loss_per_uav(spec, model(x[idx]), y[idx]).sum()
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
    return model.to_weights()


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m aoaswarm.experiments.paper_training")
    p.add_argument("--samples", type=int, default=6000)
    p.add_argument("--generations", type=int, default=1500)
    p.add_argument("--adam-epochs", type=int, default=300)
    p.add_argument("--seed", type=int, default=2019)
    p.add_argument("--only", nargs="*", default=None, help="variant names to run")
    p.add_argument("--ambiguity-rows", type=int, default=1500)
    p.add_argument("--cache", default=None, help="folder for the labelled data sets")
    p.add_argument("--fitness-rows", type=int, default=4096, help="CMA-ES fitness rows")
    p.add_argument("--no-diagnostics", action="store_true", help="skip the label statistics")
    p.add_argument("--log-every", type=int, default=0, help="held-out deviations every G gens")
    a = p.parse_args(argv)
    log = lambda s: print(f"[paper_training] {s}", file=sys.stderr, flush=True)  # noqa: E731
    t0 = time.perf_counter()
    coarse, ctx, _ = make_dataset(a.samples, 73, seed=a.seed, cache=a.cache)
    log(
        f"73-heading labels: {time.perf_counter() - t0:.0f} s, spot {coarse.metadata['spot_check']}"
    )
    t1 = time.perf_counter()
    fine, _, _ = make_dataset(a.samples, 361, seed=a.seed, cache=a.cache)
    log(f"361-heading labels: {time.perf_counter() - t1:.0f} s")
    report = {
        "settings": vars(a),
        "quantization_floor_deg": {"73": quantization_floor(73), "361": quantization_floor(361)},
        "label_73_vs_361_deg": label_floor_measured(coarse, fine),
        "label_73_vs_361_median_deg": float(
            np.median(np.rad2deg(np.abs(np.angle(np.exp(1j * (coarse.labels - fine.labels))))))
        ),
        "spot_check_73": coarse.metadata["spot_check"],
    }
    if not a.no_diagnostics:
        amb = coarse.subset(np.arange(min(a.ambiguity_rows, coarse.n_configs)))
        report["ambiguity_73"] = label_ambiguity(amb, ctx)
        log(f"ambiguity {report['ambiguity_73']}")
        keep = fine.subset(np.arange(fine.n_configs))
        report["regret_keep_heading"] = criterion_regret(keep, keep.headings, ctx)
        report["regret_label73_vs_361"] = criterion_regret(fine, coarse.labels, ctx)
        log(f"regret of keeping the heading: {report['regret_keep_heading']:.3g}")
    fr = a.fitness_rows
    variants = [
        (Variant("baseline (73 headings, raw angles, default popsize)", fitness_rows=fr), coarse),
        (Variant("361-heading labels", fitness_rows=fr), fine),
        (Variant("361 + angles / pi", angle_scale=np.pi, fitness_rows=fr), fine),
        (
            Variant(
                "361 + angles / pi + popsize 96", angle_scale=np.pi, popsize=96, fitness_rows=fr
            ),
            fine,
        ),
        (Variant("Adam, same net and loss (diagnostic)", adam=True), fine),
    ]
    rows = []
    for v, ds in variants:
        if a.only and not any(v.name.startswith(o) for o in a.only):
            continue
        g = a.adam_epochs if v.adam else a.generations
        if v.popsize:  # same number of network evaluations as the default population
            g = max(1, round(g * _default_popsize(ds) / v.popsize))
        every = max(1, round(a.log_every * g / max(a.generations, 1))) if a.log_every else 0
        r = train_variant(ds, v, generations=g, seed=a.seed, log_every=every)
        log(json.dumps(r))
        rows.append(r)
    report["rows"] = rows
    report["seconds"] = time.perf_counter() - t0
    print(json.dumps(report, indent=1))
    return 0


def _default_popsize(dataset) -> int:
    from ..learning import PolicySpec
    from ..learning.base import MLPWeights
    from ..sim import preset

    spec = PolicySpec.from_context(
        2, preset("paper-2uav").planning_context(), mode="paper", hidden=PAPER_HIDDEN
    )
    n = MLPWeights.init(spec, np.random.default_rng(0)).n_params()
    return 4 + int(3 * np.log(n))


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
