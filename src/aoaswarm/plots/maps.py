r"""CRLB maps: :math:`\sqrt{\operatorname{tr} J^{-1}}` over a grid of emitter positions.

:func:`crlb_map_data` is plain numpy (no matplotlib); :func:`plot_crlb_map` draws it with a
logarithmic colour scale, the sensors marked.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core import fisher
from ..core._validate import as_float_array, positive_int
from ..core.noise import NoiseModel
from ..errors import InputError


@dataclass(frozen=True)
class CrlbMap:
    """Grid of the position error bound.

    ``bound[k, l]`` is :math:`\\sqrt{\\operatorname{tr} J^{-1}}` [m] for an emitter at
    ``(x[l], y[k])``; ``inf`` where the information is singular or the point coincides with a
    sensor.
    """

    x: np.ndarray
    y: np.ndarray
    bound: np.ndarray
    sensors: np.ndarray
    samples: int
    variance_term: bool


def default_extent(sensors, *, margin=1.5, min_span=2000.0):
    """Square extent ``(xmin, xmax, ymin, ymax)`` around the sensors [m]."""
    s = as_float_array("sensors", sensors, last_dims=(-1, 2)).reshape(-1, 2)
    centre = 0.5 * (s.min(axis=0) + s.max(axis=0))
    span = max(float(np.ptp(s, axis=0).max()), min_span)
    half = margin * span
    return (centre[0] - half, centre[0] + half, centre[1] - half, centre[1] + half)


def _extent(extent, sensors):
    if extent is None:
        return default_extent(sensors)
    e = as_float_array("extent", extent, last_dims=(4,))
    if e.shape != (4,) or not (e[0] < e[1] and e[2] < e[3]):
        raise InputError(f"`extent` must be (xmin, xmax, ymin, ymax) with min < max, got {extent}")
    return tuple(float(v) for v in e)


def crlb_map_data(
    sensors, noise, *, extent=None, resolution=200, samples=1, variance_term=True
) -> CrlbMap:
    r"""Evaluate :math:`\sqrt{\operatorname{tr} J^{-1}}` on a regular grid of emitter positions.

    Parameters
    ----------
    sensors : array_like, shape (M, 2)
        Receiver positions [m].
    noise : NoiseModel
    extent : (xmin, xmax, ymin, ymax), optional
        Grid bounds [m]; default :func:`default_extent`.
    resolution : int
        Points along the longer side (the shorter keeps square cells).
    samples : int
        Bearing samples per receiver.
    variance_term : bool
    """
    s = as_float_array("sensors", sensors, last_dims=(-1, 2))
    if s.ndim != 2 or s.shape[0] < 1:
        raise InputError(f"`sensors` must have shape (M, 2), got {s.shape}")
    if not isinstance(noise, NoiseModel):
        raise InputError(f"`noise` must be a NoiseModel, got {type(noise).__name__}")
    resolution = positive_int("resolution", resolution)
    if resolution < 2:
        raise InputError(f"`resolution` must be >= 2, got {resolution}")
    samples = positive_int("samples", samples)
    x0, x1, y0, y1 = _extent(extent, s)
    step = max(x1 - x0, y1 - y0) / (resolution - 1)
    x = np.linspace(x0, x1, max(2, round((x1 - x0) / step) + 1))
    y = np.linspace(y0, y1, max(2, round((y1 - y0) / step) + 1))
    grid = np.stack(np.meshgrid(x, y), axis=-1)  # (ny, nx, 2)
    on_sensor = np.zeros(grid.shape[:2], dtype=bool)
    for p in s:
        on_sensor |= (grid[..., 0] == p[0]) & (grid[..., 1] == p[1])
    tr = np.full(grid.shape[:2], np.inf)
    tr[~on_sensor] = fisher.trace_crlb(
        s, grid[~on_sensor], noise, samples=samples, variance_term=variance_term
    )
    return CrlbMap(
        x=x, y=y, bound=np.sqrt(tr), sensors=s, samples=samples, variance_term=variance_term
    )


def draw_crlb_map(data: CrlbMap, *, emitter=None, ax=None, cmap="viridis", colorbar=True):
    r"""Draw a computed :class:`CrlbMap`: log colour scale, sensors ``^``, emitter ``*``.

    Returns
    -------
    matplotlib.axes.Axes
    """
    from matplotlib.colors import LogNorm

    if not isinstance(data, CrlbMap):
        raise InputError(f"`data` must be a CrlbMap, got {type(data).__name__}")
    if ax is None:
        import matplotlib.pyplot as plt

        _, ax = plt.subplots()
    values = np.ma.masked_invalid(data.bound)
    finite = values.compressed()
    if finite.size:
        lo, hi = float(finite.min()), float(finite.max())
        norm = LogNorm(vmin=lo, vmax=hi if hi > lo else lo * 10)
    else:
        norm = LogNorm(vmin=1.0, vmax=10.0)
    mesh = ax.pcolormesh(data.x, data.y, values, norm=norm, cmap=cmap, shading="nearest")
    ax.plot(
        data.sensors[:, 0],
        data.sensors[:, 1],
        linestyle="none",
        marker="^",
        color="w",
        markeredgecolor="k",
        label="sensors",
    )
    if emitter is not None:
        e = as_float_array("emitter", emitter, last_dims=(2,))
        ax.plot([e[0]], [e[1]], linestyle="none", marker="*", color="r", label="emitter")
    if colorbar:
        ax.figure.colorbar(mesh, ax=ax, label=r"$\sqrt{\mathrm{tr}\,\mathrm{CRLB}}$ [m]")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_aspect("equal")
    ax.set_title(f"CRLB map, M = {len(data.sensors)}, N = {data.samples}")
    ax.legend(loc="upper right", fontsize="small")
    return ax


def plot_crlb_map(
    sensors,
    noise,
    *,
    extent=None,
    resolution=200,
    samples=1,
    variance_term=True,
    emitter=None,
    ax=None,
    cmap="viridis",
    colorbar=True,
):
    r"""Map of :math:`\sqrt{\operatorname{tr} J^{-1}}` [m] on a log colour scale, sensors marked.

    Parameters are those of :func:`crlb_map_data`, plus

    emitter : array_like, shape (2,), optional
        A true emitter position to mark.
    ax : matplotlib.axes.Axes, optional
    colorbar : bool

    Returns
    -------
    matplotlib.axes.Axes
    """
    data = crlb_map_data(
        sensors,
        noise,
        extent=extent,
        resolution=resolution,
        samples=samples,
        variance_term=variance_term,
    )
    return draw_crlb_map(data, emitter=emitter, ax=ax, cmap=cmap, colorbar=colorbar)
