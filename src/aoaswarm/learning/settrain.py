"""Training and ONNX export of the size-independent DCAG policy.

The policy and its runtime: :mod:`aoaswarm.planners.dcag.setpolicy`.

Trained with Adam on the CRTO labels of datasets of several swarm sizes at once (each batch
from one size, the batches of all sizes shuffled together), cross-entropy over the candidate
turns. The exported graph evaluates the pooling over a dynamic neighbour axis with a mask,
so the runtime needs no torch.

    python -m aoaswarm.learning.settrain DATA_M2.parquet DATA_M3.parquet ... --out dcag_set.onnx
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from ..core.angles import wrap_pi
from ..planners.dcag.features import full_view
from ..planners.dcag.setpolicy import (
    N_NEIGHBOUR,
    N_OWN,
    SET_FORMAT,
    SET_KIND,
    SetPolicySpec,
    set_features,
)
from .export import dataset_envelope
from .heading_dataset import HeadingDataset

MASK_NEG = 1.0e4


def arrays(spec: SetPolicySpec, ds: HeadingDataset):
    """Own ``(N M, 5)``, neighbours ``(N M, M-1, 7)``, mask, class labels ``(N M,)``."""
    lp, lh, le = full_view(ds.positions, ds.headings, ds.estimates)
    own, nbr, mask = set_features(spec, lp, lh, le, dtype=np.float32)
    m = ds.n_uavs
    turn = wrap_pi(ds.labels - ds.headings)
    step = 2 * spec.u_max / (spec.n_headings - 1)
    cls = np.clip(np.rint((turn + spec.u_max) / step), 0, spec.n_headings - 1).astype(np.int64)
    n = own.shape[0] * m
    return (
        own.reshape(n, N_OWN),
        nbr.reshape(n, m - 1, N_NEIGHBOUR),
        mask.reshape(n, m - 1),
        cls.reshape(n),
    )


def _torch_model(spec: SetPolicySpec):
    import torch
    from torch import nn

    def mlp(sizes, last_act):
        layers = []
        for i in range(len(sizes) - 1):
            layers.append(nn.Linear(sizes[i], sizes[i + 1]))
            if i < len(sizes) - 2 or last_act:
                layers.append(nn.Tanh())
        return nn.Sequential(*layers)

    class DeepSet(nn.Module):
        def __init__(self):
            super().__init__()
            self.enc = mlp((N_NEIGHBOUR, *spec.encoder), True)
            self.head = mlp((N_OWN + spec.pooled_width, *spec.head, spec.n_headings), False)

        def forward(self, own, nbr, mask):
            h = self.enc(nbr)
            m3 = mask.unsqueeze(-1)
            cnt = mask.sum(1, keepdim=True)
            parts = []
            if spec.pooling in ("mean", "mean+max"):
                parts.append((h * m3).sum(1) / cnt.clamp(min=1.0))
            if spec.pooling == "sum":
                parts.append((h * m3).sum(1))
            if spec.pooling in ("max", "mean+max"):
                parts.append((h + (m3 - 1.0) * MASK_NEG).amax(1) * cnt.clamp(max=1.0))
            return self.head(torch.cat([own, *parts], dim=1))

    return DeepSet()


def train_set_policy(
    spec, datasets, *, epochs=40, lr=3e-3, batch=256, seed=0, test=None, progress=True
):
    """Train on ``datasets`` (list of :class:`HeadingDataset`); returns ``(model, history)``.

    ``test``: ``{M: HeadingDataset}`` held-out sets, evaluated after the last epoch
    (mean absolute deviation [deg] from the CRTO heading, per M).
    """
    import torch

    torch.manual_seed(seed)
    torch.set_num_threads(1)
    rng = np.random.default_rng(seed)
    data = [tuple(torch.from_numpy(a) for a in arrays(spec, ds)) for ds in datasets]
    model = _torch_model(spec)
    opt = torch.optim.Adam(model.parameters(), lr=lr)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=epochs)
    lossf = torch.nn.CrossEntropyLoss()
    history = []
    t0 = time.perf_counter()
    for ep in range(epochs):
        plan = [(i, s) for i, d in enumerate(data) for s in range(0, len(d[3]), batch)]
        perms = [torch.from_numpy(rng.permutation(len(d[3]))) for d in data]
        total = 0.0
        for k in rng.permutation(len(plan)):
            i, s = plan[k]
            idx = perms[i][s : s + batch]
            own, nbr, mask, y = (a[idx] for a in data[i])
            opt.zero_grad()
            loss = lossf(model(own, nbr, mask), y)
            loss.backward()
            opt.step()
            total += loss.item() * len(idx)
        sched.step()
        n = sum(len(d[3]) for d in data)
        history.append({"epoch": ep + 1, "loss": total / n, "seconds": time.perf_counter() - t0})
        if progress:
            sys.stderr.write(
                f"epoch {ep + 1}/{epochs} loss {total / n:.4f} ({time.perf_counter() - t0:.0f} s)\n"
            )
    return model, history


def deviation_deg(spec: SetPolicySpec, model, ds: HeadingDataset) -> float:
    """Mean absolute deviation [deg] of the model's heading from the CRTO label on ``ds``."""
    import torch

    own, nbr, mask, cls = arrays(spec, ds)
    with torch.no_grad():
        pred = (
            model(torch.from_numpy(own), torch.from_numpy(nbr), torch.from_numpy(mask))
            .argmax(1)
            .numpy()
        )
    turn = spec.turn_offsets
    return float(np.rad2deg(np.abs(turn[pred] - turn[cls]).mean()))


def to_onnx(spec: SetPolicySpec, model, metadata: dict):
    """The trained torch model as an ONNX graph (dynamic agents and neighbour axes)."""
    import onnx
    from onnx import TensorProto, helper, numpy_helper

    inits, nodes = [], []

    def const(name, arr):
        inits.append(numpy_helper.from_array(np.asarray(arr, dtype=np.float32), name))
        return name

    def dense(prefix, cur, seq, act_last):
        linears = [mod for mod in seq if hasattr(mod, "weight")]
        for i, lin in enumerate(linears):
            w = const(f"{prefix}W{i}", lin.weight.detach().numpy().T)
            b = const(f"{prefix}b{i}", lin.bias.detach().numpy())
            nodes.append(helper.make_node("MatMul", [cur, w], [f"{prefix}m{i}"]))
            nodes.append(helper.make_node("Add", [f"{prefix}m{i}", b], [f"{prefix}a{i}"]))
            cur = f"{prefix}a{i}"
            if i < len(linears) - 1 or act_last:
                nodes.append(helper.make_node("Tanh", [cur], [f"{prefix}t{i}"]))
                cur = f"{prefix}t{i}"
        return cur

    h = dense("enc", "neighbours", model.enc, True)  # (A, K, E)
    inits.append(numpy_helper.from_array(np.array([2], dtype=np.int64), "ax2"))
    inits.append(numpy_helper.from_array(np.array([1], dtype=np.int64), "ax1"))
    const("one", 1.0)
    const("neg", MASK_NEG)
    nodes += [
        helper.make_node("Unsqueeze", ["mask", "ax2"], ["m3"]),
        helper.make_node("ReduceSum", ["mask", "ax1"], ["cnt"], keepdims=1),  # (A, 1)
        helper.make_node("Mul", [h, "m3"], ["hm"]),
        helper.make_node("ReduceSum", ["hm", "ax1"], ["hsum"], keepdims=0),
        helper.make_node("Max", ["cnt", "one"], ["cntc"]),
        helper.make_node("Div", ["hsum", "cntc"], ["hmean"]),
        helper.make_node("Sub", ["m3", "one"], ["m3m1"]),
        helper.make_node("Mul", ["m3m1", "neg"], ["pen"]),
        helper.make_node("Add", [h, "pen"], ["hpen"]),
        helper.make_node("ReduceMax", ["hpen"], ["hmax0"], axes=[1], keepdims=0),
        helper.make_node("Min", ["cnt", "one"], ["any"]),
        helper.make_node("Mul", ["hmax0", "any"], ["hmax"]),
    ]
    parts = {"mean": ["hmean"], "max": ["hmax"], "sum": ["hsum"], "mean+max": ["hmean", "hmax"]}
    nodes.append(helper.make_node("Concat", ["own", *parts[spec.pooling]], ["x"], axis=1))
    out = dense("head", "x", model.head, False)
    nodes.append(helper.make_node("Identity", [out], ["logits"]))
    graph = helper.make_graph(
        nodes,
        "dcag_set_policy",
        [
            helper.make_tensor_value_info("own", TensorProto.FLOAT, ["agents", N_OWN]),
            helper.make_tensor_value_info(
                "neighbours", TensorProto.FLOAT, ["agents", "slots", N_NEIGHBOUR]
            ),
            helper.make_tensor_value_info("mask", TensorProto.FLOAT, ["agents", "slots"]),
        ],
        [helper.make_tensor_value_info("logits", TensorProto.FLOAT, ["agents", spec.n_headings])],
        initializer=inits,
    )
    onnx_model = helper.make_model(
        graph, opset_imports=[helper.make_opsetid("", 17)], producer_name="aoaswarm"
    )
    onnx_model.ir_version = 8
    helper.set_model_props(onnx_model, {"aoaswarm": json.dumps(metadata, sort_keys=True)})
    onnx.checker.check_model(onnx_model)
    return onnx_model


def save_set_policy(path, spec, model, metadata) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(to_onnx(spec, model, metadata).SerializeToString())
    path.with_suffix(".json").write_text(json.dumps(metadata, indent=2, sort_keys=True) + "\n")
    return path


def build_set_metadata(spec: SetPolicySpec, datasets, **extra) -> dict:
    from .. import __version__

    envs = {dataset_envelope(ds.metadata, size_independent=True).key(): ds for ds in datasets}
    if len(envs) != 1:
        raise ValueError("the datasets of a size-independent policy must share one envelope")
    env = dataset_envelope(datasets[0].metadata, size_independent=True)
    return {
        "kind": SET_KIND,
        "format": SET_FORMAT,
        "spec": spec.to_dict(),
        "envelope": env.to_dict(),
        "train_sizes": sorted(ds.n_uavs for ds in datasets),
        "data_hashes": [ds.data_hash() for ds in datasets],
        "package_version": __version__,
        **extra,
    }


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m aoaswarm.learning.settrain", description=__doc__)
    p.add_argument("data", nargs="+", help="training sets (Parquet, one per swarm size)")
    p.add_argument("--test", nargs="*", default=[], help="held-out sets (Parquet)")
    p.add_argument("--out", required=True)
    p.add_argument("--epochs", type=int, default=40)
    p.add_argument("--pooling", default="mean+max", choices=("mean", "max", "sum", "mean+max"))
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--lr", type=float, default=5e-3, help="Adam learning rate (cosine decay)")
    p.add_argument("--batch", type=int, default=1024, help="rows per minibatch")
    p.add_argument("--encoder", default="64,64", help="per-neighbour encoder widths")
    p.add_argument("--head", default="64,64", help="decision head widths")
    p.add_argument(
        "--configs", default="", help="use the first N configurations of each set, e.g. 6000,5000"
    )
    a = p.parse_args(argv)
    train_sets = [HeadingDataset.load(x) for x in a.data]
    if a.configs:
        limits = [int(v) for v in a.configs.split(",")]
        if len(limits) != len(train_sets):
            p.error(f"--configs: {len(limits)} numbers for {len(train_sets)} training sets")
        train_sets = [
            ds.subset(np.arange(min(n, ds.n_configs)))
            for ds, n in zip(train_sets, limits, strict=True)
        ]
    widths = lambda text: tuple(int(v) for v in text.split(","))  # noqa: E731
    spec = SetPolicySpec.from_context(
        train_sets[0].context(), pooling=a.pooling, encoder=widths(a.encoder), head=widths(a.head)
    )
    t0 = time.perf_counter()
    model, hist = train_set_policy(
        spec, train_sets, epochs=a.epochs, lr=a.lr, batch=a.batch, seed=a.seed
    )
    secs = time.perf_counter() - t0
    held = {}
    for x in a.test:
        ds = HeadingDataset.load(x)
        held[str(ds.n_uavs)] = deviation_deg(spec, model, ds)
    meta = build_set_metadata(
        spec,
        train_sets,
        training={
            "epochs": a.epochs,
            "seed": a.seed,
            "lr": a.lr,
            "batch": a.batch,
            "configs": {str(ds.n_uavs): ds.n_configs for ds in train_sets},
            "history": hist,
            "seconds": secs,
            "final_loss": hist[-1]["loss"],
            "rows": {str(ds.n_uavs): ds.n_configs * ds.n_uavs for ds in train_sets},
        },
        held_out_deg=held,
        command="python -m aoaswarm.learning.settrain " + " ".join(argv or sys.argv[1:]),
    )
    save_set_policy(a.out, spec, model, meta)
    print(json.dumps({"out": a.out, "seconds": secs, "held_out_deg": held, "pooling": a.pooling}))
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
