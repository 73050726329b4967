"""The simulator's compiled fast paths against their numpy references, bit for bit.

Each fast path (issue 15, the closed-loop target) keeps its numpy reference next to it; these
tests feed both the same seeded inputs and ask for exactly equal outputs (``array_equal``,
no tolerance), which is what keeps every seeded closed-loop figure unchanged.
"""

import numpy as np
import pytest

from aoaswarm.sim import streams
from aoaswarm.sim._normals import fill_normals, pcg_states
from aoaswarm.sim.streams import RunStreams


def test_compiled_normals_are_numpys_bit_for_bit():
    """10 streams x 200k normals: equal to ``Generator(PCG64).standard_normal`` and the
    states end where numpy's do. 2M draws pass ~1 % through the wedge test and the tail
    (|x| > r = 3.654, only from layer 0) ~100 times, so both rejection branches are run
    and a wrong draw count there would shift every later number."""
    seeds = [np.random.SeedSequence(2019, spawn_key=(b,)) for b in range(10)]
    gens = [np.random.Generator(np.random.PCG64(s)) for s in seeds]
    ref = np.empty((10, 200_000))
    for b, g in enumerate(gens):
        g.standard_normal(out=ref[b])
    state = pcg_states([np.random.PCG64(s) for s in seeds])
    out = np.empty_like(ref)
    fill_normals(state, out)
    assert np.array_equal(out, ref)
    assert np.sum(np.abs(ref) > 3.6541528853610087) > 50  # the tail branch ran
    assert np.array_equal(state, pcg_states([g.bit_generator for g in gens]))


def test_pcg_states_refuses_other_bit_generators():
    with pytest.raises(ValueError, match="PCG64"):
        pcg_states([np.random.MT19937(1)])


@pytest.mark.parametrize("block_doubles", [7 * 30, 2_000_000])
def test_run_streams_compiled_equals_numpy(monkeypatch, block_doubles):
    """The same vectors, time after time, across block refills (block of 1 and 3 times and
    the whole horizon), for arbitrary run indices."""
    runs = np.array([0, 5, 3, 17, 2, 9, 11])
    for bd in (block_doubles, 3 * 7 * 30):
        monkeypatch.setattr(streams, "BLOCK_DOUBLES", bd)
        a = RunStreams(4, runs, 30, 10, impl="numpy")
        b = RunStreams(4, runs, 30, 10)
        assert a.block == b.block and b.impl == "compiled"
        for _ in range(10):
            assert np.array_equal(a.next(), b.next())


def test_run_streams_impl_is_checked():
    with pytest.raises(ValueError, match="impl"):
        RunStreams(0, np.arange(2), 3, 4, impl="fast")


def test_sample_sums_equal_numpys_mean_and_sum_of_squares():
    """numpy's pairwise order for every row length the kernel takes (1..128), on views of a
    block buffer as the engine passes them; longer rows go to numpy."""
    from aoaswarm.sim._sample_stats import MAX_SAMPLES
    from aoaswarm.sim.engine import _sample_sums

    rng = np.random.default_rng(8)
    buf = rng.standard_normal((40, 3, 3 * 130 + 5)) * 10.0 ** rng.integers(-8, 8, (40, 3, 1))
    for N in [*range(1, 20), 31, 48, 50, 63, 64, 65, 127, MAX_SAMPLES, 130]:
        z = buf[:, 1, : 3 * N + 5]
        ref = _sample_sums(z, 40, 3, N, True, "numpy")
        out = _sample_sums(z, 40, 3, N, True, "compiled")
        assert np.array_equal(ref[0], out[0]) and np.array_equal(ref[1], out[1]), N
    assert _sample_sums(buf[:, 0], 40, 3, 50, False, "compiled")[1] is None


def _references(monkeypatch):
    """Every fast path of the loop switched to its numpy reference."""
    from aoaswarm.estimators import ekf
    from aoaswarm.sim import engine

    monkeypatch.setattr(engine._Loop, "impl", "numpy")
    monkeypatch.setattr(ekf._KalmanFilter, "_compiled", lambda self, noise: False)


def _arrays(res):
    v = res.violations
    out = {
        f: getattr(res, f)
        for f in ("positions", "headings", "estimates", "position_cov", "emitter", "crlb_trace")
    }
    out.update(nis=res.nis, local=res.local_estimates)
    out.update({f"v_{f}": getattr(v, f) for f in ("turn", "range", "range_true", "pair", "unsafe")})
    return out


@pytest.mark.slow
@pytest.mark.parametrize(
    "planner,name,upd",
    [
        ("crto", "paper-3uav", {}),
        ("dcag", "paper-3uav", {}),
        ("crto", "paper-3uav-wind", {"comms.loss_prob": 0.3, "comms.latency_steps": 1}),
        ("dcag", "paper-3uav-wind", {"comms.loss_prob": 0.3, "comms.latency_steps": 1}),
        ("dcag", "paper-3uav", {"comms.loss_prob": 0.2, "estimator.distributed": True}),
    ],
)
def test_closed_loop_fast_paths_equal_references(monkeypatch, planner, name, upd):
    """A seeded 20-run x 50-step closed loop gives byte-identical SimulationResult arrays with
    the compiled streams, sample sums and EKF updates and with all their numpy references
    (calm and wind, comms loss and latency, central and distributed estimation)."""
    from aoaswarm.sim import preset, run_simulation

    sc = preset(name).with_updates({"runs": 20, "steps": 50, "seed": 77, **upd})
    fast = _arrays(run_simulation(sc, planner=planner))
    with monkeypatch.context() as mp:
        _references(mp)
        ref = _arrays(run_simulation(sc, planner=planner))
    for k, a in ref.items():
        if a is None:
            assert fast[k] is None, k
        else:
            assert np.array_equal(a, fast[k], equal_nan=True), k


@pytest.mark.parametrize("loss", [0.0, 0.3])
def test_comms_delivered_compiled_equals_numpy(loss):
    """Range test on random swarms, pairs exactly at the limit included."""
    from aoaswarm.sim.comms import CommsModel

    rng = np.random.default_rng(11)
    B, M = 300, 4
    pos = rng.normal(0.0, 800.0, (B, M, 2))
    pos[:50, 0] = np.round(pos[:50, 0])
    pos[:50, 1] = pos[:50, 0] + (600.0, 800.0)  # |d| = 1000 exactly: on the limit
    z = rng.standard_normal((B, M * M + M))
    model = CommsModel(0, loss, 1000.0, 1)
    ref = model.delivered(pos, z, impl="numpy")
    out = model.delivered(pos, z)
    assert np.array_equal(ref[0], out[0]) and np.array_equal(ref[1], out[1])
    assert not ref[0].all()
    if loss == 0.0:
        assert ref[0][:50, 0, 1].all()  # on the limit: delivered


@pytest.mark.parametrize("latency", [0, 2])
def test_comms_state_compiled_equals_numpy(latency):
    """Beliefs over 8 exchanges with random deliveries (and what each exchange returns)."""
    from aoaswarm.sim.comms import CommsModel, CommsState, Message

    rng = np.random.default_rng(latency)
    B, M = 50, 3
    model = CommsModel(latency, 0.2, np.inf, 0)
    p0, h0 = rng.normal(0, 1e3, (B, M, 2)), rng.normal(0, 1, (B, M))
    states = [CommsState(model, p0, h0, impl=i) for i in ("numpy", "compiled")]
    for t in range(8):
        pos, head = rng.normal(0, 1e3, (B, M, 2)), rng.normal(0, 1, (B, M))
        got = rng.random((B, M, M)) < 0.6
        msg = Message(pos, head, rng.normal(0, 1, (B, M)), got, t)
        arrived = [st.exchange(msg, pos, head) for st in states]
        assert (arrived[0] is None) == (arrived[1] is None) == (t < latency)
        assert np.array_equal(states[0].positions, states[1].positions)
        assert np.array_equal(states[0].headings, states[1].headings)
