"""Importable toy chunk functions for the scale-out tests (workers import them by name)."""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np

from aoaswarm.parallel import child_seed


def seeded_chunk(arg):
    """``arg = (seed, range)``: per-item normal draws from SeedSequence(seed).spawn(n)[b]."""
    seed, runs = arg
    draws = np.stack([np.random.default_rng(child_seed(seed, b)).normal(size=4) for b in runs])
    return {"runs": np.asarray(list(runs), dtype=np.int64), "x": draws}


def dying_chunk(arg):
    """Like :func:`seeded_chunk`, but the process dies on the first attempt of chunk ``die``.

    ``arg = (seed, range, marker_dir, die)``; the first attempt of chunk ``die`` leaves a marker
    file and kills its worker process with ``os._exit(1)`` (no cleanup, like a segfault).
    """
    seed, runs, marker_dir, die = arg
    if runs.start == die:
        marker = Path(marker_dir) / f"died-{die}"
        if not marker.exists():
            marker.write_text(str(os.getpid()))
            os._exit(1)
    return seeded_chunk((seed, runs))


def logged_chunk(arg):
    """``arg = (seed, range, control_dir)``: :func:`seeded_chunk` that logs each call, and
    raises (an interruption) at the chunk starting at ``K`` if ``control_dir/stop-at`` holds
    ``"K"`` or ``"K N"``; with ``N``, only after ``N`` other calls are logged (at most 30 s).
    """
    seed, runs, control_dir = arg
    control = Path(control_dir)
    log = control / "calls.log"
    stop = control / "stop-at"
    if stop.exists():
        start, *wait_for = (int(x) for x in stop.read_text().split())
        if runs.start == start:
            deadline = time.monotonic() + 30.0
            while wait_for and _n_calls(log) < wait_for[0] and time.monotonic() < deadline:
                time.sleep(0.01)
            raise RuntimeError(f"stopped at chunk starting {runs.start}")
    result = seeded_chunk((seed, runs))
    with open(log, "a") as f:
        f.write(f"{runs.start}\n")
    return result


def _n_calls(log: Path) -> int:
    return len(log.read_text().split()) if log.exists() else 0
