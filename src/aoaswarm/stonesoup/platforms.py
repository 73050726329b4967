r"""Stone Soup platforms flying our UAV kinematics, a bearing sensor, and a CRTO sensor manager.

- :class:`HeadingMovable`: a Stone Soup movable with an actionable heading :math:`u`, moving by
  paper eq. 38, :math:`p(k+1) = p(k) + v_0 \Delta t\,[\cos u(k+1), \sin u(k+1)]`, where
  ``Δt`` is the time the action covers; carry it on a ``FixedPlatform`` through
  ``movement_controller``. Its :class:`HeadingActionGenerator` yields the candidate headings
  :math:`u + \mathrm{linspace}(-u_{max}, u_{max}, n)` (eq. 39) as :class:`ChangeHeadingAction`.
- :class:`RangeDependentBearingSensor`: the mean of ``samples`` bearings with the noise of
  DESIGN section 3, as Stone Soup detections carrying :class:`RangeDependentBearing`.
- :class:`CRTOSensorManager`: Stone Soup's ``SensorManager`` interface; ``choose_actions``
  runs our CRTO planner (:class:`aoaswarm.planners.crto.CRTOPlanner`) on the track's position
  estimate (its inverse covariance as the accumulated information) and returns one
  configuration ``{platform: [ChangeHeadingAction]}``.
- :class:`CRLBReward`: the one-step CRTO objective as a Stone Soup reward function
  (:math:`-\mathrm{tr}\,J(k+1)^{-1}` around the track's estimate), so Stone Soup's own
  ``BruteForceSensorManager`` can search the same candidates.
"""

from __future__ import annotations

import datetime
from collections.abc import Sequence

import numpy as np
from stonesoup.base import Property
from stonesoup.movable import FixedMovable
from stonesoup.platform import FixedPlatform, Platform
from stonesoup.sensor.sensor import SimpleSensor
from stonesoup.sensormanager.action import Action, RealNumberActionGenerator
from stonesoup.sensormanager.base import SensorManager
from stonesoup.sensormanager.reward import RewardFunction
from stonesoup.types.angle import Bearing
from stonesoup.types.detection import TrueDetection
from stonesoup.types.state import State, StateVector

from ..core import fisher
from ..core.angles import wrap_pi
from ..core.noise import NoiseModel, RangeDependentNoise
from ..dynamics.kinematics import candidate_headings, clip_turn
from ..planners.base import PlanningContext, SwarmView
from ..planners.crto import CRTOPlanner
from .models import RangeDependentBearing


class ChangeHeadingAction(Action):
    """Fly heading ``target_value`` [rad] until ``end_time``."""

    def act(self, current_time, timestamp, init_value, **kwargs):
        return self.target_value


class HeadingActionGenerator(RealNumberActionGenerator):
    """The turn-limited candidate headings of a :class:`HeadingMovable` (eq. 39)."""

    u_max: float = Property(default=np.deg2rad(15.0), doc="turn limit per action [rad]")
    n_headings: int = Property(default=31, doc="candidates, evenly spaced over the turn range")

    @property
    def initial_value(self):
        return float(self.current_value)

    @property
    def min(self):
        return self.initial_value - self.u_max

    @property
    def max(self):
        return self.initial_value + self.u_max

    @property
    def default_action(self):
        """Straight on."""
        return ChangeHeadingAction(
            generator=self, end_time=self.end_time, target_value=self.initial_value
        )

    def __contains__(self, item):
        value = item.target_value if isinstance(item, Action) else item
        return bool(abs(wrap_pi(float(value) - self.initial_value)) <= self.u_max + 1e-12)

    def __iter__(self):
        cand = candidate_headings(
            np.array([self.initial_value]), u_max=self.u_max, n_headings=self.n_headings
        )[0]
        for u in cand:
            yield ChangeHeadingAction(generator=self, end_time=self.end_time, target_value=float(u))

    def action_from_value(self, value):
        """The action flying ``value`` (exactly, within the turn limit; else clipped to it)."""
        u = float(value)
        if not abs(wrap_pi(u - self.initial_value)) <= self.u_max:
            u = float(clip_turn(self.initial_value, u, u_max=self.u_max))
        return ChangeHeadingAction(generator=self, end_time=self.end_time, target_value=u)


class HeadingMovable(FixedMovable):
    """A fixed-wing UAV: constant speed, heading set by actions (module docstring)."""

    heading: float = Property(default=0.0, doc="current heading u(k) [rad], from +x, CCW")
    speed: float = Property(default=100.0, doc="v0 [m/s] (paper)")
    u_max: float = Property(default=np.deg2rad(15.0), doc="turn limit per action [rad] (paper)")
    n_headings: int = Property(default=31, doc="candidate headings per action (ours)")

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._next_action = None

    def actions(self, timestamp, start_timestamp=None):
        start = self.states[-1].timestamp if start_timestamp is None else start_timestamp
        return {
            HeadingActionGenerator(
                owner=self,
                attribute="heading",
                start_time=start,
                end_time=timestamp,
                u_max=self.u_max,
                n_headings=self.n_headings,
            )
        }

    def add_actions(self, actions):
        self._next_action = actions[0]
        return True

    def move(self, timestamp, *args, **kwargs):
        current = self.states[-1].timestamp
        dt = 0.0 if current is None else (timestamp - current).total_seconds()
        action, self._next_action = self._next_action, None
        if action is not None:
            self.heading = float(action.act(current, timestamp, self.heading))
        new_state = State.from_state(self.state, timestamp=timestamp)
        new_state.state_vector = new_state.state_vector.copy()
        self.states.append(new_state)
        step = self.speed * dt
        p = np.asarray(self.position, dtype=np.float64).reshape(-1).copy()
        p[0] += step * np.cos(self.heading)
        p[1] += step * np.sin(self.heading)
        self.position = StateVector(p)

    def act(self, timestamp, *args, **kwargs):
        self.move(timestamp, *args, **kwargs)


class RangeDependentBearingSensor(SimpleSensor):
    """Passive bearing sensor: the mean of ``samples`` bearings, noise of DESIGN section 3.

    Noise comes from ``rng`` (a ``numpy.random.Generator``); the detections carry a
    :class:`RangeDependentBearing` at the sensor's position.
    """

    ndim_state: int = Property(default=2, doc="target state dimension")
    mapping: Sequence[int] = Property(default=(0, 1), doc="target x, y entries")
    noise: NoiseModel = Property(default=None, doc="default RangeDependentNoise()")
    samples: int = Property(default=50, doc="N bearing samples averaged per detection")
    rng: np.random.Generator = Property(default=None, doc="source of the measurement noise")

    @property
    def measurement_model(self) -> RangeDependentBearing:
        p = np.asarray(self.position, dtype=np.float64).reshape(-1)[:2]
        return RangeDependentBearing(
            ndim_state=self.ndim_state,
            mapping=tuple(self.mapping),
            translation_offset=StateVector(p),
            noise=self.noise if self.noise is not None else RangeDependentNoise(),
            samples=self.samples,
        )

    def is_detectable(self, state, measurement_model=None) -> bool:
        return True

    def is_clutter_detectable(self, state) -> bool:
        return True

    def measure(self, ground_truths, noise=True, **kwargs):
        if noise is True and self.rng is None:
            raise ValueError("RangeDependentBearingSensor needs `rng` for noisy detections")
        model = self.measurement_model
        out = set()
        for truth in ground_truths:
            phi = float(np.ravel(model.function(truth, noise=False))[0])
            if noise is True:
                sd = float(np.sqrt(model.covar(noise_state=truth)[0, 0]))
                phi += sd * float(self.rng.standard_normal())
            elif noise is not False:
                phi += float(np.asarray(noise).reshape(-1)[0])
            out.add(
                TrueDetection(
                    StateVector([Bearing(phi)]),
                    measurement_model=model,
                    timestamp=truth.timestamp,
                    groundtruth_path=truth,
                )
            )
        return out


def swarm_platforms(
    positions, headings, context: PlanningContext, *, timestamp, rng=None, n_headings=None
) -> list[FixedPlatform]:
    """Stone Soup ``FixedPlatform`` s flying :class:`HeadingMovable`, each with a bearing sensor.

    ``positions (M, 2)`` [m], ``headings (M,)`` [rad] at ``timestamp``; speed, turn limit,
    candidates, noise and N from ``context`` (e.g. ``Scenario.planning_context()``); the
    sensors draw their noise from ``rng``.
    """
    out = []
    for p, u in zip(np.asarray(positions, float), np.asarray(headings, float), strict=True):
        mover = HeadingMovable(
            states=[State(StateVector(p), timestamp=timestamp)],
            position_mapping=(0, 1),
            heading=float(u),
            speed=context.speed,
            u_max=context.constraints.u_max,
            n_headings=n_headings or context.n_headings,
        )
        sensor = RangeDependentBearingSensor(noise=context.noise, samples=context.samples, rng=rng)
        out.append(FixedPlatform(movement_controller=mover, sensors=[sensor]))
    return out


def _platform_states(platforms):
    pos = np.array([np.asarray(p.position, float).reshape(-1)[:2] for p in platforms])
    head = np.array([float(p.heading) for p in platforms])
    return pos, head


def _track_estimate(tracks, mapping):
    if not tracks:
        raise ValueError("`tracks` must hold the emitter's track")
    track = next(iter(tracks)) if not isinstance(tracks, Sequence) else tracks[0]
    x = np.asarray(track.state_vector, float).reshape(-1)
    P = np.asarray(track.covar, float)
    idx = list(mapping)
    return x[idx], P[np.ix_(idx, idx)]


class CRTOSensorManager(SensorManager):
    """Steers :class:`HeadingMovable` platforms with our CRTO planner (module docstring).

    ``platforms`` is an ordered sequence here (UAV 1..M); ``context`` the planning context
    (speed, constraints, noise, N, candidates), e.g. ``Scenario.planning_context()``;
    ``planner_options`` are :class:`~aoaswarm.planners.crto.CRTOPlanner` options.
    """

    platforms: Sequence[Platform] = Property(doc="the UAVs, in order")
    context: PlanningContext = Property(doc="aoaswarm planning context")
    planner_options: dict = Property(default=None, doc="CRTOPlanner options")
    mapping: Sequence[int] = Property(default=(0, 1), doc="track state's x, y entries")

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.planner = CRTOPlanner(**(self.planner_options or {}))
        self._rng = np.random.default_rng(0)  # only the evolutionary solver draws
        self._reset_for = None

    @property
    def actionables(self):
        return set(self.platforms) | self.sensors

    def headings(self, tracks) -> np.ndarray:
        """CRTO's next headings ``(M,)`` for the platforms, from the track's estimate."""
        pos, head = _platform_states(self.platforms)
        est, P = _track_estimate(tracks, self.mapping)
        M = len(self.platforms)
        if self._reset_for != M:
            self.planner.reset(batch=1, n_uavs=M, context=self.context)
            self._reset_for = M
        try:
            info = np.linalg.inv(P)
        except np.linalg.LinAlgError:
            info = np.zeros((2, 2))
        view = SwarmView(
            positions=pos[None], headings=head[None], estimate=est[None], info=info[None]
        )
        return np.asarray(self.planner.plan(view, self.context, self._rng), float)[0]

    def choose_actions(self, tracks, timestamp: datetime.datetime, nchoose=1, **kwargs):
        """``[{platform: [ChangeHeadingAction]}]``: one configuration (``nchoose`` = 1)."""
        if nchoose != 1:
            raise ValueError("CRTOSensorManager chooses one configuration (nchoose = 1)")
        u = self.headings(tracks)
        config = {}
        for platform, u_i in zip(self.platforms, u, strict=True):
            (gen,) = platform.actions(timestamp)
            config[platform] = [gen.action_from_value(u_i)]
        return [config]


class CRLBReward(RewardFunction):
    r"""``-tr J(k+1)^{-1}`` of the configured next positions around the track's estimate."""

    context: PlanningContext = Property(doc="aoaswarm planning context (noise, N)")
    mapping: Sequence[int] = Property(default=(0, 1), doc="track state's x, y entries")
    variance_term: bool = Property(default=True, doc="include the variance information")

    def __call__(self, config, tracks, metric_time, *args, **kwargs):
        est, _ = _track_estimate(tracks, self.mapping)
        nxt = []
        for platform, actions in config.items():
            if not actions or not isinstance(actions[0], ChangeHeadingAction):
                continue  # e.g. the platforms' sensors, which have nothing to choose
            u = float(actions[0].target_value)
            gen = actions[0].generator
            dt = (gen.end_time - gen.start_time).total_seconds()
            p = np.asarray(platform.position, float).reshape(-1)[:2]
            nxt.append(p + platform.speed * dt * np.array([np.cos(u), np.sin(u)]))
        tr = fisher.trace_crlb(
            np.array(nxt),
            est,
            self.context.noise,
            samples=self.context.samples,
            variance_term=self.variance_term,
        )
        return -float(tr)
