"""A results file cut short on disk gives a clear error naming the file, never garbage
(issue 17 item 5)."""

import numpy as np
import pytest

from aoaswarm.errors import InputError
from aoaswarm.sim import load_results, simulate_runs


@pytest.fixture(scope="module")
def saved(tmp_path_factory):
    from aoaswarm.sim import preset

    sc = preset("paper-2uav").with_updates({"runs": 3, "steps": 6, "seed": 5})
    res = simulate_runs(sc, range(3))
    p = tmp_path_factory.mktemp("res") / "results.nc"
    res.save(p)
    return res, p


def test_intact_file_loads(saved):
    res, p = saved
    back = load_results(p)
    np.testing.assert_array_equal(back.estimates, res.estimates)


@pytest.mark.parametrize("keep", [0.0, 0.01, 0.1, 0.35, 0.5, 0.75, 0.9, 0.99, -1])
def test_truncated_file_is_refused_naming_it(saved, tmp_path, keep):
    _, p = saved
    data = p.read_bytes()
    n = len(data) - 1 if keep == -1 else int(len(data) * keep)
    cut = tmp_path / "cut.nc"
    cut.write_bytes(data[:n])
    with pytest.raises(InputError, match=r"cut\.nc"):
        load_results(cut)


def test_garbage_file_is_refused(tmp_path):
    p = tmp_path / "noise.nc"
    p.write_bytes(np.random.default_rng(0).bytes(4096))
    with pytest.raises(InputError, match=r"noise\.nc"):
        load_results(p)
