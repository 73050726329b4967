"""Randomness: same seed -> same results; run b is the same in any batch or chunk."""

import numpy as np
import pytest

from aoaswarm.planners.straight import StraightLinePlanner
from aoaswarm.sim import merge_results, run_seed, run_simulation, simulate_runs

FIELDS = ("positions", "headings", "estimates", "position_cov", "emitter", "crlb_trace")

#: a scenario that exercises every random draw: bearings, wind, comms loss, latency
NOISY = {
    "wind.enabled": True,
    "comms.loss_prob": 0.3,
    "comms.latency_steps": 1,
    "estimator.distributed": True,
}


def _same(a, b):
    for f in FIELDS:
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f), err_msg=f)
    for f in ("turn", "range", "range_true", "pair"):
        np.testing.assert_array_equal(getattr(a.violations, f), getattr(b.violations, f))


def test_run_seed_is_the_spawned_child():
    kids = np.random.SeedSequence(42).spawn(7)
    for b in (0, 3, 6):
        g1 = np.random.default_rng(kids[b]).standard_normal(5)
        g2 = np.random.default_rng(run_seed(42, b)).standard_normal(5)
        np.testing.assert_array_equal(g1, g2)


def test_same_seed_same_results_other_seed_differs(small3):
    sc = small3.with_updates(NOISY)
    a, b = run_simulation(sc), run_simulation(sc)
    _same(a, b)
    c = run_simulation(sc, seed=sc.seed + 1)
    assert not np.array_equal(a.estimates, c.estimates)


@pytest.mark.parametrize("upd", [{}, NOISY])
def test_batched_equals_single_runs(small3, upd):
    sc = small3.with_updates(upd)
    whole = simulate_runs(sc, range(sc.runs))
    for b in (0, 4):
        single = simulate_runs(sc, [b])
        for f in FIELDS:
            np.testing.assert_array_equal(getattr(single, f)[0], getattr(whole, f)[b], err_msg=f)


def test_chunks_merge_to_the_whole(small3):
    sc = small3.with_updates(NOISY)
    whole = simulate_runs(sc, range(sc.runs))
    parts = [simulate_runs(sc, idx) for idx in ([4, 5], [0, 1, 2], [3])]
    merged = merge_results(parts)
    np.testing.assert_array_equal(merged.run_index, np.arange(sc.runs))
    _same(merged, whole)
    np.testing.assert_array_equal(merged.rmse, whole.rmse)
    np.testing.assert_array_equal(merged.crlb_bound, whole.crlb_bound)
    np.testing.assert_array_equal(merged.subtended, whole.subtended)
    with pytest.raises(ValueError, match="overlap"):
        merge_results([parts[0], parts[0]])
    with pytest.raises(ValueError, match="different simulations"):
        merge_results([parts[0], simulate_runs(sc.with_updates(seed=1), [0])])


def test_simulate_chunk_spec_is_simulate_runs(small3):
    from aoaswarm.sim import simulate_chunk

    sc = small3.with_updates(NOISY)
    spec = {"scenario": sc.to_json(), "runs": [1, 3], "planner": "straight"}
    _same(simulate_chunk(spec), simulate_runs(sc, [1, 3]))


def test_steps_prefix_property(small2):
    # the first K steps of a longer simulation are the K-step simulation
    short = run_simulation(small2.with_updates(steps=5))
    long = run_simulation(small2.with_updates(steps=9))
    np.testing.assert_array_equal(long.positions[:, :6], short.positions)
    np.testing.assert_array_equal(long.estimates[:, :6], short.estimates)


class _RandomPlanner(StraightLinePlanner):
    """Adds a random jitter to the straight-line heading: needs per-run streams."""

    name = "jitter"
    per_run_rng = True

    def plan(self, view, context, rng):
        u = super().plan(view, context, rng)
        jitter = rng.uniform(-0.05, 0.05, u.shape)
        return np.clip(u + jitter, view.headings - context.constraints.u_max, None)


def test_stochastic_planner_is_chunking_invariant(small3):
    sc = small3.with_updates(steps=6)
    whole = simulate_runs(sc, range(sc.runs), planner=_RandomPlanner())
    part = simulate_runs(sc, [2, 5], planner=_RandomPlanner())
    np.testing.assert_array_equal(part.positions, whole.positions[[2, 5]])
    plain = simulate_runs(sc, [2, 5], planner="straight")
    assert not np.array_equal(plain.positions, part.positions)
