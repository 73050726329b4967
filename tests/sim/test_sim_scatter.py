"""The scatter of the samples in the loop: exact values, carried by the comms model, run
independence with every estimator that uses it, and no divergence from the paper's start."""

import numpy as np
import pytest

from aoaswarm.sim import estimation, merge_results, run_simulation, simulate_runs
from aoaswarm.sim.streams import RunStreams


def _spy(monkeypatch, name):
    calls = []
    orig = getattr(estimation.LoopEstimator, name)

    def f(self, sensors, bearings, mask=None, scatter=None):
        calls.append((sensors.copy(), bearings.copy(), mask, None if scatter is None else scatter))
        return orig(self, sensors, bearings, mask, scatter)

    monkeypatch.setattr(estimation.LoopEstimator, name, f)
    return calls


def test_scatter_is_that_of_the_run_s_own_samples(monkeypatch, small3):
    """At t = 0 the estimator gets S = sigma^2(r) (sum z^2 - N zbar^2) of the first M*N
    normals of each run's stream, the same statistic ``estimators.measure`` forms."""
    calls = _spy(monkeypatch, "start")
    sc = small3.with_updates(steps=1)
    run_simulation(sc)
    _, z, _, q = calls[0]
    M, N = sc.n_uavs, sc.noise.samples
    normals = RunStreams(sc.seed, np.arange(sc.runs), M * N, 2).next()[:, : M * N]
    normals = normals.reshape(sc.runs, M, N)
    r = np.hypot(*(np.asarray(sc.swarm.positions) - sc.emitter.position).T)
    var = sc.noise_model().variance(r)
    chi2 = (normals**2).sum(-1) - N * normals.mean(-1) ** 2
    np.testing.assert_allclose(q, var * chi2, rtol=1e-12)
    phi = np.arctan2(*(np.asarray(sc.emitter.position) - sc.swarm.positions).T[::-1])
    np.testing.assert_allclose(z, phi + np.sqrt(var) * normals.mean(-1), rtol=1e-12)


def test_scatter_travels_with_the_bearings(monkeypatch, small3):
    """Latency 1, distributed: what node (b, a) gets from UAV j at t is what UAV j itself
    had at t - 1 (its own, current scatter), where delivered."""
    calls = _spy(monkeypatch, "update")
    sc = small3.with_updates(
        {"comms.latency_steps": 1, "comms.loss_prob": 0.3, "estimator.distributed": True}
    )
    run_simulation(sc)
    B, M = sc.runs, sc.n_uavs
    own = np.eye(M, dtype=bool)
    checked = 0
    for t in range(2, len(calls)):
        q_now = calls[t][3].reshape(B, M, M)
        q_before = calls[t - 1][3].reshape(B, M, M)
        mask = calls[t][2].reshape(B, M, M) if calls[t][2] is not None else np.ones((B, M, M))
        sent = np.broadcast_to(q_before[:, own][:, None, :], (B, M, M))  # j's own at t - 1
        got = mask.astype(bool) & ~own
        np.testing.assert_array_equal(q_now[got], sent[got])
        checked += got.sum()
    assert checked > 100


@pytest.mark.parametrize("kind", ["ekf", "plkf", "ml"])
def test_runs_are_independent_of_the_chunk_with_the_scatter(small3, kind):
    """Bit-identical runs whatever chunk they are in, with the scatter, comms loss and
    latency (masks), distributed estimation (ML: compressed and blocked solves)."""
    sc = small3.with_updates(
        {
            "estimator.kind": kind,
            "comms.loss_prob": 0.3,
            "comms.latency_steps": 1,
            "estimator.distributed": True,
        }
    )
    whole = simulate_runs(sc, range(sc.runs))
    merged = merge_results([simulate_runs(sc, idx) for idx in ([4, 5], [0, 1, 2], [3])])
    for f in ("positions", "estimates", "position_cov", "local_estimates"):
        np.testing.assert_array_equal(getattr(merged, f), getattr(whole, f), err_msg=f)


def _final_errors(sc):
    res = run_simulation(sc)
    e = res.estimates[:, -1, :2] - res.emitter[:, -1]
    return np.hypot(e[:, 0], e[:, 1]), res


def test_no_divergence_from_the_paper_start():
    """paper-3uav, straight line, 100 runs x 40 steps: no run of the preset's EKF with the
    scatter ends farther than 5 km off (bound ~86 m; largest error measured 210-280 m over
    seeds 7-9). A true divergence rate of 5 % would pass with probability 0.95^100 = 0.6 %.
    Negative control: the EKF on mean bearings alone is that far off in 57-65 % of the runs
    at this step (asserted: more than 5 %)."""
    from aoaswarm.sim import preset

    sc = preset("paper-3uav").with_updates(runs=100, steps=40, seed=7)
    err, res = _final_errors(sc)
    assert np.count_nonzero(err > 5000.0) == 0, np.sort(err)[-5:]
    assert res.final_rmse < 3 * res.crlb_bound[-1]
    # NEES over runs at the last step: 95 % interval of chi2(200)/100 is [1.63, 2.41]
    # (measured 1.9-2.2 over seeds 7-9); asserted loosely, 1.5-3
    assert 1.5 < res.nees[-1] < 3.0, res.nees[-1]
    err0, _ = _final_errors(sc.with_updates({"estimator.scatter": False}))
    assert np.count_nonzero(err0 > 5000.0) > 5


@pytest.mark.parametrize("window", [0, 3])
def test_history_buffers_equal_the_concatenated_steps(window):
    """Growth past the steps hint, the window, a mask that appears midway (True before)."""
    rng = np.random.default_rng(0)
    h = estimation._History(window, steps_hint=2)
    steps = []
    for k in range(6):
        s, z, q = rng.normal(size=(4, 3, 2)), rng.normal(size=(4, 3)), rng.random((4, 3))
        m = None if k < 2 else rng.random((4, 3)) > 0.5
        steps.append((s, z, np.ones((4, 3), bool) if m is None else m, q))
        got = h.append(s, z, m, q)
        keep = steps[-window:] if window else steps
        for i, g in enumerate(got):
            if i == 2 and k < 2:
                assert g is None
                continue
            np.testing.assert_array_equal(g, np.concatenate([st[i] for st in keep], axis=1))
