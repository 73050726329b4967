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
        assert a.block == b.block
        for _ in range(10):
            assert np.array_equal(a.next(), b.next())


def test_run_streams_impl_is_checked():
    with pytest.raises(ValueError, match="impl"):
        RunStreams(0, np.arange(2), 3, 4, impl="fast")
