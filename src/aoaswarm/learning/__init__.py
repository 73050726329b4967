"""DCAG learning: offline dataset from CRTO, per-UAV networks, training, ONNX export, runtime.

Importing this package (and running a policy) never imports torch; training does
(:mod:`aoaswarm.learning.train`, :mod:`aoaswarm.learning.model`, the ``[train]`` extra).
"""

from ..planners.dcag.features import decode, encode, full_view, targets
from ..planners.dcag.policy import DCAGPolicy, bundled_model_path, bundled_policy
from .base import MLPWeights, PolicySpec, mlp_forward
from .dataset import (
    DatasetChunk,
    DatasetConfig,
    HeadingDataset,
    assemble_chunks,
    chunk_rng,
    default_context,
    generate_chunk,
    generate_dataset,
    sample_configurations,
)
from .export import build_metadata, load_weights, save_policy, to_onnx

__all__ = [
    "DCAGPolicy",
    "DatasetChunk",
    "DatasetConfig",
    "HeadingDataset",
    "MLPWeights",
    "PolicySpec",
    "assemble_chunks",
    "build_metadata",
    "bundled_model_path",
    "bundled_policy",
    "chunk_rng",
    "decode",
    "default_context",
    "encode",
    "full_view",
    "generate_chunk",
    "generate_dataset",
    "load_weights",
    "mlp_forward",
    "sample_configurations",
    "save_policy",
    "targets",
    "to_onnx",
]
