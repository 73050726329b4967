"""Dryden gust: mean, variance and autocorrelation match the first-order filter's theory."""

import numpy as np
import pytest

from aoaswarm.dynamics.wind import DrydenWind, dryden_sequence


def test_dryden_statistics_match_theory():
    wind = DrydenWind(scale_length=533.0, airspeed=100.0)
    a = wind.coefficient(1.0)
    assert a == pytest.approx(np.exp(-100.0 / 533.0))
    # 4000 independent sequences of 40 steps (stationary from the start)
    n_seq, n_steps = 4000, 40
    v = dryden_sequence(wind, n_steps, n_seq, dt=1.0, rng=np.random.default_rng(7))
    # every time k has the stationary law N(0, 1): check at k = 0, 20, 39 over the sequences.
    # Tolerances: std error of a mean of n = 4000 unit normals is 1/sqrt(n) = 0.0158, of the
    # variance sqrt(2/n) = 0.0224; 4.5 standard errors keep the false-alarm rate < 1e-5.
    se_mean, se_var = 1 / np.sqrt(n_seq), np.sqrt(2 / n_seq)
    for k in (0, 20, 39):
        assert abs(v[k].mean()) < 4.5 * se_mean
        assert abs(v[k].var() - 1.0) < 4.5 * se_var
    # autocorrelation a^l at lags 1, 2, 5: with mean 0 and variance 1 known, the estimate is
    # mean(x * y) over the pairs (v_k, v_k+l); Var(x y) = 1 + rho^2 for a standard bivariate
    # normal pair. Pairs within one sequence are dependent, so count one pair per sequence
    # (n = n_seq, conservative): tolerance 4.5 sqrt((1 + rho^2) / n_seq) ~ 0.09.
    for lag in (1, 2, 5):
        x, y = v[:-lag].ravel(), v[lag:].ravel()
        rho = a**lag
        assert abs(np.mean(x * y) - rho) < 4.5 * np.sqrt((1 + rho**2) / n_seq)
    # and the pooled estimate sees the decay: lag 5 clearly below lag 1
    assert np.mean(v[:-5] * v[5:]) < np.mean(v[:-1] * v[1:]) - 0.2


def test_dryden_sequence_recursion_and_validation():
    wind = DrydenWind(scale_length=100.0, airspeed=50.0)
    v = dryden_sequence(wind, 5, (2,), dt=0.5, rng=np.random.default_rng(0))
    w = np.random.default_rng(0).standard_normal((5, 2))
    a = np.exp(-0.25)
    ref = [w[0]]
    for k in range(1, 5):
        ref.append(a * ref[-1] + np.sqrt(1 - a * a) * w[k])
    np.testing.assert_allclose(v, ref)
    with pytest.raises(ValueError, match="scale_length"):
        DrydenWind(scale_length=-1.0)
    with pytest.raises(ValueError, match="mean"):
        DrydenWind(mean=-1.0)
    with pytest.raises(ValueError, match="n_steps"):
        dryden_sequence(wind, 0, 1, dt=1.0, rng=np.random.default_rng(0))


def test_engine_wind_displaces_the_swarm(small3):
    from aoaswarm.sim import run_simulation

    sc = small3.with_updates(steps=30, runs=40)
    calm = run_simulation(sc)
    windy = run_simulation(sc.with_updates({"wind.enabled": True}))
    # the displacement beyond the commanded move is along psi = 45 deg with mean 20 m/s
    move = np.diff(windy.positions, axis=1)
    u = windy.headings[:, 1:]
    q = move - 100.0 * np.stack([np.cos(u), np.sin(u)], -1)
    np.testing.assert_allclose(q[..., 0], q[..., 1], atol=1e-8)  # along (1, 1)
    speed = q[..., 0] * np.sqrt(2.0)
    # mean 20, sd kappa = 10 per sample; 40 runs x 3 UAVs x 30 correlated steps: the mean of
    # the gust over that many samples has sd <= 10 / sqrt(120) (one independent draw per
    # sequence, conservative) = 0.91 m/s -> 4.5 sd = 4.1 m/s
    assert abs(speed.mean() - 20.0) < 4.1
    assert abs(speed.std() - 10.0) < 3.0
    assert not np.allclose(calm.positions, windy.positions)
