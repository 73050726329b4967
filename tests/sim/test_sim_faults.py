"""Fault injection (issue 17 item 5): lost UAV, comms blackout, biased / stuck bearing sensor."""

import numpy as np
import pytest

from aoaswarm.core.angles import wrap_pi
from aoaswarm.errors import InputError
from aoaswarm.planners.straight import StraightLinePlanner
from aoaswarm.sim import load_scenario, simulate_runs
from aoaswarm.sim.estimation import LoopEstimator
from aoaswarm.sim.faults import FaultsConfig


def _faulty(sc, **faults):
    return sc.with_updates({"faults": faults})


class _Recorder(StraightLinePlanner):
    """Straight-line planner that keeps every view it is given."""

    def __init__(self):
        super().__init__()
        self.views = []

    def plan(self, view, context, rng=None):
        self.views.append(view)
        return super().plan(view, context, rng)


def _bearings_seen(monkeypatch):
    """Record the (sensors, bearings, mask) every estimator call receives."""
    seen = []
    start, update = LoopEstimator.start, LoopEstimator.update

    def rec(fn):
        def wrapped(self, sensors, bearings, mask=None, scatter=None):
            seen.append((np.array(sensors), np.array(bearings), None if mask is None else mask))
            return fn(self, sensors, bearings, mask, scatter)

        return wrapped

    monkeypatch.setattr(LoopEstimator, "start", rec(start))
    monkeypatch.setattr(LoopEstimator, "update", rec(update))
    return seen


# -- configuration ---------------------------------------------------------------------
def test_faults_table_is_validated_with_the_field_named(small3):
    with pytest.raises(InputError, match=r"faults.lost\[0\].uav: must be <= M = 3, got 4"):
        _faulty(small3, lost=[{"uav": 4, "step": 3}])
    with pytest.raises(InputError, match="fusion node"):
        _faulty(small3, lost=[{"uav": 1, "step": 3}])  # comms.leader = 0
    with pytest.raises(InputError, match="stop"):
        _faulty(small3, blackout=[{"start": 5, "stop": 4}])
    with pytest.raises(InputError, match="unknown field"):
        _faulty(small3, lost=[{"uav": 2, "step": 3, "when": 1}])
    with pytest.raises(InputError, match="bias_deg"):
        _faulty(small3, sensor=[{"uav": 2, "kind": "bias"}])
    with pytest.raises(InputError, match="uav"):
        _faulty(small3, lost=[{"uav": 0, "step": 3}])
    with pytest.raises(InputError, match="listed twice"):
        _faulty(small3, lost=[{"uav": 2, "step": 3}, {"uav": 2, "step": 5}])


def test_faults_read_from_toml_and_written_back(tmp_path):
    p = tmp_path / "f.toml"
    p.write_text(
        "steps = 20\n[swarm]\n"
        "start = [[-9600.0, -5000.0], [-10000.0, -5000.0], [-10000.0, -5400.0]]\n"
        "[faults]\nlost = [{uav = 2, step = 6}]\nblackout = [{start = 3, stop = 4}]\n"
        'sensor = [{uav = 3, kind = "bias", bias_deg = 5.0}]\n'
    )
    sc = load_scenario(p)
    assert sc.faults.lost[0].uav == 2 and sc.faults.lost[0].step == 6
    assert sc.faults.blackout_at(4) and not sc.faults.blackout_at(5)
    assert sc.faults.sensor[0].bias_deg == 5.0 and sc.faults.sensor[0].step == 0
    again = tmp_path / "again.toml"
    again.write_text(sc.to_toml())
    assert load_scenario(again) == sc


def test_no_fault_and_a_fault_after_the_end_change_nothing(small3):
    sc = small3.with_updates({"comms.range_limited": False})  # perfect comms path
    a = simulate_runs(sc, range(3))
    b = simulate_runs(_faulty(sc, lost=[{"uav": 2, "step": 100}]), range(3))  # comms-state path
    np.testing.assert_array_equal(a.estimates, b.estimates)
    np.testing.assert_array_equal(a.positions, b.positions)


# -- lost UAV --------------------------------------------------------------------------
def test_lost_uav_is_frozen_unheard_and_inactive_in_the_view(small3, monkeypatch):
    k = 5
    sc = _faulty(small3, lost=[{"uav": 2, "step": k}])
    rec = _Recorder()
    seen = _bearings_seen(monkeypatch)
    res = simulate_runs(sc, range(4), planner=rec)
    p = res.positions
    # moves until t = k, then stays where it was at t = k; the others keep flying
    assert np.all(np.hypot(*(p[:, k] - p[:, k - 1])[:, 1].T) > 50.0)
    np.testing.assert_array_equal(p[:, k:, 1], np.broadcast_to(p[:, k, None, 1], p[:, k:, 1].shape))
    assert np.all(np.hypot(*(p[:, -1] - p[:, -2])[:, [0, 2]].reshape(-1, 2).T) > 50.0)
    # the planners' view marks it inactive from the decision at t = k on
    for t, v in enumerate(rec.views):
        assert v.active.shape == (4, 3)
        np.testing.assert_array_equal(v.active[:, 1], t < k)
        assert v.active[:, [0, 2]].all()
    # the estimator never uses its bearing from t = k on
    for t, (_, _, mask) in enumerate(seen):
        if t >= k:
            assert mask is not None and not mask[:, 1].any() and mask[:, [0, 2]].all()
    np.testing.assert_array_equal(sc.faults.active(sc.steps + 1, 3)[:, 1], np.arange(13) < k)


def test_lost_uav_bearing_has_no_influence(small3):
    k = 4
    lost = [{"uav": 3, "step": k}]
    a = simulate_runs(_faulty(small3, lost=lost), range(4))
    b = simulate_runs(
        _faulty(small3, lost=lost, sensor=[{"uav": 3, "kind": "bias", "step": k, "bias_deg": 9.0}]),
        range(4),
    )
    np.testing.assert_array_equal(a.estimates, b.estimates)


def test_lost_uav_with_distributed_estimation(small3):
    sc = _faulty(small3.with_updates({"estimator.distributed": True}), lost=[{"uav": 2, "step": 4}])
    res = simulate_runs(sc, range(3))
    assert np.all(np.isfinite(res.estimates))


# -- blackout --------------------------------------------------------------------------
def test_blackout_isolates_every_uav(small3, monkeypatch):
    k1, k2 = 4, 7
    sc = _faulty(small3, blackout=[{"start": k1, "stop": k2}])
    rec = _Recorder()
    seen = _bearings_seen(monkeypatch)
    res = simulate_runs(sc, range(3), planner=rec)
    for t, (_, _, mask) in enumerate(seen):
        if k1 <= t <= k2:  # the fusion node (UAV 1) hears only itself
            assert mask is not None and mask[:, 0].all() and not mask[:, 1:].any()
        else:
            assert mask is None or mask.all()
    # the leader's view of the others is frozen at the last message before the blackout
    for t in range(k1, k2 + 1):
        np.testing.assert_array_equal(rec.views[t].positions[:, 1:], res.positions[:, k1 - 1, 1:])
    np.testing.assert_array_equal(rec.views[k2 + 1].positions, res.positions[:, k2 + 1])
    # what the others measure during the blackout never reaches the estimate
    biased = _faulty(
        small3,
        blackout=[{"start": k1, "stop": k2}],
        sensor=[{"uav": 2, "kind": "bias", "step": k1, "bias_deg": 45.0}],
    )
    b = simulate_runs(biased, range(3))
    np.testing.assert_array_equal(res.estimates[:, : k2 + 1], b.estimates[:, : k2 + 1])
    assert not np.allclose(res.estimates[:, k2 + 1 :], b.estimates[:, k2 + 1 :])


# -- sensor faults ---------------------------------------------------------------------
def test_bias_and_stuck_sensor_bearings(small3, monkeypatch):
    seen = _bearings_seen(monkeypatch)
    simulate_runs(small3, range(3))
    clean = [z for _, z, _ in seen]
    seen.clear()
    sc = _faulty(small3, sensor=[{"uav": 2, "kind": "bias", "step": 3, "bias_deg": -7.5}])
    simulate_runs(sc, range(3))
    for t, (_, z, _) in enumerate(seen[:3]):  # identical before the fault (same positions)
        np.testing.assert_array_equal(z, clean[t])
    d = wrap_pi(seen[3][1] - clean[3])
    np.testing.assert_allclose(d[:, 1], np.deg2rad(-7.5), atol=1e-12)
    np.testing.assert_array_equal(d[:, [0, 2]], 0.0)
    seen.clear()
    simulate_runs(_faulty(small3, sensor=[{"uav": 3, "kind": "stuck", "step": 2}]), range(3))
    stuck = np.array([z[:, 2] for _, z, _ in seen])
    np.testing.assert_array_equal(stuck[:2], np.array(clean)[:2, :, 2])
    np.testing.assert_array_equal(stuck[2:], np.broadcast_to(stuck[2], stuck[2:].shape))
    assert not np.allclose(np.array(clean)[2:, :, 2], clean[2][:, 2])  # a working one moves


def test_empty_faults_config():
    f = FaultsConfig()
    assert f.empty and not f.affects_comms
    np.testing.assert_array_equal(f.active(3, 2), True)


def test_result_records_active_and_safety_leaves_the_lost_uav_out(small3, tmp_path):
    from aoaswarm.sim import load_results

    k = 4
    res = simulate_runs(_faulty(small3, lost=[{"uav": 2, "step": k}]), range(3))
    assert res.active.shape == (3, small3.steps + 1, 3)
    want = np.broadcast_to(np.arange(small3.steps + 1) < k, (3, small3.steps + 1))
    np.testing.assert_array_equal(res.active[:, :, 1], want)
    assert res.active[:, :, [0, 2]].all()
    p = tmp_path / "r.nc"
    res.save(p)
    np.testing.assert_array_equal(load_results(p).active, res.active)
    # a lost UAV parked inside R_l of the emitter is no safety violation after it is lost
    from aoaswarm.sim.safety import evaluate_safety

    pos = res.positions.copy()
    pos[:, k:, 1] = res.emitter[:, k:] + 10.0
    c = small3.constraint_set()
    masked = evaluate_safety(pos, res.emitter, c, active=res.active).step_flags("range_low")
    assert not masked[:, k + 1 :].any()
    assert evaluate_safety(pos, res.emitter, c).step_flags("range_low")[:, k + 1 :].all()
    assert simulate_runs(small3, range(3)).active is None
