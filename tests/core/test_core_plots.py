"""Plots of Figs. 2-3 and CRLB maps: assertions on the data in the axes (Agg backend)."""

import subprocess
import sys

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
import pytest
from matplotlib.colors import LogNorm

from aoaswarm import plots
from aoaswarm.core import fisher, geometry
from aoaswarm.core.noise import RangeDependentNoise

NOISE = RangeDependentNoise()
UAVS = np.array([[-9600.0, -5000.0], [-10000.0, -5000.0], [-10000.0, -5400.0]])


@pytest.fixture(autouse=True)
def _close():
    yield
    plt.close("all")


def plus_markers(ax):
    return [ln for ln in ax.lines if ln.get_marker() == "+"]


@pytest.mark.parametrize(("m", "top"), [(2, 4.0), (3, 9.0)])
def test_det_figure_data(m, top):
    ax_a, ax_b = plots.det_figure(m, n=91)
    s = geometry.det_surface(m, n=91)
    # (a) the 3-D surface spans the det range
    assert ax_a.name == "3d"
    assert ax_a.get_zlim()[1] >= top - 1e-9
    assert len(ax_a.collections) == 1
    # (b) the contour levels lie strictly between min and max, maxima marked '+'
    (cs,) = [c for c in ax_b.collections if hasattr(c, "levels")]
    assert cs.levels.min() > s.det.min() and cs.levels.max() < top
    (marks,) = plus_markers(ax_b)
    xy = np.column_stack([marks.get_xdata(), marks.get_ydata()])
    np.testing.assert_allclose(xy, s.maxima)
    c, d = np.full(m, 2.0), np.full(m, 1.0)
    at = xy if m == 2 else np.column_stack([np.zeros(len(xy)), xy])
    np.testing.assert_allclose(geometry.det_from_angles(c, d, at), top, rtol=1e-12)
    assert "phi" in ax_b.get_xlabel()


def test_det_functions_take_ax_and_return_it():
    fig = plt.figure()
    ax3 = fig.add_subplot(1, 2, 1, projection="3d")
    ax2 = fig.add_subplot(1, 2, 2)
    assert plots.det_surface_3d(3, ax=ax3) is ax3
    assert plots.det_contour(geometry.det_surface(3, n=61), ax=ax2) is ax2
    with pytest.raises(ValueError, match="`ax`"):
        plots.det_surface_3d(2, ax=ax2)


def test_crlb_map_data_matches_fisher():
    data = plots.crlb_map_data(
        UAVS, NOISE, extent=(-15e3, 5e3, -1e4, 1e4), resolution=41, samples=50
    )
    assert data.bound.shape == (data.y.size, data.x.size) == (41, 41)
    rng = np.random.default_rng(0)
    for k, ll in zip(rng.integers(0, 41, 10), rng.integers(0, 41, 10), strict=True):
        want = np.sqrt(fisher.trace_crlb(UAVS, [data.x[ll], data.y[k]], NOISE, samples=50))
        assert data.bound[k, ll] == pytest.approx(want, rel=1e-12)


def test_crlb_map_grid_point_on_a_sensor_is_inf_not_an_error():
    sensors = np.array([[0.0, 0.0], [1000.0, 0.0]])
    data = plots.crlb_map_data(sensors, NOISE, extent=(-1000, 1000, -1000, 1000), resolution=5)
    assert np.isinf(data.bound[2, 2])  # (0, 0)
    assert np.isfinite(data.bound[0, 0])


def test_plot_crlb_map_axes_data():
    fig, ax = plt.subplots()
    out = plots.plot_crlb_map(
        UAVS,
        NOISE,
        extent=(-15e3, 5e3, -1e4, 1e4),
        resolution=31,
        samples=50,
        emitter=(0.0, 0.0),
        ax=ax,
    )
    assert out is ax
    (mesh,) = ax.collections
    data = plots.crlb_map_data(
        UAVS, NOISE, extent=(-15e3, 5e3, -1e4, 1e4), resolution=31, samples=50
    )
    np.testing.assert_allclose(np.asarray(mesh.get_array()).reshape(data.bound.shape), data.bound)
    assert isinstance(mesh.norm, LogNorm)
    assert mesh.norm.vmin == pytest.approx(data.bound.min())
    assert mesh.norm.vmax == pytest.approx(data.bound.max())
    sensors_line = next(ln for ln in ax.lines if ln.get_label() == "sensors")
    np.testing.assert_allclose(sensors_line.get_xydata(), UAVS)
    emitter_line = next(ln for ln in ax.lines if ln.get_label() == "emitter")
    np.testing.assert_allclose(emitter_line.get_xydata(), [[0.0, 0.0]])
    assert len(fig.axes) == 2  # colorbar
    assert "CRLB" in fig.axes[1].get_ylabel()


def test_crlb_map_bad_inputs():
    with pytest.raises(ValueError, match="`extent`"):
        plots.crlb_map_data(UAVS, NOISE, extent=(1, 0, 0, 1))
    with pytest.raises(ValueError, match="`resolution`"):
        plots.crlb_map_data(UAVS, NOISE, resolution=1)
    with pytest.raises(ValueError, match="`sensors`"):
        plots.crlb_map_data(np.zeros((2, 3, 2)), NOISE)
    with pytest.raises(ValueError, match="`noise`"):
        plots.crlb_map_data(UAVS, None)


def test_importing_aoaswarm_and_plots_does_not_import_matplotlib():
    code = (
        "import sys, aoaswarm, aoaswarm.plots; aoaswarm.geometry.det_surface(3);"
        "print('matplotlib' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
