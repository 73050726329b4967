r"""Fast near-exact CRTO solver: coordinate descent on the additive sums, with restarts.

The criterion depends on the joint choice only through :math:`(C, X, Y)`, sums of per-UAV
terms (:mod:`.base`). Moving UAV ``i`` alone therefore costs ``n`` criterion evaluations:

.. math:: S(s_i = j) = S_0 + \sum_{k \ne i} t_{k s_k} + t_{ij}, \qquad
          V_i(j) = \rho_{ij} + \sum_{k \ne i} \pi_{ik}(j, s_k),

and only the violation terms that involve UAV ``i`` change (the others are a constant of the
move). A *sweep* gives every UAV in turn its lexicographically best candidate (violation
first, then criterion) given the others; sweeps repeat until none moves. Because one UAV's
turn shifts the sums only slightly, the criterion is nearly separable over UAVs and a few
sweeps suffice. To escape the remaining local optima, especially those the pairwise
collision / comms constraints create, the solver

1. starts from several deterministic points (straight ahead, two Jacobi best-response
   iterations from it, the two extreme turns, and spread quasi-random points), all
   processed as one batch, and
2. after the sweeps, tries joint moves of each pair of UAVs whose pairwise constraint
   blocks a single move of either at the current choice (all :math:`n^2` candidates of the
   pair), from the best few descents of each state, then sweeps again.

The result is the lexicographic best over the starts. Deterministic: no random numbers,
unless ``random_starts`` are requested with an ``rng``.

Two implementations of this algorithm: ``kernel="compiled"`` (the default; numba, one state
at a time, :mod:`._fast_kernel`) and ``kernel="numpy"`` (vectorized over states and starts,
the former solver, kept as the reference of the speed benchmark). They share the starts and
the move rules; they may end in different local optima only where two candidates tie to the
last bit in the numpy path's batched sums (tested to agree on seeded states).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from .base import HeadingProblem, criterion_of_sums, lex_argmin, lex_better, rank_key

_kern = None  # the compiled modules, imported on first use (numba's import: ~0.3-0.6 s)
_tables = None


def _compiled():
    global _kern, _tables
    if _kern is None:
        from . import _fast_kernel, _tables_kernel

        _kern, _tables = _fast_kernel, _tables_kernel
    return _kern, _tables


@lru_cache(maxsize=256)
def _spread_starts(count: int, n: int, M: int) -> np.ndarray:
    """``count`` deterministic, well-spread joint indices (additive recurrence per UAV);
    read-only (cached per ``(count, n, M)``)."""
    out = _spread(count, n, M)
    out.flags.writeable = False
    return out


def _spread(count: int, n: int, M: int) -> np.ndarray:
    if count <= 0:
        return np.zeros((0, M), dtype=np.int64)
    # irrational steps (square roots of primes) give a low-discrepancy pattern per UAV
    primes = np.array([2, 3, 5, 7, 11, 13, 17, 19, 23, 29, 31, 37, 41, 43, 47, 53])
    alpha = np.sqrt(primes[np.arange(M) % primes.size]) % 1.0
    r = np.arange(1, count + 1)[:, None]
    return np.floor(((r * alpha[None, :] + 0.5 * np.arange(M) / M) % 1.0) * n).astype(np.int64)


class _Descent:
    """Coordinate-descent state over ``N`` rows (state ``bidx[r]``, one start per row)."""

    def __init__(self, problem: HeadingProblem, bidx: np.ndarray, index: np.ndarray):
        self.p = problem
        self.bidx = bidx
        self.idx = index.copy()
        self.rows = np.arange(bidx.size)
        _, M, n = problem.shape
        self.M, self.n = M, n
        self.karr = np.arange(M)
        # per-row tables, the three sums stacked: T[r, q, i, s] for q in (C, X, Y)
        self.T = np.stack([problem.c, problem.x, problem.y], axis=1)[bidx]
        self.un = problem.unary[bidx]
        self.prior = problem.prior[bidx]
        self.unary_active = self.un.reshape(-1, M, n).max(axis=(0, 2)) > 0.0  # (M,)
        self.pair_uav = problem.pair_active[bidx].any(axis=(0, 2))  # (M,)
        self.evals = 0

    def _local(self, rows: np.ndarray):
        """Tables of the given rows: T (R, 3, M, n), unary (R, M, n), prior, idx, current."""
        T = self.T[rows]
        idx = self.idx[rows]
        cur = T[np.arange(rows.size)[:, None], :, self.karr[None, :], idx]  # (R, M, 3)
        return T, self.un[rows], self.prior[rows], idx, cur

    def _move(self, i, rows, T, un, prior, idx, cur):
        """Violation (or None if all zero) and criterion of UAV ``i``'s candidates: (R, n)."""
        tot = cur.sum(axis=1) + prior  # (R, 3)
        S = (tot - cur[:, i])[:, :, None] + T[:, :, i, :]  # (R, 3, n)
        f = criterion_of_sums(S[:, 0], S[:, 1], S[:, 2], self.p.criterion)
        self.evals += self.n * rows.size
        if self.pair_uav[i]:
            g = self.p.pair[self.bidx[rows][:, None], i, self.karr[None, :], :, idx]  # (R, M, n)
            return un[:, i, :] + g.sum(axis=1), f
        if self.unary_active[i]:
            return un[:, i, :], f
        return None, f

    def best_responses(self) -> np.ndarray:
        """Every UAV's best candidate given the others (a Jacobi step), shape (N, M)."""
        rows = self.rows
        T, un, prior, idx, cur = self._local(rows)
        out = np.empty_like(idx)
        for i in range(self.M):
            v, f = self._move(i, rows, T, un, prior, idx, cur)
            out[:, i] = np.argmin(f, axis=-1) if v is None else lex_argmin(v, f)
        return out

    def sweep(self, rows: np.ndarray) -> np.ndarray:
        """One Gauss-Seidel pass over the UAVs for ``rows``; which of them changed (bool)."""
        T, un, prior, idx, cur = self._local(rows)
        r = np.arange(rows.size)
        changed = np.zeros(rows.size, dtype=bool)
        for i in range(self.M):
            v, f = self._move(i, rows, T, un, prior, idx, cur)
            si = idx[:, i]
            if v is None:
                j = np.argmin(f, axis=-1)
                acc = f[r, j] < f[r, si]
            else:
                j = lex_argmin(v, f)
                acc = lex_better(v[r, j], f[r, j], v[r, si], f[r, si])
            if acc.any():
                changed |= acc
                idx[:, i] = np.where(acc, j, si)
                cur[:, i] = T[r, :, i, idx[:, i]]
        self.idx[rows] = idx
        return changed

    def pair_moves(self, allowed: np.ndarray) -> np.ndarray:
        """Joint moves of every pair with an active pairwise constraint, for the ``allowed``
        rows (bool, (N,)); which rows changed (N,)."""
        p = self.p
        M, n = self.M, self.n
        changed = np.zeros(self.rows.size, dtype=bool)
        for i in range(M - 1):
            for k in range(i + 1, M):
                rows = np.nonzero(allowed & p.pair_active[self.bidx, i, k])[0]
                if rows.size == 0:
                    continue
                # only where the pair constraint blocks a single move of i or k right now
                P = p.pair[self.bidx[rows], i, k]  # (R, n, n)
                si, sk = self.idx[rows, i], self.idx[rows, k]
                r0 = np.arange(rows.size)
                blocks = (P[r0, :, sk] > 0).any(axis=-1) | (P[r0, si, :] > 0).any(axis=-1)
                rows = rows[blocks]
                if rows.size == 0:
                    continue
                b = self.bidx[rows]
                idx = self.idx[rows]
                T = self.T[rows]  # (R, 3, M, n)
                cur = T[np.arange(rows.size)[:, None], :, self.karr[None, :], idx]  # (R, M, 3)
                other = cur.sum(axis=1) - cur[:, i] - cur[:, k] + self.prior[rows]
                S = other[:, :, None, None] + T[:, :, i, :, None] + T[:, :, k, None, :]
                f = criterion_of_sums(S[:, 0], S[:, 1], S[:, 2], p.criterion)
                f = f.reshape(rows.size, n * n)
                keep = (self.karr != i) & (self.karr != k)
                gi = p.pair[b[:, None], i, self.karr[None, keep], :, idx[:, keep]].sum(axis=1)
                gk = p.pair[b[:, None], k, self.karr[None, keep], :, idx[:, keep]].sum(axis=1)
                v = (
                    self.un[rows, i, :, None]
                    + self.un[rows, k, None, :]
                    + p.pair[b, i, k]
                    + gi[:, :, None]
                    + gk[:, None, :]
                ).reshape(rows.size, n * n)
                j = lex_argmin(v, f)
                r = np.arange(rows.size)
                cur_flat = idx[:, i] * n + idx[:, k]
                acc = lex_better(v[r, j], f[r, j], v[r, cur_flat], f[r, cur_flat])
                self.evals += n * n * rows.size
                if acc.any():
                    changed[rows[acc]] = True
                    self.idx[rows[acc], i] = j[acc] // n
                    self.idx[rows[acc], k] = j[acc] % n
        return changed


KERNELS = ("compiled", "numpy")


def solve_fast(
    problem: HeadingProblem,
    *,
    kernel: str = "compiled",
    spread_starts: int = 3,
    max_sweeps: int = 30,
    max_rounds: int = 4,
    random_starts: int = 0,
    pair_starts: int = 2,
    rescue_starts: int = 40,
    rng: np.random.Generator | None = None,
) -> tuple[np.ndarray, int]:
    """Coordinate descent with restarts and pair moves (see the module docstring).

    Parameters
    ----------
    problem : HeadingProblem
    spread_starts : int
        Deterministic quasi-random starts added to the five structured ones.
    max_sweeps : int
        Cap on sweeps per round.
    max_rounds : int
        Cap on (sweeps, pair moves) rounds.
    random_starts : int
        Extra uniformly random starts (needs ``rng``); used for reference solutions.
    pair_starts : int
        Pair moves are tried from this many of each state's best descents.
    rescue_starts : int
        Compiled kernel only: further spread starts, run only for states whose best
        descent still violates a constraint (a feasibility rescue; 0 = off).
    rng : numpy.random.Generator, optional
    kernel : {"compiled", "numpy"}
        The numba search (default) or the vectorized numpy one (the reference).

    Returns
    -------
    index : ndarray of int, shape (B, M)
    n_evaluations : int
        Criterion evaluations per state (all starts, sweeps and pair moves).
    """
    if kernel not in KERNELS:
        raise ValueError(f"`kernel` must be one of {KERNELS}, got {kernel!r}")
    B, M, n = problem.shape
    if random_starts > 0 and rng is None:
        raise ValueError("`rng` is required when `random_starts` > 0")
    if kernel == "compiled":
        return _solve_compiled(
            problem,
            spread_starts=spread_starts,
            max_sweeps=max_sweeps,
            max_rounds=max_rounds,
            random_starts=random_starts,
            pair_starts=pair_starts,
            rescue_starts=rescue_starts,
            rng=rng,
        )
    center = np.full((B, M), n // 2, dtype=np.int64)
    jd = _Descent(problem, np.arange(B), center)
    jac1 = jd.best_responses()
    jd.idx = jac1
    jac2 = jd.best_responses()
    fixed = [center, jac1, jac2, np.zeros_like(center), np.full_like(center, n - 1)]
    spread = _spread_starts(spread_starts, n, M)
    starts = np.concatenate(
        [np.stack(fixed, axis=1), np.broadcast_to(spread, (B, *spread.shape))], axis=1
    )
    if random_starts > 0:
        if rng is None:
            raise ValueError("`rng` is required when `random_starts` > 0")
        starts = np.concatenate([starts, rng.integers(0, n, size=(B, random_starts, M))], axis=1)
    R = starts.shape[1]
    bidx = np.repeat(np.arange(B), R)
    d = _Descent(problem, bidx, starts.reshape(B * R, M))
    live = d.rows
    for _ in range(max_rounds):
        # a row that no UAV changed in a whole sweep is a coordinate-wise fixed point
        for _ in range(max_sweeps):
            live = live[d.sweep(live)]
            if live.size == 0:
                break
        if not d.pair_uav.any():
            break
        # pair moves for the best `pair_starts` starts of each state only
        v, f = problem.evaluate(d.idx.reshape(B, R, M))
        kv, kf = rank_key(v, f)
        order = np.lexsort((kf, kv), axis=-1)[:, :pair_starts]
        allowed = np.zeros((B, R), dtype=bool)
        np.put_along_axis(allowed, order, True, axis=-1)
        live = np.nonzero(d.pair_moves(allowed.reshape(-1)))[0]
        if live.size == 0:
            break
    idx = d.idx.reshape(B, R, M)
    v, f = problem.evaluate(idx)
    j = lex_argmin(v, f)
    return idx[np.arange(B), j], (d.evals + jd.evals) // max(B, 1)


def _solve_compiled(
    problem,
    *,
    spread_starts,
    max_sweeps,
    max_rounds,
    random_starts,
    pair_starts,
    rescue_starts,
    rng,
):
    kern, _ = _compiled()
    B, M, n = problem.shape
    spread_starts = max(spread_starts, 0)
    # one set of spread starts for every state (the kernel broadcasts a leading 1)
    starts = _spread_starts(spread_starts, n, M)[None]
    # rescue starts: further spread points (after the first ones), only where infeasible
    rescue = _spread_starts(spread_starts + rescue_starts, n, M)[spread_starts:]
    if random_starts > 0:
        starts = np.concatenate(
            [
                np.broadcast_to(starts, (B, *starts.shape[1:])),
                rng.integers(0, n, (B, random_starts, M)),
            ],
            axis=1,
        )
    idx, evals = kern.solve(
        *_kernel_tables(problem),
        kern.CRITERIA[problem.criterion],
        np.ascontiguousarray(starts, dtype=np.int64),
        int(max_sweeps),
        int(max_rounds),
        int(pair_starts),
        np.ascontiguousarray(rescue, dtype=np.int64),
    )
    return idx, int(evals) // max(B, 1)


def build_problem(positions, headings, estimate, **kwargs) -> HeadingProblem:
    """:func:`.base.build_problem`, the tables compiled (:mod:`._tables_kernel`; calm air
    and wind, same tables, tested)."""
    return _compiled()[1].build_problem(positions, headings, estimate, **kwargs)


def evaluate(problem: HeadingProblem, index: np.ndarray):
    """``(violation, value, max_term)`` of joint choices ``index (B, M)``, compiled.

    The values of :meth:`.base.HeadingProblem.evaluate` and
    :meth:`~.base.HeadingProblem.max_term` (sums in another order: equal to rounding).
    """
    kern, _ = _compiled()
    return kern.evaluate(
        *_kernel_tables(problem),
        np.ascontiguousarray(index, dtype=np.int64),
        kern.CRITERIA[problem.criterion],
    )


def _kernel_tables(problem: HeadingProblem):
    return tuple(
        np.ascontiguousarray(t)
        for t in (
            problem.c,
            problem.x,
            problem.y,
            problem.prior,
            problem.unary,
            problem.pair,
            problem.pair_active,
        )
    )
