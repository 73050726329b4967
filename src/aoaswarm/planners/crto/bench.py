r"""Benchmark of the CRTO solvers: decision time and optimality gap against the swarm size M.

For each M, seeded paper-like swarm states (UAVs 5-15 km from the estimate, a few hundred
metres to a few kilometres apart, random headings) are solved one state at a time, as a
central node would, by each solver. Reported per (M, solver):

- ``decision_time_s``: median over the states of the wall time of one single-swarm
  decision (each the fastest of ``repeats`` tries, which discounts other load on a shared
  machine); ``decision_cpu_s`` the same in CPU time of the calling thread (what one
  uncontended core would take);
- ``gap``: mean relative criterion excess :math:`f/f^\star - 1` over the reference
  :math:`f^\star`, the exhaustive optimum where :math:`n^M` is within ``max_joint``, else the
  exact branch and bound of :mod:`.bnb` (``reference`` says which); ``inf`` where the
  solver's violation exceeds the reference's (violations within a relative 1e-9 tie);
  ``gap_max`` is the worst state; ``worse_violation`` counts the states where the solver
  violates more than the reference (the cause of an infinite gap). The exhaustive solver's
  own gap is 0. ``aoaswarm bench crto --json`` writes an infinite gap as the string
  ``"inf"`` (JSON has no infinity; the CLI's other non-finite numbers become ``null``).

Solver ``"fast"`` is the planner's default (compiled tables and search); ``"fast_numpy"`` the
same algorithm on the numpy path (``options={"kernel": "numpy"}``, the solver before the
compiled one), timed in the same run: its rows carry ``speedup`` = its CPU time / the
compiled one's (median over the states). Every row is measured both on the paper's one-step
constraints (``safety`` false) and on the planner's default safe problem (``safety`` true:
the calm-air fallback tables of :mod:`aoaswarm.planners.safety`, no estimate margin).

Usage::

    from aoaswarm.planners.crto.bench import bench_crto
    bench_crto(uavs=range(2, 9))  # {"crto": [{"uavs": 2, "solver": "fast", ...}, ...]}

``aoaswarm bench crto --json`` runs :func:`crto_benchmark` (registered in
:mod:`aoaswarm.experiments.bench`), which returns the list of rows.
"""

from __future__ import annotations

import time

import numpy as np

from ...core._validate import positive_int
from ...core.noise import RangeDependentNoise
from ...dynamics.constraints import Constraints
from ...errors import InputError
from ..base import PlanningContext
from .base import SOLVERS
from .exhaustive import joint_size
from .planner import optimize_headings

#: solvers of the benchmark: the planner's, plus the fast solver's numpy path
BENCH_SOLVERS = (*SOLVERS, "fast_numpy")

#: largest joint space the benchmark enumerates (31 headings: M <= 5, about 1 s per state)
BENCH_MAX_JOINT = 30_000_000

#: the paper's average decision times on an Intel i7-6500U (its Fig. 13d; endpoints only)
PAPER_TIMES_S = {"crto": {2: 1.28, 8: 29.12}, "dcag": {2: 2.64e-3, 8: 1.65e-2}}


def bench_context(n_headings: int = 31) -> PlanningContext:
    """The paper's motion, constraints and noise (DESIGN sections 3 and 6)."""
    return PlanningContext(
        speed=100.0,
        dt=1.0,
        constraints=Constraints(),
        noise=RangeDependentNoise(),
        samples=50,
        n_headings=n_headings,
    )


def bench_states(rng: np.random.Generator, n_states: int, n_uavs: int):
    """Paper-like swarm states ``(positions (S, M, 2), headings (S, M), estimate (S, 2))``."""
    est = rng.normal(0.0, 300.0, (n_states, 2))
    r = rng.uniform(5000.0, 15000.0, n_states)
    th = rng.uniform(-np.pi, np.pi, n_states)
    centre = est + np.stack([r * np.cos(th), r * np.sin(th)], axis=-1)
    spread = rng.uniform(300.0, 3000.0, (n_states, 1, 1))
    pos = centre[:, None, :] + spread * rng.normal(size=(n_states, n_uavs, 2))
    head = rng.uniform(-np.pi, np.pi, (n_states, n_uavs))
    return pos, head, est


def _time_one(fn, repeats: int) -> tuple[float, float, object]:
    """Fastest wall and CPU (this thread) time of ``repeats`` calls, and the last result."""
    wall, cpu, out = np.inf, np.inf, None
    for _ in range(repeats):
        w0, c0 = time.perf_counter(), time.thread_time()
        out = fn()
        wall = min(wall, time.perf_counter() - w0)
        cpu = min(cpu, time.thread_time() - c0)
    return float(wall), float(cpu), out


def _relative_gap(sol, ref) -> np.ndarray:
    """Criterion excess over the reference; ``inf`` where the solution violates more
    (violations within a relative 1e-9 tie: the same sum in another order)."""
    worse_v = sol.violation > ref.violation * (1 + 1e-9)
    return np.where(worse_v, np.inf, sol.value / ref.value - 1.0)


def _solve(args, solver, *, rng, max_joint, safety):
    if solver == "fast_numpy":
        return optimize_headings(
            *args, solver="fast", options={"kernel": "numpy"}, max_joint=max_joint, safety=safety
        )
    return optimize_headings(*args, solver=solver, rng=rng, max_joint=max_joint, safety=safety)


def bench_crto(
    *,
    uavs=range(2, 9),
    solvers=SOLVERS,
    safety=(False,),
    n_headings: int = 31,
    states: int = 10,
    exhaustive_states: int = 3,
    repeats: int = 3,
    max_joint: int = BENCH_MAX_JOINT,
    seed: int = 0,
    progress=None,
) -> dict:
    """Decision time and gap of each solver for each swarm size.

    Parameters
    ----------
    uavs : iterable of int
        Swarm sizes M.
    solvers : iterable of str
        Any of ``"exhaustive"``, ``"evolutionary"``, ``"fast"``, ``"fast_numpy"``; exhaustive
        runs only where :math:`n^M \\le` ``max_joint``.
    safety : iterable of bool
        Problems measured: one-step constraints (False), safe fallbacks (True). ``aoaswarm
        bench crto`` measures both, with ``solvers`` = :data:`BENCH_SOLVERS`.
    n_headings : int
        Candidates per UAV.
    states, exhaustive_states : int
        States per M (fewer for the exhaustive solver, which also sets the reference).
    repeats : int
        Timed repetitions of each single-state decision (the fastest is kept).
    max_joint : int
        Largest :math:`n^M` enumerated.
    seed : int
        Seed of the states and of the evolutionary solver.
    progress : callable, optional
        Called with a one-line message after each (M, solver).

    Returns
    -------
    dict
        ``{"crto": [{"uavs", "solver", "safety", "decision_time_s", "decision_cpu_s", "gap",
        "gap_max", "worse_violation", "reference", "states", "n_headings"[, "speedup"]},
        ...]}``.
    """
    sizes = parse_uavs(uavs)
    solvers = list(solvers)
    for s in solvers:
        if s not in BENCH_SOLVERS:
            raise InputError(f"`solvers` entries must be among {BENCH_SOLVERS}, got {s!r}")
    safeties = [bool(x) for x in np.atleast_1d(safety)]
    n = positive_int("n_headings", n_headings)
    S = positive_int("states", states)
    ctx = bench_context(n)
    rows = []
    for M in sizes:
        for safe in safeties:
            new = _bench_size(
                M, safe, solvers, n, S, exhaustive_states, repeats, max_joint, seed, ctx
            )
            rows.extend(new)
            for r in new if progress is not None else ():
                progress(
                    f"crto M={M} {r['solver']} safety={safe}: {r['decision_cpu_s']:.3g} s CPU, "
                    f"gap {r['gap']:.2e} (vs {r['reference']}, {r['states']} states)"
                )
    return {"crto": rows}


def _bench_size(M, safe, solvers, n, S, exhaustive_states, repeats, max_joint, seed, ctx):
    """The rows of one swarm size and problem (see :func:`bench_crto`)."""
    rng = np.random.default_rng([seed, M])
    exact = joint_size(n, M) <= max_joint
    n_states = min(S, positive_int("exhaustive_states", exhaustive_states)) if exact else S
    pos, head, est = bench_states(rng, n_states, M)
    cpu: dict[str, list[float]] = {s: [] for s in solvers}
    wall: dict[str, list[float]] = {s: [] for s in solvers}
    sols: dict[str, list] = {s: [] for s in solvers}
    refs = []
    for b in range(n_states):
        args = (pos[b : b + 1], head[b : b + 1], est[b : b + 1], ctx)
        for s in solvers:
            if s == "exhaustive" and not exact:
                continue
            reps = 1 if s == "exhaustive" else repeats
            ga_rng = np.random.default_rng([seed, M, b])
            t, c, sol = _time_one(
                lambda s=s, g=ga_rng, a=args: _solve(a, s, rng=g, max_joint=max_joint, safety=safe),
                reps,
            )
            wall[s].append(t)
            cpu[s].append(c)
            sols[s].append(sol)
        if exact:
            refs.append(
                sols["exhaustive"][-1]
                if "exhaustive" in solvers
                else optimize_headings(*args, solver="exhaustive", max_joint=max_joint, safety=safe)
            )
        else:
            from .bnb import reference_solution

            refs.append(reference_solution(*args, safety=safe))
    rows = []
    for s in solvers:
        if not wall[s]:
            continue
        gaps = np.array([_relative_gap(x, r)[0] for x, r in zip(sols[s], refs, strict=True)])
        rows.append(
            {
                "uavs": M,
                "solver": s,
                "safety": safe,
                "decision_time_s": float(np.median(wall[s])),
                "decision_cpu_s": float(np.median(cpu[s])),
                "gap": float(np.mean(gaps)),
                "gap_max": float(np.max(gaps)),
                "worse_violation": int(np.sum(np.isinf(gaps))),
                "reference": "exhaustive" if exact else "branch_and_bound",
                "states": len(wall[s]),
                "n_headings": n,
            }
        )
    by = {r["solver"]: r for r in rows}
    if "fast" in by and "fast_numpy" in by:  # the same states in the same run
        by["fast_numpy"]["speedup"] = float(
            np.median(np.array(cpu["fast_numpy"]) / np.array(cpu["fast"]))
        )
    return rows


def parse_uavs(value) -> list[int]:
    """Swarm sizes from ``"2..8"``, ``"2-8"``, ``"2,3,5"``, an int or an iterable of ints."""
    bad = f"`uavs` must look like 2..8 or 2,3,5, got {value!r}"
    if isinstance(value, str):
        text = value.strip()
        for sep in ("..", "-"):
            if sep in text:
                lo, _, hi = text.partition(sep)
                try:
                    a, b = int(lo), int(hi)
                except ValueError:
                    raise InputError(bad) from None
                if b < a:
                    raise InputError(f"`uavs` range is empty: {value!r}")
                return [positive_int("uavs", m) for m in range(a, b + 1)]
        try:
            return [positive_int("uavs", int(t)) for t in text.split(",")]
        except ValueError:
            raise InputError(bad) from None
    if isinstance(value, int | np.integer):
        return [positive_int("uavs", value)]
    return [positive_int("uavs", m) for m in value]


def crto_benchmark(*, uavs="2..8", quick: bool = False, **kwargs) -> list[dict]:
    """Registry entry (``aoaswarm bench crto``): the rows of :func:`bench_crto`, every solver
    of :data:`BENCH_SOLVERS`, safety off and on.

    ``quick``: M = 2..4, 11 headings, two states, one repetition (a smoke test). An
    infinite ``gap`` / ``gap_max`` is the string ``"inf"`` (:func:`json_rows`).
    """
    if quick:
        opts = {"n_headings": 11, "states": 2, "exhaustive_states": 2, "repeats": 1}
        kwargs = {**opts, **kwargs}
        uavs = "2..4" if uavs == "2..8" else uavs
    kwargs = {"solvers": BENCH_SOLVERS, "safety": (False, True), **kwargs}
    return json_rows(bench_crto(uavs=parse_uavs(uavs), **kwargs)["crto"])


def json_rows(rows: list[dict]) -> list[dict]:
    """The rows with an infinite ``gap`` / ``gap_max`` written as the string ``"inf"``."""
    out = []
    for r in rows:
        r = dict(r)
        for key in ("gap", "gap_max"):
            if np.isinf(r[key]):
                r[key] = "inf"
        out.append(r)
    return out
