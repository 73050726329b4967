"""Fisher information and CRLB (paper eqs. 3-15, DESIGN section 4)."""

import functools
import itertools
import warnings

import numpy as np
import pytest

from aoaswarm.core import fisher
from aoaswarm.core.angles import angle_diff, bearing
from aoaswarm.core.noise import ConstantNoise, RangeDependentNoise

NOISES = {
    "paper": RangeDependentNoise(),
    "other": RangeDependentNoise(a=0.05, snr0=3.0, r0=2500.0),
    "constant": ConstantNoise(sigma=0.02),
}


def random_scene(rng, m, batch=(), *, r_min=100.0, r_max=3.0e4, avoid=None):
    """Sensors at log-uniform ranges and uniform angles around a random emitter."""
    emitter = rng.uniform(-5e3, 5e3, (*batch, 2))
    r = np.exp(rng.uniform(np.log(r_min), np.log(r_max), (*batch, m)))
    if avoid is not None:  # keep finite differences off the kink of eq. 2 at r0
        r = np.where(np.abs(r / avoid - 1.0) < 1e-3, r * 1.01, r)
    a = rng.uniform(-np.pi, np.pi, (*batch, m))
    sensors = emitter[..., None, :] + np.stack([r * np.cos(a), r * np.sin(a)], axis=-1)
    return sensors, emitter


def fd_gaussian_fim(sensors, emitter, noise, samples, variance_term):
    r"""Gaussian FIM by central differences of the model itself.

    :math:`J = N [\partial\mu^T R^{-1} \partial\mu + \tfrac12 \mathrm{tr}(R^{-1}\partial_a R
    R^{-1}\partial_b R)]` with :math:`\mu_i = \phi_i(x)` and :math:`R = \mathrm{diag}\,
    \sigma^2(r_i(x))`, both differentiated numerically with respect to the emitter.
    """
    rng_min = np.min(np.hypot(*(emitter - sensors).T))
    step = 1e-5 * rng_min
    R = noise.variance(np.hypot(*(emitter - sensors).T))
    dmu, dR = [], []
    for k in range(2):
        e = np.zeros(2)
        e[k] = step
        mu_p, mu_m = bearing(sensors, emitter + e), bearing(sensors, emitter - e)
        dmu.append(angle_diff(mu_p, mu_m) / (2 * step))
        rp = np.hypot(*(emitter + e - sensors).T)
        rm = np.hypot(*(emitter - e - sensors).T)
        dR.append((noise.variance(rp) - noise.variance(rm)) / (2 * step))
    J = np.empty((2, 2))
    for a, b in itertools.product(range(2), repeat=2):
        J[a, b] = np.sum(dmu[a] * dmu[b] / R)
        if variance_term:
            J[a, b] += 0.5 * np.sum(dR[a] * dR[b] / R**2)
    return samples * J


@pytest.mark.parametrize("noise_name", sorted(NOISES))
@pytest.mark.parametrize("variance_term", [True, False])
@pytest.mark.parametrize("m", range(1, 9))
def test_fim_equals_finite_difference_gaussian_fim(m, variance_term, noise_name):
    noise = NOISES[noise_name]
    rng = np.random.default_rng(1000 * m + 10 * variance_term + len(noise_name))
    r0 = getattr(noise, "r0", None)
    for samples in (1, 7, 50):
        for _ in range(3):
            s, t = random_scene(rng, m, avoid=r0)
            J = fisher.fim(s, t, noise, samples=samples, variance_term=variance_term)
            Jfd = fd_gaussian_fim(s, t, noise, samples, variance_term)
            # relative to the matrix norm (off-diagonals may be ~0)
            assert np.linalg.norm(J - Jfd) <= 1e-7 * np.linalg.norm(Jfd)
            np.testing.assert_allclose(np.diag(J), np.diag(Jfd), rtol=1e-7)


def test_scenes_cover_both_sides_of_r0():
    # the FD test above must exercise sensors within and beyond r0 (else it proves less)
    rng = np.random.default_rng(5)
    s, t = random_scene(rng, 8, (200,))
    r = np.hypot(*(t[:, None, :] - s).transpose(2, 0, 1))
    assert (r < 1000).mean() > 0.2 and (r > 1000).mean() > 0.5


def explicit_fim(sensors, emitter, noise, samples, variance_term):
    """J = sum g u u^T + h v v^T with trigonometric unit vectors (DESIGN section 4)."""
    phi = bearing(sensors, emitter)
    r = np.hypot(*np.moveaxis(emitter[..., None, :] - sensors, -1, 0))
    g = samples / (noise.variance(r) * r * r)
    h = samples * noise.range_information(r) if variance_term else 0 * g
    u = np.stack([-np.sin(phi), np.cos(phi)], -1)
    v = np.stack([np.cos(phi), np.sin(phi)], -1)
    return np.einsum("...i,...ij,...ik->...jk", g, u, u) + np.einsum(
        "...i,...ij,...ik->...jk", h, v, v
    )


def assert_close_conditioned(actual, desired, J):
    """Relative error bound of 2x2 inverse/determinant formulas: ~eps * cond(J)."""
    rtol = 1e-14 * np.linalg.cond(J) + 1e-12
    assert np.all(np.abs(actual - desired) <= rtol * np.abs(desired))


def assert_matrix_close(actual, desired, rtol):
    """Per-matrix relative error in the Frobenius norm."""
    err = np.linalg.norm(actual - desired, axis=(-2, -1))
    assert np.all(err <= rtol * np.linalg.norm(desired, axis=(-2, -1)))


@pytest.mark.parametrize("variance_term", [True, False])
def test_cd_form_and_eqs_13_15_agree_with_the_matrix(variance_term):
    rng = np.random.default_rng(11)
    noise = NOISES["paper"]
    for m in range(2, 9):
        s, t = random_scene(rng, m, (40,))
        J = explicit_fim(s, t, noise, 50, variance_term)
        assert_matrix_close(
            fisher.fim(s, t, noise, samples=50, variance_term=variance_term), J, 1e-13
        )
        # c/d form, eq. 12, with the angles from atan2
        g, h, c, d, cos2, sin2 = fisher.coefficients(
            s, t, noise, samples=50, variance_term=variance_term
        )
        phi = bearing(s, t)
        np.testing.assert_allclose(cos2, np.cos(2 * phi), atol=1e-13)
        np.testing.assert_allclose(sin2, np.sin(2 * phi), atol=1e-13)
        np.testing.assert_allclose(c, g + h)
        np.testing.assert_allclose(d, h - g)
        C, X, Y = c.sum(-1), (d * np.cos(2 * phi)).sum(-1), (d * np.sin(2 * phi)).sum(-1)
        J12 = 0.5 * np.stack([np.stack([C + X, Y], -1), np.stack([Y, C - X], -1)], -2)
        assert_matrix_close(J12, J, 1e-13)
        # eq. 15 (trace) vs the matrix inverse
        tr = np.trace(np.linalg.inv(J), axis1=-2, axis2=-1)
        assert_close_conditioned(4 * C / (C**2 - X**2 - Y**2), tr, J)
        assert_close_conditioned(
            fisher.trace_crlb(s, t, noise, samples=50, variance_term=variance_term), tr, J
        )
        # eq. 13 is 4 det J (erratum 1)
        pair = sum(
            d[..., i] * d[..., j] * np.sin(phi[..., j] - phi[..., i]) ** 2
            for i in range(m)
            for j in range(i + 1, m)
        )
        eq13 = 4 * pair + C**2 - d.sum(-1) ** 2
        detJ = np.linalg.det(J)
        assert_close_conditioned(eq13 / 4, detJ, J)
        assert_close_conditioned(
            fisher.det_fim(s, t, noise, samples=50, variance_term=variance_term), detJ, J
        )


def test_criteria_match_numpy_linalg():
    rng = np.random.default_rng(12)
    s, t = random_scene(rng, 4, (30,))
    noise = NOISES["paper"]
    J = fisher.fim(s, t, noise, samples=3)
    inv = np.linalg.inv(J)
    want = {
        "trace": np.trace(inv, axis1=-2, axis2=-1),
        "det": np.linalg.det(inv),
        "max_eig": np.linalg.eigvalsh(inv)[..., -1],
    }
    sums = fisher.information_sums(s, t, noise, samples=3)
    for crit, w in want.items():
        np.testing.assert_allclose(fisher.criterion_of(J, crit), w, rtol=1e-9)
        np.testing.assert_allclose(fisher.criterion_from_sums(*sums, crit), w, rtol=1e-9)
    np.testing.assert_allclose(
        fisher.max_eig_crlb(s, t, noise, samples=3), want["max_eig"], rtol=1e-9
    )
    np.testing.assert_allclose(
        fisher.crlb(s, t, noise, samples=3), inv, rtol=1e-9, atol=1e-9 * np.abs(inv).max()
    )
    np.testing.assert_allclose(fisher.crlb_of(J), inv, rtol=1e-9, atol=1e-9 * np.abs(inv).max())
    np.testing.assert_allclose(fisher.det_of(J), np.linalg.det(J), rtol=1e-10)
    np.testing.assert_allclose(fisher.fim_from_sums(*sums), J, rtol=1e-14)


SINGULAR = {
    # collinear along +x: exact zeros
    "collinear_axis": (np.array([[1000.0, 0.0], [-3000.0, 0.0], [7000.0, 0.0]]), False),
    # collinear along a skew line: round-off, not exact
    "collinear_skew": (np.array([[3.0, 4.0], [-6.0, -8.0], [300.0, 400.0]]) * 700.0, False),
    # all within r0 (h = 0 even with the variance term), collinear
    "collinear_inside_r0": (np.array([[30.0, 40.0], [-60.0, -80.0]]), True),
    "one_sensor": (np.array([[5000.0, 2000.0]]), False),
    "one_sensor_inside_r0": (np.array([[500.0, 200.0]]), True),
}


@pytest.mark.parametrize("case", sorted(SINGULAR))
def test_singular_information_gives_inf_without_nan_or_warning(case):
    sensors, vt = SINGULAR[case]
    noise = NOISES["paper"]
    emitter = np.zeros(2)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        tr = fisher.trace_crlb(sensors, emitter, noise, variance_term=vt)
        me = fisher.max_eig_crlb(sensors, emitter, noise, variance_term=vt)
        J = fisher.fim(sensors, emitter, noise, variance_term=vt)
        P = fisher.crlb(sensors, emitter, noise, variance_term=vt)
        det = fisher.det_fim(sensors, emitter, noise, variance_term=vt)
        crits = [fisher.criterion_of(J, c) for c in fisher.CRITERIA]
        chunked = [
            fisher.evaluate(sensors[None], emitter[None], noise, variance_term=vt, kernel=k)
            for k in ("chunked", "compiled")
        ]
    assert tr == np.inf and me == np.inf and all(c[0] == np.inf for c in chunked)
    assert all(c == np.inf for c in crits)
    assert np.all(P == np.inf)
    assert det >= 0.0 and det <= 1e-12 * np.trace(J) ** 2
    assert not np.isnan(J).any()


def test_single_sensor_beyond_r0_with_variance_term_is_informative():
    # g along u, h along v: rank 2 (the range-dependent variance carries range information)
    tr = fisher.trace_crlb(np.array([[5000.0, 0.0]]), np.zeros(2), NOISES["paper"])
    assert np.isfinite(tr) and tr > 0


def test_singular_zero_matrix_and_unchecked_sensor_on_emitter():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert fisher.criterion_of(np.zeros((2, 2))) == np.inf
        assert np.all(fisher.crlb_of(np.zeros((3, 2, 2))) == np.inf)
        assert fisher.criterion_from_sums(0.0, 0.0, 0.0, "max_eig") == np.inf
        C, X, Y = fisher.information_sums(
            np.array([[0.0, 0.0], [10.0, 0.0]]), np.zeros(2), NOISES["paper"], check=False
        )
        assert fisher.criterion_from_sums(C, X, Y) == np.inf


BAD = [
    (dict(sensors=[[np.nan, 0.0]]), r"`sensors` contains NaN"),
    (dict(sensors=[[np.inf, 0.0]]), r"`sensors` contains NaN or inf"),
    (dict(emitter=[0.0, np.inf]), r"`emitter` contains NaN"),
    (dict(sensors=[[1.0, 2.0, 3.0]]), r"`sensors` must have shape \(\.\.\., M, 2\)"),
    (dict(sensors=[1.0, 2.0]), r"`sensors` must have shape"),
    (dict(emitter=[0.0, 1.0, 2.0]), r"`emitter` must have shape \(\.\.\., 2\)"),
    (dict(sensors=np.zeros((0, 2))), r"`sensors` must hold at least one sensor"),
    (dict(sensors=np.ones((3, 2, 2)), emitter=np.zeros((4, 2))), r"do not broadcast"),
    (dict(sensors=[["a", 1.0]]), r"`sensors` must be numeric"),
    (dict(samples=0), r"`samples` must be a positive integer"),
    (dict(samples=2.5), r"`samples`"),
    (dict(samples=True), r"`samples`"),
    (dict(samples="3"), r"`samples`"),
    (dict(samples=float("inf")), r"`samples`"),
    (dict(noise=0.01), r"`noise` must be a NoiseModel"),
    (dict(sensors=[[10.0, 0.0], [3.0, 4.0], [3.0, 4.0]]), r"`sensors` index 1 lies exactly on"),
]


@pytest.mark.parametrize(("kwargs", "match"), BAD)
@pytest.mark.parametrize(
    "func",
    [
        fisher.fim,
        fisher.crlb,
        fisher.trace_crlb,
        fisher.det_fim,
        fisher.max_eig_crlb,
        fisher.information_sums,
        fisher.coefficients,
        functools.partial(fisher.evaluate, kernel="chunked"),
        functools.partial(fisher.evaluate, kernel="compiled"),
        functools.partial(fisher.evaluate, kernel="compiled", output="sums"),
    ],
)
def test_bad_inputs_raise_value_error_naming_the_argument(func, kwargs, match):
    args = dict(sensors=[[10.0, 0.0], [0.0, 10.0]], emitter=[3.0, 4.0], noise=NOISES["paper"])
    args.update(kwargs)
    samples = args.pop("samples", 1)
    with pytest.raises(ValueError, match=match):
        func(args["sensors"], args["emitter"], args["noise"], samples=samples)


def test_sensor_on_emitter_names_sensor_and_batch_index():
    s = np.full((2, 3, 4, 2), 100.0)
    s[1, 2, 3] = 0.0
    for func in (
        fisher.fim,
        functools.partial(fisher.evaluate, kernel="chunked"),
        functools.partial(fisher.evaluate, kernel="compiled", output="det_fim"),
    ):
        with pytest.raises(ValueError, match=r"`sensors` index 3 \(batch index \(1, 2\)\)"):
            func(s, np.zeros(2), NOISES["paper"])


def test_bad_criterion_and_matrix_shapes():
    with pytest.raises(ValueError, match="`criterion`"):
        fisher.criterion_of(np.eye(2), "volume")
    with pytest.raises(ValueError, match="`criterion`"):
        fisher.criterion_from_sums(1.0, 0.0, 0.0, "trace_crlb")
    with pytest.raises(ValueError, match=r"`J` must have shape"):
        fisher.crlb_of(np.eye(3))
    with pytest.raises(ValueError, match="`chunk`"):
        fisher.evaluate(np.ones((1, 2)), np.zeros(2), NOISES["paper"], chunk=0)
    with pytest.raises(ValueError, match="`kernel`"):
        fisher.evaluate(np.ones((1, 2)), np.zeros(2), NOISES["paper"], kernel="gpu")
    with pytest.raises(ValueError, match="`output`"):
        fisher.evaluate(np.ones((1, 2)), np.zeros(2), NOISES["paper"], output="fim")


@pytest.mark.parametrize("m", [1, 3, 8, 13])
def test_batched_equals_looped_bit_for_bit(m):
    # reductions avoid BLAS, so a configuration gives identical bits in any batch
    rng = np.random.default_rng(21 + m)
    noise = NOISES["paper"]
    s, t = random_scene(rng, m, (3, 4))
    funcs = [fisher.fim, fisher.crlb, fisher.trace_crlb, fisher.det_fim, fisher.max_eig_crlb]
    for func in funcs:
        batched = func(s, t, noise, samples=9)
        for idx in np.ndindex(3, 4):
            np.testing.assert_array_equal(batched[idx], func(s[idx], t[idx], noise, samples=9))
    coeffs = fisher.coefficients(s, t, noise)
    for idx in np.ndindex(3, 4):
        for a, b in zip(coeffs, fisher.coefficients(s[idx], t[idx], noise), strict=True):
            np.testing.assert_array_equal(a[idx], b)
    # chunks of any size give the same bits as the whole batch
    flat_s, flat_t = s.reshape(12, m, 2), t.reshape(12, 2)
    whole = fisher.evaluate(flat_s, flat_t, noise, kernel="chunked", chunk=12)
    np.testing.assert_array_equal(
        fisher.evaluate(flat_s, flat_t, noise, kernel="chunked", chunk=5), whole
    )
    np.testing.assert_array_equal(fisher.evaluate(flat_s, flat_t, noise, kernel="compiled"), whole)
    np.testing.assert_array_equal(fisher.trace_crlb(flat_s, flat_t, noise), whole)
    # broadcasting: one swarm, many emitters; many swarms, one emitter
    many_t = rng.uniform(-1e3, 1e3, (6, 2))
    out = fisher.trace_crlb(s[0, 0], many_t, noise)
    assert out.shape == (6,)
    for k in range(6):
        assert out[k] == fisher.trace_crlb(s[0, 0], many_t[k], noise)
    assert fisher.fim(s, t[0, 0], noise).shape == (3, 4, 2, 2)


@pytest.mark.parametrize("criterion", fisher.CRITERIA)
def test_chunked_equals_unchunked(criterion):
    rng = np.random.default_rng(22)
    noise = NOISES["paper"]
    s, t = random_scene(rng, 8, (5, 301))
    want = fisher.criterion_from_sums(*fisher.information_sums(s, t, noise, samples=4), criterion)
    for chunk in (1, 64, 1000, 4096):
        for check in (True, False):
            got = fisher.evaluate(
                s, t, noise, samples=4, chunk=chunk, output=criterion, check=check, kernel="chunked"
            )
            assert got.shape == (5, 301)
            np.testing.assert_allclose(got, want, rtol=1e-12)
    got = fisher.evaluate(s[0, 0], t, noise, kernel="chunked")  # broadcast swarm over emitters
    np.testing.assert_allclose(got, fisher.trace_crlb(s[0, 0], t, noise), rtol=1e-12)


def test_unchecked_paths_equal_checked():
    rng = np.random.default_rng(23)
    s, t = random_scene(rng, 6, (50,))
    for noise in NOISES.values():
        for vt in (True, False):
            a = fisher.information_sums(s, t, noise, samples=5, variance_term=vt)
            b = fisher.information_sums(s, t, noise, samples=5, variance_term=vt, check=False)
            np.testing.assert_array_equal(a, b)
            ca = fisher.coefficients(s, t, noise, samples=5, variance_term=vt)
            cb = fisher.coefficients(s, t, noise, samples=5, variance_term=vt, check=False)
            for x, y in zip(ca, cb, strict=True):
                np.testing.assert_array_equal(x, y)


def test_samples_scale_information_linearly():
    rng = np.random.default_rng(24)
    s, t = random_scene(rng, 3, (10,))
    noise = NOISES["paper"]
    np.testing.assert_allclose(
        fisher.fim(s, t, noise, samples=50), 50 * fisher.fim(s, t, noise), rtol=1e-13
    )
    np.testing.assert_allclose(
        fisher.trace_crlb(s, t, noise, samples=50), fisher.trace_crlb(s, t, noise) / 50, rtol=1e-12
    )


def test_variance_term_adds_information():
    rng = np.random.default_rng(25)
    s, t = random_scene(rng, 3, (100,), r_min=1100.0)
    noise = NOISES["paper"]
    diff = fisher.fim(s, t, noise) - fisher.fim(s, t, noise, variance_term=False)
    # h v v^T is positive semi-definite and non-zero beyond r0
    assert np.all(np.linalg.eigvalsh(diff) >= -1e-18)
    assert np.all(np.trace(diff, axis1=-2, axis2=-1) > 0)
    assert np.all(
        fisher.trace_crlb(s, t, noise) < fisher.trace_crlb(s, t, noise, variance_term=False)
    )


def test_accumulate_with_prior():
    rng = np.random.default_rng(26)
    s, t = random_scene(rng, 3, (4, 6))  # 4 runs x 6 steps
    J = fisher.fim(s, t, NOISES["paper"], samples=50)
    prior = np.diag([1e-6, 2e-6])
    acc = fisher.accumulate(J, prior=prior)
    assert acc.shape == J.shape
    for b, k in np.ndindex(4, 6):
        np.testing.assert_allclose(acc[b, k], prior + J[b, : k + 1].sum(0), rtol=1e-13)
    np.testing.assert_allclose(fisher.accumulate(J)[:, -1], J.sum(1), rtol=1e-13)
    # per-run priors (4, 2, 2) broadcast along the step axis
    priors = np.eye(2) * rng.uniform(1e-6, 1e-5, (4, 1, 1))
    acc = fisher.accumulate(J, prior=priors)
    np.testing.assert_allclose(acc[2, 3], priors[2] + J[2, :4].sum(0), rtol=1e-13)
    # step axis first: (K, B, 2, 2) with axis=0
    accT = fisher.accumulate(np.swapaxes(J, 0, 1), prior=priors, axis=0)
    np.testing.assert_allclose(np.swapaxes(accT, 0, 1), acc, rtol=1e-13)
    # information only grows: the trajectory bound decreases monotonically
    tr = fisher.criterion_of(acc)
    assert np.all(np.diff(tr, axis=1) < 0)
    with pytest.raises(ValueError, match="`prior`"):
        fisher.accumulate(J, prior=[[np.nan, 0], [0, 1]])
    with pytest.raises(ValueError, match="`fims`"):
        fisher.accumulate(np.eye(2))
    with pytest.raises(ValueError, match="`axis`"):
        fisher.accumulate(J, axis=-1)
    with pytest.raises(ValueError, match="`prior`"):
        fisher.accumulate(J, prior=np.ones((3, 2, 2)))


def test_trace_crlb_chunked_is_a_deprecated_alias():
    rng = np.random.default_rng(24)
    s, t = random_scene(rng, 4, (40,))
    noise = NOISES["paper"]
    with pytest.deprecated_call():
        got = fisher.trace_crlb_chunked(s, t, noise, samples=3, chunk=7, criterion="max_eig")
    np.testing.assert_array_equal(got, fisher.max_eig_crlb(s, t, noise, samples=3))
