r"""The estimator in the loop: an EKF (default) or a batch estimator over the bearing history.

One :class:`LoopEstimator` serves ``n`` estimation nodes at once (the ``B`` runs, or ``B*M``
agents with distributed estimation). Each step it receives the bearings a node got:
sensors ``(n, M, 2)``, mean bearings ``(n, M)``, a mask ``(n, M)`` (None = all) and the
scatter of each bearing's ``N`` samples ``(n, M)`` (:attr:`LoopEstimator.uses_scatter`:
``estimator.scatter`` and ``noise.variance_term`` on, ``N >= 2``, kind ekf/plkf/ml; the
engine computes it only then). The scatter is :math:`\sigma^2(r)\chi^2_{N-1}`; its
range-dependent variance carries the range information of the FIM's variance term, which
is what fixes the range from the paper's start (a 400 m baseline 11 km away, bearings
within 2 degrees).

- ``"ekf"``, ``"plkf"``: ``estimators.EKF(motion)`` / ``PLKF``, initialized from the first
  step's bearings (``estimators.initial_estimate``, with the scatter: ML ``"full"``) or from
  the scenario's Gaussian prior followed by an update with the first bearings; then predict
  over ``T`` and update every step (with the scatter: one log-scatter pseudo-measurement
  per bearing after the bearings, see :mod:`aoaswarm.estimators.ekf`).
- ``"ml"``, ``"ple"``, ``"bc_ple"``: the batch estimator on all bearings of the last
  ``window`` steps (0 = all), held in preallocated buffers. ML uses ``model="full"`` with
  the scatter (else ``"bearing"``), starts from the previous estimate (first step: the
  filter start of ``initial_estimate``) and stops at :data:`ML_TOL` standard deviations or
  :data:`ML_MAX_ITER` iterations per step (an iteration-limited solve is kept: every
  accepted iterate lowers the objective, and the next step goes on from it); it keeps the
  previous estimate where a solve is degenerate or lands farther than 100 km from every
  current sensor (ours). A stationary emitter model only.

A constant-velocity filter started from bearings gets zero mean velocity with standard
deviation ``estimator.prior_velocity_std`` (ours).
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError
from .scenario import Scenario

_RECURSIVE = ("ekf", "plkf")
#: ML starts farther than this from every sensor [m] are replaced by the BC-PLE (ours)
_MAX_RANGE = 100_000.0
#: in-loop ML: convergence tolerance (standard deviations) and iterations per step (ours)
ML_TOL, ML_MAX_ITER = 1e-3, 20
#: ``EstimateResult.status`` of a singular or degenerate solve
_DEGENERATE = 2


def _nearest_range(x, s):
    d = x[:, None, :] - s
    return np.sqrt(d[..., 0] ** 2 + d[..., 1] ** 2).min(axis=1)


def _estimators():
    from .. import estimators

    return estimators


class _History:
    """The bearing history of ``n`` nodes in preallocated buffers (``window`` steps, 0 = all).

    :meth:`append` returns views ``s (n, L, 2)``, ``z (n, L)``, ``mask (n, L)`` or None,
    ``scatter (n, L)`` or None of the stored steps, oldest first (``L = steps * M``).
    """

    def __init__(self, window: int, steps_hint: int):
        self.window = window
        self.cap = window if window else max(1, steps_hint)
        self.k = 0  # stored steps
        self.s = self.z = self.m = self.q = None

    def _grow(self, cap):
        def grow(a):
            if a is None:
                return None
            out = np.empty((a.shape[0], cap * self.M, *a.shape[2:]), a.dtype)
            out[:, : self.k * self.M] = a[:, : self.k * self.M]
            return out

        self.s, self.z, self.m, self.q = (grow(a) for a in (self.s, self.z, self.m, self.q))
        self.cap = cap

    def append(self, sensors, bearings, mask, scatter):
        n, M = bearings.shape
        if self.z is None:
            self.M = M
            self.s = np.empty((n, self.cap * M, 2))
            self.z = np.empty((n, self.cap * M))
            if scatter is not None:
                self.q = np.empty((n, self.cap * M))
        if mask is not None and self.m is None:
            self.m = np.ones((n, self.cap * M), bool)
        if self.k == self.cap:
            if self.window:  # drop the oldest step
                for a in (self.s, self.z, self.m, self.q):
                    if a is not None:
                        a[:, : (self.k - 1) * M] = a[:, M : self.k * M].copy()
                self.k -= 1
            else:
                self._grow(2 * self.cap)
        i = slice(self.k * M, (self.k + 1) * M)
        self.s[:, i], self.z[:, i] = sensors, bearings
        if self.m is not None:
            self.m[:, i] = True if mask is None else mask
        if self.q is not None:
            self.q[:, i] = scatter
        self.k += 1
        L = self.k * M

        def view(a):
            return None if a is None else a[:, :L]

        return view(self.s), view(self.z), view(self.m), view(self.q)


class LoopEstimator:
    """Runs the scenario's estimator for ``n`` nodes; see the module docstring."""

    def __init__(self, scenario: Scenario):
        cfg = scenario.estimator
        self.kind = cfg.kind
        self.cfg = cfg
        self.noise = scenario.noise_model()
        self.samples = scenario.noise.samples
        self.dt = scenario.swarm.dt
        self.motion = scenario.filter_motion
        if self.kind not in _RECURSIVE and self.motion != "static":
            raise InputError(
                f"estimator.kind: {self.kind!r} estimates a stationary emitter; use 'ekf' for "
                "a constant-velocity model (estimator.motion / emitter.motion)"
            )
        self.dim = 4 if self.motion == "cv" else 2
        #: whether the estimator takes the scatter of the samples (engine computes it then)
        self.uses_scatter = bool(
            cfg.scatter
            and scenario.noise.variance_term
            and self.samples >= 2
            and self.kind in ("ekf", "plkf", "ml")
        )
        #: in-loop ML: Newton-decrement tolerance [sd] and iterations per step (ours)
        self.ml_tol, self.ml_max_iter = ML_TOL, ML_MAX_ITER
        self._ekf = None
        self._state = None
        self._hist: _History | None = None
        self.steps_hint = scenario.steps + 1
        self.x: np.ndarray | None = None
        self.P: np.ndarray | None = None
        #: ``(n, M)`` NIS of the last step's bearings against the estimate before them
        #: (:func:`aoaswarm.estimators.consistency.bearing_nis`; NaN: not tested, e.g. t = 0)
        self.nis: np.ndarray | None = None

    # -- public ------------------------------------------------------------------------
    def start(self, sensors, bearings, mask=None, scatter=None):
        """First step: returns ``(x (n, dim), P (n, dim, dim))``."""
        scatter = scatter if self.uses_scatter else None
        self.nis = np.full(np.shape(bearings), np.nan)
        if self.kind in _RECURSIVE:
            return self._ekf_start(sensors, bearings, mask, scatter)
        return self._batch(sensors, bearings, mask, scatter)

    def update(self, sensors, bearings, mask=None, scatter=None):
        """Later steps (after ``T`` seconds): returns ``(x, P)``."""
        scatter = scatter if self.uses_scatter else None
        if self.kind in _RECURSIVE:
            st = self._ekf.predict(self._state, self.dt)
            self._innovations(st.x, st.P, sensors, bearings, mask)
            st = self._filter_update(st, sensors, bearings, mask, scatter)
            self._set(st)
            return self.x, self.P
        self._innovations(self.x, self.P, sensors, bearings, mask)
        return self._batch(sensors, bearings, mask, scatter)

    def _innovations(self, x, P, sensors, bearings, mask):
        from ..estimators.consistency import bearing_nis

        self.nis = bearing_nis(x, P, sensors, bearings, self.noise, samples=self.samples, mask=mask)

    # -- EKF ---------------------------------------------------------------------------
    def _filter_update(self, st, sensors, bearings, mask, scatter):
        return self._ekf.update(
            st, sensors, bearings, self.noise, samples=self.samples, mask=mask, scatter=scatter
        )

    def _ekf_start(self, sensors, bearings, mask, scatter):
        est = _estimators()
        cls = est.PLKF if self.kind == "plkf" else est.EKF
        self._ekf = cls(motion=self.motion, process_noise=self.cfg.process_noise)
        n = sensors.shape[0]
        if self.cfg.prior == "bearings":
            vstd = self.cfg.prior_velocity_std if self.dim == 4 else None
            x0, P0 = est.initial_estimate(
                sensors,
                bearings,
                self.noise,
                samples=self.samples,
                scatter=scatter,
                velocity_std=vstd,
            )
            x0, P0 = self._augment(np.asarray(x0), np.asarray(P0))
            self._set(self._ekf.initialize(x0, P0))
            return self.x, self.P
        x0 = np.broadcast_to(np.asarray(self.cfg.prior_mean, dtype=np.float64), (n, 2))
        P0 = np.broadcast_to(np.eye(2) * self.cfg.prior_std**2, (n, 2, 2))
        x0, P0 = self._augment(x0, P0)
        st = self._ekf.initialize(x0, P0)
        st = self._filter_update(st, sensors, bearings, mask, scatter)
        self._set(st)
        return self.x, self.P

    def _augment(self, x0, P0):
        """Pad a position prior ``(n, 2)`` to the filter's state (zero velocity, cv)."""
        if self.dim == 2 or x0.shape[-1] == 4:
            return np.array(x0, dtype=np.float64), np.array(P0, dtype=np.float64)
        n = x0.shape[0]
        x = np.zeros((n, 4))
        x[:, :2] = x0
        P = np.zeros((n, 4, 4))
        P[:, :2, :2] = P0
        P[:, 2, 2] = P[:, 3, 3] = self.cfg.prior_velocity_std**2
        return x, P

    def _set(self, st):
        self._state = st
        self.x = np.asarray(st.x)
        self.P = np.asarray(st.P)

    # -- batch estimators ----------------------------------------------------------------
    def _append(self, sensors, bearings, mask, scatter):
        """Add one step to the history; returns the window's ``s, z, mask, scatter``."""
        if self._hist is None:
            self._hist = _History(self.cfg.window, self.steps_hint)
        return self._hist.append(sensors, bearings, mask, scatter)

    def _batch(self, sensors, bearings, mask, scatter):
        est = _estimators()
        s, z, m, sc = self._append(sensors, bearings, mask, scatter)
        if self.kind == "ml":
            return self._ml(est, s, z, m, sc, bearings.shape[1])
        w = None if m is None else m.astype(np.float64)
        if self.kind == "ple":
            res = est.ple(s, z, weights=w, noise=self.noise, samples=self.samples)
        else:
            res = est.bc_ple(s, z, weights=w, noise=self.noise, samples=self.samples)
        x = np.asarray(res.x, dtype=np.float64)
        if self.x is not None:  # keep the previous estimate where the solve failed
            x = np.where(np.asarray(res.success)[..., None], x, self.x)
        self.x, self.P = x, np.asarray(res.cov, dtype=np.float64)
        return self.x, self.P

    def _ml(self, est, s, z, m, sc, z_step):
        """ML from the previous estimate (first step: ``initial_estimate``); implausible or
        failed solves keep the start."""
        x0 = self.x
        if x0 is None:  # first step: the filter start (ML with plausibility fallbacks)
            x0 = np.asarray(
                est.initial_estimate(s, z, self.noise, samples=self.samples, scatter=sc)[0],
                dtype=np.float64,
            )
        res = est.ml(
            s,
            z,
            noise=self.noise,
            samples=self.samples,
            x0=x0,
            model="bearing" if sc is None else "full",
            scatter=sc,
            mask=m,
            max_iter=self.ml_max_iter,
            tol=self.ml_tol,
        )
        x = np.array(res.x, dtype=np.float64)
        P = np.array(res.cov, dtype=np.float64)
        # every accepted iterate lowers the objective: an iteration-limited solve is kept
        # (the next step goes on from it); degenerate or implausible ones (farther than
        # _MAX_RANGE from every sensor) are not
        ok = (np.asarray(res.status) != _DEGENERATE) & (
            _nearest_range(x, s[:, -z_step:]) <= _MAX_RANGE
        )
        x = np.where(ok[:, None], x, x0)
        self.x, self.P = x, P
        return self.x, self.P
