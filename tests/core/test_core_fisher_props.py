"""Invariances and scaling laws of tr CRLB (hypothesis)."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from aoaswarm.core import fisher
from aoaswarm.core.noise import ConstantNoise, RangeDependentNoise

NOISE = RangeDependentNoise()


@st.composite
def scenes(draw, r_min=50.0, r_max=3.0e4):
    """A seeded random swarm around an emitter, ranges log-uniform in [r_min, r_max]."""
    m = draw(st.integers(2, 7))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    emitter = rng.uniform(-1e4, 1e4, 2)
    r = np.exp(rng.uniform(np.log(r_min), np.log(r_max), m))
    a = rng.uniform(-np.pi, np.pi, m)
    sensors = emitter + np.stack([r * np.cos(a), r * np.sin(a)], -1)
    return sensors, emitter


def rel(a, b):
    return abs(a - b) / abs(b)


def tol(s, t, vt=True, noise=NOISE):
    """Evaluating tr CRLB in another frame changes rounding only, at the level eps * cond(J)
    (the 2x2 inverse loses that much); a wrong formula is off by O(1)."""
    return 1e-13 * np.linalg.cond(fisher.fim(s, t, noise, variance_term=vt)) + 1e-12


@settings(max_examples=60, deadline=None, derandomize=True)
@given(scenes(), st.floats(-np.pi, np.pi), st.booleans())
def test_rotation_invariance(scene, theta, vt):
    s, t = scene
    R = np.array([[np.cos(theta), -np.sin(theta)], [np.sin(theta), np.cos(theta)]])
    a = fisher.trace_crlb(s, t, NOISE, variance_term=vt)
    b = fisher.trace_crlb(s @ R.T, t @ R.T, NOISE, variance_term=vt)
    assert rel(b, a) < tol(s, t, vt)
    # the FIM itself rotates as R J R^T
    J = fisher.fim(s, t, NOISE, variance_term=vt)
    Jr = fisher.fim(s @ R.T, t @ R.T, NOISE, variance_term=vt)
    assert np.linalg.norm(Jr - R @ J @ R.T) < 1e-12 * np.linalg.norm(J)


@settings(max_examples=60, deadline=None, derandomize=True)
@given(scenes(), st.floats(-5e4, 5e4), st.floats(-5e4, 5e4), st.booleans())
def test_translation_invariance(scene, dx, dy, vt):
    s, t = scene
    shift = np.array([dx, dy])
    a = fisher.trace_crlb(s, t, NOISE, variance_term=vt)
    # the shift itself rounds the offsets by eps * |coordinates|, i.e. relatively by
    # eps * L / r_min, amplified like any other rounding by cond(J)
    r_min = np.min(np.hypot(*(t - s).T))
    big = np.abs(np.concatenate([s + shift, s])).max() / r_min
    b = fisher.trace_crlb(s + shift, t + shift, NOISE, variance_term=vt)
    assert rel(b, a) < tol(s, t, vt) * (1 + big)


@settings(max_examples=60, deadline=None, derandomize=True)
@given(scenes(), st.randoms(use_true_random=False), st.booleans())
def test_permutation_invariance(scene, random, vt):
    s, t = scene
    order = list(range(len(s)))
    random.shuffle(order)
    a = fisher.trace_crlb(s, t, NOISE, variance_term=vt)
    assert rel(fisher.trace_crlb(s[order], t, NOISE, variance_term=vt), a) < tol(s, t, vt)


@settings(max_examples=60, deadline=None, derandomize=True)
@given(scenes(), st.floats(0.05, 20.0), st.floats(1e-4, 1.0))
def test_scaling_constant_noise_is_s_squared(scene, scale, sigma):
    # g = 1/(sigma^2 r^2), h = 0: J scales 1/s^2, so tr J^-1 scales s^2
    s, t = scene
    noise = ConstantNoise(sigma=sigma)
    a = fisher.trace_crlb(s, t, noise)
    assert rel(fisher.trace_crlb(scale * s, scale * t, noise), scale**2 * a) < tol(
        s, t, True, noise
    )


@settings(max_examples=60, deadline=None, derandomize=True)
@given(scenes(r_min=1100.0), st.floats(1.0, 20.0))
def test_scaling_range_dependent_noise_is_s_fourth(scene, scale):
    # all ranges > r0 before and after scaling (scale >= 1): g = 1/(beta r^4); without the
    # variance term J scales 1/s^4 and tr J^-1 scales s^4
    s, t = scene
    a = fisher.trace_crlb(s, t, NOISE, variance_term=False)
    b = fisher.trace_crlb(scale * s, scale * t, NOISE, variance_term=False)
    assert rel(b, scale**4 * a) < tol(s, t, False)
    # with the variance term (h = 2/r^2 scales 1/s^2) there is no single power law:
    # the bound grows more slowly than s^4
    with_h = fisher.trace_crlb(scale * s, scale * t, NOISE) / fisher.trace_crlb(s, t, NOISE)
    assert with_h <= scale**4 * (1 + tol(s, t))
