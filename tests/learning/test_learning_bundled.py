"""The bundled models: present, small, consistent metadata, better than both baselines on a
fresh held-out CRTO-labelled set."""

import json

import numpy as np
import pytest

from aoaswarm.core.angles import wrap_pi
from aoaswarm.learning.dataset import DatasetConfig, default_context, generate_dataset
from aoaswarm.learning.train import baselines, deviation_deg
from aoaswarm.planners.dcag.envelope import NO_LABEL_SAFETY, SAFE_LABELS, wanted_label_safety
from aoaswarm.planners.dcag.policy import DCAGPolicy, bundled_model_path

CTX = default_context()


@pytest.mark.parametrize("kind", ["improved", "paper"])
@pytest.mark.parametrize("m", [2, 3])
def test_bundled_models_exist_small_with_metadata(kind, m):
    path = bundled_model_path(m, kind)
    assert path is not None and path.stat().st_size < 1_000_000
    pol = DCAGPolicy.load(path)
    # the improved mode is labelled by the safe CRTO, the paper mode by the paper's
    # full-circle one-step CRTO (no fallback on a full circle)
    pol.check(m, CTX, safety=wanted_label_safety(kind))
    assert pol.envelope.safety == {"improved": SAFE_LABELS, "paper": NO_LABEL_SAFETY}[kind]
    side = json.loads(path.with_suffix(".json").read_text())
    assert side["n_uavs"] == m and side["spec"] == pol.metadata["spec"]
    assert len(side["data_hash"]) == 64 and side["command"].startswith("python -m aoaswarm")
    assert side["spec"]["mode"] == kind


@pytest.mark.parametrize(("m", "n"), [(2, 600), (3, 400)])
def test_held_out_deviation_beats_both_baselines(m, n):
    """Fresh configurations (a seed the bundle never used), labelled by CRTO now.

    Tolerance: the per-decision deviation is heavy-tailed (mostly 0 or one 1-deg candidate
    step, a few misses of tens of degrees where the net turns the other way), standard
    deviation about 8 deg, so with n >= 400 configurations the mean is known to ~0.4 deg
    (1 sd). The bundled models sit at 1-3 deg and the best baseline at 4-5 deg: a margin of
    1 deg below each baseline, and 1.5 deg (~4 sd) of the training summary.
    """
    ds = generate_dataset(DatasetConfig(n_uavs=m, n_samples=n, seed=987654, chunk_size=n), CTX)
    pol = DCAGPolicy.load(bundled_model_path(m))
    lp = np.broadcast_to(ds.positions[:, None], (n, m, m, 2))
    lh = np.broadcast_to(ds.headings[:, None], (n, m, m))
    u = pol.decide(lp, lh, np.zeros((n, m, 2)))
    dev = np.rad2deg(np.abs(wrap_pi(u - ds.labels)).mean(axis=0))
    np.testing.assert_allclose(
        dev, deviation_deg(pol.spec, pol.outputs(ds.features(pol.spec)), ds.headings, ds.labels)
    )
    base = baselines(pol.spec, ds)
    print(f"M={m}: held-out deviation {dev.round(2)} deg, baselines {base}")
    assert np.all(dev < np.array(base["keep_heading"]) - 1.0)
    assert np.all(dev < np.array(base["toward_emitter"]) - 1.0)
    # and close to the training summary in the sidecar (same distribution)
    side = json.loads(bundled_model_path(m).with_suffix(".json").read_text())
    assert np.all(np.abs(dev - side["training"]["test_deg"]) < 1.5)
