"""The fused single-step numpy path equals the plain composition of its parts, bit for bit.

(The compiled kernels, ``impl="numba"``, are compared with it in test_learning_kernels.py.)
"""

import numpy as np
import pytest

from aoaswarm.core.angles import wrap_pi
from aoaswarm.learning.base import MLPWeights, PolicySpec
from aoaswarm.learning.dataset import default_context
from aoaswarm.learning.export import build_metadata, save_policy
from aoaswarm.planners.dcag.features import _wrap_pi, decode, encode, full_view
from aoaswarm.planners.dcag.policy import DCAGPolicy, bundled_policy

CTX = default_context()


def _views(rng, b, m):
    pos = rng.uniform(-9000.0, 9000.0, (b, m, 2))
    lp, lh, le = (np.array(a) for a in full_view(pos, rng.uniform(-4, 4, (b, m)), pos[:, 0]))
    return lp + rng.normal(0.0, 300.0, lp.shape), lh, le + rng.normal(0.0, 200.0, le.shape)


@pytest.mark.parametrize("m", [2, 3, 5])
@pytest.mark.parametrize("b", [1, 9])
def test_decide_equals_decode_of_outputs_of_encode(tmp_path, m, b):
    rng = np.random.default_rng(31 * m + b)
    pols = [bundled_policy(2, kind="paper")] if m == 2 else []
    for mode, head in (("improved", "classes"), ("improved", "sincos"), ("paper", "dual")):
        spec = PolicySpec.from_context(m, CTX, mode=mode, head=head)
        w = MLPWeights.init(spec, np.random.default_rng(m))
        path = save_policy(tmp_path / f"{head}.onnx", w, spec, build_metadata(spec))
        pols.append(DCAGPolicy.load(path))
    for pol in pols:
        lp, lh, le = _views(rng, b, m)
        current = np.array([np.diag(h) for h in lh])
        want = decode(pol.spec, pol.outputs(encode(pol.spec, lp, lh, le)), current)
        got = pol.decide(lp, lh, le, impl="numpy")
        assert got.dtype == np.float64 and got.shape == (b, m)
        np.testing.assert_array_equal(got, want)


def test_fast_wrap_equals_wrap_pi_at_the_edges():
    x = np.array([-1e-300, -1e-17, 0.0, np.pi, -np.pi, 3 * np.pi, -3 * np.pi, 7.0, -7.0, 1e6])
    np.testing.assert_array_equal(_wrap_pi(x.copy()), wrap_pi(x))
    assert _wrap_pi(np.array([-1e-17]))[0] > -np.pi
