"""Plotting (matplotlib, imported lazily inside each function; every function takes ``ax=``).

Importing this package does not import matplotlib; the first plot call does.
"""

from .geometry import det_contour, det_figure, det_surface_3d
from .maps import CrlbMap, crlb_map_data, draw_crlb_map, plot_crlb_map

__all__ = [
    "CrlbMap",
    "crlb_map_data",
    "det_contour",
    "det_figure",
    "det_surface_3d",
    "draw_crlb_map",
    "plot_crlb_map",
]
