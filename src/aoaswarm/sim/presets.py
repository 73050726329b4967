"""Built-in scenarios with the numbers of the paper's section VI.

From the paper: a = 0.01, N = 50 samples per second, R_h = 20 km, R_l = 1 km, c_l = 200 m,
emitter at (0, 0) with F = I, UAVs at (-9600, -5000), (-10000, -5000), (-10000, -5400), all
headings pi/2, v0 = 100 m/s, u_max = 15 deg, 1000 Monte Carlo runs; wind psi = pi/4,
v_bar = 20 m/s, kappa = 10.

The estimator (ours; the paper's sec. IV uses "maximum likelihood (ML) estimator [4]") is
the EKF with the scatter of the N samples (``estimator.kind = "ekf"``, ``estimator.scatter``):
started by ``estimators.initial_estimate`` with the scatter, and updated every step with
each bearing and its log-scatter. Chosen by measurement (BENCHMARKS.md, "closed-loop
estimator choice"; ``python -m aoaswarm.sim.estimator_choice``): from the paper's start --
a 400 m baseline at 11 km -- it matches the in-loop ML on the whole history (``"ml"``,
``model="full"``) in RMSE against the CRLB bound (at step 50 and 200), NEES and
divergence (none), with 1/5 to 3/5 of the simulation's CPU time (CRTO included; the ML's
own cost grows with the history). The EKF on mean bearings alone (``estimator.scatter =
false``) diverges to errors of hundreds of km in 24-40 % of the runs, with the
straight-line planner and CRTO alike.

Ours (the paper is silent): SNR0 = 10, r0 = 1000 m, T = 1 s, c_h = 20 km, 31 candidate
headings per UAV, 200 steps, seed 2019, perfect comms (no latency, no loss, range limit c_h),
Dryden scale length L = 533 m and airspeed V = v0 = 100 m/s.
"""

from __future__ import annotations

from ..errors import InputError
from .scenario import Scenario, validate_scenario

#: UAV start positions of the paper [m]
PAPER_START = ((-9600.0, -5000.0), (-10000.0, -5000.0), (-10000.0, -5400.0))

_BASE = {
    "swarm": {"headings_deg": [90.0], "speed": 100.0, "u_max_deg": 15.0},
    "noise": {"a": 0.01, "samples": 50},
    "constraints": {"r_low": 1000.0, "r_high": 20000.0, "c_low": 200.0},
    "emitter": {"position": [0.0, 0.0], "motion": "static"},
    "estimator": {"kind": "ekf", "prior": "bearings", "scatter": True},
    "runs": 1000,
}


def _make(name: str, m: int, *, wind: bool = False) -> Scenario:
    data = {**_BASE, "name": name}
    data["swarm"] = {**_BASE["swarm"], "start": [list(p) for p in PAPER_START[:m]]}
    if wind:
        data["wind"] = {"enabled": True, "mean": 20.0, "gain": 10.0, "direction_deg": 45.0}
    return validate_scenario(data, source=f"preset {name}")


#: preset name -> short description
PRESETS: dict[str, str] = {
    "paper-2uav": "paper Fig. 12: 2 UAVs, stationary emitter at the origin",
    "paper-3uav": "paper Fig. 13: 3 UAVs, stationary emitter at the origin",
    "paper-3uav-wind": "paper Fig. 14: 3 UAVs with Dryden wind (psi = 45 deg, 20 m/s, kappa 10)",
}

_BUILDERS = {
    "paper-2uav": lambda: _make("paper-2uav", 2),
    "paper-3uav": lambda: _make("paper-3uav", 3),
    "paper-3uav-wind": lambda: _make("paper-3uav-wind", 3, wind=True),
}


def preset(name: str) -> Scenario:
    """Built-in scenario by name (one of :data:`PRESETS`)."""
    try:
        return _BUILDERS[name]()
    except KeyError:
        raise InputError(
            f"unknown preset {name!r}; valid presets: {', '.join(sorted(PRESETS))}"
        ) from None
