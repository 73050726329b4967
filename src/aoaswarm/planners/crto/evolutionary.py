r"""Evolutionary CRTO solver: a genetic algorithm over candidate indices.

The paper solves the joint heading problem with "intelligent optimisation algorithms such as
heuristic or hyper-heuristic" search (its section IV). This is a plain generational GA,
vectorized over states and individuals:

- genome: one candidate index per UAV, :math:`s \in \{0..n-1\}^M`;
- fitness: lexicographic (violation, criterion), see :mod:`.base`;
- binary tournament selection on the rank, uniform crossover, per-gene mutation (half
  random resets, half steps of up to ``n // 8 + 1`` candidates), elitism;
- the initial population is uniform random plus one straight-ahead individual.

Same ``rng`` state in, same result out.
"""

from __future__ import annotations

import numpy as np

from .base import HeadingProblem, lex_argmin, lex_better, rank_key


def solve_evolutionary(
    problem: HeadingProblem,
    *,
    rng: np.random.Generator,
    population: int = 40,
    generations: int = 50,
    elite: int = 2,
    crossover: float = 0.9,
    mutation: float | None = None,
) -> tuple[np.ndarray, int]:
    """Best joint candidate found by the GA.

    Parameters
    ----------
    problem : HeadingProblem
    rng : numpy.random.Generator
    population, generations, elite : int
        Individuals per generation, generations, individuals copied unchanged.
    crossover : float
        Probability that a child is a uniform crossover of two parents (else a copy).
    mutation : float, optional
        Per-gene mutation probability (default ``1 / M``).

    Returns
    -------
    index : ndarray of int, shape (B, M)
    n_evaluations : int
        Joint candidates evaluated per state, ``population * (generations + 1)``.
    """
    B, M, n = problem.shape
    P = int(population)
    E = min(int(elite), P)
    pm = 1.0 / M if mutation is None else float(mutation)
    step_max = n // 8 + 1
    rows = np.arange(B)[:, None]

    pop = rng.integers(0, n, size=(B, P, M))
    pop[:, 0, :] = n // 2
    v, f = problem.evaluate(pop)
    j = lex_argmin(v, f)
    best_idx = pop[rows[:, 0], j]
    best_v, best_f = v[rows[:, 0], j], f[rows[:, 0], j]

    for _ in range(int(generations)):
        kv, kf = rank_key(v, f)
        order = np.lexsort((kf, kv), axis=-1)  # (B, P), best first
        rank = np.empty_like(order)
        np.put_along_axis(rank, order, np.arange(P)[None, :], axis=-1)
        # binary tournaments: two contestants per parent slot, lower rank wins
        a = rng.integers(0, P, size=(B, 2, P))
        b = rng.integers(0, P, size=(B, 2, P))
        win = np.where(
            np.take_along_axis(rank, a.reshape(B, -1), -1)
            < np.take_along_axis(rank, b.reshape(B, -1), -1),
            a.reshape(B, -1),
            b.reshape(B, -1),
        ).reshape(B, 2, P)
        mom, dad = pop[rows, win[:, 0]], pop[rows, win[:, 1]]
        cross = rng.random((B, P, 1)) < crossover
        mix = rng.random((B, P, M)) < 0.5
        child = np.where(cross & mix, dad, mom)
        # mutation: random reset or a small step, clipped to the candidate range
        mut = rng.random((B, P, M)) < pm
        reset = rng.random((B, P, M)) < 0.5
        step = rng.integers(1, step_max + 1, size=(B, P, M)) * rng.choice([-1, 1], (B, P, M))
        moved = np.where(reset, rng.integers(0, n, size=(B, P, M)), np.clip(child + step, 0, n - 1))
        child = np.where(mut, moved, child)
        # elitism: the best E of the old generation survive unchanged
        child[:, :E] = pop[rows, order[:, :E]]
        pop = child
        v, f = problem.evaluate(pop)
        j = lex_argmin(v, f)
        vj, fj = v[rows[:, 0], j], f[rows[:, 0], j]
        take = lex_better(vj, fj, best_v, best_f)
        best_v, best_f = np.where(take, vj, best_v), np.where(take, fj, best_f)
        best_idx = np.where(take[:, None], pop[rows[:, 0], j], best_idx)
    return best_idx, P * (int(generations) + 1)
