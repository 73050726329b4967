r"""Stacked weights and the numpy reference of the per-UAV networks (DESIGN section 6).

A DCAG policy is one small multilayer perceptron per UAV. All ``M`` networks of a swarm are
stored *stacked*: layer ``l`` has weights ``W_l`` of shape ``(M, n_in, n_out)`` and biases
``b_l`` of shape ``(M, n_out)``, and UAV ``a``'s network maps its own feature row
``x_a`` (built from agent ``a``'s local view only) as

.. math:: z_{l+1} = \sigma(z_l W_{l,a} + b_{l,a}), \qquad z_0 = x_a,

with :math:`\sigma` the activation on every hidden layer and the identity on the output. The
stacking is a storage and speed device: the networks share no weights and agent ``a``'s output
depends only on row ``a``.

The spec (:class:`PolicySpec`: modes, heads, feature layout, envelope) lives with the
runtime in :mod:`aoaswarm.planners.dcag.spec` and is re-exported here.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..planners.dcag.spec import (  # noqa: F401  (re-exported: the spec lives with the runtime)
    ACTIVATIONS,
    FORMAT_VERSION,
    HEADS,
    MODES,
    PolicySpec,
    dumps_metadata,
)


@dataclass(frozen=True)
class MLPWeights:
    """Stacked weights of the ``M`` per-UAV networks (float64 master copy).

    ``weights[l]``: ``(M, n_in, n_out)``; ``biases[l]``: ``(M, n_out)``.
    """

    weights: tuple[np.ndarray, ...]
    biases: tuple[np.ndarray, ...]
    activation: str = "tanh"

    def __post_init__(self):
        if len(self.weights) != len(self.biases) or not self.weights:
            raise ValueError("`weights` and `biases` must be non-empty and of equal length")
        m = self.weights[0].shape[0]
        for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            if w.ndim != 3 or b.shape != (w.shape[0], w.shape[2]) or w.shape[0] != m:
                raise ValueError(f"layer {i}: weights {w.shape} and biases {b.shape} mismatch")
            if i and w.shape[1] != self.weights[i - 1].shape[2]:
                raise ValueError(f"layer {i}: input width {w.shape[1]} != previous output")
        if self.activation not in ACTIVATIONS:
            raise InputError(f"`activation` must be one of {ACTIVATIONS}, got {self.activation!r}")

    @property
    def n_uavs(self) -> int:
        return self.weights[0].shape[0]

    @property
    def layer_sizes(self) -> tuple[int, ...]:
        return (self.weights[0].shape[1], *(w.shape[2] for w in self.weights))

    @classmethod
    def init(cls, spec: PolicySpec, rng: np.random.Generator) -> MLPWeights:
        """Glorot-uniform weights, zero biases: the *untrained* network (the paper's Fig. 11a)."""
        sizes = spec.layer_sizes
        ws, bs = [], []
        for n_in, n_out in itertools.pairwise(sizes):
            lim = np.sqrt(6.0 / (n_in + n_out))
            ws.append(rng.uniform(-lim, lim, size=(spec.n_uavs, n_in, n_out)))
            bs.append(np.zeros((spec.n_uavs, n_out)))
        return cls(tuple(ws), tuple(bs), spec.activation)

    # -- flat parameter vectors (CMA-ES works on one UAV's vector) ------------------------
    def flat(self, uav: int) -> np.ndarray:
        """UAV ``uav``'s parameters as one vector (layer by layer: W then b)."""
        parts = []
        for w, b in zip(self.weights, self.biases, strict=True):
            parts += [w[uav].ravel(), b[uav].ravel()]
        return np.concatenate(parts)

    def with_flat(self, uav: int, vector) -> MLPWeights:
        """Copy with UAV ``uav``'s parameters replaced by ``vector``."""
        v = np.asarray(vector, dtype=np.float64)
        ws = [w.copy() for w in self.weights]
        bs = [b.copy() for b in self.biases]
        i = 0
        for w, b in zip(ws, bs, strict=True):
            n = w[uav].size
            w[uav] = v[i : i + n].reshape(w.shape[1:])
            i += n
            b[uav] = v[i : i + b.shape[1]]
            i += b.shape[1]
        if i != v.size:
            raise InputError(f"`vector` has {v.size} entries, the network has {i}")
        return MLPWeights(tuple(ws), tuple(bs), self.activation)

    def n_params(self) -> int:
        """Parameters of one UAV's network."""
        return sum(w[0].size + b.shape[1] for w, b in zip(self.weights, self.biases, strict=True))


def _act(z, activation):
    return np.tanh(z) if activation == "tanh" else np.maximum(z, 0.0)


def mlp_forward(weights: MLPWeights, x) -> np.ndarray:
    """Reference forward pass: features ``(B, M, F)`` -> outputs ``(B, M, O)``."""
    z = np.asarray(x, dtype=np.float64).transpose(1, 0, 2)  # (M, B, F): batched BLAS
    last = len(weights.weights) - 1
    for i, (w, b) in enumerate(zip(weights.weights, weights.biases, strict=True)):
        z = z @ w + b[:, None, :]
        if i < last:
            z = _act(z, weights.activation)
    return z.transpose(1, 0, 2)


def population_forward(weights: list[np.ndarray], biases: list[np.ndarray], x, activation):
    """Forward pass of a population of one UAV's networks.

    ``weights[l]``: ``(P, n_in, n_out)``, ``biases[l]``: ``(P, n_out)``, ``x``: ``(N, F)``;
    returns ``(P, N, O)``. Used by the evolutionary trainer.
    """
    z = np.asarray(x, dtype=np.float64)[None]
    last = len(weights) - 1
    for i, (w, b) in enumerate(zip(weights, biases, strict=True)):
        z = z @ w + b[:, None, :]
        if i < last:
            z = _act(z, activation)
    return z
