"""Simulation scenarios: immutable, validated configuration of one closed-loop experiment.

A :class:`Scenario` holds every parameter of DESIGN sections 3, 6 and 7: the swarm, the
emitter, the noise, the constraints, the estimator and its prior, wind, comms, the planner,
and the Monte Carlo size (``steps``, ``runs``, ``seed``). It is a frozen pydantic model; change
it by copy with :meth:`Scenario.with_updates`. Angles are given in degrees (``*_deg`` fields,
this is the configuration edge) and read in radians through properties.

TOML layout (every table and key optional except ``swarm.start``)::

    steps = 200
    runs = 1000
    seed = 2019
    [swarm]
    start = [[-9600.0, -5000.0], [-10000.0, -5000.0]]
    headings_deg = [90.0, 90.0]
    [noise]
    samples = 50
    [wind]
    enabled = true

Errors are ``ValueError`` naming the field (``swarm.start``) and, from :func:`load_scenario`,
the file.
"""

from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path
from typing import Any, Literal

import numpy as np
import tomli_w
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from ..core.noise import ConstantNoise, NoiseModel, RangeDependentNoise
from ..dynamics.constraints import Constraints
from ..dynamics.wind import DEFAULT_SCALE_LENGTH, DrydenWind
from ..errors import InputError
from ..planners.base import PlanningContext
from .faults import FaultsConfig


def _tuplify(value):
    if isinstance(value, list | tuple):
        return tuple(_tuplify(v) for v in value)
    if isinstance(value, dict):
        return {k: _tuplify(v) for k, v in value.items()}
    return value


class _Config(BaseModel):
    """Frozen, strict, closed (unknown keys are errors) configuration model."""

    model_config = ConfigDict(frozen=True, strict=True, extra="forbid", allow_inf_nan=False)

    @model_validator(mode="before")
    @classmethod
    def _lists_to_tuples(cls, data):
        return {k: _tuplify(v) for k, v in data.items()} if isinstance(data, dict) else data

    @model_validator(mode="after")
    def _magnitudes(self):
        for name in type(self).model_fields:
            _check_magnitude(name, getattr(self, name))
        return self


#: largest runs x (steps + 1) x M of one simulation (its results must fit in memory)
MAX_RUN_VALUES = 2e9

#: largest magnitude of any number in a scenario (squares stay far from float overflow)
MAX_MAGNITUDE = 1e12


def _check_magnitude(name, value) -> None:
    if isinstance(value, tuple):
        for v in value:
            _check_magnitude(name, v)
    elif isinstance(value, int | float) and not isinstance(value, bool):
        if abs(value) > MAX_MAGNITUDE and not math.isinf(value):  # inf: fields allowing it
            raise InputError(f"`{name}` must be within +-{MAX_MAGNITUDE:g}, got {value!r}")


Point = tuple[float, float]


class SwarmConfig(_Config):
    """UAV swarm: start state and motion (paper eq. 38-39)."""

    start: tuple[Point, ...] = Field(description="start positions [m], one [x, y] per UAV")
    headings_deg: tuple[float, ...] = Field(
        default=(90.0,), description="start headings [deg]; one value is used for every UAV"
    )
    speed: float = Field(default=100.0, gt=0, description="v0 [m/s] (paper)")
    dt: float = Field(default=1.0, gt=0, description="time step T [s] (ours)")
    u_max_deg: float = Field(default=15.0, gt=0, le=180, description="turn limit [deg] (paper)")
    n_headings: int = Field(
        default=31, ge=1, le=10_000, description="candidate headings per UAV (ours)"
    )

    @model_validator(mode="after")
    def _check(self):
        if len(self.start) < 1:
            raise InputError("`start` must hold at least one UAV (M >= 1)")
        if len(self.headings_deg) not in (1, len(self.start)):
            raise InputError(
                f"`headings_deg` must hold 1 or M = {len(self.start)} values, "
                f"got {len(self.headings_deg)}"
            )
        for name, vals in (("start", np.ravel(self.start)), ("headings_deg", self.headings_deg)):
            if not all(math.isfinite(v) for v in vals):
                raise InputError(f"`{name}` must be finite")
        return self

    @property
    def n_uavs(self) -> int:
        return len(self.start)

    @property
    def positions(self) -> np.ndarray:
        """Start positions, shape ``(M, 2)`` [m]."""
        return np.array(self.start, dtype=np.float64)

    @property
    def headings(self) -> np.ndarray:
        """Start headings, shape ``(M,)`` [rad]."""
        return np.deg2rad(np.broadcast_to(np.array(self.headings_deg), (self.n_uavs,))).copy()

    @property
    def u_max(self) -> float:
        return float(np.deg2rad(self.u_max_deg))


class EmitterConfig(_Config):
    """True emitter: stationary (F = I) or constant velocity."""

    position: Point = (0.0, 0.0)
    motion: Literal["static", "cv"] = "static"
    velocity: Point = Field(default=(0.0, 0.0), description="[m/s], only with motion = 'cv'")

    @model_validator(mode="after")
    def _check(self):
        if not all(math.isfinite(v) for v in (*self.position, *self.velocity)):
            raise InputError("`position` and `velocity` must be finite")
        if self.motion == "static" and any(self.velocity):
            raise InputError("`velocity` must be [0, 0] for a static emitter (use motion = 'cv')")
        return self


class NoiseConfig(_Config):
    """Bearing noise (paper eq. 2) and samples per step."""

    model: Literal["range", "constant"] = "range"
    a: float = Field(default=0.01, gt=0, description="path-loss constant (paper)")
    snr0: float = Field(default=10.0, gt=0, description="minimum SNR, linear (ours)")
    r0: float = Field(default=1000.0, gt=0, description="[m] (ours)")
    sigma: float = Field(default=0.01, gt=0, description="[rad], only with model = 'constant'")
    samples: int = Field(
        default=50, ge=1, le=1_000_000, description="bearing samples N per UAV per step"
    )
    variance_term: bool = Field(default=True, description="CRLB bound with the variance term")

    @model_validator(mode="after")
    def _check(self):
        self.build()  # the noise model's ranges (bearing std, r0), named by the loader
        return self

    def build(self) -> NoiseModel:
        if self.model == "constant":
            return ConstantNoise(sigma=self.sigma)
        return RangeDependentNoise(a=self.a, snr0=self.snr0, r0=self.r0)


class ConstraintsConfig(_Config):
    """Constraints (eqs. 40-43) [m]; the turn limit is ``swarm.u_max_deg``."""

    r_low: float = Field(default=1000.0, ge=0, description="R_l [m] (paper)")
    r_high: float = Field(default=20000.0, gt=0, allow_inf_nan=True, description="R_h [m]")
    c_low: float = Field(default=200.0, ge=0, description="c_l [m] (paper)")
    c_high: float = Field(
        default=20000.0,
        gt=0,
        allow_inf_nan=True,
        description="c_h [m] (ours; the paper gives none)",
    )  # inf: no limit

    @model_validator(mode="after")
    def _check(self):
        if self.r_high <= self.r_low:
            raise InputError(f"`r_high` must exceed r_low = {self.r_low}, got {self.r_high}")
        if self.c_high <= self.c_low:
            raise InputError(f"`c_high` must exceed c_low = {self.c_low}, got {self.c_high}")
        return self


class EstimatorConfig(_Config):
    """Emitter estimator in the loop and its prior.

    ``kind``: ``"ekf"`` (recursive, default), ``"plkf"`` (pseudo-linear KF), or a batch
    estimator over the bearing history (``"ml"``, ``"ple"``, ``"bc_ple"``; ``window`` steps,
    0 = all). ``prior = "bearings"``
    initializes from the first step's bearings (``estimators.initial_estimate``);
    ``"gaussian"`` uses ``prior_mean`` and the isotropic ``prior_std``. ``distributed``: each
    UAV runs its own estimator on what it receives; otherwise one fusion node (the comms
    leader) estimates and shares the estimate. ``scatter`` (with ``noise.variance_term`` and
    N >= 2): the estimators also get the scatter of each bearing's N samples, whose
    range-dependent variance fixes the range (the filter start, the filters' log-scatter
    update, ML ``model="full"``); see :mod:`aoaswarm.sim.estimation`.
    """

    kind: Literal["ekf", "plkf", "ml", "ple", "bc_ple"] = "ekf"
    motion: Literal["auto", "static", "cv"] = Field(
        default="auto", description="filter motion model; 'auto' = the emitter's"
    )
    prior: Literal["bearings", "gaussian"] = "bearings"
    prior_mean: Point | None = Field(default=None, description="[m], with prior = 'gaussian'")
    prior_std: float = Field(default=10000.0, gt=0, description="[m] (ours)")
    prior_velocity_std: float = Field(default=20.0, gt=0, description="[m/s] cv filters (ours)")
    process_noise: float = Field(
        default=0.0,
        ge=0,
        description="filter process noise q: static [m^2/s], cv white acceleration [m^2/s^3]",
    )
    distributed: bool = False
    window: int = Field(default=0, ge=0, description="batch estimators: steps used, 0 = all")
    scatter: bool = Field(
        default=True,
        description="use the scatter of the N samples (range information of the variance; "
        "only with noise.variance_term)",
    )

    @model_validator(mode="after")
    def _check(self):
        if self.prior == "gaussian" and self.prior_mean is None:
            raise InputError("`prior_mean` is required with prior = 'gaussian'")
        return self


class WindConfig(_Config):
    """Dryden gust + mean wind of paper eq. 44 (see :mod:`aoaswarm.dynamics.wind`)."""

    enabled: bool = False
    mean: float = Field(default=20.0, ge=0, description="v_bar [m/s] (paper)")
    gain: float = Field(default=10.0, ge=0, description="kappa (paper)")
    direction_deg: float = Field(default=45.0, description="psi [deg] (paper: pi/4)")
    scale_length: float = Field(default=DEFAULT_SCALE_LENGTH, gt=0, description="L [m] (ours)")
    airspeed: float | None = Field(
        default=None, gt=0, description="V [m/s]; default the swarm speed (ours)"
    )
    prediction: Literal["known", "estimated", "none"] = Field(
        default="known",
        description="how the safe planners predict the mean wind: given (known), from each "
        "UAV's ground track (estimated), or not at all (none)",
    )

    def build(self, speed: float) -> DrydenWind:
        return DrydenWind(
            mean=self.mean,
            gain=self.gain,
            direction=float(np.deg2rad(self.direction_deg)),
            scale_length=self.scale_length,
            airspeed=self.airspeed if self.airspeed is not None else speed,
        )


class CommsConfig(_Config):
    """Message exchange between UAVs (see :mod:`aoaswarm.sim.comms`)."""

    latency_steps: int = Field(default=0, ge=0, le=1_000_000, description="delivery delay [steps]")
    loss_prob: float = Field(default=0.0, ge=0, lt=1, description="per message and receiver")
    range_limited: bool = Field(default=True, description="drop messages beyond c_high")
    leader: int = Field(default=0, ge=0, description="fusion / central planning node")


class PlannerConfig(_Config):
    """Planner used when :func:`~aoaswarm.sim.run_simulation` is not given one."""

    name: str = "straight"
    options: dict[str, Any] = Field(default_factory=dict)


class Scenario(_Config):
    """One closed-loop Monte Carlo experiment (DESIGN section 7)."""

    name: str = "custom"
    swarm: SwarmConfig
    emitter: EmitterConfig = EmitterConfig()
    noise: NoiseConfig = NoiseConfig()
    constraints: ConstraintsConfig = ConstraintsConfig()
    estimator: EstimatorConfig = EstimatorConfig()
    wind: WindConfig = WindConfig()
    comms: CommsConfig = CommsConfig()
    planner: PlannerConfig = PlannerConfig()
    faults: FaultsConfig = FaultsConfig()  # fault injection (sim.faults)
    steps: int = Field(default=200, ge=1, le=1_000_000, description="decisions K per run (ours)")
    runs: int = Field(default=1000, ge=1, le=10_000_000, description="Monte Carlo runs (paper)")
    seed: int = Field(default=2019, ge=0, lt=2**63)

    @model_validator(mode="after")
    def _check(self):
        p = self.swarm.positions
        r = np.hypot(*(p - np.array(self.emitter.position)).T)
        inside = np.flatnonzero(r < self.constraints.r_low)
        if inside.size:
            i = int(inside[0])
            raise InputError(
                f"swarm.start: UAV {i + 1} starts {r[i]:.1f} m from the emitter, inside "
                f"constraints.r_low = {self.constraints.r_low} m"
            )
        m = len(p)
        for i in range(m):
            for j in range(i + 1, m):
                d = float(np.hypot(*(p[i] - p[j])))
                if d < self.constraints.c_low:
                    raise InputError(
                        f"swarm.start: UAVs {i + 1} and {j + 1} start {d:.1f} m apart, closer "
                        f"than constraints.c_low = {self.constraints.c_low} m"
                    )
        if self.comms.leader >= m:
            raise InputError(f"comms.leader: must be < M = {m}, got {self.comms.leader}")
        self.faults.check_swarm(m, self.comms.leader)
        size = self.runs * (self.steps + 1) * m
        if size > MAX_RUN_VALUES:
            raise InputError(
                f"runs: runs x (steps + 1) x M = {size:.3g} positions exceed {MAX_RUN_VALUES:g} "
                "(tens of GB of results); use fewer runs or steps"
            )
        return self

    # -- derived objects -------------------------------------------------------------
    @property
    def n_uavs(self) -> int:
        return self.swarm.n_uavs

    @property
    def filter_motion(self) -> str:
        m = self.estimator.motion
        return self.emitter.motion if m == "auto" else m

    def noise_model(self) -> NoiseModel:
        return self.noise.build()

    def constraint_set(self) -> Constraints:
        c = self.constraints
        return Constraints(
            u_max=self.swarm.u_max, r_low=c.r_low, r_high=c.r_high, c_low=c.c_low, c_high=c.c_high
        )

    def planning_context(self) -> PlanningContext:
        return PlanningContext(
            speed=self.swarm.speed,
            dt=self.swarm.dt,
            constraints=self.constraint_set(),
            noise=self.noise_model(),
            samples=self.noise.samples,
            n_headings=self.swarm.n_headings,
            wind=self.wind_model(),
            wind_prediction=self.wind.prediction if self.wind.enabled else "none",
        )

    def wind_model(self) -> DrydenWind | None:
        return self.wind.build(self.swarm.speed) if self.wind.enabled else None

    # -- change by copy --------------------------------------------------------------
    def with_updates(self, updates: dict | None = None, /, **changes) -> Scenario:
        """Copy with some fields changed; keys may be dotted (``"wind.enabled"``).

        ``sc.with_updates(runs=200, steps=150)``,
        ``sc.with_updates({"wind.enabled": True, "swarm.u_max_deg": 10})``. The copy is
        validated like a new scenario.
        """
        data = self.model_dump()
        for key, value in {**(updates or {}), **changes}.items():
            parts = key.split(".")
            node = data
            for i, part in enumerate(parts[:-1]):
                if not isinstance(node.get(part), dict):
                    raise InputError(f"`{'.'.join(parts[: i + 1])}` is not a scenario section")
                node = node[part]
            node[parts[-1]] = value.model_dump() if isinstance(value, BaseModel) else value
        return validate_scenario(data)

    def to_json(self) -> str:
        return self.model_dump_json()

    def to_toml(self) -> str:
        """The scenario as TOML text that :func:`load_scenario` reads back."""
        return _to_toml(self.model_dump(mode="json"))


# -- loading and error messages --------------------------------------------------------
def _loc_text(loc) -> str:
    out = ""
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out


def _unit_of(loc) -> str:
    """`` [unit]`` of the field at ``loc`` from its description (``"v0 [m/s] (paper)"``)."""
    cls, info = Scenario, None
    for part in loc:
        if isinstance(part, int):
            continue
        fields = getattr(cls, "model_fields", None)
        if not isinstance(fields, dict) or part not in fields:
            return ""
        info = fields[part]
        cls = info.annotation
    desc = (info.description or "") if info is not None else ""
    i, j = desc.find("["), desc.find("]")
    return f" {desc[i : j + 1]}" if 0 <= i < j else ""


def _format_error(exc: ValidationError, source: str | None) -> str:
    """One line: ``source: field.path: message (got value)``."""
    errs = exc.errors()
    e = errs[0]
    loc = _loc_text(e["loc"])
    msg = e["msg"].removeprefix("Value error, ")
    if e["type"] == "value_error":
        if msg.startswith("`"):  # a sub-model validator naming one of its fields
            field, _, rest = msg[1:].partition("`")
            text = f"{loc + '.' if loc else ''}{field}:{rest}"
        else:
            text = msg if not loc or msg.startswith(loc) else f"{loc}: {msg}"
    else:
        if e["type"] == "extra_forbidden":
            msg = "unknown field"
        got = e.get("input")
        shown = "" if isinstance(got, dict) or e["type"] == "missing" else f" (got {got!r:.60})"
        text = f"{loc or 'scenario'}: {msg}{_unit_of(e['loc'])}{shown}"
    more = f" (and {len(errs) - 1} more)" if len(errs) > 1 else ""
    return f"{source or 'scenario'}: {text}{more}"


def validate_scenario(data: dict, *, source: str | None = None) -> Scenario:
    """Validate a nested mapping into a :class:`Scenario`; errors name the field (and source)."""
    if not isinstance(data, dict):
        raise InputError(f"{source or 'scenario'}: expected a table, got {type(data).__name__}")
    try:
        return Scenario.model_validate(_tuplify(data))
    except ValidationError as exc:
        raise InputError(_format_error(exc, source)) from None


def load_scenario(path) -> Scenario:
    """Read a scenario from a TOML file; ``InputError`` names the field and the file."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise InputError(f"{p}: cannot read scenario file ({exc.strerror})") from None
    except UnicodeDecodeError:
        raise InputError(f"{p}: not a text (UTF-8) TOML file") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{p}: not valid TOML ({exc})") from None
    data.setdefault("name", p.stem)
    return validate_scenario(data, source=str(p))


def scenario_from_json(text: str) -> Scenario:
    """Inverse of :meth:`Scenario.to_json` (used by the results reader)."""
    return validate_scenario(json.loads(text), source="scenario JSON")


def _drop_none(value):
    """TOML has no null: absent keys stand for None (the fields' defaults)."""
    if isinstance(value, dict):
        return {k: _drop_none(v) for k, v in value.items() if v is not None}
    if isinstance(value, list | tuple):
        return [_drop_none(v) for v in value]
    return value


def _to_toml(data: dict) -> str:
    """TOML text of a JSON-mode dump (tomli-w; None values are left out)."""
    return tomli_w.dumps(_drop_none(data))
