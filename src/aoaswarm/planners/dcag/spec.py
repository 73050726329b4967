r"""DCAG policy specification: the shape, meaning and envelope of a policy, and its metadata.

A :class:`PolicySpec` fixes what a DCAG policy's inputs and outputs are (mode, head, hidden
widths, the feature layout) and the envelope it was trained for (DESIGN section 13). The
metadata of an exported model (JSON under the ONNX ``metadata_props`` key ``"aoaswarm"``) holds
the format version and the spec; :func:`read_metadata_props` checks it when a model is loaded.

Two modes:

- ``"paper"``: inputs :math:`r_j` and :math:`\phi_j` of every UAV in both angle ranges, self
  first (the ranges scaled by :math:`R_h`); ``M`` hidden layers of ``2M`` units (4 x 12 for
  M = 2, the paper's experiment); outputs the next heading in both ranges, head ``"dual"``,
  loss the smaller of the two deviations.
- ``"improved"``: sin/cos angles in a frame rotated to the UAV's own bearing to the estimate,
  current headings of all UAVs, normalized ranges and proximity indicators; head
  ``"classes"`` (logits over the candidate turns) or ``"sincos"`` (sin/cos of the turn).

This module is numpy only: running a policy (:mod:`aoaswarm.planners.dcag`) needs it, training
(:mod:`aoaswarm.learning`) builds on it.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field, fields
from functools import cached_property
from pathlib import Path

import numpy as np

from ...core._validate import positive_int, positive_scalar
from ...errors import InputError

MODES = ("paper", "improved")
HEADS = ("dual", "classes", "sincos")
ACTIVATIONS = ("tanh", "relu")
#: version of the model metadata layout
FORMAT_VERSION = 1
#: key of the JSON metadata in an ONNX model's ``metadata_props``
META_KEY = "aoaswarm"
#: ``kind`` field of a DCAG policy's metadata
KIND = "aoaswarm-dcag-policy"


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
            raise InputError(f"`n_uavs` must be >= 2 for a swarm policy, got {self.n_uavs}")
        if self.mode not in MODES:
            raise InputError(f"`mode` must be one of {MODES}, got {self.mode!r}")
        if self.head not in HEADS:
            raise InputError(f"`head` must be one of {HEADS}, got {self.head!r}")
        if (self.mode == "paper") != (self.head == "dual"):
            raise InputError(
                f"`head` {self.head!r} does not fit `mode` {self.mode!r}: the paper mode uses "
                "'dual', the improved mode 'classes' or 'sincos'"
            )
        if self.activation not in ACTIVATIONS:
            raise InputError(f"`activation` must be one of {ACTIVATIONS}, got {self.activation!r}")
        hidden = tuple(positive_int("hidden", h) for h in self.hidden)
        object.__setattr__(self, "hidden", hidden)
        object.__setattr__(self, "n_headings", positive_int("n_headings", self.n_headings))
        if self.head == "classes" and self.n_headings < 2:
            raise InputError("`n_headings` must be >= 2 for the 'classes' head")
        for name in ("u_max", "r_low", "r_high", "c_low", "step"):
            object.__setattr__(self, name, positive_scalar(name, getattr(self, name)))
        if self.r_high <= self.r_low:
            raise InputError(f"`r_high` ({self.r_high}) must exceed `r_low` ({self.r_low})")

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
            raise InputError(f"invalid policy spec {d!r}: {exc}") from exc

    def envelope_mismatch(self, n_uavs: int, context) -> list[str]:
        """Differences of the spec's own fields from a swarm/context (empty = ok).

        Only M, u_max, R_l, R_h, c_l, v0 T and n_headings: the full check of everything the
        labels depend on is :meth:`~.policy.DCAGPolicy.mismatch` (:mod:`.envelope`).
        """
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


def dumps_metadata(meta: dict) -> str:
    """Canonical JSON of model metadata (sorted keys)."""
    return json.dumps(meta, sort_keys=True)


def read_metadata_props(props: dict, source) -> dict:
    """Parse and check the embedded metadata of a model (``ValueError`` if absent or foreign)."""
    raw = props.get(META_KEY)
    if raw is None:
        raise InputError(f"{source} is not an aoaswarm DCAG model (no '{META_KEY}' metadata)")
    try:
        meta = json.loads(raw)
    except json.JSONDecodeError as exc:
        raise InputError(f"{source}: corrupt model metadata: {exc}") from exc
    if meta.get("kind") != KIND:
        raise InputError(f"{source} is not an aoaswarm DCAG model (kind {meta.get('kind')!r})")
    if meta.get("format") != FORMAT_VERSION:
        raise InputError(
            f"{source}: model format {meta.get('format')!r} is not supported "
            f"(this version reads {FORMAT_VERSION})"
        )
    return meta


def read_model_bytes(path) -> bytes:
    """The bytes of the model file ``path`` (``InputError`` naming it when it cannot be read)."""
    p = Path(path)
    try:
        return p.read_bytes()
    except OSError as exc:
        raise InputError(f"cannot read DCAG model {p}: {exc.strerror or exc}") from exc
