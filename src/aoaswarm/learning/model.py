"""torch version of the stacked per-UAV networks and their losses (training only).

The module mirrors :func:`aoaswarm.learning.base.mlp_forward`: features ``(B, M, F)`` ->
outputs ``(B, M, O)``, UAV ``a``'s output a function of row ``a`` and of its own weights only.
Computation in float32 (what the exported ONNX graph uses).
"""

from __future__ import annotations

import numpy as np
import torch

from .base import MLPWeights, PolicySpec


class StackedMLP(torch.nn.Module):
    """``M`` independent MLPs evaluated together with batched matrix products."""

    def __init__(self, weights: MLPWeights):
        super().__init__()
        self.activation = weights.activation
        self.ws = torch.nn.ParameterList(
            torch.nn.Parameter(torch.tensor(w, dtype=torch.float32)) for w in weights.weights
        )
        self.bs = torch.nn.ParameterList(
            torch.nn.Parameter(torch.tensor(b, dtype=torch.float32)) for b in weights.biases
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        z = x.transpose(0, 1)  # (M, B, F)
        last = len(self.ws) - 1
        for i, (w, b) in enumerate(zip(self.ws, self.bs, strict=True)):
            z = torch.baddbmm(b[:, None, :], z, w)
            if i < last:
                z = torch.tanh(z) if self.activation == "tanh" else torch.relu(z)
        return z.transpose(0, 1)

    def to_weights(self) -> MLPWeights:
        """Current parameters as (float64) :class:`MLPWeights`."""
        return MLPWeights(
            tuple(w.detach().cpu().numpy().astype(np.float64) for w in self.ws),
            tuple(b.detach().cpu().numpy().astype(np.float64) for b in self.bs),
            self.activation,
        )


def loss_per_uav(spec: PolicySpec, outputs: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Training loss per UAV, shape ``(M,)`` (mean over the batch).

    - ``"dual"`` (paper): :math:`\\min(|o_1 - \\Phi_{[-\\pi,\\pi]}|, |o_2 - \\Phi_{[0,2\\pi]}|)`;
    - ``"classes"``: cross-entropy over the candidate turns;
    - ``"sincos"``: squared error of (sin, cos) of the turn.
    """
    if spec.head == "dual":
        d = torch.minimum(
            (outputs[..., 0] - target[..., 0]).abs(), (outputs[..., 1] - target[..., 1]).abs()
        )
        return d.mean(dim=0)
    if spec.head == "classes":
        logp = torch.log_softmax(outputs, dim=-1)
        nll = -torch.gather(logp, -1, target[..., None]).squeeze(-1)
        return nll.mean(dim=0)
    return ((outputs - target) ** 2).sum(-1).mean(dim=0)


def as_tensor(spec: PolicySpec, array) -> torch.Tensor:
    """Features or targets as tensors (class targets as int64, the rest float32)."""
    a = np.asarray(array)
    if spec.head == "classes" and a.dtype.kind in "iu":
        return torch.as_tensor(a, dtype=torch.int64)
    return torch.as_tensor(a, dtype=torch.float32)
