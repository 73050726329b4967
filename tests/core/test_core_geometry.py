"""Optimal static geometry: closed forms vs a numerical maximiser (DESIGN section 5)."""

import itertools

import numpy as np
import pytest

import aoaswarm as aw
from aoaswarm.core import fisher, geometry
from aoaswarm.core.noise import ConstantNoise, RangeDependentNoise

NOISE = RangeDependentNoise()
REL = 1e-9


def check_against_numeric(res, rng, n_starts=8):
    """Closed form == multi-start numeric maximum, and its angles attain it."""
    num = geometry.numeric_max_det(c=res.c, d=res.d, rng=rng, n_starts=n_starts)
    scale = max(res.det, 1e-300)
    assert abs(res.det - num.det) <= REL * scale, (res, num)
    attained = geometry.det_from_angles(res.c, res.d, res.angles)
    assert abs(attained - res.det) <= REL * scale
    assert res.angles[0] == 0.0
    assert np.all((res.angles > -np.pi / 2) & (res.angles <= np.pi / 2))
    return num


def range_sets(rng):
    """Hundreds of random range sets: clustered (often tight) and spread (often dominant)."""
    for k in range(360):
        m = int(rng.integers(1, 9))
        if k % 3 == 0:  # spread over 200 m .. 40 km: r^-4 makes one receiver dominate
            r = np.exp(rng.uniform(np.log(200.0), np.log(4e4), m))
        else:  # clustered within 25 % of a base range (inside and beyond r0)
            r = np.exp(rng.uniform(np.log(300.0), np.log(4e4))) * rng.uniform(1.0, 1.25, m)
        yield r, bool(rng.integers(2))


def test_closed_forms_reach_the_numeric_maximum_over_random_range_sets():
    rng = np.random.default_rng(2019)
    cases = {}
    for r, vt in range_sets(rng):
        res = geometry.optimal_angles(r, NOISE, variance_term=vt)
        check_against_numeric(res, rng)
        cases[res.case] = cases.get(res.case, 0) + 1
        # the closed form is also the best the FIM itself sees: place the receivers
        if r.size >= 2:
            sensors = -r[:, None] * np.stack([np.cos(res.angles), np.sin(res.angles)], -1)
            got = fisher.det_fim(sensors, np.zeros(2), NOISE, variance_term=vt)
            assert abs(got - res.det) <= 1e-8 * res.det
    # every closed form was exercised, many times
    assert set(cases) == set(geometry.CASES)
    assert min(cases.values()) >= 20, cases


@pytest.mark.parametrize(
    "lengths",
    [
        (1.0, 1.0, 1.5),  # paper's eq. 25 rejects it; the polygon inequality holds
        (1.5, 1.0, 1.0),
        (1.0, 1.5, 1.0),
        (1.0, 1.0, 2.0),  # degenerate triangle (boundary)
        (1.0, 1.0, 2.0 + 1e-6),  # just dominant
        (3.0, 4.0, 5.0),
        (1.0, 1.0, 1.0, 2.9),  # M = 4 tight, paper's test rejects (8.41 > 3)
        (1.0, 1.0, 1.0, 3.1),  # M = 4 dominant
        (5.0, 1.0, 1.0, 1.0, 1.0, 1.0),  # boundary, M = 6
        (2.0, 2.0, 2.0, 2.0, 2.0, 2.0, 2.0, 9.0),
        (0.0, 1.0, 1.0),  # a receiver without information on Z
        (0.0, 0.0, 0.0, 0.0),
    ],
)
@pytest.mark.parametrize("signs", ["neg", "mixed"])
def test_closed_forms_at_and_near_the_polygon_boundary(lengths, signs):
    rng = np.random.default_rng(7)
    d = -np.array(lengths)
    if signs == "mixed":
        d[::2] *= -1
    c = np.abs(d) + 0.25
    res = geometry.optimal_angles_cd(c, d)
    check_against_numeric(res, rng, n_starts=16)
    L = np.abs(d)
    assert res.tight == bool(L.max() <= L.sum() - L.max())


def test_paper_eq25_is_wrong_for_d_1_1_1p5():
    # |d| = (1, 1, 1.5) realised with ranges: ConstantNoise(sigma=1) has d_i = -1/r_i^2
    ranges = 1.0 / np.sqrt([1.0, 1.0, 1.5])
    res = geometry.optimal_angles(ranges, ConstantNoise(sigma=1.0))
    np.testing.assert_allclose(res.d, [-1.0, -1.0, -1.5], rtol=1e-12)
    assert res.tight and res.case == "triangle" and res.residual == 0.0
    C = res.c.sum()
    assert res.det == pytest.approx(C**2 / 4, rel=1e-12)
    num = check_against_numeric(res, np.random.default_rng(0), n_starts=16)
    assert num.residual < 1e-6
    # the paper's test says d_m^2 > sum of the others' squares: no tight frame, and its
    # eq. 20 geometry (m orthogonal to the rest) is strictly worse than the true optimum
    assert 1.5**2 > 1.0**2 + 1.0**2
    paper = geometry.det_from_angles(res.c, res.d, [0.0, 0.0, np.pi / 2])
    assert paper < num.det * (1 - 1e-3)


def test_m3_eq19_magnitudes_and_opposite_signs():
    rng = np.random.default_rng(19)
    n = 0
    while n < 40:
        d = -rng.uniform(0.2, 2.0, 3)
        if np.abs(d).max() > np.abs(d).sum() - np.abs(d).max():
            continue
        n += 1
        res = geometry.optimal_angles_cd(np.abs(d) + 1.0, d)
        d1, d2, d3 = d
        phi12 = abs(0.5 * np.arccos((d3**2 - d2**2 - d1**2) / (2 * d1 * d2)))
        phi13 = abs(0.5 * np.arccos((d2**2 - d1**2 - d3**2) / (2 * d1 * d3)))
        assert abs(res.angles[1]) == pytest.approx(phi12, abs=1e-12)
        assert abs(res.angles[2]) == pytest.approx(phi13, abs=1e-12)
        # erratum 3: phi_2 and phi_3 on opposite sides of phi_1
        assert np.sign(res.angles[1]) == -np.sign(res.angles[2])
        # the same magnitudes with equal signs are not optimal
        same = geometry.det_from_angles(res.c, res.d, [0.0, phi12, phi13])
        assert same < res.det * (1 - 1e-9)


def test_m2_orthogonal_for_equal_signs():
    for r in ([3000.0, 3000.0], [2000.0, 9000.0], [500.0, 800.0]):
        res = geometry.optimal_angles(r, NOISE)
        assert res.case == "pair"
        assert abs(res.angles[1]) == pytest.approx(np.pi / 2, abs=1e-12)
    assert geometry.optimal_angles([3000.0, 3000.0], NOISE).tight
    # d changes sign at r = r0 sqrt(snr0 / (2 a)) ~ 22.4 km: across it, aligned is optimal
    res = geometry.optimal_angles([5000.0, 40000.0], NOISE)
    assert res.d[0] < 0 < res.d[1]
    assert res.angles[1] == pytest.approx(0.0, abs=1e-12)
    check_against_numeric(res, np.random.default_rng(1))


@pytest.mark.parametrize("m", range(2, 9))
def test_equal_range_arrays_are_optimal(m):
    ranges = np.full(m, 4000.0)
    res = geometry.optimal_angles(ranges, NOISE)
    best = res.c.sum() ** 2 / 4
    assert res.det == pytest.approx(best, rel=1e-12)
    spacings = ["pi/M"] + (["2pi/M"] if m >= 3 else [])
    for spacing in spacings:
        phi = geometry.uniform_angular_array(m, spacing=spacing)
        assert phi[0] == 0.0
        np.testing.assert_allclose(np.diff(phi), (2 if spacing == "2pi/M" else 1) * np.pi / m)
        assert geometry.det_from_angles(res.c, res.d, phi) == pytest.approx(best, rel=1e-12)


def test_uniform_array_rejects_small_m_and_bad_spacing():
    with pytest.raises(ValueError, match="`m` must be >= 3"):
        geometry.uniform_angular_array(2)
    with pytest.raises(ValueError, match="`m` must be >= 2"):
        geometry.uniform_angular_array(1, spacing="pi/M")
    with pytest.raises(ValueError, match="`spacing`"):
        geometry.uniform_angular_array(4, spacing="pi/2")
    # M = 2 with 2pi/M spacing would be collinear: singular
    c, d = geometry.receiver_coefficients([4000.0, 4000.0], NOISE, variance_term=False)
    assert geometry.det_from_angles(c, d, [0.0, np.pi]) <= 1e-12 * (c.sum() ** 2 / 4)


def test_figs_2_and_3_maxima():
    s2 = geometry.det_surface(2)
    assert s2.max_det == 4.0
    assert s2.det.max() == pytest.approx(4.0, rel=1e-12)
    assert s2.det.shape == (s2.phi_b.size, s2.phi_a.size)
    c, d = np.full(2, 2.0), np.full(2, 1.0)
    # |phi_1 - phi_2| = 90 deg attains 4, whatever phi_1
    for p1 in np.radians([0.0, 17.0, 200.0]):
        assert geometry.det_from_angles(c, d, [p1, p1 + np.pi / 2]) == pytest.approx(4.0)
    assert geometry.det_from_angles(c, d, [0.0, np.pi / 3]) < 4.0
    for a, b in s2.maxima:
        assert abs(abs(a - b) % np.pi - np.pi / 2) < 1e-12
    s3 = geometry.det_surface(3)
    assert s3.max_det == 9.0 and s3.det.max() == pytest.approx(9.0, rel=1e-12)
    paper_pairs = {
        (60, 120),
        (60, 300),
        (120, 60),
        (120, 240),
        (240, 120),
        (240, 300),
        (300, 60),
        (300, 240),
    }
    found = {tuple(round(float(v)) for v in np.degrees(p)) for p in s3.maxima}
    assert found == paper_pairs
    c, d = np.full(3, 2.0), np.full(3, 1.0)
    for a, b in paper_pairs:
        assert geometry.det_from_angles(c, d, np.radians([0, a, b])) == pytest.approx(9.0)
    # the grid value at each listed pair is the maximum (2-degree grid hits them exactly)
    for a, b in paper_pairs:
        ia, ib = (
            int(np.argmin(abs(s3.phi_a - np.radians(a)))),
            int(np.argmin(abs(s3.phi_b - np.radians(b)))),
        )
        assert s3.det[ib, ia] == pytest.approx(9.0, rel=1e-12)


def test_corollary_3_shrinking_a_range_increases_det():
    rng = np.random.default_rng(3)
    for _ in range(300):
        m = int(rng.integers(2, 7))
        r = np.exp(rng.uniform(np.log(100.0), np.log(4e4), m))
        phi = rng.uniform(-np.pi, np.pi, m)
        k = int(rng.integers(m))
        r_new = r.copy()
        r_new[k] *= rng.uniform(0.3, 0.999)
        for vt in (True, False):
            before = geometry.det_from_angles(
                *geometry.receiver_coefficients(r, NOISE, variance_term=vt), phi
            )
            after = geometry.det_from_angles(
                *geometry.receiver_coefficients(r_new, NOISE, variance_term=vt), phi
            )
            same_side = (r[k] > NOISE.r0) == (r_new[k] > NOISE.r0)
            if vt and not same_side:
                continue  # see the exception below
            assert after > before


def test_corollary_3_fails_across_r0_with_the_variance_term():
    # h = 2/r^2 vanishes below r0 while g is continuous there: stepping from just above r0
    # to just below loses range information (a limitation of eq. 2's kink, not of the code)
    r = np.array([1000.0 * (1 + 1e-6), 1500.0])
    phi = np.array([0.0, np.pi / 2])
    r_new = np.array([1000.0 * (1 - 1e-6), 1500.0])
    d_before = geometry.det_from_angles(*geometry.receiver_coefficients(r, NOISE), phi)
    d_after = geometry.det_from_angles(*geometry.receiver_coefficients(r_new, NOISE), phi)
    assert d_after < d_before
    # without the variance term the corollary holds there too
    nv = dict(variance_term=False)
    assert geometry.det_from_angles(*geometry.receiver_coefficients(r_new, NOISE, **nv), phi) > (
        geometry.det_from_angles(*geometry.receiver_coefficients(r, NOISE, **nv), phi)
    )


def test_numeric_maximiser_batches_over_sets():
    rng = np.random.default_rng(8)
    r = np.exp(rng.uniform(np.log(2000.0), np.log(2600.0), (4, 5, 3)))
    batched = geometry.numeric_max_det(r, NOISE, rng=rng, n_starts=6)
    assert batched.det.shape == (4, 5) and batched.angles.shape == (4, 5, 3)
    for idx in np.ndindex(4, 5):
        want = geometry.optimal_angles(r[idx], NOISE).det
        assert batched.det[idx] == pytest.approx(want, rel=REL)
    assert np.all(batched.success)


def test_result_is_immutable_and_exported():
    res = aw.geometry.optimal_angles([3000.0, 3100.0, 3200.0], NOISE)
    assert aw.geometry is geometry
    with pytest.raises(AttributeError):
        res.det = 1.0
    with pytest.raises(ValueError):
        res.angles[0] = 1.0
    np.testing.assert_allclose(res.angles_deg, np.degrees(res.angles))


@pytest.mark.parametrize(
    ("call", "match"),
    [
        (lambda: geometry.optimal_angles([1000.0, -5.0], NOISE), "`ranges`"),
        (lambda: geometry.optimal_angles([1000.0, np.nan], NOISE), "`ranges`"),
        (lambda: geometry.optimal_angles([[1000.0, 2000.0]], NOISE), "`ranges`"),
        (lambda: geometry.optimal_angles([], NOISE), "`ranges`"),
        (lambda: geometry.optimal_angles([1000.0], "noise"), "`noise`"),
        (lambda: geometry.optimal_angles_cd([1.0, 1.0], [2.0, 0.0]), "`c`"),
        (lambda: geometry.optimal_angles_cd([1.0, 1.0], [0.5]), "`c` and `d`"),
        (lambda: geometry.det_from_angles([1.0], [0.5], [np.inf]), "`angles`"),
        (lambda: geometry.det_surface(4), "`m`"),
        (lambda: geometry.det_surface(2, d0=3.0), "`d0`"),
        (lambda: geometry.det_surface(2, n=1), "`n`"),
        (lambda: geometry.numeric_max_det([1000.0, 2000.0], NOISE, rng=1), "`rng`"),
        (lambda: geometry.numeric_max_det(rng=np.random.default_rng()), "either"),
        (lambda: geometry.numeric_max_det(c=[1.0], rng=np.random.default_rng()), "together"),
        (
            lambda: geometry.numeric_max_det([1.0], NOISE, n_starts=0, rng=np.random.default_rng()),
            "`n_starts`",
        ),
    ],
)
def test_bad_inputs(call, match):
    with pytest.raises(ValueError, match=match):
        call()


def test_numeric_maximiser_is_reproducible_and_never_beats_theory():
    r = [3000.0, 3300.0, 3100.0, 5000.0]
    a = geometry.numeric_max_det(r, NOISE, rng=np.random.default_rng(5))
    b = geometry.numeric_max_det(r, NOISE, rng=np.random.default_rng(5))
    assert a.det == b.det and np.array_equal(a.angles, b.angles)
    assert a.success and a.n_starts == 16 and a.n_iter > 0
    # the bound C^2/4 is never exceeded
    c, _ = geometry.receiver_coefficients(r, NOISE)
    assert a.det <= c.sum() ** 2 / 4 * (1 + 1e-12)
    for perm in itertools.permutations(range(4)):
        res = geometry.optimal_angles(np.array(r)[list(perm)], NOISE)
        assert res.det == pytest.approx(a.det, rel=REL)
