"""On-demand training of a DCAG policy for an envelope (``model=auto``).

Called by :mod:`aoaswarm.planners.dcag.auto`.

:func:`train_for_envelope` labels a dataset with CRTO for the envelope (the scenario's planning
context, criterion, objective, variance term, label safety: the safe CRTO unless the
envelope asks for the one-step CRTO's labels), trains the improved-mode network (Adam) and
writes ONNX + JSON metadata to the cache path. Before it starts it prints one line with its
sizes and an estimate of the time: the labelling rate measured on a small probe chunk of the
same envelope, and the training rate recorded by the bundled M = 2 model's own training on
this package's reference machine, scaled by rows x epochs; progress bars follow.
"""

from __future__ import annotations

import json
import os
import sys
import time
from dataclasses import replace
from pathlib import Path

from ..errors import InputError
from ..planners.dcag.envelope import NO_LABEL_SAFETY, SAFE_LABELS, Envelope, differences
from ..planners.dcag.policy import bundled_model_path
from ..planners.dcag.spec import PolicySpec
from .dataset import DatasetConfig, generate_chunk, generate_dataset
from .export import dataset_envelope, save_policy

#: configurations of the probe chunk that times the labelling
PROBE = 32


def _train_rate() -> float | None:
    """Rows x epochs per second of the bundled M = 2 model's recorded training."""
    p = bundled_model_path(2)
    if p is None:
        return None
    try:
        meta = json.loads(p.with_suffix(".json").read_text())
        tr = meta["training"]
        rows = meta["dataset"]["config"]["n_samples"] * 2 * (1 - tr["config"]["test_fraction"])
        return rows * tr["generation"] / tr["seconds"]
    except (OSError, KeyError, ValueError, ZeroDivisionError):
        return None


def estimate_seconds(config: DatasetConfig, context, epochs: int) -> tuple[float, float | None]:
    """(labelling, training) seconds expected for ``config`` (training ``None`` if unknown)."""
    probe = replace(config, n_samples=min(PROBE, config.n_samples), chunk_size=PROBE)
    t0 = time.perf_counter()
    generate_chunk(0, probe, context)
    label = (time.perf_counter() - t0) * config.n_samples / probe.n_samples
    rate = _train_rate()
    rows = config.n_samples * config.n_uavs * 0.8
    return label, (None if rate is None else rows * epochs / rate)


def train_for_envelope(envelope: Envelope, context, path, *, training, progress=True) -> Path:
    """Label, train and save a policy for ``envelope`` at ``path`` (see the module docstring).

    ``training``: :class:`~aoaswarm.planners.dcag.auto.AutoTraining` (samples, epochs, seed).
    """
    from .train import TrainConfig, train

    labellers = {SAFE_LABELS: True, NO_LABEL_SAFETY: False}  # label safety -> safety flag
    if envelope.safety not in labellers:
        raise InputError(
            f"label_safety: no labeller for safety margins {envelope.safety!r} "
            f"(available: {', '.join(repr(k) for k in labellers)})"
        )
    m = int(envelope.n_uavs)
    cfg = DatasetConfig(
        n_uavs=m,
        n_samples=training.samples,
        seed=training.seed,
        chunk_size=min(2048, training.samples),
        objective=envelope.objective,
        criterion=envelope.criterion,
        variance_term=envelope.variance_term,
        safety=labellers[envelope.safety],
        spot_check=0,
    )
    label_s, train_s = estimate_seconds(cfg, context, training.epochs)
    if progress:
        est = f"~{label_s:.0f} s labelling" + (
            f" + ~{train_s:.0f} s training" if train_s is not None else ""
        )
        sys.stderr.write(
            f"DCAG model=auto: no model for this envelope yet; training one for M = {m} "
            f"({training.samples} CRTO-labelled configurations, {training.epochs} epochs): "
            f"{est}; cached as {path}\n"
        )
    t0 = time.perf_counter()
    ds = generate_dataset(cfg, context, progress=progress)
    got = dataset_envelope(ds.metadata)
    diff = differences(got, envelope)
    if diff:  # the labels must be exactly what was asked for
        raise InputError(f"the labelled set does not have the envelope asked for: {diff}")
    t_data = time.perf_counter() - t0
    spec = PolicySpec.from_context(m, context, mode="improved")
    tcfg = TrainConfig(generations=training.epochs, seed=training.seed)
    t0 = time.perf_counter()
    res = train(ds, spec, tcfg, progress=progress)
    meta = res.metadata(tcfg)
    meta["dataset"] = {"config": cfg.to_dict(), "seconds": t_data}
    meta["training"]["seconds"] = time.perf_counter() - t0
    meta["command"] = "model=auto"
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.onnx")
    save_policy(tmp, res.weights, spec, meta)
    os.replace(tmp.with_suffix(".json"), path.with_suffix(".json"))
    os.replace(tmp, path)
    if progress:
        sys.stderr.write(
            f"DCAG model=auto: trained in {t_data + meta['training']['seconds']:.0f} s "
            f"(held-out deviation {', '.join(f'{v:.2f}' for v in res.final().get('test_deg', []))}"
            " deg per UAV)\n"
        )
    return path
