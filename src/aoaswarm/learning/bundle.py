"""Rebuild the bundled DCAG models (``aoaswarm/models/``) with one command::

    python -m aoaswarm.learning.bundle            # writes src/aoaswarm/models/*.onnx + *.json
    python -m aoaswarm.learning.bundle --out-dir DIR --quick   # small, for a smoke test

For M = 2 and 3 it draws a CRTO-labelled dataset (the paper's envelope, fixed seeds; the
improved mode's labels are the *safe* CRTO's, :class:`~aoaswarm.learning.dataset.DatasetConfig`
``safety``; the paper mode's the full-circle labels, which have no fallback), trains with Adam
and exports:

- ``dcag_m{M}.onnx``: the default, improved mode (classification over the candidate turns,
  rotation-invariant sin/cos features with current headings), labels under the turn limit;
- ``dcag_paper_m{M}.onnx``: the paper mode (inputs r, phi in both ranges; M hidden layers of
  2M units; outputs the heading in both ranges), trained on paper-style labels (best heading
  over the full circle, which its inputs can represent).

Each JSON sidecar records the dataset and training settings, the held-out deviations, the
baselines and this command. Deterministic for the fixed seeds (same library versions).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from .base import PolicySpec
from .dataset import DatasetConfig, default_context, generate_dataset
from .export import save_policy

#: (file name, mode, dataset overrides, spec overrides, training overrides)
RECIPES = {
    "improved": ("dcag_m{m}.onnx", "improved", {}, {"head": "classes"}, {}),
    "paper": ("dcag_paper_m{m}.onnx", "paper", {"turn_limited": False}, {}, {}),
}
#: configurations per (kind, M): the paper-style labels search 73 headings per UAV (slower)
SAMPLES = {("improved", 2): 80000, ("improved", 3): 60000, ("paper", 2): 30000, ("paper", 3): 8000}
#: hidden layers where not the mode's default (64 x 64 for the improved mode). Measured for
#: M = 2 on 80k configurations (2026-12-13; 2000 fresh held-out configurations, closed loop
#: 200 runs x 100 steps, seeds 0 / 1, batched decisions per second in one run): 128 x 128:
#: 0.91 / 0.86 deg, DCAG/CRTO 0.977 / 0.975, 1.05e6/s; 96 x 96: 1.07 / 1.01 deg, 1.002 /
#: 1.004, 1.45e6/s; 64 x 64: 1.09 / 1.05 deg, 0.983 / 0.986, 1.83e6/s. The default 64 x 64
#: keeps the closed loop within 1 % and makes the batched decision 1.75x faster.
HIDDEN: dict[tuple[str, int], tuple[int, ...]] = {}
#: Adam epochs per kind. The improved mode's safe-CRTO labels (2026-12-17) are harder to learn
#: than the one-step labels (where the safety layer changes the label, 13-14 % of the UAV rows,
#: the 40-epoch M = 2 net deviates 2.9 deg): 40 epochs gave held-out 1.34 / 1.30 deg (M = 2)
#: and 2.56-2.78 deg (M = 3), so it trains longer
GENERATIONS = {"improved": 80, "paper": 40}
SEED = 2019


def build(
    out_dir, *, uavs=(2, 3), kinds=("improved", "paper"), quick=False, progress=True, command=None
) -> list[dict]:
    """Make the bundled models; returns one summary per model."""
    from .train import TrainConfig, train

    out_dir = Path(out_dir)
    context = default_context()
    summaries = []
    for m in uavs:
        for kind in kinds:
            name, mode, ds_kw, spec_kw, tr_kw = RECIPES[kind]
            n = 600 if quick else SAMPLES[kind, m]
            cfg = DatasetConfig(n_uavs=m, n_samples=n, seed=SEED + m, chunk_size=4096, **ds_kw)
            t0 = time.perf_counter()
            ds = generate_dataset(cfg, context, progress=progress)
            t_data = time.perf_counter() - t0
            if (kind, m) in HIDDEN:
                spec_kw = {**spec_kw, "hidden": HIDDEN[kind, m]}
            spec = PolicySpec.from_context(m, context, mode=mode, **spec_kw)
            tcfg = TrainConfig(generations=2 if quick else GENERATIONS[kind], seed=SEED, **tr_kw)
            t0 = time.perf_counter()
            res = train(ds, spec, tcfg, progress=progress)
            t_train = time.perf_counter() - t0
            meta = res.metadata(tcfg)
            meta["dataset"] = {
                "config": cfg.to_dict(),
                "spot_check": ds.metadata["spot_check"],
                "seconds": t_data,
            }
            meta["training"]["seconds"] = t_train
            meta["command"] = command or (
                "python -m aoaswarm.learning.bundle" + (" --quick" if quick else "")
            )
            path = save_policy(out_dir / name.format(m=m), res.weights, spec, meta)
            summary = {
                "model": str(path),
                "uavs": m,
                "kind": kind,
                "bytes": path.stat().st_size,
                "dataset_s": t_data,
                "train_s": t_train,
                **res.final(),
                "baselines_test_deg": res.baselines,
            }
            summaries.append(summary)
            if progress:
                sys.stderr.write(f"{summary}\n")
    return summaries


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m aoaswarm.learning.bundle", description=__doc__)
    default = Path(__file__).resolve().parent.parent / "models"
    p.add_argument("--out-dir", default=str(default), help=f"default {default}")
    p.add_argument("--quick", action="store_true", help="tiny datasets, 2 epochs (smoke test)")
    p.add_argument("--uavs", default="2,3", help="swarm sizes (default 2,3)")
    p.add_argument("--kinds", default="improved,paper", help="improved,paper (default both)")
    p.add_argument("--quiet", action="store_true")
    a = p.parse_args(argv)
    uavs = tuple(int(v) for v in a.uavs.split(","))
    kinds = tuple(k for k in a.kinds.split(","))
    bad = [k for k in kinds if k not in RECIPES]
    if bad:
        p.error(f"--kinds: unknown {bad}; valid: {', '.join(RECIPES)}")
    opts = [f"--{k}" for k in ("quick",) if a.quick]
    opts += [f"--uavs {a.uavs}"] if a.uavs != "2,3" else []
    opts += [f"--kinds {a.kinds}"] if a.kinds != "improved,paper" else []
    cmd = " ".join(["python -m aoaswarm.learning.bundle", *opts])
    build(a.out_dir, uavs=uavs, kinds=kinds, quick=a.quick, progress=not a.quiet, command=cmd)
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
