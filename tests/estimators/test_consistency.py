"""Bearing NIS and the per-sensor outlier flag (issue 17 item 5, estimators.consistency)."""

import numpy as np
import pytest
from scipy.stats import chi2

from aoaswarm.core.noise import ConstantNoise
from aoaswarm.errors import InputError
from aoaswarm.estimators.consistency import (
    FLAG_ALPHA,
    GATE_QUANTILE,
    WINDOW,
    bearing_nis,
    consistency_report,
)


def _tol(p, n, k=4.0):
    """k standard deviations of a binomial fraction with probability p over n trials."""
    return k * np.sqrt(p * (1 - p) / n)


def test_nis_closed_form_with_a_certain_estimate():
    noise = ConstantNoise(sigma=0.02)
    s = np.array([[[0.0, 0.0], [100.0, -50.0]]])
    x = np.array([[1000.0, 1000.0]])
    phi = np.arctan2(x[0, 1] - s[0, :, 1], x[0, 0] - s[0, :, 0])
    z = phi[None] + np.array([[0.01, -0.03]])
    d = bearing_nis(x, np.zeros((1, 2, 2)), s, z, noise, samples=4)
    np.testing.assert_allclose(d, np.array([[0.01, 0.03]]) ** 2 / (0.02**2 / 4), rtol=1e-9)


def test_nis_adds_the_estimate_covariance_along_the_bearing_gradient():
    noise = ConstantNoise(sigma=0.01)
    s = np.zeros((1, 1, 2))
    x = np.array([[0.0, 2000.0]])  # due north: the bearing gradient is (-1/r, 0)
    P = np.array([[[400.0**2, 0.0], [0.0, 1.0e6]]])  # range variance does not count
    z = np.array([[np.pi / 2 + 0.05]])
    d = bearing_nis(x, P, s, z, noise)
    S = (400.0 / 2000.0) ** 2 + 0.01**2
    np.testing.assert_allclose(d, [[0.05**2 / S]], rtol=1e-9)


def test_nis_is_chi2_1_for_a_consistent_estimate():
    rng = np.random.default_rng(5)
    n, M, N = 20000, 3, 10
    noise = ConstantNoise(sigma=0.02)
    truth = np.array([0.0, 0.0])
    s = np.array([[-9000.0, -4000.0], [-9500.0, -5000.0], [-9000.0, -6000.0]])
    s = np.broadcast_to(s, (n, M, 2))
    L = np.array([[150.0, 0.0], [60.0, 90.0]])
    P = np.broadcast_to(L @ L.T, (n, 2, 2))
    xh = truth + rng.standard_normal((n, 2)) @ L.T
    d = truth - s
    z = np.arctan2(d[..., 1], d[..., 0]) + 0.02 / np.sqrt(N) * rng.standard_normal((n, M))
    nis = bearing_nis(xh, P, s, z, noise, samples=N)
    assert nis.mean() == pytest.approx(1.0, abs=4 * np.sqrt(2.0 / (n * M)) + 0.01)
    rate = np.mean(nis > chi2.ppf(GATE_QUANTILE, 1))
    assert rate == pytest.approx(1 - GATE_QUANTILE, abs=_tol(1 - GATE_QUANTILE, n) + 0.001)


def test_nis_is_nan_where_not_tested_and_checks_shapes():
    noise = ConstantNoise(sigma=0.01)
    s = np.zeros((2, 2, 2))
    s[:, 1] = [10.0, 0.0]
    x = np.array([[0.0, 100.0], [0.0, 0.0]])  # run 1: on sensor 0
    P = np.stack([np.eye(2), np.full((2, 2), np.inf)])
    z = np.ones((2, 2))
    d = bearing_nis(x, P, s, z, noise, mask=np.array([[True, False], [True, True]]))
    assert np.isfinite(d[0, 0]) and np.isnan(d[0, 1]) and np.isnan(d[1]).all()
    with pytest.raises(InputError, match="expected"):
        bearing_nis(x[0], P, s, z, noise)


def _window_reference(nis, window, alpha):
    """Looped reference of the flag: first step whose last-`window`-tested-steps sum is high."""
    B, T, M = nis.shape
    first = np.full((B, M), -1)
    for b in range(B):
        for i in range(M):
            for t in range(T):
                if not np.isfinite(nis[b, t, i]):
                    continue
                vals = nis[b, max(0, t - window + 1) : t + 1, i]
                vals = vals[np.isfinite(vals)]
                if vals.sum() > chi2.isf(alpha, vals.size):
                    first[b, i] = t
                    break
    return first


def test_window_flag_equals_the_looped_reference():
    rng = np.random.default_rng(2)
    nis = rng.chisquare(1, (12, 60, 3)) * rng.choice([1.0, 4.0], (12, 1, 3))
    nis[rng.random(nis.shape) < 0.2] = np.nan
    rep = consistency_report(nis, window=5, flag_alpha=1e-3)
    np.testing.assert_array_equal(rep.first_flag, _window_reference(nis, 5, 1e-3))
    np.testing.assert_array_equal(rep.tested, np.isfinite(nis).sum(axis=1))
    gate = chi2.ppf(GATE_QUANTILE, 1)
    np.testing.assert_array_equal(rep.exceeded, np.nansum(nis > gate, axis=1))


def test_flag_false_alarms_and_a_faulty_sensor():
    rng = np.random.default_rng(3)
    B, T, M = 300, 150, 3
    nis = rng.chisquare(1, (B, T, M))
    nis[:, 0] = np.nan  # t = 0 is never tested
    clean = consistency_report(nis)
    # expected false flags: at most B * M * T * alpha = 0.14
    assert clean.flagged.sum() <= 1 and np.all(clean.culprit[clean.flagged.any(1)] >= 0)
    rate = clean.exceeded.sum() / clean.tested.sum()
    n = clean.tested.sum()
    assert rate == pytest.approx(1 - GATE_QUANTILE, abs=_tol(1 - GATE_QUANTILE, n))
    bad = nis.copy()
    bad[:, 40:, 1] *= 8.0  # sensor 2 (0-based 1) disagrees from step 40 on
    rep = consistency_report(bad)
    assert np.mean(rep.culprit == 1) >= 0.95
    f = rep.first_flag[:, 1]
    assert np.all((f >= 40) & (f < 40 + 3 * WINDOW))
    s = rep.summary()
    assert s["inconsistent_uavs"][0] == 2 and s["uavs"][1]["runs_culprit"] >= 0.95 * B
    assert s["flag_alpha"] == FLAG_ALPHA and s["applies"] is True
    assert "UAV 2" in rep.sentence()
    assert "none flagged" in consistency_report(nis[:5]).sentence()


def test_biased_estimators_are_not_flagged_and_say_why():
    nis = np.full((2, 20, 3), 500.0)
    rep = consistency_report(nis, kind="ple")
    assert not rep.flagged.any() and (rep.culprit == -1).all()
    s = rep.summary()
    assert s["applies"] is False and "ple" in s["why"] and s["inconsistent_uavs"] is None
    assert "not tested" in rep.sentence()
    assert consistency_report(nis, kind="ekf").flagged.all()
    with pytest.raises(InputError, match="nis"):
        consistency_report(nis[0])


def test_ekf_state_nis_first_bearing_equals_bearing_nis_and_is_chi2_1():
    from aoaswarm.estimators import EKF, PLKF

    rng = np.random.default_rng(8)
    B, N = 4000, 10
    noise = ConstantNoise(sigma=0.02)
    s = np.array([[-9000.0, -4000.0], [-9500.0, -5000.0], [-9000.0, -6000.0]])
    L = np.array([[300.0, 0.0], [100.0, 200.0]])
    P0 = L @ L.T
    x0 = rng.standard_normal((B, 2)) @ L.T  # the truth is the origin: a consistent prior
    d = -s
    z = np.arctan2(d[:, 1], d[:, 0]) + 0.02 / np.sqrt(N) * rng.standard_normal((B, 3))
    mask = np.ones((B, 3), bool)
    mask[:7, 1] = False
    ekf = EKF()
    st = ekf.update(ekf.initialize(x0, P0), s, z, noise, samples=N, mask=mask)
    ref = bearing_nis(
        x0, np.broadcast_to(P0, (B, 2, 2)), np.broadcast_to(s, (B, 3, 2)), z, noise, samples=N
    )
    np.testing.assert_allclose(st.nis[:, 0], ref[:, 0], rtol=1e-9, atol=1e-15)
    assert np.isnan(st.nis[:7, 1]).all() and np.isfinite(st.nis[7:]).all()
    # sequential innovations of a consistent filter are each chi^2_1
    tol = 4 * np.sqrt(2.0 / B) + 0.02
    assert np.nanmean(st.nis, axis=0) == pytest.approx(np.ones(3), abs=tol)
    assert PLKF().update(PLKF().initialize(x0, P0), s, z, noise, samples=N).nis.shape == (B, 3)
