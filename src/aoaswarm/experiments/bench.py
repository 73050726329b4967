"""Benchmark registry and the Fisher-information benchmark (``aoaswarm bench``).

Registry protocol: :data:`BENCHMARKS` maps a benchmark name to ``"module:function"``; the
function takes keyword arguments only and returns a JSON-able ``dict`` of metrics for that
benchmark (not wrapped in its name). :data:`QUICK` optionally maps the name to keyword
arguments for a small run (``aoaswarm bench NAME --quick``, used by tests). Each subsystem
keeps its benchmark in its own module and registers it here with one line.

    aoaswarm bench fisher --json    ->  {"fisher": {"receiver_evals_per_s": ..., ...}}
"""

from __future__ import annotations

import importlib
import inspect
import os
import time

import numpy as np

from ..errors import InputError

#: name -> "module:function" (one line per benchmark; add yours here)
BENCHMARKS: dict[str, str] = {
    "fisher": "aoaswarm.experiments.bench:bench_fisher",
    "estimators": "aoaswarm.estimators.bench:bench_estimators",
    "crto": "aoaswarm.planners.crto.bench:crto_benchmark",
    "sim": "aoaswarm.sim.bench:bench_sim",
    "dcag": "aoaswarm.learning.bench:bench_dcag",
    "scaleout": "aoaswarm.experiments.scaleout_bench:bench_scaleout",
}

#: name -> keyword arguments of a small run (``--quick``)
QUICK: dict[str, dict] = {
    "fisher": {"configs": 20_000, "reference_configs": 5_000, "repeats": 1},
    "estimators": {"quick": True},
    "crto": {"quick": True},
    "sim": {"runs": 20, "steps": 20, "trace_memory": False},
    "dcag": {"quick": True},
    "scaleout": {"runs": 32, "steps": 5, "dataset_samples": 128, "dataset_chunk": 32},
}

#: issue 2 target for :func:`bench_fisher` on one core
FISHER_TARGET = 40e6


def resolve(name: str):
    """The benchmark function registered under ``name``."""
    if name not in BENCHMARKS:
        raise InputError(f"unknown benchmark {name!r}; known: {', '.join(sorted(BENCHMARKS))}")
    module, _, func = BENCHMARKS[name].partition(":")
    return getattr(importlib.import_module(module), func)


def accepts(name: str, option: str) -> bool:
    """Whether the benchmark registered under ``name`` takes the keyword ``option``."""
    return option in inspect.signature(resolve(name)).parameters


def run_benchmarks(names, *, quick: bool = False, options: dict | None = None) -> dict:
    """Run the named benchmarks (``"all"`` expands to every registered one), in order.

    ``options`` (e.g. ``{"uavs": "2..8"}``) are passed to the benchmarks that accept them.
    """
    names = list(names)
    if "all" in names:
        names = list(BENCHMARKS)
    results = {}
    for name in dict.fromkeys(names):
        kwargs = dict(QUICK.get(name, {})) if quick else {}
        for key, value in (options or {}).items():
            if accepts(name, key):
                kwargs[key] = value
        results[name] = resolve(name)(**kwargs)
    return results


def _scene(rng, configs: int, receivers: int):
    """Emitters within 2 km of the origin, receivers 1-20 km away (the paper's R_l, R_h)."""
    emitter = rng.uniform(-2000.0, 2000.0, (configs, 2))
    r = rng.uniform(1000.0, 20000.0, (configs, receivers))
    a = rng.uniform(-np.pi, np.pi, (configs, receivers))
    sensors = emitter[:, None, :] + np.stack([r * np.cos(a), r * np.sin(a)], axis=-1)
    return sensors, emitter


def reference_trace_crlb(sensors, emitter, noise, *, samples=1, chunk=4096):
    r"""Naive reference: :math:`J = \sum g\,u u^T + h\,v v^T` with trigonometry, then
    ``numpy.linalg.inv`` and the trace (chunked only to bound memory)."""
    out = np.empty(sensors.shape[0])
    for i in range(0, sensors.shape[0], chunk):
        s, t = sensors[i : i + chunk], emitter[i : i + chunk]
        d = t[:, None, :] - s
        phi = np.arctan2(d[..., 1], d[..., 0])
        r = np.hypot(d[..., 0], d[..., 1])
        g = samples / (noise.variance(r) * r * r)
        h = samples * noise.range_information(r)
        u = np.stack([-np.sin(phi), np.cos(phi)], axis=-1)
        v = np.stack([np.cos(phi), np.sin(phi)], axis=-1)
        J = np.einsum("nm,nmi,nmj->nij", g, u, u) + np.einsum("nm,nmi,nmj->nij", h, v, v)
        out[i : i + chunk] = np.trace(np.linalg.inv(J), axis1=-2, axis2=-1)
    return out


def _best_time(fn, repeats: int):
    wall, cpu, result = np.inf, np.inf, None
    for _ in range(repeats):
        w0, c0 = time.perf_counter(), time.process_time()
        result = fn()
        wall = min(wall, time.perf_counter() - w0)
        cpu = min(cpu, time.process_time() - c0)
    return wall, cpu, result


def bench_fisher(
    *,
    configs: int = 1_000_000,
    receivers: int = 8,
    chunk: int | None = None,
    reference_configs: int = 100_000,
    repeats: int = 5,
    seed: int = 0,
) -> dict:
    """tr CRLB of ``configs`` random swarm-emitter configurations of ``receivers`` each.

    Times :func:`aoaswarm.core.fisher.trace_crlb_chunked` (validated, and with
    ``check=False``) on one core, best of ``repeats``, and beside it the naive
    :func:`reference_trace_crlb` on the first ``reference_configs`` configurations; reports
    receiver evaluations per second (configurations x receivers / s) from wall and from CPU
    time (the latter is less sensitive to other jobs on a shared machine; the 1-minute load
    average is reported too), and the agreement with the reference. The scene: emitters
    within 2 km of the origin, receivers 1-20 km away (the paper's R_l, R_h), N = 50.
    """
    from ..core import fisher
    from ..core.noise import RangeDependentNoise

    chunk = fisher.DEFAULT_CHUNK if chunk is None else int(chunk)
    rng = np.random.default_rng(seed)
    noise = RangeDependentNoise()
    sensors, emitter = _scene(rng, configs, receivers)
    evals = configs * receivers

    wall, cpu, tr = _best_time(
        lambda: fisher.trace_crlb_chunked(sensors, emitter, noise, samples=50, chunk=chunk),
        repeats,
    )
    wall_u, _, _ = _best_time(
        lambda: fisher.trace_crlb_chunked(
            sensors, emitter, noise, samples=50, chunk=chunk, check=False
        ),
        repeats,
    )
    n_ref = min(reference_configs, configs)
    wall_ref, _, ref = _best_time(
        lambda: reference_trace_crlb(sensors[:n_ref], emitter[:n_ref], noise, samples=50),
        max(1, repeats - 1),
    )
    rate = evals / wall
    rate_ref = n_ref * receivers / wall_ref
    return {
        "receiver_evals_per_s": rate,
        "receiver_evals_per_cpu_s": evals / cpu,
        "receiver_evals_per_s_unchecked": evals / wall_u,
        "seconds": wall,
        "configs": configs,
        "receivers": receivers,
        "chunk": chunk,
        "reference": "trigonometric J, numpy.linalg.inv, trace",
        "reference_receiver_evals_per_s": rate_ref,
        "speedup_vs_reference": rate / rate_ref,
        "max_rel_diff_vs_reference": float(np.max(np.abs(tr[:n_ref] / ref - 1.0))),
        "target_receiver_evals_per_s": FISHER_TARGET,
        "meets_target": bool(rate >= FISHER_TARGET),
        # wall time on a shared machine depends on other jobs: report the load beside it
        "load_avg_1min": os.getloadavg()[0] if hasattr(os, "getloadavg") else None,
    }
