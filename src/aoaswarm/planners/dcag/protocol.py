r"""DCAG safe decisions: a priority protocol that keeps every pair's fallbacks jointly safe.

Each agent ``i`` flies a *committed fallback* :math:`F_i` (:mod:`aoaswarm.planners.safety`:
the orbit in calm air, outbound in wind): its last chosen heading and then the fallback
manoeuvre for ever. Its *continuation* :math:`C_i` is the candidate of this step that flies
on along :math:`F_i` (orbit: the extreme turn :math:`s_i u_{max}` of the committed direction
:math:`s_i`; outbound: the turn toward the outward radial rounded to the grid), so the
fallback of :math:`C_i` is the rest of :math:`F_i`.

**Protocol** (:func:`priority_filter`). The agents decide one after the other in a fixed
priority order (the UAV index). Agent ``i`` checks each of its candidates ``x`` (the
network's proposal first, then the grid :math:`u_i(k) + \mathrm{linspace}(-u_{max},
u_{max}, n)`) with its fallback :math:`F(x)` against

- its own estimate, widened by the covariance margin (range, eqs. 40-41);
- the fallback :math:`F(x_j)` of the heading :math:`x_j` each higher-priority agent
  ``j < i`` chose this step (received within the step);
- the fallback :math:`F(C_j)` of each lower-priority agent's continuation ``j > i``
  (received at the start of the step);

and takes the proposal when it is safe, otherwise the safe candidate closest to it, and
only when none is safe (flagged unsafe) the least violation, pairs first: the least summed
pair violation, then the least total. A candidate that is unsafe only against the range
margin (a wide estimate at the start) is thus never traded for one closing on a neighbour
(measured: with the total alone, M = 5 from a 400 m square with ML on mean bearings had
7/200 runs with a pair at 109 m in the first 15 steps; with pairs first 0/200).

**Why it is safe (recursive feasibility).** Invariant :math:`I(k)`: the committed
fallbacks are each range-safe and pairwise safe. Suppose :math:`I(k)` and let agents
``1..i-1`` have chosen. For agent ``i`` the continuation :math:`C_i` is safe: its range
check and its pairs with ``j > i`` are parts of :math:`F_i`, :math:`F_j` (by :math:`I(k)`),
and each ``j < i`` chose :math:`x_j` checked against :math:`F(C_i)` (``i > j``), or kept
:math:`C_j`, safe against :math:`C_i` by :math:`I(k)`. So a safe candidate exists for
every agent, and for every pair ``j < i`` agent ``i``'s choice was checked against ``j``'s
final choice: :math:`I(k+1)` holds. Two agents never both deviate from what the other
assumed, which is the failure of checking only the others' continuations (option
``protocol="independent"``, kept as the negative control: it is unsound, and measured to
violate). The estimate moving between steps, and the gusts, are absorbed by the
:data:`~aoaswarm.planners.safety.SLACK_M` hysteresis and the gust margin, as in the
centralized planners.

**What it costs.** No agent reads another's private state: agent ``j``'s fallback is
computed by ``j`` from its own position, heading, estimate and wind forecast and sent with
its message (calm: its position, heading and one bit, the direction :math:`s_j`; wind: its
estimate and predicted drift too, 4 more numbers). Per step every agent sends one message
*after* it decided, and agent ``i`` waits for the messages of ``1..i-1``: ``M`` broadcasts
per step, but ``M`` sequential hops of latency (versus one for the unsafe independent
check). **Assumption:** those messages are delivered within the step among the active
UAVs (perfect comms, as in the presets); a lost UAV (``active`` false) sends nothing and
is out of the safety contract (DESIGN section 12), so no agent checks against it.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from ...core._validate import positive_int
from ...core.angles import wrap_pi
from .. import safety as S
from ..base import PlanningContext

PROTOCOLS = ("priority", "independent")


def select(fa: S.Fallbacks, idx) -> S.Fallbacks:
    """The fallbacks of one candidate per UAV, ``idx (B, M)``: a :class:`Fallbacks` with
    ``n = 1``."""
    idx = np.asarray(idx)

    def g(a):
        if a is None:
            return None
        ix = idx.reshape(idx.shape + (1,) * (a.ndim - 2))
        return np.take_along_axis(a, ix, axis=2)

    return S.Fallbacks(
        fa.kind,
        g(fa.unary),
        fa.rho,
        g(fa.centre),
        g(fa.turn),
        g(fa.phase),
        g(fa.path),
        g(fa.velocity),
        fa.margin,
    )


def continuation_index(fa: S.Fallbacks, positions, headings, estimate, committed, n, u_max):
    """Index ``(B, M)`` into the candidates ``[proposal, grid...]`` of each agent's
    continuation (module docstring); ``committed (B, M)``: the orbit directions (+-1)."""
    if fa.kind == "orbit":
        return np.where(np.asarray(committed) > 0, n, 1)
    d = np.asarray(positions) - np.asarray(estimate)
    turn = np.clip(wrap_pi(np.arctan2(d[..., 1], d[..., 0]) - headings), -u_max, u_max)
    if n == 1:
        return np.ones(turn.shape, dtype=np.int64)
    grid = 2.0 * u_max / (n - 1)
    return 1 + np.clip(np.round((turn + u_max) / grid).astype(np.int64), 0, n - 1)


def priority_filter(
    headings,
    positions,
    own_headings,
    estimates,
    context: PlanningContext,
    *,
    cov=None,
    info=None,
    forecast: S.WindForecast | None = None,
    committed=None,
    active=None,
    protocol: str = "priority",
    impl: str = "numpy",
):
    """Safe headings of the agents by the priority protocol (module docstring).

    Parameters
    ----------
    headings : array_like, shape (B, M)
        Proposed next headings (the network's, after the one-step filter).
    positions : array_like, shape (B, M, 2)
        Each agent's own position.
    own_headings : array_like, shape (B, M)
        Each agent's own current heading.
    estimates : array_like, shape (B, M, 2)
        Each agent's own emitter estimate.
    cov : array_like, shape (B, 2, 2), optional
        Estimate covariance (the margin of :func:`~aoaswarm.planners.safety.estimate_margin`).
    info : array_like, shape (B, 2, 2), optional
        Instead of ``cov``: the estimator's information, whose inverse is the covariance
        (:func:`~aoaswarm.planners.safety.covariance_from_info`).
    forecast : WindForecast, optional
        Wind forecast per agent: the outbound fallback; None: calm air, the orbit.
    committed : array_like, shape (B, M), optional
        Orbit direction (+-1) each agent committed to at its last decision; None (first
        decision): the direction away from its estimate.
    active : array_like of bool, shape (B, M), optional
        False: a lost UAV, left out of every check (and its own decision is not checked).
    protocol : {"priority", "independent"}
        ``"independent"``: every agent checks the others' continuations only (the unsound
        negative control).
    impl : {"numpy", "numba"}
        ``"numba"``: the compiled kernel :func:`._protocol_kernel.priority_orbit` in calm air
        (``forecast`` None; the same decisions); the outbound fallback runs on numpy either way.

    Returns
    -------
    headings : ndarray, shape (B, M)
    unsafe : ndarray of bool, shape (B,)
        Some active agent found no candidate with a safe fallback (beyond
        :data:`~aoaswarm.planners.safety.SLACK_M`).
    direction : ndarray, shape (B, M)
        The orbit direction of each chosen fallback (calm air; +-1), to pass as
        ``committed`` next step.
    """
    if protocol not in PROTOCOLS:
        raise ValueError(f"`protocol` must be one of {', '.join(PROTOCOLS)}, got {protocol!r}")
    if impl == "numba" and forecast is None:
        return _compiled_orbit(
            headings, positions, own_headings, estimates, context, cov, info, committed, active,
            protocol,
        )  # fmt: skip
    if cov is None and info is not None:
        cov = S.covariance_from_info(info)
    c = context.constraints
    own = np.asarray(positions, dtype=np.float64)
    cur = np.asarray(own_headings, dtype=np.float64)
    est = np.asarray(estimates, dtype=np.float64)[..., :2]
    u = np.asarray(headings, dtype=np.float64)
    B, M = u.shape
    n = positive_int("n_headings", context.n_headings)
    grid = np.linspace(-c.u_max, c.u_max, n) if n > 1 else np.zeros(1)
    prop_off = np.clip(wrap_pi(u - cur), -c.u_max, c.u_max)
    cand = np.concatenate([wrap_pi(cur + prop_off)[..., None], wrap_pi(cur[..., None] + grid)], -1)
    off = np.concatenate([prop_off[..., None], np.broadcast_to(grid, (B, M, n))], -1)
    cs = S.with_slack(c)
    fa = S.fallbacks(
        own,
        cand,
        off,
        est,
        speed=context.speed,
        dt=context.dt,
        constraints=cs,
        cov=cov,
        forecast=forecast,
        grid_step=2.0 * c.u_max / (n - 1) if n > 1 else None,
    )
    if committed is None:
        committed = S.fallback_directions(own, cur[..., None], np.zeros(1), est, c.u_max)[..., 0]
    cont = continuation_index(fa, own, cur, est, committed, n, c.u_max)
    act = np.ones((B, M), dtype=bool) if active is None else np.asarray(active, dtype=bool)
    miss = np.abs(wrap_pi(cand - u[..., None]))
    chosen = cont.copy()
    bad = np.zeros((B, M), dtype=bool)
    known = select(fa, cont)  # what the others know of each agent before it decides
    for i in range(M):
        v, worst = fa.unary[:, i], fa.unary[:, i]
        pair = np.zeros_like(v)
        if M > 1:
            others = np.array([j for j in range(M) if j != i])
            pv = S.pair_table(fa, np.full(M - 1, i), known, others, cs)[..., 0]
            pv = np.where(act[:, others, None], pv, 0.0)  # lost UAVs are out of the checks
            pair = pv.sum(axis=1)
            v, worst = v + pair, np.maximum(worst, pv.max(axis=1))
        # least violation, pairs first (a collision is never traded for range margin)
        pbest = pair.min(axis=-1, keepdims=True)
        v = np.where(pair <= pbest + 1e-9, v, np.inf)
        best = v.min(axis=-1, keepdims=True)
        k = np.argmin(np.where(v <= best + 1e-9, miss[:, i], np.inf), axis=-1)
        chosen[:, i] = k
        bad[:, i] = act[:, i] & (np.take_along_axis(worst, k[:, None], -1)[:, 0] > S.SLACK_M)
        if protocol == "priority":  # agent i's decision message
            known = select(fa, np.where(np.arange(M) <= i, chosen, cont))
    pick = np.take_along_axis(cand, chosen[..., None], -1)[..., 0]
    if fa.turn is not None:
        direction = np.take_along_axis(fa.turn, chosen[..., None], -1)[..., 0]
    else:
        direction = np.asarray(committed, dtype=np.float64)
    return pick, bad.any(axis=-1), direction


_ZERO22 = np.zeros((1, 2, 2))


@lru_cache(maxsize=16)
def _kernel_constants(speed, dt, c, n_headings):
    """The candidate grid and the ``prm`` of :func:`._protocol_kernel.priority_orbit`."""
    n = positive_int("n_headings", n_headings)
    grid = np.linspace(-c.u_max, c.u_max, n) if n > 1 else np.zeros(1)
    cs = S.with_slack(c)
    rho = S.turn_radius(speed, dt, c.u_max)
    limits = [cs.r_low, cs.r_high, cs.c_low, cs.c_high]
    prm = np.array([c.u_max, speed * dt, rho, *limits, S.K_SIGMA, S.MARGIN_CAP_M, S.SLACK_M])
    grid.flags.writeable = prm.flags.writeable = False
    return grid, prm


_K = None  # the kernel module, imported (and numba loaded) on first use
_LAST: list = [None, None]  # [context, (grid, prm)]: the last context's constants
_FILL: dict = {}  # (B, M) -> (zero committed, all-active) placeholders, read only


def _constants(context):
    """:func:`_kernel_constants` of ``context``, kept for the last context (a single run's
    decision is ~10 us: hashing the constraints for the cache was 0.5 us of it)."""
    if _LAST[0] is not context:
        c = _kernel_constants(context.speed, context.dt, context.constraints,
                              context.n_headings)  # fmt: skip
        _LAST[0], _LAST[1] = context, c
    return _LAST[1]


def _fill(B, M):
    f = _FILL.get((B, M))
    if f is None:
        if len(_FILL) > 64:
            _FILL.clear()
        z, a = np.zeros((B, M)), np.ones((B, M), dtype=bool)
        z.flags.writeable = a.flags.writeable = False
        f = _FILL[B, M] = (z, a)
    return f


def _compiled_orbit(headings, positions, own_headings, estimates, context, cov, info,
                    committed, active, protocol, *, exhaustive=False, eps=1e-9):  # fmt: skip
    """:func:`._protocol_kernel.priority_orbit` (early exit) on the arguments of
    :func:`priority_filter`; ``exhaustive``: :func:`._protocol_kernel.priority_orbit_full`
    (every candidate checked: the early exit's reference); ``eps``: the ties' tolerance
    (the tests widen it to reach the early exit's fallback often)."""
    global _K
    if _K is None:
        from . import _protocol_kernel

        _K = _protocol_kernel
    u = np.ascontiguousarray(headings, dtype=np.float64)
    B, M = u.shape
    grid, prm = _constants(context)
    f64 = np.float64
    zero, ones = _fill(B, M)
    est = np.asarray(estimates, dtype=f64)
    if est.shape[-1] != 2:
        est = est[..., :2]
    kernel = _K.priority_orbit_full if exhaustive else _K.priority_orbit
    out_u, out_unsafe, out_dir = np.empty((B, M)), np.empty(B, dtype=bool), np.empty((B, M))
    kernel(
        u,
        np.ascontiguousarray(positions, dtype=f64),
        np.ascontiguousarray(own_headings, dtype=f64),
        np.ascontiguousarray(est),
        _ZERO22 if cov is None else np.ascontiguousarray(cov, dtype=f64),
        cov is not None,
        _ZERO22 if info is None else np.ascontiguousarray(info, dtype=f64),
        info is not None,
        zero if committed is None else np.ascontiguousarray(committed, dtype=f64),
        committed is not None,
        ones if active is None else np.ascontiguousarray(active, dtype=bool),
        grid,
        prm,
        protocol == "priority",
        out_u,
        out_unsafe,
        out_dir,
        eps,
    )
    return out_u, out_unsafe, out_dir
