"""The DCAG labels are the safe CRTO's (issue 12 item 5): each labelled joint heading keeps
every UAV's and pair's fallback orbit inside the limits, checked here by rolling the orbit out
step by step (not with the safety layer's closed-form bounds), and among the joint headings
that the rollout finds clearly safe the label has the best CRLB; the one-step labels of the
same states break it (negative control). The envelope follows the labels: a model labelled
without safety is refused by a safe DCAG run, naming ``safety``."""

import numpy as np
import pytest

from aoaswarm.core import fisher
from aoaswarm.core.angles import wrap_pi
from aoaswarm.dynamics.kinematics import candidate_headings
from aoaswarm.learning.dataset import DatasetConfig, default_context, generate_dataset
from aoaswarm.planners import safety as _safety
from aoaswarm.planners.dcag import DCAGPlanner
from aoaswarm.planners.dcag.envelope import NO_LABEL_SAFETY, SAFE_LABELS

CTX = default_context()
#: samples per step of the rollout (the chord sag between samples is < 0.1 m)
SUB = 8


def rollout_clearance(positions, headings, turns, context, steps=None):
    """Smallest clearance [m] of the fallback paths from the limits, ``(B,)`` (< 0: broken).

    ``positions (B, M, 2)``, current ``headings (B, M)``, chosen ``turns (B, M)`` (offsets on
    the candidate grid). Each UAV flies its chosen heading one step, then turns ``s u_max``
    every step for two full circles, ``s`` its fallback direction (the extreme candidates keep
    their turn, the others turn away from the emitter at the origin). Positions are sampled
    ``SUB`` times per step on the straight segments, all UAVs at the same times.
    """
    c = context.constraints
    th, L = c.u_max, context.speed * context.dt
    n = steps or 2 * _safety.orbit_steps(th)
    h = headings + turns
    s = _safety.fallback_directions(
        positions, h[..., None], turns[..., None], np.zeros_like(positions), th
    )[..., 0]
    p, pts = positions, [positions]
    for k in range(n + 1):
        u = h + k * s * th
        step = L * np.stack([np.cos(u), np.sin(u)], axis=-1)
        for j in range(1, SUB + 1):
            pts.append(p + step * j / SUB)
        p = p + step
    x = np.stack(pts, axis=1)  # (B, T, M, 2)
    r = np.hypot(x[..., 0], x[..., 1])
    clear = np.minimum((r - c.r_low).min(axis=(1, 2)), (c.r_high - r).min(axis=(1, 2)))
    M = positions.shape[1]
    for i in range(M):
        for j in range(i + 1, M):
            d = np.hypot(*(x[:, :, i] - x[:, :, j]).transpose(2, 0, 1))
            clear = np.minimum(clear, np.minimum(d - c.c_low, c.c_high - d).min(axis=1))
    return clear


@pytest.fixture(scope="module")
def labelled():
    out = {}
    for safe in (True, False):
        cfg = DatasetConfig(
            n_uavs=2, n_samples=80, seed=41, chunk_size=80, spot_check=0, safety=safe
        )
        out[safe] = generate_dataset(cfg, CTX)
    return out


def test_safe_labels_keep_the_fallback_and_the_one_step_labels_do_not(labelled):
    safe, plain = labelled[True], labelled[False]
    np.testing.assert_array_equal(safe.positions, plain.positions)  # same states
    assert safe.metadata["label_safety"] == SAFE_LABELS
    assert plain.metadata["label_safety"] == NO_LABEL_SAFETY
    clear = {}
    for key, ds in labelled.items():
        turns = wrap_pi(ds.labels - ds.headings)
        clear[key] = rollout_clearance(ds.positions, ds.headings, turns, CTX)
    # every state the safe CRTO calls feasible keeps the limits on the rolled-out fallback
    ok = safe.feasible
    assert ok.mean() > 0.8  # random states: some start too close to R_l or to each other
    assert clear[True][ok].min() >= -0.5, clear[True][ok].min()
    # negative control: the one-step labels of the same states break a fallback in some
    broken = (clear[False] < -50.0) & ok
    assert broken.sum() >= 3, np.sort(clear[False])[:5]


def test_safe_labels_are_the_best_clearly_safe_joint_heading(labelled):
    """Brute force over the 31 x 31 joint grid: among the choices whose rolled-out fallback
    keeps every limit by more than the planning slack plus 20 m (the chord sag of the safety
    layer's bounds is < 7 m), none has a smaller trace CRLB than the label."""
    ds = labelled[True]
    rows = np.flatnonzero(ds.feasible)[:40]
    c = CTX.constraints
    cand = candidate_headings(ds.headings[rows], u_max=c.u_max, n_headings=CTX.n_headings)
    n = CTX.n_headings
    gi, gj = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    idx = np.stack([gi.ravel(), gj.ravel()], axis=-1)  # (J, 2)
    worse = 0
    for b, row in enumerate(rows):
        joint = cand[b][np.arange(2)[None, :], idx]  # (J, 2)
        pos = np.broadcast_to(ds.positions[row], (len(idx), 2, 2))
        head = np.broadcast_to(ds.headings[row], (len(idx), 2))
        clear = rollout_clearance(pos, head, wrap_pi(joint - head), CTX, steps=24)
        nxt = pos + CTX.speed * CTX.dt * np.stack([np.cos(joint), np.sin(joint)], axis=-1)
        val = fisher.trace_crlb(nxt, np.zeros(2), CTX.noise, samples=CTX.samples)
        good = clear > _safety.SLACK_M + 20.0
        if good.any() and ds.values[row] > val[good].min() * (1 + 1e-9):
            worse += 1
    assert worse == 0


def test_a_model_labelled_without_safety_is_refused_by_a_safe_run(tmp_path):
    pytest.importorskip("torch")
    from aoaswarm.learning.base import PolicySpec
    from aoaswarm.learning.export import save_policy
    from aoaswarm.learning.train import TrainConfig, train

    cfg = DatasetConfig(n_uavs=2, n_samples=64, seed=3, chunk_size=64, spot_check=0, safety=False)
    ds = generate_dataset(cfg, CTX)
    spec = PolicySpec.from_context(2, CTX, mode="improved")
    tcfg = TrainConfig(generations=1, seed=0)
    res = train(ds, spec, tcfg, progress=False)
    assert res.metadata(tcfg)["envelope"]["safety"] == NO_LABEL_SAFETY
    path = save_policy(tmp_path / "plain.onnx", res.weights, spec, res.metadata(tcfg))
    with pytest.raises(ValueError, match=r"safety: model none, scenario safe-crto"):
        DCAGPlanner(str(path)).reset(batch=1, n_uavs=2, context=CTX)
    DCAGPlanner(str(path), label_safety="none").reset(batch=1, n_uavs=2, context=CTX)


def test_bundled_models_carry_the_labels_they_were_made_with():
    for kind, want in (("improved", SAFE_LABELS), ("paper", NO_LABEL_SAFETY)):
        pl = DCAGPlanner(kind)
        pl.reset(batch=1, n_uavs=2, context=CTX)  # the default asks for what the kind has
        assert pl.policy.envelope.safety == want
    pl = DCAGPlanner("set")
    pl.reset(batch=1, n_uavs=5, context=CTX)
    assert pl.policy.envelope.safety == SAFE_LABELS
    with pytest.raises(ValueError, match="safety: model safe-crto"):
        DCAGPlanner("improved", label_safety="none").reset(batch=1, n_uavs=2, context=CTX)
