"""``aoaswarm dataset`` and ``aoaswarm train``: the offline half of DCAG (paper sec. V).

    aoaswarm dataset --uavs 2 --samples 20000 --out m2.parquet --seed 1
    aoaswarm train m2.parquet --out m2.onnx --optimizer adam --generations 30
    aoaswarm train m2.parquet --out m2p.onnx --mode paper --optimizer cmaes \\
        --generations 10000 --checkpoints 0,100,1000,10000

``train`` writes MODEL.onnx (+ MODEL.json metadata), MODEL.history.csv/.json (mean deviation
per generation and UAV on both splits) and MODEL.fig10.png (the paper's Fig. 10).
"""

from __future__ import annotations

import csv
import json
import sys
import time
from pathlib import Path

from ._common import UsageError, add_scaleout_options, emit_json, parse_floats


def register(subparsers) -> None:
    d = subparsers.add_parser(
        "dataset",
        help="DCAG training set: random configurations labelled by CRTO (Parquet)",
        description="Draw random swarm-emitter configurations over the envelope and label them "
        "with the CRTO-optimal joint headings; one row per (configuration, UAV).",
    )
    d.add_argument("--uavs", type=int, required=True, help="swarm size M (>= 2)")
    d.add_argument("--samples", type=int, required=True, help="configurations N (rows = N*M)")
    d.add_argument("--out", required=True, help="output Parquet file")
    d.add_argument("--seed", type=int, default=0, help="root seed (default 0)")
    d.add_argument("--preset", help="take the envelope from a simulator preset (default: paper)")
    d.add_argument("--chunk-size", type=int, default=2048, help="configurations per chunk")
    d.add_argument("--solver", default="fast", help="CRTO solver for the labels (default fast)")
    d.add_argument("--range-law", default="log", help="log (default) or uniform")
    d.add_argument("--cluster-fraction", type=float, default=0.5, help="clustered share")
    d.add_argument("--spot-check", type=int, default=16, help="exhaustive checks per chunk")
    d.add_argument(
        "--no-turn-limit",
        action="store_true",
        help="paper-style labels: best heading over the full circle (for --mode paper)",
    )
    d.add_argument(
        "--unsafe-labels",
        action="store_true",
        help="label with the paper's one-step CRTO (default: the safe CRTO; envelope safety none)",
    )
    add_scaleout_options(
        d, resume_help="continue an interrupted run from the finished chunks kept in OUT.chunks/"
    )
    d.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    d.add_argument("--quiet", action="store_true", help="no progress bar")
    d.set_defaults(func=run_dataset)

    t = subparsers.add_parser(
        "train",
        help="train the per-UAV DCAG networks and export them to ONNX",
        description="Train one network per UAV on a dataset from `aoaswarm dataset` with Adam "
        "or CMA-ES; log the mean deviation per generation, plot it, export ONNX.",
    )
    t.add_argument("dataset", metavar="DATASET", help="Parquet file from `aoaswarm dataset`")
    t.add_argument("--out", required=True, help="output model MODEL.onnx")
    t.add_argument("--optimizer", default="adam", help="adam (default) or cmaes")
    t.add_argument("--mode", default="improved", help="improved (default) or paper")
    t.add_argument("--head", default="classes", help="improved mode: classes or sincos")
    t.add_argument("--hidden", help="hidden widths, e.g. 64,64 (paper mode: M layers of 2M)")
    t.add_argument("--generations", type=int, help="epochs (adam) / generations (cmaes)")
    t.add_argument("--checkpoints", help="generations to checkpoint, e.g. 0,100,1000,10000")
    t.add_argument("--resume", metavar="CKPT", help="continue from a checkpoint .onnx")
    t.add_argument("--seed", type=int, default=0, help="seed (split, init, shuffling)")
    t.add_argument("--lr", type=float, default=3e-3, help="Adam learning rate")
    t.add_argument("--batch-size", type=int, default=256, help="Adam minibatch")
    t.add_argument("--popsize", type=int, help="CMA-ES population (default 4 + 3 ln n)")
    t.add_argument("--sigma0", type=float, default=0.3, help="CMA-ES initial step size")
    t.add_argument("--test-fraction", type=float, default=0.2, help="held-out share")
    t.add_argument("--no-plot", action="store_true", help="skip the Fig. 10 plot")
    t.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    t.add_argument("--quiet", action="store_true", help="no progress bar")
    t.set_defaults(func=run_train)


def _int_opt(name, value, low, high=10**12):
    if value is not None and not low <= value <= high:
        raise UsageError(f"--{name}: must be in {low}..{high:g}, got {value}")


def run_dataset(args) -> int:
    from ..learning.dataset import DatasetConfig, default_context

    _int_opt("uavs", args.uavs, 2, 1000)
    _int_opt("samples", args.samples, 1, 10**9)
    _int_opt("seed", args.seed, 0, 2**63 - 1)
    _int_opt("chunk-size", args.chunk_size, 1, 10**7)
    _int_opt("spot-check", args.spot_check, 0, 10**6)
    if args.workers is None or args.workers < 1:
        raise UsageError(f"--workers: must be >= 1, got {args.workers}")
    if args.workers > 1 and args.scheduler:
        raise UsageError("--workers and --scheduler: give one of them")
    from ..planners.crto import SOLVERS

    if args.solver not in SOLVERS:
        raise UsageError(f"--solver: must be one of {', '.join(SOLVERS)}, got {args.solver!r}")
    if args.range_law not in ("log", "uniform"):
        raise UsageError(f"--range-law: must be log or uniform, got {args.range_law!r}")
    if not 0.0 <= args.cluster_fraction <= 1.0:
        raise UsageError(f"--cluster-fraction: must be in [0, 1], got {args.cluster_fraction}")
    if args.preset:
        from ..sim import preset

        context = preset(args.preset).planning_context()
    else:
        context = default_context()
    config = DatasetConfig(
        n_uavs=args.uavs,
        n_samples=args.samples,
        seed=args.seed,
        chunk_size=args.chunk_size,
        cluster_fraction=args.cluster_fraction,
        range_law=args.range_law,
        solver=args.solver,
        spot_check=args.spot_check,
        turn_limited=not args.no_turn_limit,
        safety=not args.unsafe_labels,
    )
    out = Path(args.out)
    if out.parent and not out.parent.exists():
        out.parent.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    # scale-out: finished chunks are kept in OUT.chunks/ until the file is written (--resume)
    from ..experiments.scaleout import ScaleOutInterrupted, dataset_parallel, report_interrupt

    try:
        ds = dataset_parallel(
            config,
            context,
            workers=args.workers,
            scheduler=args.scheduler,
            store_dir=out.with_name(out.name + ".chunks"),
            resume=args.resume,
            progress=not args.quiet,
            out_path=out,
        )
    except ScaleOutInterrupted as exc:
        return report_interrupt(exc, "dataset")
    seconds = time.perf_counter() - t0
    spot = ds.metadata["spot_check"]
    summary = {
        "path": str(out),
        "uavs": ds.n_uavs,
        "configs": ds.n_configs,
        "rows": ds.n_configs * ds.n_uavs,
        "seed": args.seed,
        "solver": args.solver,
        "seconds": seconds,
        "configs_per_s": ds.n_configs / seconds if seconds > 0 else None,
        "feasible_fraction": float(ds.feasible.mean()),
        "spot_check": spot,
        "data_hash": ds.data_hash(),
    }
    if args.json:
        emit_json(summary)
    else:
        agree = "n/a" if spot["agreement"] is None else f"{100 * spot['agreement']:.1f} %"
        sys.stdout.write(
            f"{ds.n_configs} configurations x {ds.n_uavs} UAVs -> {out} in {seconds:.1f} s "
            f"({summary['configs_per_s']:.0f} configs/s); fast vs exhaustive agreement "
            f"{agree} on {spot['n']} configurations\n"
        )
    return 0


def _parse_ints(text, option):
    vals = parse_floats(text, option=option)
    if any(v != int(v) or v < 0 for v in vals):
        raise UsageError(f"{option}: expected non-negative integers, got {text!r}")
    return tuple(int(v) for v in vals)


def run_train(args) -> int:
    from ..learning.base import PolicySpec
    from ..learning.dataset import HeadingDataset

    if args.optimizer not in ("adam", "cmaes"):
        raise UsageError(f"--optimizer: must be adam or cmaes, got {args.optimizer!r}")
    if args.mode not in ("improved", "paper"):
        raise UsageError(f"--mode: must be improved or paper, got {args.mode!r}")
    if args.mode == "improved" and args.head not in ("classes", "sincos"):
        raise UsageError(f"--head: must be classes or sincos, got {args.head!r}")
    _int_opt("generations", args.generations, 0)
    _int_opt("batch-size", args.batch_size, 1)
    _int_opt("popsize", args.popsize, 2)
    if not 0.0 < args.test_fraction < 1.0:
        raise UsageError(f"--test-fraction: must be in (0, 1), got {args.test_fraction}")
    if not args.lr > 0 or not args.sigma0 > 0:
        raise UsageError("--lr and --sigma0 must be positive")
    try:
        from ..learning.train import TrainConfig, train
    except ModuleNotFoundError as exc:  # torch / cma missing: the [train] extra
        raise UsageError(
            f"training needs the [train] extra (pip install 'aoaswarm[train]'): {exc}"
        ) from None
    out = Path(args.out)
    if out.suffix != ".onnx":
        raise UsageError(f"--out: expected a .onnx file name, got {args.out!r}")
    ds = HeadingDataset.load(args.dataset)
    kw = {}
    if args.hidden:
        kw["hidden"] = _parse_ints(args.hidden, "--hidden")
        if not kw["hidden"] or min(kw["hidden"]) < 1:
            raise UsageError(f"--hidden: widths must be >= 1, got {args.hidden!r}")
    if args.mode == "improved":
        kw["head"] = args.head
    spec = PolicySpec.from_context(ds.n_uavs, ds.context(), mode=args.mode, **kw)
    default_gens = 30 if args.optimizer == "adam" else 1000
    config = TrainConfig(
        optimizer=args.optimizer,
        generations=default_gens if args.generations is None else args.generations,
        checkpoints=_parse_ints(args.checkpoints, "--checkpoints") if args.checkpoints else (),
        seed=args.seed,
        test_fraction=args.test_fraction,
        batch_size=args.batch_size,
        lr=args.lr,
        popsize=args.popsize,
        sigma0=args.sigma0,
    )
    if args.resume and not Path(args.resume).is_file():
        raise UsageError(f"--resume: no such checkpoint {args.resume!r}")
    t0 = time.perf_counter()
    res = train(ds, spec, config, checkpoint_stem=out, resume=args.resume, progress=not args.quiet)
    seconds = time.perf_counter() - t0
    from ..learning.export import save_policy

    save_policy(out, res.weights, res.spec, res.metadata(config))
    stem = out.with_suffix("")
    hist_csv = stem.with_name(stem.name + ".history.csv")
    hist_json = stem.with_name(stem.name + ".history.json")
    write_history(res.history, hist_csv)
    hist_json.write_text(json.dumps({"history": res.history, "baselines": res.baselines}) + "\n")
    plot = None
    if not args.no_plot:
        from ..plots.learning import save_training_plot

        plot = stem.with_name(stem.name + ".fig10.png")
        metric = "paper" if res.spec.head == "dual" else "flown"
        save_training_plot(res.history, plot, baselines=res.baselines, metric=metric)
    final = res.final()
    summary = {
        "model": str(out),
        "uavs": res.spec.n_uavs,
        "mode": res.spec.mode,
        "head": res.spec.head,
        "optimizer": config.optimizer,
        "generations": res.generation,
        "train_deg": final["train_deg"],
        "test_deg": final["test_deg"],
        "baselines_test_deg": res.baselines,
        "history": str(hist_csv),
        "plot": None if plot is None else str(plot),
        "checkpoints": res.checkpoints,
        "seconds": seconds,
    }
    if args.json:
        emit_json(summary)
    else:
        dev = ", ".join(f"UAV {a + 1}: {v:.2f}" for a, v in enumerate(final["test_deg"]))
        keep = ", ".join(f"{v:.2f}" for v in res.baselines["keep_heading"])
        toward = ", ".join(f"{v:.2f}" for v in res.baselines["toward_emitter"])
        sys.stdout.write(
            f"{res.spec.mode}/{res.spec.head} M={res.spec.n_uavs}, {config.optimizer}, "
            f"{res.generation} generations in {seconds:.1f} s -> {out}\n"
            f"held-out mean deviation [deg]: {dev} (keep heading: {keep}; toward emitter: "
            f"{toward})\n"
        )
    return 0


def write_history(history, path) -> None:
    """Per-generation deviations as CSV (generation, uav, train_deg, test_deg[, loss])."""
    keys = ["generation", "uav", "train_deg", "test_deg", "loss"]
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=keys, extrasaction="ignore")
        w.writeheader()
        for row in history:
            w.writerow({k: row.get(k, "") for k in keys})
