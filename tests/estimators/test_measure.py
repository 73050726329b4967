"""measure(): shapes, seeding, one rng call, and the statistics of mean and scatter."""

import numpy as np
import pytest

import aoaswarm as aw
from aoaswarm.estimators import Measurement, measure

NOISE = aw.RangeDependentNoise()
S = np.array([[-4000.0, -3000.0], [3000.0, -4000.0], [500.0, 4500.0]])
X = np.array([200.0, 300.0])


def test_shapes_and_types():
    rng = np.random.default_rng(0)
    m = measure(np.broadcast_to(S, (7, 3, 2)), X, NOISE, samples=5, rng=rng, return_samples=True)
    assert isinstance(m, Measurement)
    assert m.mean.shape == m.scatter.shape == (7, 3)
    assert m.samples.shape == (7, 3, 5)
    assert m.n == 5
    assert measure(S, X, NOISE, samples=5, rng=rng).samples is None
    assert np.all((m.mean > -np.pi) & (m.mean <= np.pi))
    assert np.all((m.samples > -np.pi) & (m.samples <= np.pi))


def test_same_seed_same_measurement_and_one_rng_call():
    shape = (4, 3)
    m1 = measure(
        np.broadcast_to(S, (*shape[:1], 3, 2)), X, NOISE, samples=9, rng=np.random.default_rng(42)
    )
    m2 = measure(
        np.broadcast_to(S, (*shape[:1], 3, 2)), X, NOISE, samples=9, rng=np.random.default_rng(42)
    )
    np.testing.assert_array_equal(m1.mean, m2.mean)
    np.testing.assert_array_equal(m1.scatter, m2.scatter)
    # all normals come from one standard_normal call of shape (..., M, N)
    rng, ref = np.random.default_rng(7), np.random.default_rng(7)
    m = measure(np.broadcast_to(S, (4, 3, 2)), X, NOISE, samples=9, rng=rng)
    z = ref.standard_normal((4, 3, 9))
    phi = aw.angles.bearing(S, X)
    sd = NOISE.std(np.linalg.norm(X - S, axis=-1))
    np.testing.assert_allclose(m.mean, aw.angles.wrap_pi(phi + sd * z.mean(-1)), atol=1e-12)
    assert rng.standard_normal() == ref.standard_normal()


def test_samples_consistent_with_statistics():
    m = measure(S, X, NOISE, samples=20, rng=np.random.default_rng(3), return_samples=True)
    dev = aw.angles.angle_diff(m.samples, m.mean[..., None])  # unwrap about the mean
    np.testing.assert_allclose(dev.mean(-1), 0.0, atol=1e-12)
    np.testing.assert_allclose((dev**2).sum(-1), m.scatter, rtol=1e-9)


@pytest.mark.slow
def test_mean_and_scatter_distributions():
    """mean ~ N(phi, s^2/N), scatter/s^2 ~ chi2_{N-1}, checked with T = 20000 draws.

    Tolerances: 4 standard errors. For the mean error, se = s/sqrt(N T); for its variance
    (a chi-square sum) the relative se is sqrt(2/T). For scatter/s^2 the mean N-1 has se
    sqrt(2(N-1)/T) and the variance 2(N-1) has relative se ~ sqrt((2 + 12/(N-1))/T)
    (kurtosis of chi2).
    """
    T, N = 20000, 10
    m = measure(np.broadcast_to(S, (T, 3, 2)), X, NOISE, samples=N, rng=np.random.default_rng(5))
    phi = aw.angles.bearing(S, X)
    s2 = NOISE.variance(np.linalg.norm(X - S, axis=-1))
    e = aw.angles.angle_diff(m.mean, phi)
    assert np.all(np.abs(e.mean(0)) < 4 * np.sqrt(s2 / N / T))
    assert np.all(np.abs(e.var(0) / (s2 / N) - 1) < 4 * np.sqrt(2 / T))
    c = m.scatter / s2
    assert np.all(np.abs(c.mean(0) - (N - 1)) < 4 * np.sqrt(2 * (N - 1) / T))
    assert np.all(np.abs(c.var(0) / (2 * (N - 1)) - 1) < 4 * np.sqrt((2 + 12 / (N - 1)) / T))


def test_single_sample_has_zero_scatter():
    m = measure(S, X, NOISE, samples=1, rng=np.random.default_rng(1))
    np.testing.assert_array_equal(m.scatter, 0.0)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"samples": 0}, "samples"),
        ({"samples": 2.5}, "samples"),
        ({"rng": 3}, "rng"),
        ({"emitter": [np.nan, 0.0]}, "emitter"),
        ({"sensors": [[0.0, 0.0], [200.0, 300.0]]}, "lies exactly on the emitter"),
        ({"sensors": np.zeros((0, 2))}, "at least one sensor"),
        ({"noise": "loud"}, "noise"),
    ],
)
def test_bad_input_raises(kwargs, match):
    args = {
        "sensors": S,
        "emitter": X,
        "noise": NOISE,
        "samples": 5,
        "rng": np.random.default_rng(0),
    }
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        measure(args.pop("sensors"), args.pop("emitter"), args.pop("noise"), **args)
