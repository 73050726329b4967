"""Scenario TOML written by tomli-w reads back to the same scenario (every preset and field)."""

from __future__ import annotations

import math
import tomllib

import pytest

from aoaswarm.sim import load_scenario, preset
from aoaswarm.sim.presets import PRESETS
from aoaswarm.sim.scenario import Scenario


def _leaves(data, prefix=""):
    """Dotted path -> value of every non-None leaf of a nested mapping."""
    out = {}
    for key, value in data.items():
        path = f"{prefix}.{key}" if prefix else key
        if isinstance(value, dict) and value:
            out.update(_leaves(value, path))
        elif value is not None:
            out[path] = value
    return out


def _round_trip(sc: Scenario, tmp_path) -> Scenario:
    text = sc.to_toml()
    # every field the scenario holds (None = absent in TOML) is written, with its value
    written = _leaves(tomllib.loads(text))
    assert written == _leaves(sc.model_dump(mode="json"))
    path = tmp_path / f"{sc.name}.toml"
    path.write_text(text, encoding="utf-8")
    return load_scenario(path)


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_every_preset_round_trips(name, tmp_path):
    sc = preset(name)
    assert _round_trip(sc, tmp_path) == sc


def _all_fields_changed() -> Scenario:
    """A scenario with (nearly) every field away from its default, of every value type."""
    return preset("paper-3uav").with_updates(
        {
            "name": 'odd "name" \\ with ünïcode',
            "steps": 17,
            "runs": 3,
            "seed": 123456789012,
            "swarm.headings_deg": [90.0, 89.9999999999, -0.1],
            "swarm.speed": 99.5,
            "swarm.dt": 0.1 + 0.2,  # 0.30000000000000004: the repr must survive
            "swarm.u_max_deg": 12.5,
            "swarm.n_headings": 7,
            "emitter.position": [12.25, -3.5e-3],
            "emitter.motion": "cv",
            "emitter.velocity": [1.0e-7, -2.0],
            "noise.model": "constant",
            "noise.a": 0.02,
            "noise.snr0": 12.0,
            "noise.r0": 900.0,
            "noise.sigma": 0.005,
            "noise.samples": 20,
            "noise.variance_term": False,
            "constraints.r_low": 800.0,
            "constraints.r_high": 25000.0,
            "constraints.c_low": 150.0,
            "constraints.c_high": math.inf,
            "estimator.kind": "plkf",
            "estimator.motion": "cv",
            "estimator.prior": "gaussian",
            "estimator.prior_mean": [100.0, -200.0],
            "estimator.prior_std": 5000.0,
            "estimator.prior_velocity_std": 10.0,
            "estimator.process_noise": 1.5,
            "estimator.distributed": True,
            "estimator.window": 4,
            "estimator.scatter": False,
            "wind.enabled": True,
            "wind.mean": 15.0,
            "wind.gain": 5.0,
            "wind.direction_deg": -30.0,
            "wind.scale_length": 400.0,
            "wind.airspeed": 80.0,
            "comms.latency_steps": 2,
            "comms.loss_prob": 0.125,
            "comms.range_limited": False,
            "comms.leader": 2,
            "planner.name": "crto",
            "planner.options": {
                "solver": "exhaustive",
                "n_headings": 5,
                "compute_delay_s": 0.25,
                "variance_term": False,
                "weights": [1, 2.5],
                "nested": {"a": 1, "b": "x"},
            },
        }
    )


def test_every_field_round_trips(tmp_path):
    sc = _all_fields_changed()
    back = _round_trip(sc, tmp_path)
    assert back == sc
    assert back.swarm.dt == 0.1 + 0.2 and back.constraints.c_high == math.inf
    # the test can fail: a field the writer dropped would come back as its default
    default = Scenario(swarm={"start": sc.swarm.start})
    changed = {
        k
        for k, v in _leaves(sc.model_dump(mode="json")).items()
        if _leaves(default.model_dump(mode="json")).get(k) != v
    }
    assert {"swarm.dt", "estimator.prior_mean", "planner.options.nested.b"} <= changed
