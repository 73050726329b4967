"""Results: metrics from the per-run arrays, NetCDF round trip, interruption keeps steps."""

import json

import numpy as np
import pytest

from aoaswarm.core import fisher
from aoaswarm.core.angles import wrap_pi
from aoaswarm.planners.straight import StraightLinePlanner
from aoaswarm.sim import SimulationInterrupted, load_results, run_simulation, simulate_runs


def test_metrics_match_their_definitions(small3):
    res = run_simulation(small3.with_updates({"noise.variance_term": True}))
    K = res.steps
    err2 = ((res.estimates[..., :2] - res.emitter) ** 2).sum(-1)
    np.testing.assert_allclose(res.rmse, np.sqrt(err2.mean(0))[1:])
    assert res.rmse.shape == (K,) and res.final_rmse == res.rmse[-1]
    # CRLB bound: information accumulated along each true path
    sc = res.scenario
    J = fisher.fim(res.positions, res.emitter, sc.noise_model(), samples=50, variance_term=True)
    tr = fisher.criterion_of(np.cumsum(J, axis=1), "trace")
    np.testing.assert_allclose(res.crlb_bound, np.sqrt(tr.mean(0))[1:], rtol=1e-12)
    # subtended angles, pairs (1,2), (1,3), (2,3)
    phi = np.arctan2(*(res.emitter[:, :, None] - res.positions).transpose(3, 0, 1, 2)[::-1])
    pairs = [(0, 1), (0, 2), (1, 2)]
    sub = np.stack([np.abs(wrap_pi(phi[..., i] - phi[..., j])) for i, j in pairs], -1)
    np.testing.assert_allclose(res.subtended, sub.mean(0)[1:])
    assert res.subtended.shape == (K, 3) and np.all(res.subtended <= np.pi)
    # NEES of the position
    e = res.estimates[..., :2] - res.emitter
    nees = np.einsum("...i,...ij,...j->...", e, np.linalg.inv(res.position_cov), e)
    np.testing.assert_allclose(res.nees, nees.mean(0)[1:], rtol=1e-9)
    assert res.decision_time_s > 0 and res.decision_time.shape == (K,)


def test_cv_bound_equals_the_trajectory_fim(small2):
    # deterministic CV: J_acc(k) = F^-T J_acc(k-1) F^-1 + J_pos(k) is the FIM of the state at
    # k from all bearings so far; check it against the FIM of the initial state, mapped.
    sc = small2.with_updates(
        {"emitter.motion": "cv", "emitter.velocity": [8.0, 3.0], "steps": 8, "runs": 2}
    )
    res = run_simulation(sc)
    noise = sc.noise_model()
    for b in range(2):
        J0 = np.zeros((4, 4))  # information on the state at time 0
        for t in range(sc.steps + 1):
            Jp = fisher.fim(res.positions[b, t], res.emitter[b, t], noise, samples=50)
            G = np.hstack([np.eye(2), t * np.eye(2)])  # position(t) = G x(0)
            J0 += G.T @ Jp @ G
            if t >= 2:
                Finv = np.eye(4)
                Finv[0, 2] = Finv[1, 3] = -t  # x(0) = F^-t x(t)
                Jt = Finv.T @ J0 @ Finv
                ref = np.trace(np.linalg.inv(Jt)[:2, :2])
                assert res.crlb_trace[b, t] == pytest.approx(ref, rel=1e-6)


def test_results_file_round_trips(tmp_path, small3):
    sc = small3.with_updates({"estimator.distributed": True, "comms.loss_prob": 0.1})
    path = tmp_path / "r" / "res.nc"
    res = run_simulation(sc, results_path=path)
    back = load_results(path)
    assert back.scenario == res.scenario and back.seed == res.seed
    assert back.planner == "straight" and not back.interrupted
    for f in ("positions", "headings", "estimates", "position_cov", "emitter", "crlb_trace"):
        np.testing.assert_array_equal(getattr(back, f), getattr(res, f))
    np.testing.assert_array_equal(back.local_estimates, res.local_estimates)
    np.testing.assert_array_equal(back.violations.pair, res.violations.pair)
    np.testing.assert_array_equal(back.rmse, res.rmse)
    ds = res.to_dataset()
    assert {"run", "step", "uav", "xy"} <= set(ds.dims)
    assert ds.sizes["step"] == sc.steps + 1 and ds.sizes["uav"] == 3
    assert json.loads(ds.attrs["scenario"])["swarm"]["speed"] == 100.0
    assert ds.attrs["seed"] == sc.seed and ds.attrs["aoaswarm_version"]
    import xarray as xr

    with xr.open_dataset(path, engine="h5netcdf") as raw:
        assert list(raw["pair"].values) == ["1-2", "1-3", "2-3"]


def test_load_results_errors(tmp_path):
    with pytest.raises(ValueError, match="no results file"):
        load_results(tmp_path / "missing.nc")
    bad = tmp_path / "bad.nc"
    bad.write_text("not netcdf")
    with pytest.raises(ValueError, match="not an aoaswarm results file"):
        load_results(bad)


class _InterruptAt(StraightLinePlanner):
    def __init__(self, n):
        super().__init__()
        self.n, self.calls = n, 0

    def plan(self, view, context, rng):
        self.calls += 1
        if self.calls == self.n:
            raise KeyboardInterrupt
        return super().plan(view, context, rng)


def test_interrupt_keeps_the_finished_steps(tmp_path, small2):
    full = simulate_runs(small2, range(small2.runs))
    path = tmp_path / "part.nc"
    with pytest.raises(SimulationInterrupted) as exc:
        run_simulation(small2, planner=_InterruptAt(6), results_path=path)
    part = exc.value.result
    # the 6th decision (t = 5) raised: times 0..5 (5 decisions) are kept
    assert part.interrupted and part.steps == 5
    np.testing.assert_array_equal(part.positions, full.positions[:, :6])
    back = load_results(path)
    assert back.interrupted and back.steps == 5
    np.testing.assert_array_equal(back.estimates, full.estimates[:, :6])
    np.testing.assert_array_equal(back.rmse, full.rmse[:5])
    first = simulate_runs(small2, [0], planner=_InterruptAt(1))  # only the start estimate
    assert first.interrupted and first.steps == 0 and first.rmse.size == 0
