"""The closed loop as a reinforcement-learning environment (optional extra ``[env]``).

``parallel_env(scenario=None, **options)`` -- a PettingZoo ``ParallelEnv``, one agent per
UAV; ``gym_env(scenario=None, **options)`` -- Gymnasium, one central agent with the joint
action; :class:`SwarmBatch` -- the batch mode (``B`` runs stepped together, no PettingZoo or
Gymnasium needed). Observations, actions, rewards and seeding: :mod:`aoaswarm.env.core`.
Baseline policies (straight, CRTO, DCAG) and a small learned one: :mod:`aoaswarm.env.policies`.
"""

from __future__ import annotations

from .core import SwarmBatch, agent_names, as_scenario, obs_size
from .policies import (
    BASELINES,
    Episode,
    LinearTurnPolicy,
    PlannerPolicy,
    Policy,
    baseline,
    run_episode,
)

__all__ = [
    "BASELINES",
    "Episode",
    "LinearTurnPolicy",
    "PlannerPolicy",
    "Policy",
    "SwarmBatch",
    "agent_names",
    "as_scenario",
    "baseline",
    "gym_env",
    "obs_size",
    "parallel_env",
    "run_episode",
]


def _needs(module: str):
    try:
        __import__(module)
    except ImportError:
        raise ImportError(f"aoaswarm.env needs {module}: pip install 'aoaswarm[env]'") from None


def parallel_env(scenario=None, **options):
    """PettingZoo ``ParallelEnv`` (:class:`~aoaswarm.env.parallel.SwarmParallelEnv`)."""
    _needs("pettingzoo")
    from .parallel import SwarmParallelEnv

    return SwarmParallelEnv(scenario, **options)


def gym_env(scenario=None, **options):
    """Gymnasium ``Env`` with the joint action (:class:`~aoaswarm.env.gym.SwarmGymEnv`)."""
    _needs("gymnasium")
    from .gym import SwarmGymEnv

    return SwarmGymEnv(scenario, **options)
