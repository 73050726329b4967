r"""Communication model: what each UAV knows of the others (DESIGN section 7, "share").

Every step each UAV ``j`` broadcasts one message: its position, heading, mean bearing (with
the scatter of its samples, where the estimator uses it) and, for the fusion node, the
shared emitter estimate. Receiver ``a`` gets the message of
``j != a``

- ``latency_steps`` steps after it was sent,
- unless it was lost: independently per (receiver, sender, step) with ``loss_prob``,
- and only if the two were within ``c_high`` of each other when it was sent
  (``range_limited``; constraint eq. 42).

A receiver that got nothing new from ``j`` keeps what it last had (initially the start
configuration, which every UAV knows). Bearings are not reused: a lost bearing is simply
missing from that step's update. Each UAV knows its own state exactly and at once.

Loss is decided by comparing standard normals with :math:`\Phi^{-1}(p)`, so the whole step's
randomness of a run comes from one draw of standard normals (see :mod:`aoaswarm.sim.engine`).
The emitter truth never enters a message.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.special import ndtri

from ..core.angles import wrap_pi
from ..dynamics.kinematics import turn_toward


@dataclass(frozen=True)
class CommsModel:
    """Latency [steps], per-message loss probability, range limit [m], fusion node index."""

    latency_steps: int = 0
    loss_prob: float = 0.0
    range_limit: float = np.inf
    leader: int = 0

    @property
    def perfect(self) -> bool:
        return (
            self.latency_steps == 0 and self.loss_prob == 0.0 and not np.isfinite(self.range_limit)
        )

    def n_draws(self, n_uavs: int) -> int:
        """Normals per run and step: ``M*M`` broadcasts + ``M`` commands (0 if lossless)."""
        return n_uavs * n_uavs + n_uavs if self.loss_prob > 0.0 else 0

    def delivered(self, positions, z, *, impl="compiled") -> tuple[np.ndarray, np.ndarray]:
        """Delivery masks of this step's messages.

        Parameters
        ----------
        positions : ndarray, shape (B, M, 2)
            Sender and receiver positions when the messages are sent.
        z : ndarray, shape (B, M*M + M) or None
            Standard normals of this step (None when ``loss_prob == 0``).

        Returns
        -------
        broadcast : ndarray of bool, shape (B, M, M)
            ``broadcast[b, a, j]``: receiver ``a`` gets ``j``'s message (True on the diagonal).
        command : ndarray of bool, shape (B, M)
            UAV ``j`` gets a central command from the leader.

        ``impl="compiled"`` runs the range test as :func:`aoaswarm.sim._comms_kernel.in_range`
        (the same booleans); ``"numpy"`` is the reference.
        """
        B, M = positions.shape[:2]
        ok = np.ones((B, M, M), dtype=bool)
        cmd = np.ones((B, M), dtype=bool)
        if np.isfinite(self.range_limit):
            if impl == "numpy":
                d = positions[:, :, None, :] - positions[:, None, :, :]
                ok &= d[..., 0] ** 2 + d[..., 1] ** 2 <= self.range_limit**2
            else:
                from ._comms_kernel import in_range

                in_range(np.ascontiguousarray(positions, dtype=np.float64), self.range_limit**2, ok)
            cmd = ok[:, :, self.leader].copy()
        if self.loss_prob > 0.0:
            thr = ndtri(self.loss_prob)
            ok &= z[:, : M * M].reshape(B, M, M) >= thr
            cmd &= z[:, M * M : M * M + M] >= thr
        idx = np.arange(M)
        ok[:, idx, idx] = True
        cmd[:, self.leader] = True
        return ok, cmd


@dataclass(frozen=True)
class Message:
    """One step's broadcast of every UAV, plus its delivery mask (arrays over ``B``)."""

    positions: np.ndarray  # (B, M, 2) sender positions
    headings: np.ndarray  # (B, M)
    bearings: np.ndarray  # (B, M) mean bearings
    delivered: np.ndarray  # (B, M, M) receiver a gets sender j
    step: int = 0  # time the message was sent
    scatter: np.ndarray | None = None  # (B, M) scatter of the samples (when estimators use it)


class CommsState:
    """Per-receiver beliefs and the in-flight messages (mutable, owned by one simulation).

    Attributes
    ----------
    positions : ndarray, shape (B, M, M, 2)
        ``positions[b, a, j]``: where ``a`` believes ``j`` is.
    headings : ndarray, shape (B, M, M)
    estimates : ndarray, shape (B, M, n) or None
        The shared estimate each UAV last received from the fusion node.
    """

    def __init__(self, model: CommsModel, positions, headings, *, impl="compiled"):
        B, M = positions.shape[:2]
        self.model = model
        #: "compiled": beliefs merged by :func:`aoaswarm.sim._comms_kernel.merge_beliefs`
        #: (identical values); "numpy": the reference
        self.impl = impl
        self.positions = np.broadcast_to(positions[:, None], (B, M, M, 2)).copy()
        self.headings = np.broadcast_to(headings[:, None], (B, M, M)).copy()
        self.estimates: np.ndarray | None = None
        self._queue: list[Message] = []
        self._est_queue: list[tuple[np.ndarray, np.ndarray]] = []

    def exchange(self, message: Message, own_positions, own_headings) -> Message | None:
        """Send ``message``; return the one arriving now (sent ``latency`` steps ago) or None.

        Updates the beliefs with what arrives; own entries are set to the current truth.
        """
        self._queue.append(message)
        arrived = None
        if len(self._queue) > self.model.latency_steps:
            arrived = self._queue.pop(0)
            d = arrived.delivered
            if self.impl != "numpy":
                from ._comms_kernel import merge_beliefs

                pos, head = np.empty_like(self.positions), np.empty_like(self.headings)
                merge_beliefs(
                    np.ascontiguousarray(d),
                    np.ascontiguousarray(arrived.positions, dtype=np.float64),
                    np.ascontiguousarray(arrived.headings, dtype=np.float64),
                    self.positions,
                    self.headings,
                    np.ascontiguousarray(own_positions, dtype=np.float64),
                    np.ascontiguousarray(own_headings, dtype=np.float64),
                    pos,
                    head,
                )
                self.positions, self.headings = pos, head
                return arrived
            self.positions = np.where(d[..., None], arrived.positions[:, None], self.positions)
            self.headings = np.where(d, arrived.headings[:, None], self.headings)
        M = own_positions.shape[1]
        idx = np.arange(M)
        self.positions[:, idx, idx] = own_positions
        self.headings[:, idx, idx] = own_headings
        return arrived

    def share_estimate(self, estimate, delivered) -> np.ndarray:
        """Broadcast the fusion node's estimate ``(B, n)``; return each UAV's ``(B, M, n)``.

        ``delivered`` is this step's broadcast mask; the leader's own copy is current.
        """
        B, M = delivered.shape[:2]
        lead = self.model.leader
        if self.estimates is None:
            self.estimates = np.broadcast_to(estimate[:, None], (B, M, estimate.shape[-1])).copy()
        self._est_queue.append((estimate, delivered[:, :, lead]))
        if len(self._est_queue) > self.model.latency_steps:
            est, got = self._est_queue.pop(0)
            self.estimates = np.where(got[..., None], est[:, None], self.estimates)
        self.estimates[:, lead] = estimate
        return self.estimates


class CommandLink:
    """Delayed central commands: decision ``t`` applies at ``t + d`` (:mod:`aoaswarm.sim.engine`).

    ``d = ceil(delay / T)``; until a command arrives each UAV turns toward its last one by
    at most ``u_max`` per step (initially: straight on); a lost command keeps the previous.
    Commands due at one step are applied in the order they were decided (the last wins).

    With ``d > 0`` a request is not clipped when it is decided: it is a heading relative to
    the state the UAV will be in when it arrives (a delay-aware planner predicts that state,
    :mod:`aoaswarm.planners.pending`), so the turn limit is applied, and a request beyond it
    recorded, against the heading at application time: :attr:`excess` ``(B, M)`` [rad] is
    how far the commands applied at the last :meth:`step` were beyond ``u_max`` of the
    heading then (0 where none arrived).
    """

    def __init__(self, head0, dt: float, u_max: float):
        self.command = head0.copy()
        self.pending: list[tuple[int, int, np.ndarray, np.ndarray]] = []
        self.dt, self.u_max = dt, u_max
        self.excess = np.zeros_like(self.command)

    def delay_steps(self, delay: float) -> int:
        """``d = ceil(delay / T)`` (0 for no delay)."""
        return math.ceil(delay / self.dt - 1e-9) if delay > 0 else 0

    def step(self, t: int, delay: float, u_req, delivered, head) -> np.ndarray:
        """Queue decision ``t``; apply what is due; next headings toward the command."""
        d = self.delay_steps(delay)
        self.pending.append((t + d, t, u_req, delivered))
        due = sorted((p for p in self.pending if p[0] <= t), key=lambda p: p[1])
        self.pending = [p for p in self.pending if p[0] > t]
        arrived = np.zeros(self.command.shape, dtype=bool)
        for _, _, u_cmd, ok in due:  # a lost command leaves the previous one
            self.command = np.where(ok, u_cmd, self.command)
            arrived |= np.asarray(ok, dtype=bool)
        excess = np.maximum(np.abs(wrap_pi(self.command - head)) - self.u_max, 0.0)
        excess[excess < 1e-12] = 0.0
        self.excess = np.where(arrived, excess, 0.0)
        return turn_toward(head, self.command, u_max=self.u_max)
