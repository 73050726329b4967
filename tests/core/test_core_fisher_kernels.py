"""The Fisher kernels behind the public functions: choice, equality, speed ratios (issue 15)."""

import time

import numpy as np
import pytest
from test_core_fisher import NOISES, SINGULAR, random_scene

import aoaswarm.core._fisher_batch as batch_mod
from aoaswarm.core import fisher
from aoaswarm.core.noise import ConstantNoise, NoiseModel, RangeDependentNoise

OUTPUTS = ("trace", "det", "max_eig", "det_fim", "sums")


class SquareLawNoise(NoiseModel):
    """A user-defined model (no closed form in the compiled kernel): sigma^2 = k r^2."""

    def variance(self, r):
        return 1e-10 * np.asarray(r, dtype=np.float64) ** 2

    def dvariance_dr(self, r):
        return 2e-10 * np.asarray(r, dtype=np.float64)


def _all(out):
    return np.stack(out) if isinstance(out, tuple) else out


@pytest.mark.parametrize("noise_name", sorted(NOISES))
@pytest.mark.parametrize("m", [1, 2, 3, 5, 8, 13])
def test_compiled_and_chunked_kernels_equal_the_numpy_kernel_bit_for_bit(noise_name, m):
    # ranges 100 m - 30 km: both sides of r0, so both branches of the range-dependent model
    rng = np.random.default_rng(100 + m)
    s, t = random_scene(rng, m, (257,))
    noise = NOISES[noise_name]
    for vt in (True, False):
        for samples in (1, 50):
            for output in OUTPUTS:
                kw = dict(samples=samples, variance_term=vt, output=output)
                want = _all(fisher.evaluate(s, t, noise, kernel="numpy", **kw))
                for kernel in ("chunked", "compiled"):
                    got = _all(fisher.evaluate(s, t, noise, kernel=kernel, chunk=50, **kw))
                    np.testing.assert_array_equal(got, want, err_msg=f"{kernel} {output}")


@pytest.mark.parametrize("m", range(1, 10))
def test_compiled_offsets_block_transposes_every_tile_shape(m):
    # the 4 x 4 shuffle tiles, the leftover receivers (m % 4) and configurations (k % 4)
    from aoaswarm.core import _fisher_kernels as kern

    rng = np.random.default_rng(m)
    s, t = rng.normal(0.0, 1e4, (23, m, 2)), rng.normal(0.0, 1e4, (23, 2))
    for i0, k in ((0, 23), (0, 1), (3, 4), (5, 7), (16, 7), (2, 20)):
        xb, yb = np.full((m, 25), np.nan), np.full((m, 25), np.nan)
        kern._offsets_block(s, t, i0, k, xb, yb)
        sl = slice(i0, i0 + k)
        np.testing.assert_array_equal(xb[:, :k], (t[sl, None, 0] - s[sl, :, 0]).T)
        np.testing.assert_array_equal(yb[:, :k], (t[sl, None, 1] - s[sl, :, 1]).T)
        assert np.isnan(xb[:, k:]).all() and np.isnan(yb[:, k:]).all()  # nothing beyond k


def test_public_functions_give_the_same_bits_whichever_kernel_they_pick(monkeypatch):
    rng = np.random.default_rng(7)
    s, t = random_scene(rng, 6, (3, 50))
    noise = NOISES["paper"]
    funcs = (fisher.fim, fisher.crlb, fisher.trace_crlb, fisher.det_fim, fisher.max_eig_crlb)
    want = [f(s, t, noise, samples=5) for f in funcs]
    for chunk_min, compiled_min in ((1, 10**18), (10**18, 1)):
        monkeypatch.setattr(fisher, "CHUNK_MIN", chunk_min)
        monkeypatch.setattr(fisher, "COMPILED_MIN_EVALS", compiled_min)
        monkeypatch.setattr(fisher, "COMPILED_WARM_MIN_EVALS", compiled_min)
        for f, w in zip(funcs, want, strict=True):
            np.testing.assert_array_equal(f(s, t, noise, samples=5), w)


def test_kernel_choice(monkeypatch):
    paper = RangeDependentNoise()
    monkeypatch.setattr(batch_mod, "compiled_loaded", lambda: False)
    monkeypatch.setattr(batch_mod, "_numpy_evals", 0)
    assert fisher.kernel_for(1, 4, paper) == "numpy"  # small: not worth numba's import
    assert fisher.kernel_for(fisher.CHUNK_MIN, 8, paper) == "chunked"
    assert fisher.kernel_for(fisher.CHUNK_MIN - 1, 8, paper) == "numpy"
    big = fisher.COMPILED_MIN_EVALS // 8
    assert fisher.kernel_for(big, 8, paper) == "compiled"
    assert fisher.kernel_for(big, 8, ConstantNoise()) == "compiled"
    # a model without a closed form there stays on numpy
    assert fisher.kernel_for(big, 8, SquareLawNoise()) == "chunked"
    # the numpy work of this process counts: once it reaches the threshold, compile
    monkeypatch.setattr(batch_mod, "_numpy_evals", 0)
    half = fisher.COMPILED_MIN_EVALS // 2
    assert fisher.kernel_for(half // 8, 8, paper) == "chunked"
    assert fisher.kernel_for(half // 8 + 1, 8, paper) == "compiled"
    monkeypatch.setattr(batch_mod, "compiled_loaded", lambda: True)
    assert fisher.kernel_for(1, 1, paper) == "compiled"  # loaded: faster at every size
    assert fisher.kernel_for(1, 1, SquareLawNoise()) == "numpy"


def test_generic_noise_model_falls_back_to_numpy_with_kernel_compiled():
    rng = np.random.default_rng(8)
    s, t = random_scene(rng, 4, (30,))
    noise = SquareLawNoise()
    want = fisher.evaluate(s, t, noise, kernel="numpy")
    np.testing.assert_array_equal(fisher.evaluate(s, t, noise, kernel="compiled"), want)


@pytest.mark.parametrize("case", sorted(SINGULAR))
def test_compiled_singular_gives_inf_and_zero_det(case):
    sensors, vt = SINGULAR[case]
    noise = NOISES["paper"]
    batch_s = np.broadcast_to(sensors, (3, *sensors.shape))
    for output in ("trace", "det", "max_eig"):
        got = fisher.evaluate(
            batch_s, np.zeros(2), noise, variance_term=vt, output=output, kernel="compiled"
        )
        assert np.all(got == np.inf)
    det = fisher.evaluate(
        batch_s, np.zeros(2), noise, variance_term=vt, output="det_fim", kernel="compiled"
    )
    assert np.all(det >= 0.0) and np.all(np.isfinite(det))


def test_unchecked_compiled_sensor_on_emitter_gives_inf_silently():
    s = np.array([[[0.0, 0.0], [10.0, 0.0]], [[0.0, 5.0], [10.0, 0.0]]])
    got = fisher.evaluate(s, np.zeros(2), NOISES["paper"], kernel="compiled", check=False)
    assert got[0] == np.inf and np.isfinite(got[1])
    with pytest.raises(ValueError, match=r"`sensors` index 0 \(batch index \(0,\)\)"):
        fisher.evaluate(s, np.zeros(2), NOISES["paper"], kernel="compiled")


def _best(fn, n):
    # CPU time of this (single-threaded) process: less sensitive to other jobs than wall
    best = np.inf
    for _ in range(n):
        t0 = time.process_time()
        fn()
        best = min(best, time.process_time() - t0)
    return best


def _paired_best(fns, rounds=7):
    """Best time of each function over ``rounds`` interleaved rounds (robust to load)."""
    for fn in fns:
        fn()
    best = [np.inf] * len(fns)
    for _ in range(rounds):
        for i, fn in enumerate(fns):
            best[i] = min(best[i], _best(fn, 1))
    return best


@pytest.fixture(scope="module")
def big_batch():
    # 400k configurations x 8 receivers, random geometry, paper noise (issue 15)
    from aoaswarm.experiments.bench import _scene

    return _scene(np.random.default_rng(0), 400_000, 8)


@pytest.mark.slow
def test_public_trace_crlb_at_least_0p9x_its_chunked_kernel(big_batch):
    s, t = big_batch
    noise = RangeDependentNoise()
    pub, chunked = _paired_best(
        [
            lambda: fisher.trace_crlb(s, t, noise, samples=50),
            lambda: fisher.evaluate(s, t, noise, samples=50, kernel="chunked"),
        ]
    )
    assert chunked / pub >= 0.9, (pub, chunked)


@pytest.mark.slow
def test_compiled_trace_crlb_at_least_3x_the_chunked_numpy_kernel(big_batch):
    # issue 15's ratio target; 3.9-6.3x measured on the 2-core AMD EPYC VM (BENCHMARKS.md)
    s, t = big_batch
    noise = RangeDependentNoise()
    compiled, chunked = _paired_best(
        [
            lambda: fisher.evaluate(s, t, noise, samples=50, kernel="compiled"),
            lambda: fisher.evaluate(s, t, noise, samples=50, kernel="chunked"),
        ]
    )
    assert chunked / compiled >= 3.0, f"{chunked / compiled:.2f}x ({compiled=}, {chunked=})"
