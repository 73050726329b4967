"""ONNX export of DCAG policies, with metadata, and reading weights back (resume).

The graph is built directly with :mod:`onnx.helper` from the weights (no torch needed, so
networks trained by CMA-ES export the same way). For input ``features`` ``(B, M, F)``::

    z = Transpose(features, perm=[1, 0, 2])          # (M, B, F)
    z = act(MatMul(z, W_l) + b_l)  for each hidden layer   (W_l: (M, n_in, n_out))
    outputs = Transpose(MatMul(z, W_L) + b_L, perm=[1, 0, 2])   # (B, M, O)

float32 throughout; the batch dimension is dynamic. The metadata (JSON, key
``"aoaswarm"`` of ``metadata_props``) holds the format version, the :class:`PolicySpec`
(``n_uavs`` and the feature spec), the training-data hash and the package version; a JSON
sidecar next to the file repeats it for people and tools.
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..planners.dcag.envelope import NO_LABEL_SAFETY, Envelope
from ..planners.dcag.spec import (
    FORMAT_VERSION,
    KIND,
    META_KEY,
    PolicySpec,
    dumps_metadata,
    read_metadata_props,
)
from .base import MLPWeights

OPSET = 17


def spec_envelope(spec: PolicySpec, context=None, **labels) -> Envelope:
    """The envelope of ``spec``: its turn limit, grid, step and constraints, the rest from
    ``context`` (default: the paper's, :func:`~.dataset.default_context`).

    For networks that were not trained on a labelled set (the untrained baseline, test
    fixtures); a trained policy records its data's envelope (:func:`dataset_envelope`).
    """
    from .heading_dataset import default_context

    env = Envelope.from_context(spec.n_uavs, context or default_context(), **labels)
    return replace(
        env,
        u_max=spec.u_max,
        n_headings=spec.n_headings,
        step=spec.step,
        r_low=spec.r_low,
        r_high=spec.r_high,
        c_low=spec.c_low,
    )


def dataset_envelope(metadata: dict, *, size_independent: bool = False) -> Envelope:
    """The envelope of the labels of a dataset (its metadata: context and config)."""
    from .heading_dataset import context_from_dict

    cfg = metadata.get("config", {})
    env = Envelope.from_context(
        None if size_independent else int(metadata["n_uavs"]),
        context_from_dict(metadata["context"]),
        criterion=cfg.get("criterion", "trace"),
        objective=cfg.get("objective", "instantaneous"),
        variance_term=cfg.get("variance_term", True),
        # datasets made before the safe labeller say nothing: the one-step CRTO's labels
        safety=metadata.get("label_safety", cfg.get("label_safety", NO_LABEL_SAFETY)),
    )
    return env


def build_metadata(
    spec: PolicySpec, *, data_hash: str | None = None, envelope: Envelope | None = None, **extra
) -> dict:
    """Model metadata: format, spec, feature layout, envelope, data hash, package version,
    extras. ``envelope`` defaults to :func:`spec_envelope` of ``spec``."""
    from .. import __version__

    meta = {
        "kind": KIND,
        "format": FORMAT_VERSION,
        "n_uavs": spec.n_uavs,
        "spec": spec.to_dict(),
        "features": {
            "mode": spec.mode,
            "n_features": spec.n_features,
            "head": spec.head,
            "n_outputs": spec.n_outputs,
            "order": "self first, then the others in index order",
        },
        "envelope": (envelope or spec_envelope(spec)).to_dict(),
        "data_hash": data_hash,
        "package_version": __version__,
    }
    meta.update(extra)
    return meta


def to_onnx(weights: MLPWeights, spec: PolicySpec, metadata: dict):
    """The policy as an :class:`onnx.ModelProto` (checked)."""
    import onnx
    from onnx import TensorProto, helper, numpy_helper

    if weights.layer_sizes != spec.layer_sizes or weights.n_uavs != spec.n_uavs:
        raise InputError(
            f"weights of layer sizes {weights.layer_sizes} for {weights.n_uavs} UAVs do not fit "
            f"the spec {spec.layer_sizes} for {spec.n_uavs}"
        )
    m, f, o = spec.n_uavs, spec.n_features, spec.n_outputs
    nodes = [helper.make_node("Transpose", ["features"], ["z0"], perm=[1, 0, 2])]
    inits = []
    last = len(weights.weights) - 1
    cur = "z0"
    act = "Tanh" if weights.activation == "tanh" else "Relu"
    for i, (w, b) in enumerate(zip(weights.weights, weights.biases, strict=True)):
        inits.append(numpy_helper.from_array(w.astype(np.float32), f"W{i}"))
        inits.append(numpy_helper.from_array(b[:, None, :].astype(np.float32), f"b{i}"))
        nodes.append(helper.make_node("MatMul", [cur, f"W{i}"], [f"m{i}"]))
        nodes.append(helper.make_node("Add", [f"m{i}", f"b{i}"], [f"a{i}"]))
        if i < last:
            nodes.append(helper.make_node(act, [f"a{i}"], [f"z{i + 1}"]))
            cur = f"z{i + 1}"
        else:
            cur = f"a{i}"
    nodes.append(helper.make_node("Transpose", [cur], ["outputs"], perm=[1, 0, 2]))
    graph = helper.make_graph(
        nodes,
        "dcag_policy",
        [helper.make_tensor_value_info("features", TensorProto.FLOAT, ["batch", m, f])],
        [helper.make_tensor_value_info("outputs", TensorProto.FLOAT, ["batch", m, o])],
        initializer=inits,
    )
    model = helper.make_model(
        graph, opset_imports=[helper.make_opsetid("", OPSET)], producer_name="aoaswarm"
    )
    model.ir_version = 8
    helper.set_model_props(model, {META_KEY: dumps_metadata(metadata)})
    onnx.checker.check_model(model)
    return model


def save_policy(path, weights: MLPWeights, spec: PolicySpec, metadata: dict) -> Path:
    """Write ``path`` (ONNX) and its JSON sidecar ``path.with_suffix('.json')``."""
    path = Path(path)
    model = to_onnx(weights, spec, metadata)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(model.SerializeToString())
    path.with_suffix(".json").write_text(json.dumps(metadata, indent=2, sort_keys=True) + "\n")
    return path


def load_weights(path) -> tuple[MLPWeights, PolicySpec, dict]:
    """Weights, spec and metadata of a saved policy (to resume training or inspect it)."""
    import onnx
    from onnx import numpy_helper

    try:
        model = onnx.load(str(path))
    except Exception as exc:  # protobuf DecodeError, OSError, ...
        raise InputError(f"cannot read DCAG model {path}: {exc}") from exc
    meta = read_metadata_props({p.key: p.value for p in model.metadata_props}, path)
    spec = PolicySpec.from_dict(meta["spec"])
    arrays = {t.name: numpy_helper.to_array(t) for t in model.graph.initializer}
    n_layers = len(spec.layer_sizes) - 1
    try:
        ws = tuple(arrays[f"W{i}"].astype(np.float64) for i in range(n_layers))
        bs = tuple(arrays[f"b{i}"][:, 0, :].astype(np.float64) for i in range(n_layers))
    except KeyError as exc:
        raise InputError(f"{path}: missing weight tensor {exc}") from exc
    weights = MLPWeights(ws, bs, spec.activation)
    if weights.layer_sizes != spec.layer_sizes:
        raise InputError(f"{path}: weight shapes {weights.layer_sizes} != spec {spec.layer_sizes}")
    return weights, spec, meta
