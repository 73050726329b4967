"""Shared helpers of the figure tasks: figures (Agg), data files, number formatting.

matplotlib is imported lazily, inside the functions, with the Agg backend.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np

#: resolution of the figure PNGs
DPI = 90


def figure(nrows: int = 1, ncols: int = 1, *, size=(6.0, 4.5), **kw):
    """A new ``(fig, axes)`` on the Agg backend (no window is ever opened)."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt.subplots(nrows, ncols, figsize=size, **kw)


def save_png(run, fig, name: str) -> str:
    """Write ``fig`` to ``run.out / name`` and close it; returns the relative name."""
    import matplotlib.pyplot as plt

    try:
        fig.tight_layout()
    except (ValueError, RuntimeError):  # 3-D axes or odd layouts: keep matplotlib's layout
        pass
    fig.savefig(run.path(name), dpi=DPI, bbox_inches="tight")  # legends outside the axes too
    plt.close(fig)
    return name


def write_csv(run, name: str, columns: dict, *, header: list[str] | None = None) -> str:
    """Columns of equal length (name -> 1-D values) to a CSV file; returns the name."""
    keys = list(columns)
    cols = [np.asarray(columns[k]).reshape(-1) for k in keys]
    n = {len(c) for c in cols}
    if len(n) != 1:
        raise ValueError(f"columns of {name} differ in length: {[len(c) for c in cols]}")
    with open(run.path(name), "w", newline="") as fh:
        w = csv.writer(fh)
        for line in header or []:
            fh.write(f"# {line}\n")
        w.writerow(keys)
        for row in zip(*cols, strict=True):
            w.writerow([_cell(v) for v in row])
    return name


def _cell(v):
    if isinstance(v, float | np.floating):
        return repr(float(v))
    if isinstance(v, np.bool_):
        return bool(v)
    return v.item() if isinstance(v, np.generic) else v


def write_json(run, name: str, obj) -> str:
    from .._jsonutil import jsonable

    run.path(name).write_text(json.dumps(jsonable(obj), indent=1, allow_nan=False))
    return name


def write_netcdf(run, name: str, dataset) -> str:
    """Write an :class:`xarray.Dataset` (h5netcdf engine)."""
    p = run.path(name)
    tmp = Path(str(p) + ".part")
    dataset.to_netcdf(tmp, engine="h5netcdf")
    tmp.replace(p)
    return name


def fmt(x, digits: int = 3) -> str:
    """Number as short text: ``3.14``, ``1.28e-03``, ``inf``, ``n/a`` for None/NaN."""
    if x is None:
        return "n/a"
    x = float(x)
    if math.isnan(x):
        return "n/a"
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    if x != 0 and (abs(x) >= 1e7 or abs(x) < 10 ** -(digits - 1)):
        return f"{x:.{digits - 1}e}"
    if abs(x) >= 10**digits:
        return f"{x:.0f}"
    return f"{x:.{digits}g}"


def fmt_range(values, digits: int = 3, unit: str = "") -> str:
    v = np.asarray(values, dtype=float)
    u = f" {unit}" if unit else ""
    return f"{fmt(np.nanmin(v), digits)} .. {fmt(np.nanmax(v), digits)}{u}"


def first_step(mask) -> int | None:
    """1-based step of the first True in ``mask`` after which it stays True; None if never."""
    m = np.asarray(mask, dtype=bool)
    if m.size == 0 or not m[-1]:
        return None
    bad = np.flatnonzero(~m)
    return int(bad[-1] + 2) if bad.size else 1


def bound_of(result) -> tuple[np.ndarray, str]:
    """The CRLB bound of the estimator that flew ``result`` (steps 1..K) and its legend.

    Mean-bearing estimators (the paper's ML) reach the bound *without* the variance term,
    scatter-aware ones the bound with it (DESIGN section 4,
    :func:`aoaswarm.sim.bound.estimator_bound`).
    """
    from ..sim.bound import estimator_bound

    bound, vt = estimator_bound(result)
    e = result.scenario.estimator
    what = f"{e.kind.upper()} {'with the scatter' if e.scatter else 'on mean bearings'}"
    label = f"CRLB {'with' if vt else 'without'} the variance term ({what})"
    return bound, label


def rmse_curves(run, name: str, results: dict, *, header=None) -> str:
    """CSV of step, RMSE and CRLB bounds of several simulation results (label -> result).

    ``crlb_bound_*``: the bound of the estimator flown (the plotted one, :func:`bound_of`);
    ``crlb_model_bound_*``: the bound of the scenario's noise model (with its variance term),
    which a mean-bearing estimator cannot reach.
    """
    first = next(iter(results.values()))
    cols = {"step": np.arange(1, first.steps + 1)}
    legends = []
    for label, res in results.items():
        tag = label.replace(" ", "_")
        bound, legend = bound_of(res)
        cols[f"rmse_{tag}_m"] = res.rmse
        cols[f"crlb_bound_{tag}_m"] = bound
        cols[f"crlb_model_bound_{tag}_m"] = res.crlb_bound
        cols[f"median_error_{tag}_m"] = median_error(res)
        legends.append(f"crlb_bound_{tag}_m: {legend}")
    return write_csv(run, name, cols, header=[*(header or []), *legends])


def median_error(result) -> np.ndarray:
    """Median over runs of the position error at steps 1..K [m] (robust to diverged runs)."""
    e = result.estimates[:, 1:, :2] - result.emitter[:, 1:]
    return np.median(np.hypot(e[..., 0], e[..., 1]), axis=0)


def paths_csv(run, name: str, result, runs_shown, *, header=None) -> str:
    """CSV of the UAV paths and estimates of the shown runs (one row per run, step, UAV)."""
    rows = {
        k: []
        for k in ("run", "step", "uav", "x_m", "y_m", "heading_rad", "estimate_x_m", "estimate_y_m")
    }
    for b in runs_shown:
        pos = result.positions[b]
        K1, M = pos.shape[:2]
        for i in range(M):
            rows["run"].append(np.full(K1, int(result.run_index[b])))
            rows["step"].append(np.arange(K1))
            rows["uav"].append(np.full(K1, i + 1))
            rows["x_m"].append(pos[:, i, 0])
            rows["y_m"].append(pos[:, i, 1])
            rows["heading_rad"].append(result.headings[b, :, i])
            rows["estimate_x_m"].append(result.estimates[b, :, 0])
            rows["estimate_y_m"].append(result.estimates[b, :, 1])
    return write_csv(run, name, {k: np.concatenate(v) for k, v in rows.items()}, header=header)


def final_errors(result) -> np.ndarray:
    """Final position error of every run [m], ``(B,)``."""
    e = result.estimates[:, -1, :2] - result.emitter[:, -1]
    return np.hypot(e[:, 0], e[:, 1])


def median_run(result) -> int:
    """Position (in ``result``) of the run with the median final error: a typical run."""
    return int(np.argsort(final_errors(result), kind="stable")[(result.runs - 1) // 2])


def geo_mean(values) -> float:
    """Geometric mean of a positive curve (the time average of its log; RMSE curves span
    decades, so this weighs every step alike)."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v) & (v > 0)]
    return float(np.exp(np.mean(np.log(v)))) if v.size else float("nan")
