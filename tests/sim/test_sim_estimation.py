"""Estimators in the loop: every kind runs, masks reach them, priors and errors."""

import numpy as np
import pytest

from aoaswarm.sim import run_simulation


@pytest.mark.parametrize("kind", ["ekf", "plkf", "ml", "ple", "bc_ple"])
def test_every_estimator_kind_runs(small3, kind):
    sc = small3.with_updates({"estimator.kind": kind, "steps": 8, "runs": 4})
    res = run_simulation(sc)
    assert res.estimates.shape == (4, 9, 2)
    assert np.all(np.isfinite(res.estimates))
    assert res.scenario.estimator.kind == kind


def test_ml_with_lost_bearings_solves_the_rest(small3):
    # a row with a lost bearing is solved on the received ones only
    from aoaswarm import estimators
    from aoaswarm.sim.estimation import LoopEstimator

    sc = small3.with_updates({"estimator.kind": "ml"})
    rng = np.random.default_rng(5)
    s = rng.uniform(-8000, -3000, (3, 3, 2))
    z = np.arctan2(-s[..., 1], -s[..., 0]) + rng.normal(0, 0.01, (3, 3))
    est = LoopEstimator(sc)
    x0, _ = est.start(s, z)
    s2 = s + np.array([300.0, 900.0])
    z2 = np.arctan2(-s2[..., 1], -s2[..., 0]) + rng.normal(0, 0.01, (3, 3))
    mask = np.ones((3, 3), bool)
    mask[1, 2] = False
    x1, _ = est.update(s2, z2, mask)
    S, Z = np.concatenate([s, s2], 1), np.concatenate([z, z2], 1)
    keep = np.array([True] * 5 + [False])
    kw = {"noise": sc.noise_model(), "samples": 50, "tol": est.ml_tol, "max_iter": est.ml_max_iter}
    ref = estimators.ml(S[1, keep], Z[1, keep], x0=x0[1], **kw)
    full = estimators.ml(S[0], Z[0], x0=x0[0], **kw)
    # both stop within tol standard deviations of the optimum; sums over a masked and a
    # subset array round differently, so allow 2 tol sd (largest sd) between them
    for x, r in ((x1[1], ref), (x1[0], full)):
        sd = np.sqrt(np.linalg.eigvalsh(r.cov)[-1])
        assert np.hypot(*(x - r.x)) <= 2 * est.ml_tol * sd + 1e-9
    assert np.hypot(*x1[1]) < 500.0  # and it is a sensible estimate of the origin


def test_batch_kinds_need_a_static_model(small2):
    sc = small2.with_updates(
        {"estimator.kind": "ml", "emitter.motion": "cv", "emitter.velocity": [1.0, 0.0]}
    )
    with pytest.raises(ValueError, match=r"estimator\.kind: 'ml' estimates a stationary emitter"):
        run_simulation(sc)


def test_gaussian_prior_is_used(small2):
    sc = small2.with_updates(
        {
            "estimator.prior": "gaussian",
            "estimator.prior_mean": [500.0, -300.0],
            "estimator.prior_std": 50.0,
            "steps": 2,
        }
    )
    res = run_simulation(sc)
    # a tight prior dominates the first (poor-geometry) bearings
    np.testing.assert_allclose(res.estimates[:, 0], [[500.0, -300.0]] * sc.runs, atol=60.0)
    with pytest.raises(ValueError, match=r"estimator\.prior_mean: is required"):
        small2.with_updates({"estimator.prior": "gaussian"})


def test_distributed_estimates_per_uav(small3):
    sc = small3.with_updates({"estimator.distributed": True, "comms.loss_prob": 0.5})
    res = run_simulation(sc)
    assert res.local_estimates.shape == (sc.runs, sc.steps + 1, 3, 2)
    # start exchange: every UAV starts from the same bearings
    np.testing.assert_array_equal(res.local_estimates[:, 0, 0], res.local_estimates[:, 0, 2])
    # then they differ (each UAV gets a different subset of the bearings)
    assert not np.allclose(res.local_estimates[:, -1, 0], res.local_estimates[:, -1, 2])
    # the reported estimate is the leader's own
    np.testing.assert_array_equal(res.estimates, res.local_estimates[:, :, 0])
