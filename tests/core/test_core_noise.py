"""Noise models (paper eq. 2, DESIGN section 3)."""

import dataclasses

import numpy as np
import pytest

from aoaswarm.core.noise import ConstantNoise, NoiseModel, RangeDependentNoise


class GenericRangeNoise(NoiseModel):
    """The paper's model written only through the base-class interface (reference path)."""

    def __init__(self, a, snr0, r0):
        self.a, self.snr0, self.r0 = a, snr0, r0

    def variance(self, r):
        r = np.asarray(r, dtype=float)
        return self.a / self.snr0 * np.maximum(1.0, r * r / self.r0**2)

    def dvariance_dr(self, r):
        r = np.asarray(r, dtype=float)
        return np.where(r > self.r0, 2 * self.a / self.snr0 * r / self.r0**2, 0.0)


def test_defaults_and_eq2():
    n = RangeDependentNoise()
    assert (n.a, n.snr0, n.r0) == (0.01, 10.0, 1000.0)
    assert n.beta == pytest.approx(0.01 / (10.0 * 1000.0**2))
    r = np.array([10.0, 999.0, 1000.0, 1001.0, 5000.0])
    want = np.where(r > 1000.0, 0.001 * r**2 / 1000.0**2, 0.001)
    np.testing.assert_allclose(n.variance(r), want, rtol=1e-15)
    np.testing.assert_allclose(n.std(r), np.sqrt(want), rtol=1e-15)


@pytest.mark.parametrize("r", [50.0, 700.0, 1500.0, 2.0e4])
def test_variance_derivative_and_range_information(r):
    n = RangeDependentNoise(a=0.02, snr0=5.0, r0=1000.0)
    h = 1e-4 * r
    fd = (n.variance(r + h) - n.variance(r - h)) / (2 * h)
    assert n.dvariance_dr(r) == pytest.approx(fd, rel=1e-8, abs=1e-18)
    expected_h = 2.0 / r**2 if r > n.r0 else 0.0
    assert n.range_information(r) == pytest.approx(expected_h, rel=1e-14)
    # base-class formula (sigma2'/sigma2)^2/2 agrees with the closed form
    assert NoiseModel.range_information(n, r) == pytest.approx(expected_h, rel=1e-14)


def test_information_terms_closed_form_matches_generic_path():
    rng = np.random.default_rng(3)
    fast = RangeDependentNoise(a=0.03, snr0=20.0, r0=800.0)
    slow = GenericRangeNoise(0.03, 20.0, 800.0)
    for r in (rng.uniform(900, 3e4, (5, 4)), rng.uniform(1, 700, 7), rng.uniform(1, 3e3, (50,))):
        r2 = r * r
        for vt in (True, False):
            g1, h1 = fast.information_terms(r2, variance_term=vt)
            g2, h2 = slow.information_terms(r2, variance_term=vt)
            np.testing.assert_allclose(g1, g2, rtol=1e-13)
            np.testing.assert_allclose(
                np.zeros_like(g1) if h1 is None else h1,
                np.zeros_like(g2) if h2 is None else h2,
                rtol=1e-13,
            )
            np.testing.assert_allclose(g1, 1.0 / (fast.variance(r) * r2), rtol=1e-13)


def test_constant_noise():
    n = ConstantNoise(sigma=0.02)
    assert n.variance(3.0) == pytest.approx(4e-4)
    assert n.variance(np.ones((2, 3))).shape == (2, 3)
    assert np.all(n.dvariance_dr(np.ones(4)) == 0)
    g, h = n.information_terms(np.array([4.0, 9.0]))
    np.testing.assert_allclose(g, [1 / (4e-4 * 4), 1 / (4e-4 * 9)])
    assert h is None


@pytest.mark.parametrize(
    ("factory", "name"),
    [
        (lambda: RangeDependentNoise(a=-1.0), "`a`"),
        (lambda: RangeDependentNoise(snr0=0.0), "`snr0`"),
        (lambda: RangeDependentNoise(r0=float("nan")), "`r0`"),
        (lambda: RangeDependentNoise(r0=float("inf")), "`r0`"),
        (lambda: RangeDependentNoise(a="x"), "`a`"),
        (lambda: RangeDependentNoise(a=True), "`a`"),
        (lambda: ConstantNoise(sigma=0.0), "`sigma`"),
        (lambda: ConstantNoise(sigma=-2.0), "`sigma`"),
    ],
)
def test_bad_parameters_name_the_field(factory, name):
    with pytest.raises(ValueError, match=name):
        factory()


def test_immutable():
    n = RangeDependentNoise()
    with pytest.raises(dataclasses.FrozenInstanceError):
        n.a = 0.5
    m = dataclasses.replace(n, snr0=100.0)
    assert m.snr0 == 100.0 and n.snr0 == 10.0


@pytest.mark.parametrize("vt", [True, False])
def test_sum_terms_fused_form_matches_coefficients_and_is_batch_independent(vt):
    rng = np.random.default_rng(4)
    fast = RangeDependentNoise(a=0.03, snr0=20.0, r0=800.0)
    slow = GenericRangeNoise(0.03, 20.0, 800.0)
    r = np.concatenate([rng.uniform(900, 3e4, 50), rng.uniform(1, 700, 50)])
    r2 = r * r
    c1, w1 = fast.sum_terms(r2, variance_term=vt)
    c2, w2 = slow.sum_terms(r2, variance_term=vt)  # base class: from information_terms
    np.testing.assert_allclose(c1, c2, rtol=1e-13)
    np.testing.assert_allclose(w1, w2, rtol=1e-13)
    # each element has the same bits alone, in an all-far, all-near or mixed array
    for k in (0, 75):
        alone = fast.sum_terms(r2[k : k + 1], variance_term=vt)
        same_side = fast.sum_terms(r2[:50] if k < 50 else r2[50:], variance_term=vt)
        j = k if k < 50 else k - 50
        for a, b, m in zip(alone, same_side, (c1, w1), strict=True):
            assert a[0] == b[j] == m[k]
    c3, w3 = ConstantNoise(sigma=0.1).sum_terms(r2)
    np.testing.assert_allclose(c3, 1 / (0.01 * r2))
    np.testing.assert_allclose(w3, -c3 / r2)
