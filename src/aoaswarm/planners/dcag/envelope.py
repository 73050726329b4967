r"""The envelope of a DCAG policy: every quantity its CRTO labels depend on (DESIGN section 13).

A network imitates the CRTO decision :math:`u^* = \arg\min_u f(J(u))` of its training set, and
that decision changes with the swarm size ``M`` (unless the policy is size-independent), the
turn limit and candidate grid (:math:`u_{max}`, ``n_headings``), the step :math:`v_0 T`, the
constraints (:math:`R_l, R_h, c_l, c_h`), the noise model (eq. 2: ``a``, :math:`SNR_0`,
:math:`r_0`, or the constant :math:`\sigma`), the samples per step ``N``, the variance term of
the Fisher information, the criterion and objective, and the safety margins of the labeller.
Flying a policy where any of them differs is refused with a message naming each differing
field (:func:`differences`), or a policy is trained for the scenario (``model=auto``).

:class:`Envelope` is recorded in the model metadata (key ``"envelope"``) by training and
compared at :meth:`~aoaswarm.planners.dcag.DCAGPlanner.reset`.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import asdict, dataclass, fields

from ...errors import InputError
from ..safety import SLACK_M

NOISE_MODELS = ("range", "constant")
#: ``safety`` of labels made by the one-step CRTO of the paper (no fallback check): the models
#: before the safe planners, and the paper mode's full-circle labels
NO_LABEL_SAFETY = "none"
#: ``safety`` of labels made by the safe CRTO (:class:`aoaswarm.learning.dataset.DatasetConfig`
#: ``safety=True``): every UAV's and pair's fallback orbit inside the limits tightened by the
#: planning slack; estimate margin 0 (a labelled state's emitter is known exactly), calm air.
#: Of the safety layer's settings only the slack and the fallback change these labels (the
#: k-sigma factor and cap of the estimate margin act on a covariance the labels do not have),
#: so the string names those; a change of either makes older models an envelope mismatch
SAFE_LABELS = f"safe-crto(orbit fallback, slack {SLACK_M:g} m, estimate margin 0 m)"
#: what the bundled models' labeller carries, and what a DCAG planner asks for by default
DEFAULT_LABEL_SAFETY = SAFE_LABELS
#: label safety of each policy mode when the planner is not told (``label_safety=None``):
#: the paper mode imitates the paper's full-circle labels, which have no fallback
MODE_LABEL_SAFETY = {"paper": NO_LABEL_SAFETY}


def wanted_label_safety(mode: str | None) -> str:
    """The label safety a DCAG planner asks of a policy of ``mode`` by default."""
    return MODE_LABEL_SAFETY.get(mode, DEFAULT_LABEL_SAFETY)


@dataclass(frozen=True)
class Envelope:
    """Everything the CRTO labels of a policy depend on.

    Attributes
    ----------
    n_uavs : int or None
        Swarm size ``M``; ``None`` for a size-independent policy (any ``M`` it was built for).
    u_max : float
        Turn limit [rad].
    n_headings : int
        Candidate headings per UAV.
    step : float
        :math:`v_0 T` [m].
    r_low, r_high, c_low, c_high : float
        Constraints [m] (eqs. 40-43).
    noise : {"range", "constant"}
    a, snr0, r0 : float or None
        Parameters of the range-dependent noise (``None`` with the constant model).
    sigma : float or None
        Bearing standard deviation [rad] of the constant model (``None`` otherwise).
    samples : int
        Bearing samples ``N`` per UAV and step.
    variance_term : bool
        Range-dependent variance information included in :math:`J`.
    criterion, objective : str
        CRTO criterion (``trace``, ``det``, ``max_eig``) and objective (``instantaneous``,
        ``accumulated``).
    safety : str
        The labeller's safety margins: :data:`SAFE_LABELS` (the safe CRTO, the default) or
        :data:`NO_LABEL_SAFETY` (``"none"``: the paper's one-step CRTO).
    """

    n_uavs: int | None
    u_max: float
    n_headings: int
    step: float
    r_low: float
    r_high: float
    c_low: float
    c_high: float
    noise: str
    a: float | None
    snr0: float | None
    r0: float | None
    sigma: float | None
    samples: int
    variance_term: bool
    criterion: str = "trace"
    objective: str = "instantaneous"
    safety: str = NO_LABEL_SAFETY  # metadata that does not say: labelled before the safe CRTO

    def __post_init__(self):
        if self.noise not in NOISE_MODELS:
            raise InputError(f"`noise` must be one of {NOISE_MODELS}, got {self.noise!r}")
        for name in ("u_max", "step", "r_low", "r_high", "c_low", "c_high"):
            v = float(getattr(self, name))
            if not math.isfinite(v) or v < 0:
                raise InputError(f"`{name}` must be finite and >= 0, got {v}")
            object.__setattr__(self, name, v)
        object.__setattr__(self, "variance_term", bool(self.variance_term))
        object.__setattr__(self, "samples", int(self.samples))
        object.__setattr__(self, "n_headings", int(self.n_headings))
        if self.n_uavs is not None:
            object.__setattr__(self, "n_uavs", int(self.n_uavs))

    # -- constructors -------------------------------------------------------------------
    @classmethod
    def from_context(
        cls,
        n_uavs: int | None,
        context,
        *,
        criterion: str = "trace",
        objective: str = "instantaneous",
        variance_term: bool = True,
        safety: str = DEFAULT_LABEL_SAFETY,
    ) -> Envelope:
        """The envelope of labels made (or wanted) for ``context`` (a ``PlanningContext``)."""
        c = context.constraints
        noise = context.noise
        params = {"a": None, "snr0": None, "r0": None, "sigma": None}
        if hasattr(noise, "snr0"):
            kind = "range"
            params.update(a=float(noise.a), snr0=float(noise.snr0), r0=float(noise.r0))
        elif hasattr(noise, "sigma"):
            kind = "constant"
            params["sigma"] = float(noise.sigma)
        else:
            raise InputError(f"unknown noise model {type(noise).__name__} for a DCAG envelope")
        return cls(
            n_uavs=n_uavs,
            u_max=c.u_max,
            n_headings=context.n_headings,
            step=context.speed * context.dt,
            r_low=c.r_low,
            r_high=c.r_high,
            c_low=c.c_low,
            c_high=c.c_high,
            noise=kind,
            samples=context.samples,
            variance_term=variance_term,
            criterion=criterion,
            objective=objective,
            safety=safety,
            **params,
        )

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> Envelope:
        try:
            return cls(**{f.name: d[f.name] for f in fields(cls) if f.name in d})
        except (TypeError, ValueError) as exc:
            raise InputError(f"invalid DCAG envelope {d!r}: {exc}") from exc

    def size_independent(self) -> Envelope:
        """The same envelope without a swarm size."""
        return Envelope(**{**self.to_dict(), "n_uavs": None})

    def key(self) -> str:
        """Hex digest naming the envelope (the ``model=auto`` cache key)."""
        text = json.dumps(self.to_dict(), sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:16]


def _fmt(v) -> str:
    if v is None:
        return "none"
    if isinstance(v, bool):
        return "on" if v else "off"
    if isinstance(v, float):
        return f"{v:g}"
    return str(v)


def _same(a, b) -> bool:
    if isinstance(a, float) and isinstance(b, float):
        return math.isclose(a, b, rel_tol=1e-9, abs_tol=0.0)
    return a == b


def differences(model: Envelope, wanted: Envelope) -> list[str]:
    """Each field where ``model`` differs from ``wanted``, as ``"name: model X, scenario Y"``.

    A size-independent model (``n_uavs is None``) fits any swarm size.
    """
    out = []
    for f in fields(Envelope):
        mv, wv = getattr(model, f.name), getattr(wanted, f.name)
        if f.name == "n_uavs" and mv is None:
            continue
        if not _same(mv, wv):
            out.append(f"{f.name}: model {_fmt(mv)}, scenario {_fmt(wv)}")
    return out
