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
    "scaling": "aoaswarm.experiments.scaling_bench:bench_scaling",
}

#: name -> keyword arguments of a small run (``--quick``)
QUICK: dict[str, dict] = {
    "fisher": {
        "configs": 20_000,
        "reference_configs": 5_000,
        "repeats": 1,
        "scaling": False,
        "startup": False,
    },
    "estimators": {"quick": True},
    "crto": {"quick": True},
    "sim": {"runs": 20, "steps": 20, "trace_memory": False},
    "dcag": {"quick": True},
    "scaleout": {"runs": 32, "steps": 5, "dataset_samples": 128, "dataset_chunk": 32},
    "scaling": {"quick": True},
}

#: issue 2 target for :func:`bench_fisher` on one core
FISHER_TARGET = 40e6
#: issue 15 target of the compiled kernel (receiver evaluations per CPU-second)
COMPILED_TARGET = 1e8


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
    BLAS runs in one thread unless the environment sets a thread count
    (:func:`aoaswarm._threads.limit_blas_threads`).
    """
    from .._threads import limit_blas_threads

    limit_blas_threads()  # as the CLI does: the figures are those of `aoaswarm bench`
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


def _paired_best(fns: dict, rounds: int) -> dict:
    """Best wall and CPU time of each function over ``rounds`` interleaved rounds (the
    machine's slow and fast phases reach all of them alike): name -> (wall, cpu, result)."""
    best = {k: (np.inf, np.inf, None) for k in fns}
    for _ in range(rounds):
        for name, fn in fns.items():
            w, c, r = _best_time(fn, 1)
            best[name] = (min(best[name][0], w), min(best[name][1], c), r)
    return best


#: batch sizes (configurations) of the Fisher rate-vs-batch table
SCALING_BATCHES = (1, 10, 100, 1_000, 10_000, 100_000, 1_000_000)


def fisher_scaling(*, receivers: int = 8, batches=SCALING_BATCHES, seed: int = 0, budget_s=0.05):
    """Receiver evaluations / s (CPU time, best of 3) of each kernel against the batch size.

    Rows ``{"configs", "public", "numpy", "chunked", "compiled"}`` (rates), the public
    function's chosen kernel beside them (``kernel``: what :func:`fisher.kernel_for` picks
    in this process, where the compiled kernel is already loaded).
    """
    from ..core import fisher
    from ..core.noise import RangeDependentNoise

    noise = RangeDependentNoise()
    rows = []
    for n in batches:
        sensors, emitter = _scene(np.random.default_rng(seed), int(n), receivers)
        fns = {
            "public": lambda s=sensors, t=emitter: fisher.trace_crlb(s, t, noise, samples=50),
            **{
                k: lambda s=sensors, t=emitter, k=k: fisher.evaluate(
                    s, t, noise, samples=50, kernel=k
                )
                for k in ("numpy", "chunked", "compiled")
            },
        }
        # calls per timing: ~budget_s each (per-call overhead ~50 us, ~3e7 evaluations / s)
        reps = max(1, int(budget_s / (50e-6 + n * receivers / 3e7)))
        row = {"configs": int(n), "kernel": fisher.kernel_for(int(n), receivers, noise)}
        for name, fn in fns.items():
            fn()
            best = np.inf
            for _ in range(3):
                c0 = time.process_time()
                for _ in range(reps):
                    fn()
                best = min(best, (time.process_time() - c0) / reps)
            row[name] = n * receivers / max(best, 1e-9)
        rows.append(row)
    return rows


def fisher_startup() -> dict:
    """Seconds a fresh process spends before its first compiled Fisher result.

    ``cached``: numba's import plus loading the cached kernel (the normal case after the
    first use); ``compile``: the same with an empty numba cache (a fresh environment),
    measured in a subprocess each with ``NUMBA_CACHE_DIR`` pointing at a new directory.
    """
    import subprocess
    import sys
    import tempfile

    code = (
        "import time, numpy as np\n"
        "from aoaswarm.core import fisher\n"
        "from aoaswarm.core.noise import RangeDependentNoise as N\n"
        "s = np.ones((2, 3, 2)); t = np.zeros((2, 2))\n"
        "t0 = time.perf_counter()\n"
        "fisher.evaluate(s, t, N(), kernel='compiled')\n"
        "print(time.perf_counter() - t0)\n"
    )

    def run(env):
        out = subprocess.run(
            [sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True
        )
        return float(out.stdout.strip().splitlines()[-1])

    with tempfile.TemporaryDirectory() as tmp:
        env = {**os.environ, "NUMBA_CACHE_DIR": tmp}
        compile_s = run(env)
        cached_s = run(env)
    return {"compile_s": compile_s, "cached_s": cached_s}


def bench_fisher(
    *,
    configs: int = 1_000_000,
    receivers: int = 8,
    chunk: int | None = None,
    reference_configs: int = 100_000,
    repeats: int = 5,
    seed: int = 0,
    scaling: bool = True,
    startup: bool = True,
) -> dict:
    """tr CRLB of ``configs`` random swarm-emitter configurations of ``receivers`` each.

    Times, interleaved in ``repeats`` rounds (best of each): the public
    :func:`aoaswarm.core.fisher.trace_crlb` (as a user calls it; it picks its kernel),
    and each kernel forced through :func:`aoaswarm.core.fisher.evaluate`: ``compiled``
    (numba), ``chunked`` (numpy, validated and with ``check=False``), and the one-pass numpy
    kernel and the naive :func:`reference_trace_crlb` on the first ``reference_configs``
    configurations. Reports receiver evaluations per second (configurations x receivers /
    s) from wall and from CPU time (less sensitive to other jobs on a shared machine; the
    1-minute load average is reported too), the ratios in the same run, the agreement with
    the reference, the rate-vs-batch table (``scaling``, :func:`fisher_scaling`) and the
    compiled kernel's start-up cost (``startup``, :func:`fisher_startup`). The scene:
    emitters within 2 km of the origin, receivers 1-20 km away (the paper's R_l, R_h), N = 50.
    """
    from ..core import fisher
    from ..core.noise import RangeDependentNoise

    chunk = fisher.DEFAULT_CHUNK if chunk is None else int(chunk)
    rng = np.random.default_rng(seed)
    noise = RangeDependentNoise()
    sensors, emitter = _scene(rng, configs, receivers)
    evals = configs * receivers
    n_ref = min(reference_configs, configs)
    s_ref, t_ref = sensors[:n_ref], emitter[:n_ref]

    def kern(kernel, **kw):
        return lambda: fisher.evaluate(
            sensors, emitter, noise, samples=50, kernel=kernel, chunk=chunk, **kw
        )

    # the public function first, alone, as a fresh process sees it (before the compiled
    # kernel is loaded by the forced runs below)
    public_first_kernel = fisher.kernel_for(configs, receivers, noise)
    t = _paired_best(
        {
            "public": lambda: fisher.trace_crlb(sensors, emitter, noise, samples=50),
            "compiled": kern("compiled"),
            "chunked": kern("chunked"),
            "unchecked": kern("chunked", check=False),
        },
        repeats,
    )
    tr = t["chunked"][2]
    r = _paired_best(
        {
            "numpy": lambda: fisher.evaluate(s_ref, t_ref, noise, samples=50, kernel="numpy"),
            "reference": lambda: reference_trace_crlb(s_ref, t_ref, noise, samples=50),
        },
        max(1, repeats - 1),
    )
    rate = evals / t["chunked"][0]
    rate_ref = n_ref * receivers / r["reference"][0]
    out = {
        "receiver_evals_per_s": evals / t["public"][0],
        "receiver_evals_per_cpu_s": evals / t["public"][1],
        "public_kernel": fisher.kernel_for(configs, receivers, noise),
        "public_kernel_first_call": public_first_kernel,
        "compiled_receiver_evals_per_s": evals / t["compiled"][0],
        "compiled_receiver_evals_per_cpu_s": evals / t["compiled"][1],
        "chunked_receiver_evals_per_s": rate,
        "chunked_receiver_evals_per_cpu_s": evals / t["chunked"][1],
        "receiver_evals_per_s_unchecked": evals / t["unchecked"][0],
        "numpy_one_pass_receiver_evals_per_s": n_ref * receivers / r["numpy"][0],
        "public_over_chunked": t["chunked"][0] / t["public"][0],
        "compiled_over_chunked": t["chunked"][0] / t["compiled"][0],
        "compiled_over_chunked_cpu": t["chunked"][1] / t["compiled"][1],
        "compiled_equals_chunked": bool(np.array_equal(t["compiled"][2], tr)),
        "seconds": t["public"][0],
        "configs": configs,
        "receivers": receivers,
        "chunk": chunk,
        "reference": "trigonometric J, numpy.linalg.inv, trace",
        "reference_receiver_evals_per_s": rate_ref,
        "speedup_vs_reference": evals / t["public"][0] / rate_ref,
        "max_rel_diff_vs_reference": float(np.max(np.abs(tr[:n_ref] / r["reference"][2] - 1.0))),
        "target_receiver_evals_per_s": FISHER_TARGET,
        "meets_target": bool(evals / t["public"][0] >= FISHER_TARGET),
        "compiled_target_receiver_evals_per_s": COMPILED_TARGET,
        "compiled_meets_target": bool(evals / t["compiled"][1] >= COMPILED_TARGET),
        # wall time on a shared machine depends on other jobs: report the load beside it
        "load_avg_1min": os.getloadavg()[0] if hasattr(os, "getloadavg") else None,
    }
    from .._threads import thread_settings

    out["threads"] = thread_settings()
    if scaling:
        out["scaling"] = fisher_scaling(receivers=receivers, seed=seed)
    if startup:
        out["startup"] = fisher_startup()
    return out
