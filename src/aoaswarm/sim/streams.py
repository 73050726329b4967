"""Per-run random streams: run ``b`` of a simulation with root seed ``seed`` draws from
``SeedSequence(seed).spawn(runs)[b]`` (built directly as ``spawn_key=(b,)``), whatever batch
or chunk it runs in; a stochastic planner gets the run's second stream ``spawn_key=(b, 0)``.
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError

#: cap on the doubles of one block of pre-drawn normals (B x steps x draws), ~16 MB
BLOCK_DOUBLES = 2_000_000
#: ways of drawing the normals (the same numbers): numba kernel or numpy's generators
STREAM_IMPLS = ("compiled", "numpy")


def run_seed(seed: int, run: int) -> np.random.SeedSequence:
    """The stream of run ``run``: ``SeedSequence(seed).spawn(runs)[run]``."""
    return np.random.SeedSequence(int(seed), spawn_key=(int(run),))


class RunStreams:
    """Per-run generators handing out one vector of standard normals per run and time.

    Run ``b``'s normals are those of ``Generator(PCG64(run_seed(seed, b))).standard_normal``,
    drawn a block of times at once into one reused buffer (a returned vector is valid until
    the next block is drawn). ``impl="numpy"`` draws them with the numpy generators (the
    reference); ``"compiled"`` (default) with :func:`aoaswarm.sim._normals.fill_normals`,
    bit for bit the same numbers at ~2x the speed.
    """

    def __init__(self, seed: int, runs: np.ndarray, n_draw: int, n_times: int, *, impl="compiled"):
        if impl not in STREAM_IMPLS:
            raise InputError(f"`impl` must be one of {STREAM_IMPLS}, got {impl!r}")
        bits = [np.random.PCG64(run_seed(seed, b)) for b in runs]
        if impl == "compiled":
            try:  # the kernel reads numba's copy of numpy's ziggurat tables (private module)
                from ._normals import pcg_states
            except ImportError:  # pragma: no cover - a numba without them: the reference
                impl = "numpy"
        self.impl = impl
        if impl == "numpy":
            self.gens = [np.random.Generator(bg) for bg in bits]
        else:
            self._state = pcg_states(bits)
        self.n = n_draw
        self.block = max(1, min(n_times, BLOCK_DOUBLES // max(1, len(runs) * n_draw)))
        self._buf = np.empty((len(runs), self.block, n_draw))
        self._i = self.block

    def next(self) -> np.ndarray:
        """The next time's normals ``(B, n_draw)`` (a view into the block buffer)."""
        if self._i >= self.block:
            self._fill()
            self._i = 0
        self._i += 1
        return self._buf[:, self._i - 1]

    def _fill(self):
        if self.impl == "numpy":
            for b, g in enumerate(self.gens):
                g.standard_normal(out=self._buf[b])
            return
        from ._normals import fill_normals

        fill_normals(self._state, self._buf.reshape(self._buf.shape[0], -1))


def planner_rngs(seed: int, runs: np.ndarray) -> list[np.random.Generator]:
    return [
        np.random.Generator(
            np.random.PCG64(np.random.SeedSequence(int(seed), spawn_key=(int(b), 0)))
        )
        for b in runs
    ]
