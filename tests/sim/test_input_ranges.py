"""Physical ranges of every number a user can type (issue 17 item 3): messages name the
field and its unit."""

import numpy as np
import pytest

from aoaswarm.core.noise import RangeDependentNoise
from aoaswarm.dynamics.constraints import Constraints
from aoaswarm.errors import InputError
from aoaswarm.planners.base import PlanningContext


@pytest.mark.parametrize("u_max", [10.0, np.pi + 1e-9, 0.0, -0.1, np.nan, np.inf])
def test_constraints_refuse_turn_limits_outside_0_pi_rad(u_max):
    with pytest.raises(InputError, match=r"u_max.*rad"):
        Constraints(u_max=u_max)


def test_constraints_accept_radians_up_to_pi():
    assert Constraints(u_max=np.pi).u_max == np.pi
    assert Constraints(u_max=np.deg2rad(15)).u_max == pytest.approx(0.2618, abs=1e-4)
    with pytest.raises(InputError, match=r"r_low.*\[m\]"):
        Constraints(r_low=-1.0)


@pytest.mark.parametrize(
    ("field", "value", "unit"),
    [("speed", 0.0, "m/s"), ("speed", np.inf, "m/s"), ("dt", -1.0, r"\[s\]")],
)
def test_planning_context_refuses_bad_motion(field, value, unit):
    kw = {"speed": 100.0, "dt": 1.0, "constraints": Constraints(), "noise": RangeDependentNoise()}
    kw[field] = value
    with pytest.raises(InputError, match=f"{field}.*{unit}"):
        PlanningContext(**kw)
    kw[field] = 1.0
    with pytest.raises(InputError, match="samples"):
        PlanningContext(**kw, samples=0)


@pytest.mark.parametrize(
    ("update", "word"),
    [
        ({"swarm.speed": float("inf")}, "speed"),
        ({"noise.a": float("nan")}, "a"),
        ({"swarm.u_max_deg": 200.0}, "u_max_deg"),
        ({"comms.loss_prob": 1.0}, "loss_prob"),
        ({"runs": 10**8}, "runs"),
        ({"steps": 2_000_000}, "steps"),
        ({"runs": 5_000_000, "steps": 1000}, "runs x"),
        ({"emitter.position": (1e13, 0.0)}, "position"),
        ({"wind.mean": 1e13}, "mean"),
    ],
)
def test_scenario_refuses_out_of_range_numbers(small2, update, word):
    with pytest.raises(InputError, match=word):
        small2.with_updates(update)
