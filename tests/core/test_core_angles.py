"""Angle wrapping and encodings (aoaswarm.core.angles)."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from aoaswarm.core import angles

finite_angles = st.floats(min_value=-1e4, max_value=1e4, allow_nan=False)


@settings(max_examples=100, deadline=None)
@given(finite_angles)
def test_wrap_ranges_and_equivalence(a):
    w = angles.wrap_pi(a)
    w2 = angles.wrap_2pi(a)
    assert -np.pi < w <= np.pi
    assert 0.0 <= w2 < 2 * np.pi
    # same direction as the input
    assert np.isclose(np.cos(w), np.cos(a), atol=1e-9) and np.isclose(
        np.sin(w), np.sin(a), atol=1e-9
    )
    assert np.isclose(angles.wrap_2pi(w), w2, atol=1e-9) or np.isclose(
        abs(w2 - angles.wrap_2pi(w)), 2 * np.pi
    )


def test_wrap_edges():
    assert angles.wrap_pi(np.pi) == np.pi
    assert angles.wrap_pi(-np.pi) == np.pi
    # just above pi and just below -pi must stay inside (-pi, pi]
    for a in (np.nextafter(np.pi, 4.0), np.pi + 4e-16, -np.pi - 1e-16, 3 * np.pi):
        assert -np.pi < angles.wrap_pi(a) <= np.pi
    assert angles.wrap_2pi(-1e-18) == 0.0 or angles.wrap_2pi(-1e-18) < 2 * np.pi
    assert angles.wrap_2pi(2 * np.pi) == 0.0
    np.testing.assert_allclose(
        angles.wrap_pi([0.0, 3 * np.pi / 2, -3 * np.pi / 2]), [0.0, -np.pi / 2, np.pi / 2]
    )
    assert isinstance(angles.wrap_pi(1.0), float)
    assert angles.wrap_pi(np.zeros((2, 3))).shape == (2, 3)


def test_angle_diff_is_wrapped():
    assert angles.angle_diff(np.radians(350), np.radians(10)) == pytest.approx(np.radians(-20))
    assert angles.abs_angle_diff(np.radians(10), np.radians(350)) == pytest.approx(np.radians(20))
    assert angles.subtended_angle(0.0, np.pi) == pytest.approx(np.pi)
    np.testing.assert_allclose(angles.angle_diff([0.1, 3.0], [-0.1, -3.0]), [0.2, 6.0 - 2 * np.pi])


def test_dual_and_sincos_roundtrip():
    rng = np.random.default_rng(1)
    a = rng.uniform(-10, 10, (4, 5))
    e = angles.dual_encode(a)
    assert e.shape == (4, 5, 2)
    assert np.all((e[..., 0] > -np.pi) & (e[..., 0] <= np.pi))
    assert np.all((e[..., 1] >= 0) & (e[..., 1] < 2 * np.pi))
    np.testing.assert_allclose(angles.angle_diff(angles.dual_decode(e), a), 0, atol=1e-12)
    s = angles.sincos_encode(a)
    np.testing.assert_allclose(s, np.stack([np.sin(a), np.cos(a)], -1))
    np.testing.assert_allclose(angles.angle_diff(angles.sincos_decode(3.0 * s), a), 0, atol=1e-12)


def test_dual_deviation_takes_the_smaller_unwrapped_deviation():
    # target just below 2pi: the [0, 2pi) output sees a small error, the (-pi, pi] one too
    t = np.radians(359.0)
    pred = np.array([np.radians(-2.0), np.radians(350.0)])
    # (-pi,pi] channel: |-2 - (-1)| = 1 deg; [0, 2pi) channel: |350 - 359| = 9 deg
    assert angles.dual_deviation(pred, t) == pytest.approx(np.radians(1.0))
    pred = np.array([np.radians(170.0), np.radians(3.0)])
    t = np.radians(1.0)
    # first channel: 169 deg off (no wrapping), second: 2 deg
    assert angles.dual_deviation(pred, t) == pytest.approx(np.radians(2.0))


def test_bearing_convention():
    # counter-clockwise from +x, atan2(y_t - y_i, x_t - x_i) (DESIGN section 2)
    sensors = np.array([[0.0, 0.0], [1.0, 1.0], [2.0, -5.0]])
    emitter = np.array([1.0, 0.0])
    np.testing.assert_allclose(
        angles.bearing(sensors, emitter), [0.0, -np.pi / 2, np.arctan2(5.0, -1.0)]
    )
    assert angles.bearing(np.zeros((3, 4, 2)), np.ones(2)).shape == (3, 4)
