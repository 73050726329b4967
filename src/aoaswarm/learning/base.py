r"""DCAG policy specification and the numpy reference of the per-UAV networks (DESIGN section 6).

A DCAG policy is one small multilayer perceptron per UAV. All ``M`` networks of a swarm are
stored *stacked*: layer ``l`` has weights ``W_l`` of shape ``(M, n_in, n_out)`` and biases
``b_l`` of shape ``(M, n_out)``, and UAV ``a``'s network maps its own feature row
``x_a`` (built from agent ``a``'s local view only) as

.. math:: z_{l+1} = \sigma(z_l W_{l,a} + b_{l,a}), \qquad z_0 = x_a,

with :math:`\sigma` the activation on every hidden layer and the identity on the output. The
stacking is a storage and speed device: the networks share no weights and agent ``a``'s output
depends only on row ``a``.

Two modes:

- ``"paper"``: inputs :math:`r_j` and :math:`\phi_j` of every UAV in both angle ranges, self
  first (the ranges scaled by :math:`R_h`); ``M`` hidden layers of ``2M`` units (4 x 12 for
  M = 2, the paper's experiment); outputs the
  next heading in both ranges, head ``"dual"``, loss the smaller of the two deviations.
- ``"improved"``: sin/cos angles in a frame rotated to the UAV's own bearing to the estimate,
  current headings of all UAVs, normalized ranges and proximity indicators; head
  ``"classes"`` (logits over the candidate turns) or ``"sincos"`` (sin/cos of the turn).
"""

from __future__ import annotations

import itertools
import json
from dataclasses import dataclass, field, fields
from functools import cached_property

import numpy as np

from ..core._validate import positive_int, positive_scalar

MODES = ("paper", "improved")
HEADS = ("dual", "classes", "sincos")
ACTIVATIONS = ("tanh", "relu")
#: version of the model metadata layout
FORMAT_VERSION = 1


@dataclass(frozen=True)
class PolicySpec:
    """Everything that fixes the shape and meaning of a DCAG policy's inputs and outputs.

    Attributes
    ----------
    n_uavs : int
        Swarm size ``M`` (one network per UAV).
    mode : {"paper", "improved"}
    head : {"dual", "classes", "sincos"}
        ``"dual"`` only with ``"paper"``; ``"classes"``/``"sincos"`` only with ``"improved"``.
    hidden : tuple of int
        Hidden-layer widths (paper: ``(2M,) * M``).
    activation : {"tanh", "relu"}
    u_max : float
        Turn limit [rad] (eq. 39); the candidate turns are ``linspace(-u_max, u_max, n_headings)``.
    n_headings : int
    r_low, r_high : float
        Range envelope [m] (eqs. 40-41).
    c_low : float
        Anti-collision distance [m] (eq. 43).
    step : float
        Distance flown per decision, :math:`v_0 T` [m].
    """

    n_uavs: int
    mode: str = "improved"
    head: str = "classes"
    hidden: tuple[int, ...] = field(default=(64, 64))
    activation: str = "tanh"
    u_max: float = float(np.deg2rad(15.0))
    n_headings: int = 31
    r_low: float = 1000.0
    r_high: float = 20000.0
    c_low: float = 200.0
    step: float = 100.0

    def __post_init__(self):
        object.__setattr__(self, "n_uavs", positive_int("n_uavs", self.n_uavs))
        if self.n_uavs < 2:
            raise ValueError(f"`n_uavs` must be >= 2 for a swarm policy, got {self.n_uavs}")
        if self.mode not in MODES:
            raise ValueError(f"`mode` must be one of {MODES}, got {self.mode!r}")
        if self.head not in HEADS:
            raise ValueError(f"`head` must be one of {HEADS}, got {self.head!r}")
        if (self.mode == "paper") != (self.head == "dual"):
            raise ValueError(
                f"`head` {self.head!r} does not fit `mode` {self.mode!r}: the paper mode uses "
                "'dual', the improved mode 'classes' or 'sincos'"
            )
        if self.activation not in ACTIVATIONS:
            raise ValueError(f"`activation` must be one of {ACTIVATIONS}, got {self.activation!r}")
        hidden = tuple(positive_int("hidden", h) for h in self.hidden)
        object.__setattr__(self, "hidden", hidden)
        object.__setattr__(self, "n_headings", positive_int("n_headings", self.n_headings))
        if self.head == "classes" and self.n_headings < 2:
            raise ValueError("`n_headings` must be >= 2 for the 'classes' head")
        for name in ("u_max", "r_low", "r_high", "c_low", "step"):
            object.__setattr__(self, name, positive_scalar(name, getattr(self, name)))
        if self.r_high <= self.r_low:
            raise ValueError(f"`r_high` ({self.r_high}) must exceed `r_low` ({self.r_low})")

    # -- constructors -------------------------------------------------------------------
    @classmethod
    def from_context(cls, n_uavs: int, context, *, mode: str = "improved", **kw) -> PolicySpec:
        """Spec whose envelope is taken from a :class:`~aoaswarm.planners.base.PlanningContext`.

        ``mode="paper"`` defaults to the paper's architecture: the 4 layers of 12 units of its
        2-UAV experiment (sec. VI-B) for M = 2, its rule of ``M`` hidden layers of ``2M``
        units (sec. V-B) otherwise.
        """
        c = context.constraints
        n = positive_int("n_uavs", n_uavs)
        if mode == "paper":
            kw.setdefault("head", "dual")
            kw.setdefault("hidden", (12,) * 4 if n == 2 else (2 * n,) * n)
        return cls(
            n_uavs=n,
            mode=mode,
            u_max=c.u_max,
            n_headings=context.n_headings,
            r_low=c.r_low,
            r_high=c.r_high,
            c_low=c.c_low,
            step=context.speed * context.dt,
            **kw,
        )

    # -- shapes ---------------------------------------------------------------------------
    @property
    def n_features(self) -> int:
        """Input width of each UAV's network."""
        m = self.n_uavs
        return 3 * m if self.mode == "paper" else 5 + 6 * (m - 1)

    @property
    def n_outputs(self) -> int:
        return {"dual": 2, "sincos": 2, "classes": self.n_headings}[self.head]

    @property
    def layer_sizes(self) -> tuple[int, ...]:
        return (self.n_features, *self.hidden, self.n_outputs)

    @cached_property
    def turn_offsets(self) -> np.ndarray:
        """Candidate turns ``linspace(-u_max, u_max, n_headings)`` [rad] (read-only)."""
        t = np.linspace(-self.u_max, self.u_max, self.n_headings)
        t.flags.writeable = False
        return t

    # -- (de)serialization ----------------------------------------------------------------
    def to_dict(self) -> dict:
        d = {f.name: getattr(self, f.name) for f in fields(self)}
        d["hidden"] = list(self.hidden)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> PolicySpec:
        try:
            d = dict(d)
            d["hidden"] = tuple(d["hidden"])
            return cls(**d)
        except (KeyError, TypeError) as exc:
            raise ValueError(f"invalid policy spec {d!r}: {exc}") from exc

    def envelope_mismatch(self, n_uavs: int, context) -> list[str]:
        """Differences between this spec and a swarm/context, as readable strings (empty = ok)."""
        c = context.constraints
        want = {
            "n_uavs": (self.n_uavs, n_uavs),
            "u_max": (self.u_max, c.u_max),
            "r_low": (self.r_low, c.r_low),
            "r_high": (self.r_high, c.r_high),
            "c_low": (self.c_low, c.c_low),
            "step (speed*dt)": (self.step, context.speed * context.dt),
        }
        if self.head == "classes":
            want["n_headings"] = (self.n_headings, context.n_headings)
        out = []
        for name, (model_val, swarm_val) in want.items():
            if not np.isclose(model_val, swarm_val, rtol=1e-9, atol=0.0):
                out.append(f"{name}: model {model_val:g}, swarm {swarm_val:g}")
        return out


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
            raise ValueError(f"`activation` must be one of {ACTIVATIONS}, got {self.activation!r}")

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
            raise ValueError(f"`vector` has {v.size} entries, the network has {i}")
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


def dumps_metadata(meta: dict) -> str:
    """Canonical JSON of model metadata (sorted keys)."""
    return json.dumps(meta, sort_keys=True)
