"""The CRLB bound along the true paths (DESIGN section 7): accumulated information per run."""

from __future__ import annotations

import numpy as np

from ..core import fisher
from .scenario import Scenario


class TruthBound:
    r"""Information accumulated along the true paths and its position CRLB trace.

    Stationary emitter: :math:`J(t) = J_{prior} + \sum_{s \le t} J_{pos}(s)`. Constant
    velocity (deterministic): :math:`J(t) = F^{-T} J(t-1) F^{-1} + \mathrm{diag}(J_{pos}(t),
    0)`, the information on the state at ``t``; the bound is the trace of the position block
    of :math:`J^{-1}`.
    """

    def __init__(self, sc: Scenario, B: int):
        self.cv = sc.emitter.motion == "cv"
        n = 4 if self.cv else 2
        self.J = np.zeros((B, n, n))
        self.F_inv = np.eye(n)
        if self.cv:
            self.F_inv[0, 2] = self.F_inv[1, 3] = -sc.swarm.dt
        if sc.estimator.prior == "gaussian":
            self.J[:, 0, 0] = self.J[:, 1, 1] = sc.estimator.prior_std**-2
            if self.cv:
                self.J[:, 2, 2] = self.J[:, 3, 3] = sc.estimator.prior_velocity_std**-2
        self.started = False

    def add(self, Jm) -> np.ndarray:
        """Fold in this step's information ``(B, 2, 2)``; returns the trace bound ``(B,)``."""
        if not self.cv:
            self.J = self.J + Jm
            return fisher.criterion_of(self.J, "trace")
        J = self.F_inv.T @ self.J @ self.F_inv if self.started else self.J.copy()
        J[:, :2, :2] += Jm
        self.J, self.started = J, True
        return _position_crlb_trace(J)


def _position_crlb_trace(J) -> np.ndarray:
    """Trace of the position block of :math:`J^{-1}` for 4x4 information; inf if singular."""
    w = np.linalg.eigvalsh(J)
    sing = ~(w[:, 0] > fisher.SINGULAR_RTOL * np.maximum(w[:, -1], 0.0))
    out = np.full(J.shape[0], np.inf)
    ok = ~sing
    if ok.any():
        inv = np.linalg.inv(J[ok])
        out[ok] = inv[:, 0, 0] + inv[:, 1, 1]
    return out
