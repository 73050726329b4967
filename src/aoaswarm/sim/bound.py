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


def estimator_variance_term(scenario: Scenario) -> bool:
    """Whether the scenario's in-loop estimator uses the information of the variance term.

    Only the estimators that take the scatter of the N samples (DESIGN section 4: EKF, PLKF
    or ML with ``estimator.scatter``, the variance term in the noise model, N >= 2) reach
    the bound *with* the variance term; ML or an EKF on mean bearings reach the bound
    without it. Same rule as :attr:`aoaswarm.sim.estimation.LoopEstimator.uses_scatter`.
    """
    from .estimation import LoopEstimator

    return LoopEstimator(scenario).uses_scatter


def bound_along_paths(result, *, variance_term: bool) -> np.ndarray:
    r"""CRLB bound :math:`(\frac1B\sum_b \operatorname{tr} J_{acc,b}(t)^{-1})^{1/2}` at
    ``t = 0..K`` along the true paths of ``result``, with or without the variance term.

    Recomputes what the simulator records (:class:`TruthBound`, the same prior and
    emitter motion) for the information of the estimator in question:
    ``variance_term=result.scenario.noise.variance_term`` gives
    ``result.crlb_bound_all()``; ``variance_term=False`` the bound a mean-bearing estimator
    can reach (DESIGN section 4). Returns shape ``(K+1,)`` [m].
    """
    sc = result.scenario
    noise = sc.noise_model()
    pos = np.asarray(result.positions, dtype=np.float64)
    emitter = np.asarray(result.emitter, dtype=np.float64)
    B, K1 = pos.shape[:2]
    tb = TruthBound(sc, B)
    tr = np.empty((B, K1))
    for t in range(K1):
        C, X, Y = fisher.information_sums(
            pos[:, t],
            emitter[:, t],
            noise,
            samples=sc.noise.samples,
            variance_term=bool(variance_term),
            check=False,
        )
        tr[:, t] = tb.add(fisher.fim_from_sums(C, X, Y))
    return np.sqrt(np.mean(tr, axis=0))


def estimator_bound(result) -> tuple[np.ndarray, bool]:
    """The bound of the estimator that flew ``result`` at steps ``1..K`` and whether it
    holds the variance term: ``(bound (K,), variance_term)``."""
    vt = bool(result.scenario.noise.variance_term) and estimator_variance_term(result.scenario)
    if vt == bool(result.scenario.noise.variance_term):
        return np.asarray(result.crlb_bound), vt
    return bound_along_paths(result, variance_term=vt)[1:], vt
