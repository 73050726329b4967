"""Per-run random streams: run ``b`` of a simulation with root seed ``seed`` draws from
``SeedSequence(seed).spawn(runs)[b]`` (built directly as ``spawn_key=(b,)``), whatever batch
or chunk it runs in; a stochastic planner gets the run's second stream ``spawn_key=(b, 0)``.
"""

from __future__ import annotations

import numpy as np

#: cap on the doubles of one block of pre-drawn normals (B x steps x draws), ~16 MB
BLOCK_DOUBLES = 2_000_000


def run_seed(seed: int, run: int) -> np.random.SeedSequence:
    """The stream of run ``run``: ``SeedSequence(seed).spawn(runs)[run]``."""
    return np.random.SeedSequence(int(seed), spawn_key=(int(run),))


class RunStreams:
    """Per-run generators handing out one vector of standard normals per run and time."""

    def __init__(self, seed: int, runs: np.ndarray, n_draw: int, n_times: int):
        self.gens = [np.random.Generator(np.random.PCG64(run_seed(seed, b))) for b in runs]
        self.n = n_draw
        self.block = max(1, min(n_times, BLOCK_DOUBLES // max(1, len(runs) * n_draw)))
        self._buf = np.empty((len(runs), 0, n_draw))
        self._i = 0

    def next(self) -> np.ndarray:
        if self._i >= self._buf.shape[1]:
            self._buf = np.empty((len(self.gens), self.block, self.n))
            for b, g in enumerate(self.gens):
                g.standard_normal(out=self._buf[b])
            self._i = 0
        self._i += 1
        return self._buf[:, self._i - 1]


def planner_rngs(seed: int, runs: np.ndarray) -> list[np.random.Generator]:
    return [
        np.random.Generator(
            np.random.PCG64(np.random.SeedSequence(int(seed), spawn_key=(int(b), 0)))
        )
        for b in runs
    ]
