r"""Reproduce every figure and table of the paper, with the paper's claim beside our value.

:func:`reproduce` runs the figure tasks of :data:`FIGURES` in order. Each task calls the
library's own functions (simulator, planners, estimators, Fisher information, training),
draws one PNG per panel and writes one data file per panel (CSV, JSON or NetCDF), and
returns :class:`Record` objects: the paper's caption, our measured numbers beside the
paper's claims (:class:`Claim`), the parameters used. The records, the settings, the
versions and the run time go to ``DIR/manifest.json``; :mod:`aoaswarm.experiments.report`
renders ``DIR/report.html`` from it.

Three sizes (:data:`PROFILES`): ``full`` (the paper's 1000 Monte Carlo runs, 10000 training
generations; ~27 minutes measured on two cores), ``quick`` (at most 10 minutes on two cores:
100 runs, a small training set, checkpoints at 0/100/1000 generations, the bundled models
for the closed loop) and ``tiny`` (a test-sized run of every task in about a minute).
Ctrl-C (or SIGTERM) stops after the current figure's step; the finished figures are kept
and the report is written with them.
"""

from __future__ import annotations

import contextlib
import json
import platform
import signal
import time
import traceback
from collections.abc import Callable
from pathlib import Path

from .._jsonutil import jsonable
from .figures_base import (
    PROFILES,
    VERDICTS,
    Claim,
    Record,
    Run,
    Settings,
    claim,
    settings_for,
)


# -- the tasks --------------------------------------------------------------------------------
def _task(module: str, name: str) -> Callable[[Run], list[Record]]:
    def call(run: Run) -> list[Record]:
        from importlib import import_module

        return getattr(import_module(f"aoaswarm.experiments.{module}"), name)(run)

    call.__name__ = name
    return call


#: task key -> (short description, function(run) -> records), in report order
FIGURES: dict[str, tuple[str, Callable[[Run], list[Record]]]] = {
    "fig2": ("det J surface, M = 2", _task("figures_static", "fig2")),
    "fig3": ("det J surface, M = 3", _task("figures_static", "fig3")),
    "table1": ("training set rows", _task("figures_learning", "table1")),
    "fig10": ("training deviation per generation", _task("figures_learning", "fig10")),
    "fig11": ("closed loop after 0/100/1000/10000 generations", _task("figures_learning", "fig11")),
    "fig12": ("2 UAVs: DCAG paths, angles, straight line, RMSE", _task("figures_sim", "fig12")),
    "fig13": ("3 UAVs: path shapes, RMSE, compute time", _task("figures_swarm3", "fig13")),
    "fig14": ("3 UAVs in wind", _task("figures_sim", "fig14")),
    "safety": ("safety: constraints on the true paths", _task("figures_safety", "safety")),
    "generality": ("generality: DCAG models and envelopes", _task("figures_safety", "generality")),
    "crlb_map": ("extra: CRLB map", _task("figures_static", "crlb_map")),
    "efficiency": ("extra: estimator efficiency", _task("figures_static", "efficiency")),
    "solvers": ("extra: CRTO solver comparison", _task("figures_timing", "solvers")),
    "objective": (
        "extra: accumulated vs instantaneous objective",
        _task("figures_sim", "objective"),
    ),
}


def _versions() -> dict:
    from importlib import metadata

    out = {"python": platform.python_version(), "platform": platform.platform()}
    for pkg in (
        "aoaswarm",
        "numpy",
        "scipy",
        "matplotlib",
        "xarray",
        "onnxruntime",
        "torch",
        "cma",
        "dask",
    ):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            pass
    return out


def _machine() -> dict:
    import os

    cpu = platform.processor() or ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {"cpu": cpu, "cores": os.cpu_count()}


def _raise_interrupt(signum, frame):  # pragma: no cover - signal handler
    raise KeyboardInterrupt


def reproduce(settings: Settings, out, *, progress: bool = True) -> dict:
    """Run the figure tasks, write every PNG and data file, ``manifest.json`` and ``report.html``.

    Parameters
    ----------
    settings : Settings
    out : path
        Output folder (created).
    progress : bool
        Progress lines (and tqdm bars) on stderr.

    Returns
    -------
    dict
        The manifest (also written to ``out/manifest.json``). ``manifest["interrupted"]`` is
        true when Ctrl-C stopped the run; the finished figures are kept.
    """
    from . import report

    if not isinstance(settings, Settings):
        raise ValueError(f"`settings` must be a Settings, got {type(settings).__name__}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    run = Run(settings, out, progress=progress)
    from .figures_static import errata_checks

    run._cache["errata"] = errata_checks(settings.seed)
    keys = [k for k in FIGURES if settings.only is None or k in settings.only]
    records: list[Record] = []
    tasks: list[dict] = []
    interrupted = False
    t_start = time.perf_counter()
    started = time.strftime("%Y-%m-%d %H:%M:%S %Z")
    prev = None
    try:
        prev = signal.signal(signal.SIGTERM, _raise_interrupt)
    except ValueError:  # not the main thread
        prev = None
    current = None
    try:
        for i, key in enumerate(keys):
            current = key
            desc, fn = FIGURES[key]
            run.log(f"({i + 1}/{len(keys)}) {key}: {desc}")
            t0 = time.perf_counter()
            try:
                recs = fn(run)
            except KeyboardInterrupt:
                raise
            except Exception as exc:  # a failing task must not lose the others
                tb = traceback.format_exc()[-4000:]
                tasks.append(
                    {"key": key, "status": "failed", "error": f"{exc}"[:2000], "traceback": tb}
                )
                current = None
                run.log(f"  {key} FAILED: {exc}")
                continue
            dt = time.perf_counter() - t0
            for r in recs:
                r.seconds = r.seconds or dt / max(len(recs), 1)
                r.task = r.task or key
            records.extend(recs)
            tasks.append({"key": key, "status": "done", "seconds": dt})
            current = None
            run.log(f"  {key} done in {dt:.1f} s ({len(recs)} panels)")
            seconds = time.perf_counter() - t_start
            _write_manifest(
                out, _manifest(settings, run, records, tasks, keys, started, seconds, False)
            )
    except KeyboardInterrupt:
        interrupted = True
        if current is not None:
            tasks.append({"key": current, "status": "interrupted"})
        run.log(
            f"interrupted{f' during {current}' if current else ''}; keeping the finished figures"
        )
    finally:
        if prev is not None:
            signal.signal(signal.SIGTERM, prev)
    # a second Ctrl-C while the manifest and the report are written must not lose them
    with _ignoring_sigint():
        seconds = time.perf_counter() - t_start
        manifest = _manifest(settings, run, records, tasks, keys, started, seconds, interrupted)
        _write_manifest(out, manifest)
        report.write_report(manifest, out)
    run.log(f"report: {out / 'report.html'} ({time.perf_counter() - t_start:.0f} s)")
    return manifest


@contextlib.contextmanager
def _ignoring_sigint():
    try:
        prev = signal.signal(signal.SIGINT, signal.SIG_IGN)
    except ValueError:  # not the main thread
        prev = None
    try:
        yield
    finally:
        if prev is not None:
            signal.signal(signal.SIGINT, prev)


def _manifest(settings, run, records, tasks, keys, started, seconds, interrupted) -> dict:
    from .report import parameter_rows

    done = {t["key"] for t in tasks if t["status"] == "done"}
    return {
        "kind": "aoaswarm-reproduce",
        "settings": settings.to_json(),
        "started": started,
        "seconds": seconds,
        "interrupted": bool(interrupted),
        "complete": len(done) == len(keys),
        "tasks": tasks,
        "pending": [k for k in keys if k not in {t["key"] for t in tasks}],
        "records": [r.to_json() for r in records],
        "parameters": parameter_rows(run.used_scenarios, localization=run.settings.localization),
        "versions": _versions(),
        "machine": _machine(),
        "errata": run._cache.get("errata", {}),
    }


def _write_manifest(out: Path, manifest: dict) -> None:
    tmp = out / "manifest.json.part"
    tmp.write_text(json.dumps(jsonable(manifest), indent=1, allow_nan=False))
    tmp.replace(out / "manifest.json")


__all__ = [
    "FIGURES",
    "PROFILES",
    "VERDICTS",
    "Claim",
    "Record",
    "Run",
    "Settings",
    "claim",
    "reproduce",
    "settings_for",
]
