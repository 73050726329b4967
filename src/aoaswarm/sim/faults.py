r"""Fault injection in the closed loop: the scenario's ``[faults]`` table.

.. code-block:: toml

    [faults]
    lost = [{uav = 2, step = 60}]                # UAV 2 is lost at t = 60
    blackout = [{start = 80, stop = 90}]         # no message between UAVs at t = 80..90
    sensor = [{uav = 1, kind = "bias", step = 0, bias_deg = 5.0},
              {uav = 3, kind = "stuck", step = 40}]

UAV numbers are 1-based, as users say them; steps are times ``t = 0..K`` of the loop.

- **lost** UAV ``i`` at step ``k`` (``k >= 1``): from ``t = k`` on it neither measures nor
  sends; its true position and heading stay those of ``t = k`` (it moves ``k-1 -> k`` as
  usual, then never again). :attr:`SwarmView.active` ``[b, i-1]`` is False from the decision
  at ``t = k`` on, and the comms model delivers none of its messages. The fusion node
  (``comms.leader``) cannot be lost. :meth:`FaultsConfig.active` gives the same mask
  ``(K+1, M)`` from the scenario alone (the safety metrics exclude lost UAVs with it).
- **blackout** ``start..stop`` (inclusive): at those times no UAV receives any other's
  message and no central command is delivered (each UAV keeps its last command); every
  estimator sees only its own node's bearing.
- **sensor** fault of UAV ``i`` from ``step`` on: ``kind = "bias"`` adds ``bias_deg`` to its
  mean bearing :math:`\bar z_i \to \mathrm{wrap}(\bar z_i + b)`; ``kind = "stuck"`` repeats
  the mean bearing it measured at ``t = step`` for ever (its sample scatter is 0). The
  estimators are not told: this measures their robustness to outlier bearings. They are
  **not** robust (BENCHMARKS.md, "faults"): they still use the faulty bearings, so a stuck
  sensor raises the EKF's RMSE ~20-30x and makes the batch ML diverge. They say so: the
  bearings' innovations are tested (:mod:`aoaswarm.estimators.consistency`) and
  :attr:`SimulationResult.outliers` names the inconsistent UAV and the step of the flag.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from ..core.angles import wrap_pi
from ..errors import InputError


class _FaultModel(BaseModel):
    model_config = ConfigDict(frozen=True, strict=True, extra="forbid", allow_inf_nan=False)


class LostUAV(_FaultModel):
    """UAV ``uav`` (1-based) lost at time ``step`` (>= 1)."""

    uav: int = Field(ge=1, description="UAV number, 1-based")
    step: int = Field(ge=1, description="time at which the UAV is lost [steps]")


class Blackout(_FaultModel):
    """No inter-UAV message and no command at times ``start..stop`` (inclusive)."""

    start: int = Field(ge=1, description="first time without comms [steps]")
    stop: int = Field(ge=1, description="last time without comms [steps]")

    @model_validator(mode="after")
    def _check(self):
        if self.stop < self.start:
            raise InputError(f"`stop` must be >= start = {self.start}, got {self.stop}")
        return self


class SensorFault(_FaultModel):
    """Bearing sensor of UAV ``uav`` biased (``bias_deg``) or stuck from time ``step`` on."""

    uav: int = Field(ge=1, description="UAV number, 1-based")
    kind: Literal["bias", "stuck"]
    step: int = Field(default=0, ge=0, description="first faulty time [steps]")
    bias_deg: float = Field(default=0.0, description="bias added to the bearing [deg]")

    @model_validator(mode="after")
    def _check(self):
        if not math.isfinite(self.bias_deg) or abs(self.bias_deg) > 180.0:
            raise InputError(f"`bias_deg` must be finite in [-180, 180] deg, got {self.bias_deg}")
        if self.kind == "bias" and self.bias_deg == 0.0:
            raise InputError("`bias_deg` must be non-zero for kind = 'bias' [deg]")
        if self.kind == "stuck" and self.bias_deg != 0.0:
            raise InputError("`bias_deg` applies to kind = 'bias' only")
        return self


class FaultsConfig(_FaultModel):
    """The scenario's ``[faults]`` table (empty: no fault)."""

    lost: tuple[LostUAV, ...] = ()
    blackout: tuple[Blackout, ...] = ()
    sensor: tuple[SensorFault, ...] = ()

    @model_validator(mode="before")
    @classmethod
    def _lists_to_tuples(cls, data):
        if isinstance(data, dict):
            return {k: tuple(v) if isinstance(v, list) else v for k, v in data.items()}
        return data

    @model_validator(mode="after")
    def _check(self):
        seen = [f.uav for f in self.lost]
        if len(set(seen)) != len(seen):
            raise InputError("`lost`: a UAV is listed twice")
        seen = [f.uav for f in self.sensor]
        if len(set(seen)) != len(seen):
            raise InputError("`sensor`: a UAV has two sensor faults")
        return self

    @property
    def empty(self) -> bool:
        return not (self.lost or self.blackout or self.sensor)

    @property
    def affects_comms(self) -> bool:
        return bool(self.lost or self.blackout)

    def check_swarm(self, n_uavs: int, leader: int) -> None:
        """Refuse UAV numbers beyond ``M``, a lost fusion node and a swarm lost entirely."""
        for name, items in (("lost", self.lost), ("sensor", self.sensor)):
            for i, f in enumerate(items):
                if f.uav > n_uavs:
                    raise InputError(
                        f"faults.{name}[{i}].uav: must be <= M = {n_uavs}, got {f.uav}"
                    )
        for i, f in enumerate(self.lost):
            if f.uav - 1 == leader:
                raise InputError(
                    f"faults.lost[{i}].uav: UAV {f.uav} is the fusion node (comms.leader = "
                    f"{leader}, 0-based) and cannot be lost"
                )

    def lost_step(self, n_uavs: int) -> np.ndarray:
        """Time each UAV is lost, ``(M,)`` int (a huge value where never)."""
        out = np.full(n_uavs, np.iinfo(np.int64).max, dtype=np.int64)
        for f in self.lost:
            out[f.uav - 1] = f.step
        return out

    def active(self, n_times: int, n_uavs: int) -> np.ndarray:
        """``(n_times, M)`` bool: UAV still flying, measuring and sending at ``t``."""
        return np.arange(n_times)[:, None] < self.lost_step(n_uavs)[None, :]

    def blackout_at(self, t: int) -> bool:
        return any(b.start <= t <= b.stop for b in self.blackout)


class FaultState:
    """The faults of one simulation, applied step by step by :mod:`aoaswarm.sim.engine`."""

    def __init__(self, faults: FaultsConfig, batch: int, n_uavs: int):
        self.cfg, self.B, self.M = faults, batch, n_uavs
        self.lost_step = faults.lost_step(n_uavs)
        self._stuck: dict[int, np.ndarray] = {}

    def active(self, t: int) -> np.ndarray:
        """``(B, M)`` bool mask of the UAVs active at ``t``."""
        return np.broadcast_to(t < self.lost_step, (self.B, self.M))

    def bearings(self, t: int, mean, scatter):
        """Mean bearings ``(B, M)`` (and scatter) as the faulty sensors report them at ``t``."""
        if not self.cfg.sensor:
            return mean, scatter
        mean = mean.copy()
        scatter = None if scatter is None else scatter.copy()
        for f in self.cfg.sensor:
            if t < f.step:
                continue
            i = f.uav - 1
            if f.kind == "bias":
                mean[:, i] = wrap_pi(mean[:, i] + math.radians(f.bias_deg))
            else:
                if i not in self._stuck:
                    self._stuck[i] = mean[:, i].copy()
                mean[:, i] = self._stuck[i]
                if scatter is not None:
                    scatter[:, i] = 0.0
        return mean, scatter

    def deliveries(self, t: int, ok, cmd, leader: int):
        """Delivery masks ``(B, M, M)`` / ``(B, M)`` with the lost senders and blackouts."""
        ok, cmd = ok.copy(), cmd.copy()
        act = self.active(t)
        ok &= act[:, None, :]  # a lost UAV sends nothing
        cmd &= act
        if self.cfg.blackout_at(t):
            ok[:] = False
            cmd[:] = False
        idx = np.arange(self.M)
        ok[:, idx, idx] = True
        cmd[:, leader] = True
        return ok, cmd

    def measuring(self, t: int, mask, n_nodes: int):
        """Estimator mask ``(n, M)`` without the lost UAVs' bearings (None: all)."""
        act = self.active(t)
        if act.all():
            return mask
        cols = np.repeat(act, n_nodes // self.B, axis=0) if n_nodes != self.B else act
        m = cols if mask is None else mask & cols
        return m

    def freeze(self, t: int, before, after):
        """Positions/headings ``(B, M, ...)`` at ``t+1``: a UAV lost by ``t`` stays put."""
        frozen = ~self.active(t)
        if not frozen.any():
            return after
        pos = np.where(frozen[..., None], before.positions, after.positions)
        head = np.where(frozen, before.headings, after.headings)
        return dataclasses.replace(after, positions=pos, headings=head)


__all__ = ["Blackout", "FaultState", "FaultsConfig", "LostUAV", "SensorFault"]
