r"""The paper's Figs. 2 and 3: :math:`\det J` over two bearings, surface and contour.

Data come from :func:`aoaswarm.core.geometry.det_surface` (c0 = 2, d0 = 1 by default); the
maxima (4 for M = 2, 9 for M = 3) are marked with ``+`` on the contour plot.
"""

from __future__ import annotations

import numpy as np

from ..core.geometry import DetSurface, det_surface
from ..errors import InputError


def _surface(surface_or_m) -> DetSurface:
    if isinstance(surface_or_m, DetSurface):
        return surface_or_m
    return det_surface(surface_or_m)


def _label(name: str) -> str:
    return rf"$\phi_{name[-1]}$ [rad]"


def det_surface_3d(surface, *, ax=None, cmap="viridis"):
    """3-D surface of :math:`\\det J` (panel (a) of Figs. 2-3).

    Parameters
    ----------
    surface : DetSurface or int
        A :func:`~aoaswarm.core.geometry.det_surface` result, or M (2 or 3).
    ax : mpl_toolkits.mplot3d.Axes3D, optional
        A 3-D axes (``projection="3d"``); a new figure is made if omitted.

    Returns
    -------
    Axes3D
    """
    s = _surface(surface)
    if ax is None:
        import matplotlib.pyplot as plt

        ax = plt.figure().add_subplot(projection="3d")
    if not hasattr(ax, "plot_surface"):
        raise InputError("`ax` must be a 3-D axes (projection='3d')")
    A, B = np.meshgrid(s.phi_a, s.phi_b)
    ax.plot_surface(A, B, s.det, cmap=cmap, linewidth=0, antialiased=True)
    ax.set_xlabel(_label(s.labels[0]))
    ax.set_ylabel(_label(s.labels[1]))
    ax.set_zlabel(r"$\det J$")
    return ax


def det_contour(surface, *, ax=None, levels=20, cmap="viridis"):
    """Contour of :math:`\\det J` with the maxima marked ``+`` (panel (b) of Figs. 2-3).

    Parameters
    ----------
    surface : DetSurface or int
        A :func:`~aoaswarm.core.geometry.det_surface` result, or M (2 or 3).
    ax : matplotlib.axes.Axes, optional
    levels : int

    Returns
    -------
    matplotlib.axes.Axes
    """
    s = _surface(surface)
    if ax is None:
        import matplotlib.pyplot as plt

        _, ax = plt.subplots()
    # interior levels only: the extreme values are attained on lines/points (degenerate)
    lo, hi = float(s.det.min()), float(s.det.max())
    ax.contour(s.phi_a, s.phi_b, s.det, levels=np.linspace(lo, hi, levels + 2)[1:-1], cmap=cmap)
    ax.plot(
        s.maxima[:, 0],
        s.maxima[:, 1],
        linestyle="none",
        marker="+",
        markersize=10,
        color="k",
        label=rf"max $\det J$ = {s.max_det:g}",
    )
    ax.set_xlabel(_label(s.labels[0]))
    ax.set_ylabel(_label(s.labels[1]))
    ax.set_xlim(s.phi_a[0], s.phi_a[-1])
    ax.set_ylim(s.phi_b[0], s.phi_b[-1])
    ax.set_aspect("equal")
    return ax


def det_figure(m, *, axes=None, c0=2.0, d0=1.0, n=181):
    """Fig. 2 (``m = 2``) or Fig. 3 (``m = 3``): surface (a) beside contour (b).

    Parameters
    ----------
    m : {2, 3}
    axes : (Axes3D, Axes), optional
        Target axes; a new 1x2 figure if omitted.
    c0, d0, n :
        Passed to :func:`~aoaswarm.core.geometry.det_surface`.

    Returns
    -------
    (Axes3D, Axes)
    """
    s = det_surface(m, c0=c0, d0=d0, n=n)
    if axes is None:
        import matplotlib.pyplot as plt

        fig = plt.figure(figsize=(11, 4.5))
        axes = (fig.add_subplot(1, 2, 1, projection="3d"), fig.add_subplot(1, 2, 2))
        fig.suptitle(
            rf"$\det J$ for M = {m} equal ranges ($c_0$ = {c0:g}, $d_0$ = {d0:g})"
            + ("" if m == 2 else r", $\phi_1 = 0$")
        )
    ax_a, ax_b = axes
    det_surface_3d(s, ax=ax_a)
    det_contour(s, ax=ax_b)
    ax_a.set_title("(a)")
    ax_b.set_title(rf"(b) maxima '+' ($\det J$ = {s.max_det:g})")
    return ax_a, ax_b
