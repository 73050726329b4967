"""Safety metrics on the true paths (DESIGN section 12): closed forms vs dense sampling,
segments that violate between fine endpoints, batched == looped, tolerance, lost UAVs,
results file and merge."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from aoaswarm.dynamics.constraints import Constraints
from aoaswarm.sim import (
    evaluate_safety,
    load_results,
    merge_results,
    run_simulation,
    simulate_runs,
)
from aoaswarm.sim.safety import KINDS, segment_min_distance

C = Constraints()  # R_l 1 km, R_h 20 km, c_l 200 m, c_h 20 km
coord = st.floats(-2000.0, 2000.0, allow_nan=False, allow_infinity=False)
S = np.linspace(0.0, 1.0, 4001)


def _dense_min(d0, d1):
    """Sampled closest approach and the sampling error bound |delta| / (2 (n - 1))."""
    d = d0[..., None, :] + S[:, None] * (d1 - d0)[..., None, :]
    err = np.linalg.norm(d1 - d0, axis=-1) / (2 * (S.size - 1))
    return np.linalg.norm(d, axis=-1).min(-1), err


@settings(max_examples=200, deadline=None)
@given(arrays(np.float64, (2, 2), elements=coord))
def test_closest_approach_matches_dense_sampling(d):
    got = segment_min_distance(d[0], d[1])
    dense, err = _dense_min(d[0], d[1])
    # the closed form is a minimum (never above a sample) and within the sampling error
    assert got <= dense + 1e-9
    assert dense - got <= err + 1e-9
    assert got <= min(np.linalg.norm(d[0]), np.linalg.norm(d[1])) + 1e-12


def test_closest_approach_degenerate_and_through_origin():
    assert segment_min_distance([3.0, 4.0], [3.0, 4.0]) == 5.0  # no relative motion
    assert segment_min_distance([-5.0, 0.0], [5.0, 0.0]) == 0.0  # passes through
    assert segment_min_distance([1.0, 1.0], [2.0, 3.0]) == pytest.approx(np.sqrt(2.0))


def _dense_steps(pos, emit):
    """Per-step extremes by dense sampling of every segment (and the errors allowed)."""
    M = pos.shape[2]
    s = np.linspace(0.0, 1.0, 801)[:, None, None, None, None]
    p = pos[:, :-1] + s * (pos[:, 1:] - pos[:, :-1])  # (S, B, K, M, 2)
    e = emit[:, :-1] + s[..., 0, :, :] * (emit[:, 1:] - emit[:, :-1])  # (S, B, K, 2)
    rng = np.linalg.norm(p - e[..., None, :], axis=-1)  # (S, B, K, M)
    i, j = np.triu_indices(M, k=1)
    pair = np.linalg.norm(p[..., i, :] - p[..., j, :], axis=-1)
    step_r = np.linalg.norm(pos - emit[:, :, None], axis=-1)
    step_p = np.linalg.norm(pos[:, :, i] - pos[:, :, j], axis=-1)

    def join(first, seg):
        return np.concatenate([first[:, :1], seg], axis=1)

    # error of the sampled minimum: relative motion of one step / (2 * 800)
    vmax = 2 * np.abs(np.diff(pos, axis=1)).max(initial=0) + np.abs(np.diff(emit, axis=1)).max(
        initial=0
    )
    err = 2.0 * vmax / 1600 + 1e-9
    return {
        "min_range": join(step_r.min(-1), rng.min(axis=(0, 3))),
        "max_range": join(step_r.max(-1), rng.max(axis=(0, 3))),
        "min_pair": join(step_p.min(-1), pair.min(axis=(0, 3))),
        "max_pair": join(step_p.max(-1), pair.max(axis=(0, 3))),
    }, err


@settings(max_examples=40, deadline=None)
@given(
    st.integers(1, 3),
    st.integers(1, 4),
    st.integers(2, 4),
    st.integers(0, 2**32 - 1),
    st.booleans(),
)
def test_step_extremes_match_dense_sampling(B, K, M, seed, moving):
    rng = np.random.default_rng(seed)
    pos = rng.uniform(-1500.0, 1500.0, (B, 1, M, 2)) + np.cumsum(
        rng.uniform(-400.0, 400.0, (B, K + 1, M, 2)), axis=1
    )
    emit = rng.uniform(-300.0, 300.0, (B, 1, 2)) + (
        np.cumsum(rng.uniform(-50.0, 50.0, (B, K + 1, 2)), axis=1) if moving else 0.0
    )
    emit = np.broadcast_to(emit, (B, K + 1, 2))
    sf = evaluate_safety(pos, emit, C)
    want, err = _dense_steps(pos, emit)
    for name, got in (
        ("min_range", sf.step_min_range_m),
        ("min_pair", sf.step_min_pair_distance_m),
    ):
        assert np.all(got <= want[name] + 1e-9)
        assert np.all(want[name] - got <= err)
    # the farthest point of a segment is an endpoint: exact
    np.testing.assert_allclose(sf.step_max_range_m, want["max_range"], rtol=1e-12)
    np.testing.assert_allclose(sf.step_max_pair_distance_m, want["max_pair"], rtol=1e-12)
    np.testing.assert_allclose(sf.min_range_m, sf.step_min_range_m.min(1))


def _crossing():
    """Two UAVs crossing at 100 m per step: 205.9 m apart at both steps, 180 m halfway;
    emitter 5 km away. UAV 3 flies a 1.6 km step past the emitter (1204 m at both ends,
    900 m at the nearest point)."""
    emit = np.array([[5000.0, 0.0]])
    pos = np.array(
        [
            [[0.0, 0.0], [100.0, -180.0], [4200.0, -900.0]],
            [[100.0, 0.0], [0.0, -180.0], [5800.0, -900.0]],
        ]
    )[None]
    return pos, emit


def test_segment_violations_between_fine_endpoints():
    pos, emit = _crossing()
    r_end = np.linalg.norm(pos[0, :, 2] - emit[0], axis=-1)
    d_end = np.linalg.norm(pos[0, :, 0] - pos[0, :, 1], axis=-1)
    assert np.all(r_end > 1200.0) and np.all(d_end > 205.0)  # every step point is safe
    sf = evaluate_safety(pos, emit, C)
    assert sf.min_pair_distance_m[0] == pytest.approx(180.0)
    assert sf.min_range_m[0] == pytest.approx(900.0)
    np.testing.assert_array_equal(sf.violating, [[False, True]])
    assert {k: int(v[0]) for k, v in sf.counts.items()} == {
        "collision": 1,
        "range_low": 1,
        "range_high": 0,
        "comms": 0,
    }
    assert sf.first_violation.tolist() == [1]
    s = sf.summary()
    assert s == {
        "min_pair_distance_m": pytest.approx(180.0),
        "min_range_m": pytest.approx(900.0),
        "max_range_m": pytest.approx(np.linalg.norm(pos[0, :, :2] - emit[0], axis=-1).max()),
        "violating_runs": 1,
        "violating_run_steps": 0.5,
        "counts": {"collision": 1, "range_low": 1, "range_high": 0, "comms": 0},
    }
    # two UAVs passing through each other in one (long) step: distance 0 between them
    through = np.array([[[[-150.0, 0.0], [150.0, 0.0]], [[150.0, 0.0], [-150.0, 0.0]]]])
    sf = evaluate_safety(through, emit, C)
    assert sf.min_pair_distance_m[0] == 0.0 and sf.counts["collision"][0] == 1


def test_batched_equals_looped():
    rng = np.random.default_rng(5)
    B, K, M = 7, 30, 4
    pos = rng.uniform(-3000.0, 3000.0, (B, 1, M, 2)) + np.cumsum(
        rng.normal(0.0, 100.0, (B, K + 1, M, 2)), axis=1
    )
    emit = rng.uniform(-200.0, 200.0, (B, K + 1, 2))
    active = rng.random((B, K + 1, M)) > 0.1
    c = Constraints(c_high=4000.0, r_high=4000.0)
    whole = evaluate_safety(pos, emit, c, active=active)
    for b in range(B):
        one = evaluate_safety(pos[b : b + 1], emit[b : b + 1], c, active=active[b : b + 1])
        for f in ("step_min_pair_distance_m", "step_max_pair_distance_m"):
            np.testing.assert_array_equal(getattr(one, f), getattr(whole, f)[b : b + 1])
        for f in ("step_min_range_m", "step_max_range_m", "violating"):
            np.testing.assert_array_equal(getattr(one, f), getattr(whole, f)[b : b + 1])
        for k in KINDS:
            assert one.counts[k][0] == whole.counts[k][b]
    assert whole.violating_runs == sum(
        evaluate_safety(pos[b : b + 1], emit[b : b + 1], c, active=active[b : b + 1]).violating_runs
        for b in range(B)
    )
    # all four kinds occur in this crafted batch, so the counts are exercised
    assert all(whole.counts[k].sum() > 0 for k in KINDS)


def _one_violation(kind, x):
    """Two UAVs, one step, the emitter at (0, 30 km): only ``kind`` is off by ``x`` metres."""
    if kind == "collision":
        uavs = [[0.0, 20000.0], [200.0 - x, 20000.0]]
    elif kind == "comms":
        uavs = [[-10000.0 - x / 2, 30000.0], [10000.0 + x / 2, 30000.0]]
    elif kind == "range_low":
        uavs = [[0.0, 30000.0 - (1000.0 - x)], [9000.0, 21000.0]]
    else:
        uavs = [[0.0, 30000.0 - (20000.0 + x)], [9000.0, 21000.0]]
    return np.array([[uavs]]), np.array([[0.0, 30000.0]])


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize(
    ("excess", "tol", "flag"),
    [(0.9, 1.0, False), (1.1, 1.0, True), (0.9, 0.5, True), (0.4, 0.5, False)],
)
def test_tolerance(kind, excess, tol, flag):
    pos, emit = _one_violation(kind, excess)
    sf = evaluate_safety(pos, emit, C, tol_m=tol)
    assert bool(sf.violating[0, 0]) is flag
    assert int(sf.counts[kind][0]) == int(flag)
    assert sum(int(v[0]) for v in sf.counts.values()) == int(flag)
    assert evaluate_safety(pos, emit, C, tol_m=0.0).counts[kind][0] == 1


def test_lost_uavs_are_left_out():
    pos, emit = _crossing()
    active = np.ones((1, 2, 3), dtype=bool)
    active[0, 1, 1] = False  # UAV 2 lost at step 1: its segment into 1 does not count
    sf = evaluate_safety(pos, emit, C, active=active)
    assert sf.counts["collision"][0] == 0 and sf.counts["range_low"][0] == 1
    active[0, 1, 2] = False
    sf = evaluate_safety(pos, emit, C, active=active)
    assert not sf.violating.any()
    # a single UAV: no pairs (inf), written as null in the JSON object
    one = evaluate_safety(pos[:, :, :1], emit, C)
    assert one.min_pair_distance_m[0] == np.inf and one.summary()["min_pair_distance_m"] == np.inf


def test_emitter_shapes_and_bad_input():
    pos, emit = _crossing()
    a = evaluate_safety(pos, emit, C)
    b = evaluate_safety(pos, np.broadcast_to(emit[:, None], (1, 2, 2)), C)
    np.testing.assert_array_equal(a.step_min_range_m, b.step_min_range_m)
    for kw, name in (
        ({"positions": pos[0]}, "positions"),
        ({"emitter": np.zeros((1, 3, 2))}, "emitter"),
        ({"tol_m": -1.0}, "tol_m"),
        ({"active": np.ones((1, 2, 2), bool)}, "active"),
        ({"constraints": {"c_low": 1.0}}, "constraints"),
        ({"positions": np.full_like(pos, np.nan)}, "positions"),
    ):
        args = {"positions": pos, "emitter": emit, "constraints": C} | kw
        with pytest.raises(ValueError, match=name):
            evaluate_safety(
                args.pop("positions"), args.pop("emitter"), args.pop("constraints"), **args
            )
    with pytest.raises(ValueError, match="kind"):
        a.step_flags("bogus")


def test_results_carry_safety_through_file_and_merge(tmp_path, small3):
    # UAVs 1 and 3 start 566 m apart: a 500 m comms limit is violated from the start
    sc = small3.with_updates({"constraints.c_high": 500.0, "runs": 4, "steps": 8})
    path = tmp_path / "res.nc"
    res = run_simulation(sc, results_path=path)
    sf = res.safety
    ref = evaluate_safety(res.positions, res.emitter, sc.constraint_set())
    np.testing.assert_array_equal(sf.violating, ref.violating)
    assert sf.constraints.c_high == 500.0 and sf.counts["comms"].sum() > 0
    assert res.summary()["safety"] == sf.summary()
    back = load_results(path)
    assert back.safety.summary() == sf.summary()
    np.testing.assert_array_equal(back.safety.step_min_range_m, sf.step_min_range_m)
    import xarray as xr

    with xr.open_dataset(path, engine="h5netcdf") as ds:  # stored for readers of the file
        np.testing.assert_array_equal(ds["safety_violating"].values.astype(bool), sf.violating)
        np.testing.assert_array_equal(
            ds["safety_step_min_pair_distance"].values, sf.step_min_pair_distance_m
        )
    parts = [simulate_runs(sc, [0, 1]), simulate_runs(sc, range(2, sc.runs))]
    merged = merge_results(parts[::-1])
    np.testing.assert_array_equal(merged.safety.violating, sf.violating)
    assert merged.safety.summary() == sf.summary()
    # lost UAVs travel with the result (file and merge)
    act = np.ones(res.positions.shape[:3], dtype=bool)
    act[:, 5:, 2] = False
    from dataclasses import replace

    lost = replace(res, active=act)
    assert (
        lost.safety.summary()
        == evaluate_safety(res.positions, res.emitter, sc.constraint_set(), active=act).summary()
    )
    lost.save(tmp_path / "lost.nc")
    np.testing.assert_array_equal(load_results(tmp_path / "lost.nc").active, act)
