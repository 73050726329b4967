r"""Delay-aware central planning: the state a delayed decision will act on (DESIGN section 12).

A central planner's decision made from the view at :math:`t` is applied at :math:`t + d`,
:math:`d = \lceil \delta / T \rceil` for its decision delay :math:`\delta`
(:mod:`aoaswarm.sim.engine`, :class:`aoaswarm.sim.comms.CommandLink`). Until then every UAV
flies toward the last command it received, turning at most :math:`u_{max}` per step
(:func:`aoaswarm.dynamics.kinematics.turn_toward`; before the first command: straight on).
The headings of the steps :math:`t, \dots, t+d-1` are therefore already fixed by the
planner's own earlier decisions (the *pending* commands, which it made and remembers), and
decision :math:`t` sets only the heading flown over :math:`[t+d, t+d+1]`.

**Prediction.** :class:`PendingCommands` keeps the decisions with the step each applies at,
and rolls the view's state through them with the link's exact rule: at step :math:`k` the
command is that of the entry with the largest (application step, decision step) among those
due by :math:`k` (the link applies due commands in decision order, the last wins), the
heading is :math:`u(k+1) = \mathrm{toward}(u(k), c(k))` and

.. math:: p(k+1) = p(k) + v_0 T\, e\big(u(k+1)\big) + \bar w T,

with :math:`\bar w T` the planner's mean-wind forecast (0 in calm air, where the prediction
is exact: the headings never depend on the wind, the positions only through it). The planner
then plans from :math:`(p(t+d), u(t+d))`: its candidates
:math:`u(t+d) + \mathrm{linspace}(-u_{max}, u_{max}, n)` are all within :math:`u_{max}` of the
heading they will be applied to, so the link flies them unchanged.

**Gust margin over the delay.** The wind the UAVs meet during the pending steps is predicted
by its mean only. A fallback point :math:`n` steps after :math:`t + d` is :math:`n + d` steps
after the last known state, so its gust displacement is :math:`G_{n+d}` with variance
:math:`\kappa^2 T^2 S_{n+d}` (:mod:`aoaswarm.planners.wind_forecast`), and a drift-estimate
error adds :math:`z_q (n+d) \sigma_{\bar w}`. Without delay the gust growth is capped at the
correlation time :math:`n_c` because a longer excursion is seen by the next decisions, which
turn away from it; with the delay a decision reacts :math:`d` steps after it sees, so the
cap is :math:`n_c + d`:

.. math:: m_d(n) = z_q \kappa T \sqrt{S_{\min(n + d,\ n_c + d)}} + z_q (n + d)\,\sigma_{\bar w}

(:func:`delayed_forecast`); the pending steps :math:`j = 1..d` keep :math:`m_d(j - d)`.

**Recursive feasibility with delay.** Decision :math:`t` takes a candidate whose path (the
candidate over :math:`[t+d, t+d+1]`, then the fallback from :math:`t+d+1` on) is safe
against the widened estimate. At :math:`t + 1` the predicted state :math:`(p(t+1+d),
u(t+1+d))` is the end of that candidate's step (exactly, in calm air), and the first step of
its fallback (the committed continuation, :meth:`CRTOPlanner.continuation`, computed from the
predicted state) is again a candidate, so a safe choice exists at every decision, as for
:math:`d = 0`. The pending steps :math:`t..t+d-1` cannot be changed any more; each was the
checked candidate of an earlier decision, and they are checked again against the current
estimate (:func:`committed_violation`) so that a decision whose committed steps became
unsafe is reported as such.

**Limits.** (a) A command lost by the command link (``comms.loss_prob``, a blackout) is not
known to the planner, which predicts it as delivered; after a loss the prediction is wrong
until the UAVs have flown the next commands, and the guarantee does not hold there.
(b) The delay must be known when the decision is made: a planner whose delay includes the
wall time measured after the decision (``measured_delay = True``) is refused
(:func:`check_known_delay`); CRTO's ``compute_delay_s="measured"`` is timed once per swarm
size, so it is known. (c) With comms latency the view itself is older than :math:`t`; the
prediction starts from the view as given. (d) A UAV lost (``faults``) during the pending
steps is predicted as flying.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from ..dynamics.constraints import Constraints
from ..dynamics.kinematics import turn_toward
from ..errors import InputError
from .safety import _norm, segment_distance
from .safety_margin import _range_margins
from .wind_forecast import WindForecast


def delay_steps(delay_s: float, dt: float) -> int:
    r""":math:`d = \lceil \delta / T \rceil` (0 for no delay), as the engine's command link."""
    return math.ceil(delay_s / dt - 1e-9) if delay_s > 0 else 0


def check_known_delay(planner) -> None:
    """Refuse a delay that is only known after the decision (see the module's limit (b))."""
    if getattr(planner, "measured_delay", False):
        raise InputError(
            "`delay_aware` needs the decision delay before the decision; this planner adds "
            "the measured wall time afterwards (measured_delay=True): set delay_aware=false"
        )


@dataclass(frozen=True)
class DelayedForecast(WindForecast):
    r"""A :class:`WindForecast` seen from :math:`d` steps before the fallback starts:
    ``margin(n)`` is :math:`m_d(n)` of the module docstring (``corr_steps`` already holds
    :math:`n_c + d`)."""

    lead: int = 0

    def margin(self, n) -> np.ndarray:
        return WindForecast.margin(self, np.asarray(n, dtype=np.float64) + self.lead)

    def rows(self, sl) -> DelayedForecast:
        return replace(self, drift=self.drift[sl], drift_sigma=self.drift_sigma[sl])

    def uavs(self, sl) -> DelayedForecast:
        return replace(self, drift=self.drift[:, sl], drift_sigma=self.drift_sigma[:, sl])


def delayed_forecast(forecast: WindForecast | None, d: int) -> WindForecast | None:
    """The forecast of a fallback that starts ``d`` steps after the last known state."""
    if forecast is None or d == 0:
        return forecast
    return DelayedForecast(
        drift=forecast.drift,
        gust_sigma=forecast.gust_sigma,
        coefficient=forecast.coefficient,
        corr_steps=forecast.corr_steps + int(d),
        drift_sigma=forecast.drift_sigma,
        lead=int(d),
    )


class PendingCommands:
    """A central planner's own decisions not yet flown, and the state they lead to.

    The simulator calls a planner with ``per_run_rng`` once per run with batch-1 views in
    run order; :meth:`rows` then cycles through the rows given to :meth:`reset` (as
    :class:`~aoaswarm.planners.wind_forecast.DriftTracker` does).
    """

    def __init__(self):
        self.reset(0, 0)

    def reset(self, batch: int, n_uavs: int) -> None:
        self.batch, self.m = int(batch), int(n_uavs)
        self.initial = np.full((self.batch, self.m), np.nan)  # straight on: the first headings
        self.entries: dict[int, tuple[int, np.ndarray]] = {}  # decision step -> (apply, cmd)
        self._row, self._step = 0, -1

    def rows(self, n: int, step: int, n_uavs: int | None = None) -> slice:
        """Rows of a view of ``n`` runs at ``step`` (all, or the next run of a per-run call).

        A view of another batch (not a per-run call) or swarm size starts afresh.
        """
        if (n != self.batch and n != 1) or (n_uavs is not None and n_uavs != self.m):
            self.reset(n, self.m if n_uavs is None else n_uavs)
        if n == self.batch:
            return slice(None)
        if step != self._step:
            self._row, self._step = 0, step
        r = self._row % self.batch
        self._row += n
        return slice(r, r + n)

    def _command_at(self, k: int, rows, base) -> np.ndarray:
        due = [(a, t) for t, (a, _) in self.entries.items() if a <= k]
        if not due:
            return base
        return self.entries[max(due)[1]][1][rows]

    def predict(
        self,
        rows,
        positions,
        headings,
        step: int,
        d: int,
        *,
        speed: float,
        dt: float,
        u_max: float,
        drift=None,
        moving=None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Path ``(b, M, d+1, 2)`` and headings ``(b, M, d+1)`` from the view at ``step``
        through the pending commands (index 0: the view; ``d``: the state decision ``step``
        acts on). ``drift (b, M, 2)``: mean wind displacement per step; ``moving (b, M)``:
        False for a UAV that stays put (lost)."""
        p = np.array(positions, dtype=np.float64)
        u = np.array(headings, dtype=np.float64)
        if self.batch == 0:
            self.reset(u.shape[0], u.shape[1])
        init = self.initial[rows]
        fresh = np.isnan(init)
        if fresh.any():
            init = np.where(fresh, u, init)
            self.initial[rows] = init
        # entries applied before `step` matter only through the last of them
        done = [(a, t) for t, (a, _) in self.entries.items() if a < step]
        if done:
            last = max(done)
            for a, t in done:
                if (a, t) != last:
                    del self.entries[t]
        path = np.empty((*u.shape, d + 1, 2))
        heads = np.empty((*u.shape, d + 1))
        path[..., 0, :], heads[..., 0] = p, u
        for j in range(d):
            cmd = self._command_at(step + j, rows, init)
            nu = turn_toward(u, cmd, u_max=u_max)
            np_ = p.copy()
            np_[..., 0] += speed * dt * np.cos(nu)
            np_[..., 1] += speed * dt * np.sin(nu)
            if drift is not None:
                np_ += drift
            if moving is not None:
                mv = np.asarray(moving, dtype=bool)
                np_ = np.where(mv[..., None], np_, p)
                nu = np.where(mv, nu, u)
            p, u = np_, nu
            path[..., j + 1, :], heads[..., j + 1] = p, u
        return path, heads

    def push(self, rows, step: int, d: int, command) -> None:
        """Remember decision ``step`` (rows ``rows``), applied at ``step + d``."""
        if step not in self.entries:
            self.entries[step] = (step + int(d), np.full((self.batch, self.m), np.nan))
        self.entries[step][1][rows] = np.asarray(command, dtype=np.float64)


def committed_violation(
    path,
    estimate,
    constraints: Constraints,
    *,
    cov=None,
    margins=None,
    active=None,
) -> np.ndarray:
    """Largest violation [m] ``(B,)`` of the committed (pending) steps, each segment checked.

    ``path (B, M, d+1, 2)`` from :meth:`PendingCommands.predict`; ``estimate (B, 2)``;
    ``cov`` the estimate covariance (the safety layer's margins); ``margins (B, M, d)`` the
    gust margin of each step's far end (None: calm); ``active (B, M)`` limits the check to
    the flying UAVs. Range: the nearest point of each segment to the estimate against
    :math:`R_l` (and its far end against :math:`R_h`); pairs: the closest approach of the two
    linear motions against :math:`c_l` (ends against :math:`c_h`), as the true-path metrics.
    """
    c = constraints
    P = np.asarray(path, dtype=np.float64)
    B, M, S, _ = P.shape
    if S < 2:
        return np.zeros(B)
    e = np.asarray(estimate, dtype=np.float64)[:, None, None, :]
    g = np.zeros((B, M, S - 1)) if margins is None else np.asarray(margins, dtype=np.float64)
    r_now = _norm(P[..., 0, :] - e[..., 0, :])[..., None]  # the sensors' range (safety_margin)
    ml, mh = _range_margins(cov, P[..., 1:, :] - e, None, r_now)
    seg = segment_distance(P[..., :-1, :], P[..., 1:, :], e) - g
    far = _norm(P[..., 1:, :] - e) + g
    rng = np.maximum(c.r_low + ml - seg, 0.0) + np.maximum(far + mh - c.r_high, 0.0)
    act = np.ones((B, M), bool) if active is None else np.asarray(active, dtype=bool)
    worst = np.where(act[..., None], rng, 0.0).max(axis=(-2, -1))
    I, K = np.triu_indices(M, k=1)
    if I.size:
        rel = P[:, I] - P[:, K]
        pm = np.sqrt(g[:, I] ** 2 + g[:, K] ** 2)
        dmin = segment_distance(rel[..., :-1, :], rel[..., 1:, :]) - pm
        dmax = _norm(rel[..., 1:, :]) + pm
        pv = np.maximum(c.c_low - dmin, 0.0) + np.maximum(dmax - c.c_high, 0.0)
        both = act[:, I] & act[:, K]
        worst = np.maximum(worst, np.where(both[..., None], pv, 0.0).max(axis=(-2, -1)))
    return worst
