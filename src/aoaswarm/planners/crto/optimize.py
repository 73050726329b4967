r"""CRTO's optimization: :func:`optimize_headings` (paper section IV, DESIGN section 6).

At step ``k`` the central node chooses every UAV's next heading from its candidate set
:math:`u_i(k) + \mathrm{linspace}(-u_{max}, u_{max}, n)` (turn limit, eq. 39) to minimise

.. math::
    f\big(J(k+1)\big) \;\text{(instantaneous, eq. 37)} \quad\text{or}\quad
    f\big(J_{acc}(k) + J(k+1)\big) \;\text{(accumulated)},

where :math:`J(k+1)` is the Fisher information of the next positions
:math:`p_i(k+1) = p_i(k) + v_0 T [\cos u_i, \sin u_i]` (eq. 38) around the current estimate
:math:`\hat x_t(k)` and ``f`` the trace (A), determinant (D) or largest eigenvalue (E) of the
CRLB, subject to the range, anti-collision and comms constraints (eqs. 40-43) as feasibility;
when no joint candidate is feasible the least total violation wins (ties by the criterion).

The planner around it (the delay, the committed fallbacks, a lost UAV): :mod:`.planner`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from ...core import fisher
from ...core._validate import as_float_array, positive_int, positive_scalar
from ...errors import InputError
from .. import safety as _safety
from ..base import PlanningContext
from .base import OBJECTIVES, SOLVERS, HeadingSolution, build_problem, lex_better
from .evolutionary import solve_evolutionary
from .exhaustive import MAX_JOINT, check_joint, solve_exhaustive
from .fast import KERNELS, solve_fast
from .fast import build_problem as build_problem_compiled
from .fast import evaluate as evaluate_compiled

#: float64 elements of the pair-violation tables held at once (about 64 MiB)
_TABLE_ELEMENTS = 1 << 23

_SOLVER_OPTIONS = {
    "exhaustive": (),
    "evolutionary": ("population", "generations", "elite", "crossover", "mutation"),
    "fast": (
        "spread_starts",
        "max_sweeps",
        "max_rounds",
        "random_starts",
        "pair_starts",
        "rescue_starts",
        "kernel",
    ),
}
_FLOAT_OPTIONS = ("crossover", "mutation")


def _choice(name: str, value, allowed) -> str:
    if not isinstance(value, str) or value not in allowed:
        raise InputError(f"`{name}` must be one of {tuple(allowed)}, got {value!r}")
    return value


def _int(name: str, value) -> int:
    """Positive integer, also from its string form (command-line options)."""
    if isinstance(value, str):
        try:
            value = int(value.strip())
        except ValueError:
            raise InputError(f"`{name}` must be a positive integer, got {value!r}") from None
    return positive_int(name, value)


def _solver_options(solver: str, options: Mapping | None) -> dict:
    out = {}
    for key, val in dict(options or {}).items():
        if key not in _SOLVER_OPTIONS[solver]:
            raise InputError(
                f"unknown option {key!r} for solver {solver!r}; allowed: "
                f"{_SOLVER_OPTIONS[solver] or 'none'}"
            )
        if key == "kernel":
            out[key] = _choice(key, val, KERNELS)
        elif key in _FLOAT_OPTIONS:
            out[key] = positive_scalar(key, val, allow_zero=True)
        elif key in ("random_starts", "rescue_starts"):
            out[key] = 0 if str(val).strip() == "0" else _int(key, val)
        else:
            out[key] = _int(key, val)
    return out


def _flat(a, batch, tail):
    """``a`` broadcast to ``(*batch, *tail)`` and flattened to ``(prod(batch), *tail)``."""
    shape = (*batch, *tail)
    if a.shape != shape:
        a = np.broadcast_to(a, shape)
    return a.reshape(-1, *tail)


def optimize_headings(
    positions,
    headings,
    estimate,
    context: PlanningContext,
    *,
    objective: str = "instantaneous",
    prior_info=None,
    criterion: str = "trace",
    solver: str = "fast",
    n_headings: int | None = None,
    rng: np.random.Generator | None = None,
    max_joint: int = MAX_JOINT,
    variance_term: bool = True,
    options: Mapping | None = None,
    safety: bool = False,
    cov=None,
    forecast=None,
    continuation=None,
) -> HeadingSolution:
    r"""Best next headings of every UAV (see the module docstring for the problem).

    Parameters
    ----------
    positions : array_like, shape (B, M, 2)
        Current UAV positions [m] (any leading batch shape ``(...)`` works in place of ``B``).
    headings : array_like, shape (B, M)
        Current headings :math:`u_i(k)` [rad].
    estimate : array_like, shape (B, 2)
        Current emitter estimate :math:`\hat x_t(k)` [m].
    context : PlanningContext
        Speed, time step, constraints, noise model, samples per step, default ``n_headings``.
    objective : {"instantaneous", "accumulated"}
        :math:`f(J(k+1))` (the paper) or :math:`f(J_{prior} + J(k+1))`.
    prior_info : array_like, shape (B, 2, 2), optional
        Accumulated information :math:`J_{acc}(k)`; required for ``"accumulated"``, ignored
        for ``"instantaneous"``.
    criterion : {"trace", "det", "max_eig"}
        A-, D- or E-optimality of the CRLB.
    solver : {"exhaustive", "evolutionary", "fast"}
        Exact enumeration of all :math:`n^M` joint candidates, the genetic algorithm, or
        coordinate descent with restarts (near-exact, scales to large ``M``).
    n_headings : int, optional
        Candidates per UAV (default ``context.n_headings``).
    rng : numpy.random.Generator, optional
        Required by ``"evolutionary"`` (and by ``"fast"`` with ``random_starts``).
    max_joint : int
        Largest :math:`n^M` the exhaustive solver accepts; beyond it raises ``ValueError``.
    variance_term : bool
        Include the range-dependent variance information (the paper's model).
    options : mapping, optional
        Solver settings: evolutionary ``population``, ``generations``, ``elite``,
        ``crossover``, ``mutation``; fast ``spread_starts``, ``max_sweeps``, ``max_rounds``,
        ``random_starts``, ``pair_starts``, ``rescue_starts``, ``kernel`` (``"compiled"``:
        numba tables and search, the default; ``"numpy"``: the vectorized numpy path, the
        reference).
    safety : bool
        Hold the constraints on each candidate's fallback (:mod:`aoaswarm.planners.safety`):
        the joint choice must leave every UAV and every pair a safe fallback; the least
        (fallback) violation wins only when no joint choice does.
    cov : array_like, shape (B, 2, 2), optional
        Estimate covariance for the safety margin (None: no estimate margin).
    forecast : WindForecast, optional
        Predicted wind (None: calm air, the orbit fallback).
    continuation : array_like of int, shape (B, M), optional
        Candidate indices of the fallbacks committed to at the previous decision, one step
        on (:meth:`CRTOPlanner.continuation`). Every solver's choice is compared with it and
        it is taken where it is lexicographically better (violation, then criterion): the
        committed fallback was safe, so this keeps a safe choice whatever the solver finds
        (recursive feasibility does not depend on the search; module docstring of
        :mod:`aoaswarm.planners.safety`).

    With ``safety``, ``violation`` is that of the fallbacks against the limits tightened by
    :data:`~aoaswarm.planners.safety.SLACK_M` and ``feasible`` says that no UAV's or pair's
    fallback breaks the limits themselves.

    Returns
    -------
    HeadingSolution
        ``headings`` (B, M), ``index`` (B, M), ``value`` (B,), ``violation`` (B,) [m],
        ``feasible`` (B,).
    """
    if not isinstance(context, PlanningContext):
        raise InputError(f"`context` must be a PlanningContext, got {type(context).__name__}")
    objective = _choice("objective", objective, OBJECTIVES)
    criterion = _choice("criterion", criterion, fisher.CRITERIA)
    solver = _choice("solver", solver, SOLVERS)
    n = positive_int("n_headings", context.n_headings if n_headings is None else n_headings)
    max_joint = positive_int("max_joint", max_joint)
    opts = _solver_options(solver, options)
    if rng is not None and not isinstance(rng, np.random.Generator):
        raise InputError(f"`rng` must be a numpy.random.Generator, got {type(rng).__name__}")
    if rng is None and (solver == "evolutionary" or opts.get("random_starts", 0) > 0):
        raise InputError(f"solver={solver!r} needs `rng` (a numpy.random.Generator)")

    p = as_float_array("positions", positions, last_dims=(-1, 2))
    u = as_float_array("headings", headings, last_dims=(-1,))
    e = as_float_array("estimate", estimate, last_dims=(2,))
    M = p.shape[-2]
    if M < 1:
        raise InputError(f"`positions` must hold at least one UAV, got shape {p.shape}")
    if u.shape[-1] != M:
        raise InputError(
            f"`headings` must have shape (..., {M}) to match `positions`, got {u.shape}"
        )
    shapes = [p.shape[:-2], u.shape[:-1], e.shape[:-1]]
    J0 = None
    if objective == "accumulated":
        if prior_info is None:
            raise InputError("objective='accumulated' needs `prior_info` (shape (B, 2, 2))")
        J0 = as_float_array("prior_info", prior_info, last_dims=(2, 2))
        shapes.append(J0.shape[:-2])
    try:
        batch = np.broadcast_shapes(*shapes)
    except ValueError as exc:
        raise InputError(
            "batch shapes of `positions`, `headings`, `estimate`"
            + (", `prior_info`" if J0 is not None else "")
            + f" do not broadcast: {shapes}"
        ) from exc
    if solver == "exhaustive":
        check_joint(n, M, max_joint)

    B = math.prod(batch)
    p, u, e = _flat(p, batch, (M, 2)), _flat(u, batch, (M,)), _flat(e, batch, (2,))
    if J0 is not None:
        J0 = _flat(J0, batch, (2, 2))

    per_state = M * M * n * n + 8 * M * n
    if safety and forecast is not None:  # the outbound rollout of every candidate pair
        per_state += 8 * M * M * n * n * (_safety.outbound_steps(context.constraints.u_max) + 2)
    if cov is not None:
        cov = np.broadcast_to(np.asarray(cov, dtype=np.float64), (*batch, 2, 2)).reshape(B, 2, 2)
    if continuation is not None:
        continuation = np.asarray(continuation, dtype=np.int64)
        if continuation.shape != (B, M) or continuation.min() < 0 or continuation.max() >= n:
            raise InputError(
                f"`continuation` must be indices in [0, {n}) of shape {(B, M)}, "
                f"got shape {continuation.shape}"
            )
    step = max(1, _TABLE_ELEMENTS // per_state)
    idx = np.zeros((B, M), dtype=np.int64)
    heads = np.zeros((B, M))
    value = np.zeros(B)
    viol = np.zeros(B)
    unsafe = np.zeros(B, dtype=bool)
    n_eval = 0
    compiled = solver == "fast" and opts.get("kernel", "compiled") == "compiled"
    for lo in range(0, B, step):
        sl = slice(lo, min(lo + step, B))
        table_args = dict(
            speed=context.speed,
            dt=context.dt,
            constraints=context.constraints,
            noise=context.noise,
            samples=context.samples,
            n_headings=n,
            criterion=criterion,
            prior_info=None if J0 is None else J0[sl],
            variance_term=bool(variance_term),
            safety=bool(safety),
            cov=None if cov is None else cov[sl],
        )
        if compiled:  # the same tables, built by numba (fast.py)
            wind = None if forecast is None else forecast.rows(sl)
            prob = build_problem_compiled(p[sl], u[sl], e[sl], **table_args, forecast=wind)
        else:
            prob = build_problem(
                p[sl],
                u[sl],
                e[sl],
                **table_args,
                forecast=None if forecast is None else forecast.rows(sl),
            )
        if solver == "exhaustive":
            ix, n_eval = solve_exhaustive(prob, max_joint=max_joint)
        elif solver == "evolutionary":
            ix, n_eval = solve_evolutionary(prob, rng=rng, **opts)
        else:
            ix, n_eval = solve_fast(prob, rng=rng, **opts)
        if compiled:
            v, f, worst = evaluate_compiled(prob, ix)
        else:
            v, f = prob.evaluate(ix)
        if continuation is not None:  # the committed fallbacks, one step on
            if compiled:
                vc, fc, wc = evaluate_compiled(prob, continuation[sl])
            else:
                vc, fc = prob.evaluate(continuation[sl])
            take = lex_better(vc, fc, v, f)
            ix = np.where(take[:, None], continuation[sl], ix)
            v, f = np.where(take, vc, v), np.where(take, fc, f)
            if compiled:
                worst = np.where(take, wc, worst)
        if safety and not compiled:
            worst = prob.max_term(ix)
        idx[sl], viol[sl], value[sl] = ix, v, f
        if safety:  # safe = every fallback keeps the limits, within the planning slack
            unsafe[sl] = worst > _safety.SLACK_M
        rows = np.arange(ix.shape[0])[:, None]
        heads[sl] = prob.candidates[rows, np.arange(M), ix]
    return HeadingSolution(
        headings=heads.reshape(*batch, M),
        index=idx.reshape(*batch, M),
        value=value.reshape(batch),
        violation=viol.reshape(batch),
        feasible=(~unsafe if safety else viol == 0.0).reshape(batch),
        solver=solver,
        n_evaluations=int(n_eval),
    )
