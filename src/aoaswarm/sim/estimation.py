"""The estimator in the loop: an EKF (default) or a batch estimator over the bearing history.

One :class:`LoopEstimator` serves ``n`` estimation nodes at once (the ``B`` runs, or ``B*M``
agents with distributed estimation). Each step it receives the bearings a node got:
sensors ``(n, M, 2)``, mean bearings ``(n, M)`` and a mask ``(n, M)`` (None = all).

- ``"ekf"``: ``estimators.EKF(motion)``, initialized from the first step's bearings
  (``estimators.initial_estimate``) or from the scenario's Gaussian prior followed by an
  update with the first bearings; then predict over ``T`` and update every step.
- ``"ml"``, ``"ple"``, ``"bc_ple"``: the batch estimator on all bearings of the last
  ``window`` steps (0 = all); ML starts from the previous estimate (first step: the filter
  start of ``initial_estimate``) and keeps it where a solve fails or lands farther than
  100 km from every sensor (ours). A stationary emitter model only.

A constant-velocity filter started from bearings gets zero mean velocity with standard
deviation ``estimator.prior_velocity_std`` (ours).
"""

from __future__ import annotations

import numpy as np

from .scenario import Scenario

_RECURSIVE = ("ekf", "plkf")
#: ML starts farther than this from every sensor [m] are replaced by the BC-PLE (ours)
_MAX_RANGE = 100_000.0


def _nearest_range(x, s):
    d = x[:, None, :] - s
    return np.sqrt(d[..., 0] ** 2 + d[..., 1] ** 2).min(axis=1)


def _estimators():
    from .. import estimators

    return estimators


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
            raise ValueError(
                f"estimator.kind: {self.kind!r} estimates a stationary emitter; use 'ekf' for "
                "a constant-velocity model (estimator.motion / emitter.motion)"
            )
        self.dim = 4 if self.motion == "cv" else 2
        self._ekf = None
        self._state = None
        self._hist: list[tuple[np.ndarray, np.ndarray, np.ndarray | None]] = []
        self.x: np.ndarray | None = None
        self.P: np.ndarray | None = None

    # -- public ------------------------------------------------------------------------
    def start(self, sensors, bearings, mask=None):
        """First step: returns ``(x (n, dim), P (n, dim, dim))``."""
        if self.kind in _RECURSIVE:
            return self._ekf_start(sensors, bearings, mask)
        return self._batch(sensors, bearings, mask)

    def update(self, sensors, bearings, mask=None):
        """Later steps (after ``T`` seconds): returns ``(x, P)``."""
        if self.kind in _RECURSIVE:
            st = self._ekf.predict(self._state, self.dt)
            st = self._ekf.update(
                st, sensors, bearings, self.noise, samples=self.samples, mask=mask
            )
            self._set(st)
            return self.x, self.P
        return self._batch(sensors, bearings, mask)

    # -- EKF ---------------------------------------------------------------------------
    def _ekf_start(self, sensors, bearings, mask):
        est = _estimators()
        cls = est.PLKF if self.kind == "plkf" else est.EKF
        self._ekf = cls(motion=self.motion, process_noise=self.cfg.process_noise)
        n = sensors.shape[0]
        if self.cfg.prior == "bearings":
            vstd = self.cfg.prior_velocity_std if self.dim == 4 else None
            x0, P0 = est.initial_estimate(
                sensors, bearings, self.noise, samples=self.samples, velocity_std=vstd
            )
            x0, P0 = self._augment(np.asarray(x0), np.asarray(P0))
            self._set(self._ekf.initialize(x0, P0))
            return self.x, self.P
        x0 = np.broadcast_to(np.asarray(self.cfg.prior_mean, dtype=np.float64), (n, 2))
        P0 = np.broadcast_to(np.eye(2) * self.cfg.prior_std**2, (n, 2, 2))
        x0, P0 = self._augment(x0, P0)
        st = self._ekf.initialize(x0, P0)
        st = self._ekf.update(st, sensors, bearings, self.noise, samples=self.samples, mask=mask)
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
    def _batch(self, sensors, bearings, mask):
        est = _estimators()
        self._hist.append((sensors, bearings, mask))
        if self.cfg.window:
            self._hist = self._hist[-self.cfg.window :]
        s = np.concatenate([h[0] for h in self._hist], axis=1)
        z = np.concatenate([h[1] for h in self._hist], axis=1)
        if any(h[2] is not None for h in self._hist):
            w = np.concatenate(
                [np.ones(h[1].shape) if h[2] is None else h[2].astype(float) for h in self._hist],
                axis=1,
            )
        else:
            w = None
        if self.kind == "ple":
            res = est.ple(s, z, weights=w, noise=self.noise, samples=self.samples)
        elif self.kind == "bc_ple":
            res = est.bc_ple(s, z, weights=w, noise=self.noise, samples=self.samples)
        else:
            return self._ml(est, s, z, w)
        x = np.asarray(res.x, dtype=np.float64)
        if self.x is not None:  # keep the previous estimate where the solve failed
            x = np.where(np.asarray(res.success)[..., None], x, self.x)
        self.x, self.P = x, np.asarray(res.cov, dtype=np.float64)
        return self.x, self.P

    def _ml(self, est, s, z, w):
        """ML from the previous estimate (first step: ``initial_estimate``); rows with missing
        bearings are solved one by one; implausible or failed solves keep the start."""
        x0 = self.x
        if x0 is None:  # first step: the filter start (ML with plausibility fallbacks)
            x0 = np.asarray(
                est.initial_estimate(s, z, self.noise, samples=self.samples)[0], dtype=np.float64
            )
        kw = {"noise": self.noise, "samples": self.samples}
        res = est.ml(s, z, x0=x0, **kw)
        x = np.array(res.x, dtype=np.float64)
        P = np.array(res.cov, dtype=np.float64)
        ok = np.array(res.success)
        if w is not None:
            for b in np.flatnonzero((w == 0).any(axis=1)):
                keep = w[b] > 0
                rb = est.ml(s[b, keep], z[b, keep], x0=None if x0 is None else x0[b], **kw)
                x[b], P[b], ok[b] = rb.x, rb.cov, rb.success
        # an implausible solve (farther than _MAX_RANGE from every sensor) counts as failed
        ok &= _nearest_range(x, s) <= _MAX_RANGE
        x = np.where(ok[:, None], x, x0)
        self.x, self.P = x, P
        return self.x, self.P
