"""Closed-loop Monte Carlo simulation of the swarm (DESIGN section 7).

from aoaswarm.sim import preset, run_simulation, load_results
sc = preset("paper-2uav").with_updates(runs=100, steps=100)
res = run_simulation(sc, planner="straight", results_path="out/sim.nc")
res.rmse, res.crlb_bound, res.subtended, res.final_rmse
res.safety.summary()   # constraints on the true paths (DESIGN section 12)
"""

from .engine import (
    LoopStep,
    SimulationInterrupted,
    loop_steps,
    resolve_planner,
    run_simulation,
    simulate_chunk,
    simulate_runs,
)
from .motion import MotionState, motion_step
from .presets import PRESETS, preset
from .results import SimulationResult, Violations, load_results, merge_results
from .safety import SafetyMetrics, evaluate_safety
from .scenario import Scenario, load_scenario, validate_scenario
from .streams import run_seed

__all__ = [
    "PRESETS",
    "LoopStep",
    "MotionState",
    "SafetyMetrics",
    "Scenario",
    "SimulationInterrupted",
    "SimulationResult",
    "Violations",
    "evaluate_safety",
    "load_results",
    "load_scenario",
    "loop_steps",
    "merge_results",
    "motion_step",
    "preset",
    "resolve_planner",
    "run_seed",
    "run_simulation",
    "simulate_chunk",
    "simulate_runs",
    "validate_scenario",
]
