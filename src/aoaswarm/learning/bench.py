"""DCAG timing benchmark (``aoaswarm bench dcag``): decision time vs swarm size M = 2..8.

Per M it times, on this machine, in one run:

- ``decision_time_s``: one swarm decision of :class:`~aoaswarm.planners.dcag.DCAGPlanner`
  for a single run as installed (features, networks, decoding, safety filter and protocol:
  for one run the compiled forward pass, all in one call, :mod:`aoaswarm.planners.dcag._fused`):
  the best of 5 rounds of the median of ``repeats / 5`` calls;
- ``onnxruntime_decision_time_s``: the same with onnxruntime evaluating the networks
  (``DCAGPolicy.forward = "onnxruntime"``: the kernels called one by one around it);
- ``policy_time_s``: the same without the safety filter;
- ``decisions_per_s_batched``: UAV decisions per second for a batch of runs (``B * M``
  decisions per call, best of 5 calls), the best over batch sizes ``BATCHES`` (``per_batch``
  lists each:
  cache-sized batches are faster per decision than very large ones);
- ``reference_decision_time_s``, ``reference_decisions_per_s_batched``
  (``reference_per_batch``): the same for the numpy reference (``impl="numpy"``), timed in
  the same rounds, interleaved with the kernels (``speedup_single``, ``speedup_batched``:
  reference time / kernel time);
- ``compiled_forward_decision_time_s``: ``decision_time_s`` with the compiled forward pass
  forced (``DCAGPolicy.forward = "compiled"``: the default's choice for one run);
  ``numpy_forward_time_s``: a bare numpy float32 forward pass of the same networks for the M
  agents of one run (issue 15's yardstick; ``compiled_decision_over_numpy_forward`` = the
  one / the other), timed in the same rounds;
- ``crto_fast_decision_time_s``: one swarm decision of CRTO's ``fast`` solver (same state);
- ``set_decision_time_s``, ``set_decisions_per_s_batched`` (where the size-independent model
  is bundled): the same single-run and batched decisions of the size-independent policy
  (:mod:`aoaswarm.planners.dcag.setpolicy`, with the safety filter), timed in the same rounds
  as the compiled fixed-size step; ``set_over_fixed``: its single-run time / the fixed-size one;
  ``set_numpy_forward_time_s``: a bare numpy float32 forward pass of the size-independent
  network for the M agents of one run (``set_decision_over_numpy_forward``: issue 15's
  yardstick for the default model);
- ``labelling_configs_per_s`` (M in ``LABEL_SIZES``): dataset labelling rate of
  :func:`~aoaswarm.learning.dataset.generate_chunk` (CRTO fast, no spot check).

M without a bundled model uses an untrained network of the default architecture
(``model: "untrained"``): the timing depends on the shape only.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

from ..planners.base import SwarmView
from ..planners.dcag.features import full_view
from ..planners.dcag.policy import DCAGPolicy, bundled_model_path
from ..planners.dcag.setpolicy import bundled_set_path
from .base import MLPWeights, PolicySpec
from .dataset import DatasetConfig, default_context, generate_chunk
from .export import build_metadata, save_policy

SIZES = tuple(range(2, 9))
BATCHES = (256, 1024, 4096)
LABEL_SIZES = (2, 3, 8)


def _state(batch: int, m: int, rng: np.random.Generator):
    """A paper-like swarm (rows of UAVs 400 m apart, ~11 km out) with small per-run jitter."""
    k = np.arange(m)
    base = np.stack([-10000.0 + 400.0 * (k % 3), -5000.0 - 400.0 * (k // 3)], axis=-1)
    pos = base + rng.normal(0.0, 20.0, (batch, m, 2))
    head = np.full((batch, m), np.pi / 2) + rng.normal(0.0, 0.1, (batch, m))
    est = rng.normal(0.0, 100.0, (batch, 2))
    lp, lh, le = full_view(pos, head, est)
    return SwarmView(
        positions=pos,
        headings=head,
        estimate=est,
        info=np.broadcast_to(np.eye(2) * 1e-6, (batch, 2, 2)),
        local_positions=np.ascontiguousarray(lp),
        local_headings=np.ascontiguousarray(lh),
        local_estimates=np.ascontiguousarray(le),
    )


def _median_time(fn, repeats: int, rounds: int = 5) -> float:
    """Best over ``rounds`` of the median of ``repeats / rounds`` timed calls [s].

    The best round filters out the slow phases of a shared machine (other jobs, frequency
    changes), the median within a round the single slow calls.
    """
    fn()
    per = max(1, repeats // rounds)
    best = float("inf")
    for _ in range(rounds if repeats >= rounds else 1):
        times = []
        for _ in range(per):
            t0 = time.perf_counter()
            fn()
            times.append(time.perf_counter() - t0)
        best = min(best, float(np.median(times)))
    return best


def _paired_times(fns, repeats: int, rounds: int = 5) -> list[float]:
    """:func:`_median_time` of several functions with their rounds interleaved, so that the
    VM's slow and fast phases reach all of them alike."""
    for fn in fns:
        fn()
    per = max(1, repeats // rounds)
    best = [float("inf")] * len(fns)
    for _ in range(rounds if repeats >= rounds else 1):
        for i, fn in enumerate(fns):
            times = []
            for _ in range(per):
                t0 = time.perf_counter()
                fn()
                times.append(time.perf_counter() - t0)
            best[i] = min(best[i], float(np.median(times)))
    return best


def _numpy_forward(policy: DCAGPolicy, view: SwarmView):
    """A bare numpy float32 forward pass of ``policy``'s networks for one view's agents
    (features made once, outside the timing): the yardstick of issue 15."""
    from ..planners.dcag.forward import CompiledForward

    cf = CompiledForward(policy._model)
    ws = [w.astype(np.float32) for w in cf.weights]
    bs = [b.astype(np.float32)[:, None, :] for b in cf.biases]
    x = np.ascontiguousarray(
        np.random.default_rng(0).normal(size=(cf.n_uavs, 1, cf.n_features)), dtype=np.float32
    )
    act = (lambda z: np.maximum(z, 0.0)) if cf.relu else np.tanh

    def run():
        z = x
        for w, b in zip(ws[:-1], bs[:-1], strict=True):
            z = act(np.matmul(z, w) + b)
        return np.matmul(z, ws[-1]) + bs[-1]

    return run


def _numpy_set_forward(policy, m: int):
    """A bare numpy float32 forward pass of the size-independent network for the ``m``
    agents of one run, every other UAV heard (features made once, outside the timing): the
    encoder on the ``m (m - 1)`` neighbour rows, the pooling, the head on the ``m`` rows."""
    cf = policy.compiled_forward()
    rng = np.random.default_rng(0)
    own = rng.normal(size=(m, cf.n_own)).astype(np.float32)
    nbr = rng.normal(size=(m, m - 1, cf.n_neighbour)).astype(np.float32)
    enc = [(wb[:-1].copy(), wb[-1].copy()) for wb in cf.enc]
    head = [(wb[:-1].copy(), wb[-1].copy()) for wb in cf.head]
    pool = policy.spec.pooling

    def run():
        z = nbr
        for w, b in enc:
            z = np.tanh(z @ w + b)
        parts = [own]
        if pool in ("mean", "mean+max"):
            parts.append(z.mean(axis=1))
        if pool in ("max", "mean+max"):
            parts.append(z.max(axis=1))
        if pool == "sum":
            parts.append(z.sum(axis=1))
        x = np.concatenate(parts, axis=1)
        for w, b in head[:-1]:
            x = np.tanh(x @ w + b)
        return x @ head[-1][0] + head[-1][1]

    return run


def _policy_for(m: int, context, tmp: Path) -> tuple[DCAGPolicy, str]:
    path = bundled_model_path(m)
    if path is not None:
        return DCAGPolicy.load(path), "bundled"
    spec = PolicySpec.from_context(m, context)
    weights = MLPWeights.init(spec, np.random.default_rng(m))
    p = save_policy(tmp / f"untrained_m{m}.onnx", weights, spec, build_metadata(spec))
    return DCAGPolicy.load(p), "untrained"


def bench_dcag(
    *,
    sizes=SIZES,
    batches=BATCHES,
    repeats: int = 1000,
    label_configs: int = 256,
    quick: bool = False,
) -> list[dict]:
    """Run the benchmark; one row per M (see the module docstring).

    ``aoaswarm bench dcag --json`` prints ``{"dcag": [row, ...]}``. ``quick``: M = 2, 3, 8
    with small batches and few repeats (a smoke test).
    """
    if quick:
        sizes, batches, repeats, label_configs = (2, 3, 8), (256,), 20, 32
    from ..planners.crto import optimize_headings
    from ..planners.dcag import DCAGPlanner

    context = default_context()
    rng = np.random.default_rng(0)
    rows = []
    set_planner = DCAGPlanner("set") if bundled_set_path() is not None else None
    with tempfile.TemporaryDirectory() as tmp:
        for m in sizes:
            policy, kind = _policy_for(m, context, Path(tmp))
            planner = DCAGPlanner(policy)
            planner.reset(batch=1, n_uavs=m, context=context)
            reference = DCAGPlanner(policy, impl="numpy")
            reference.reset(batch=1, n_uavs=m, context=context)
            # the same planner with the compiled forward pass of the networks (issue 15), and
            # with onnxruntime
            cf_policy = DCAGPolicy(policy._model, source=policy.source)
            cf_policy.forward = "compiled"
            cf_planner = DCAGPlanner(cf_policy)
            cf_planner.reset(batch=1, n_uavs=m, context=context)
            ort_policy = DCAGPolicy(policy._model, source=policy.source)
            ort_policy.forward = "onnxruntime"
            ort_planner = DCAGPlanner(ort_policy)
            ort_planner.reset(batch=1, n_uavs=m, context=context)
            one = _state(1, m, rng)
            bare = _numpy_forward(policy, one)
            timed = [
                lambda: planner.plan(one, context, rng),  # noqa: B023
                lambda: reference.plan(one, context, rng),  # noqa: B023
                lambda: cf_planner.plan(one, context, rng),  # noqa: B023
                bare,
                lambda: ort_planner.plan(one, context, rng),  # noqa: B023
            ]
            if set_planner is not None:
                set_planner.reset(batch=1, n_uavs=m, context=context)
                timed.append(lambda: set_planner.plan(one, context, rng))  # noqa: B023
                timed.append(_numpy_set_forward(set_planner.policy, m))
            t_one, t_ref, t_cf, t_bare, t_ort, *t_set = _paired_times(timed, repeats)
            t_pol = _median_time(
                lambda: policy.decide(  # noqa: B023
                    one.local_positions,  # noqa: B023
                    one.local_headings,  # noqa: B023
                    one.local_estimates,  # noqa: B023
                ),
                repeats,
            )
            per_batch, ref_batch, set_batch = {}, {}, {}
            for b in batches:
                many = _state(b, m, rng)
                t, tr = _paired_times(
                    [
                        lambda: planner.plan(many, context, rng),  # noqa: B023
                        lambda: reference.plan(many, context, rng),  # noqa: B023
                    ],
                    5,
                )
                per_batch[str(b)] = b * m / t
                ref_batch[str(b)] = b * m / tr
                if set_planner is not None:
                    (ts,) = _paired_times([lambda: set_planner.plan(many, context, rng)], 5)  # noqa: B023
                    set_batch[str(b)] = b * m / ts
            t_crto = _median_time(
                lambda: optimize_headings(
                    one.positions,  # noqa: B023
                    one.headings,  # noqa: B023
                    one.estimate,  # noqa: B023
                    context,
                    solver="fast",
                ),
                max(3, repeats // 20),
            )
            row = {
                "uavs": m,
                "model": kind,
                "decision_time_s": t_one,
                "policy_time_s": t_pol,
                "decisions_per_s_batched": max(per_batch.values()),
                "per_batch": per_batch,
                "reference_decision_time_s": t_ref,
                "reference_decisions_per_s_batched": max(ref_batch.values()),
                "reference_per_batch": ref_batch,
                "speedup_single": t_ref / t_one,
                "speedup_batched": max(per_batch.values()) / max(ref_batch.values()),
                "onnxruntime_decision_time_s": t_ort,
                "compiled_forward_decision_time_s": t_cf,
                "numpy_forward_time_s": t_bare,
                "compiled_decision_over_numpy_forward": t_cf / t_bare,
                "hidden": list(policy.spec.hidden),
                "crto_fast_decision_time_s": t_crto,
                "crto_over_dcag": t_crto / t_one,
            }
            if set_planner is not None:
                row["set_decision_time_s"] = t_set[0]
                row["set_numpy_forward_time_s"] = t_set[1]
                row["set_decision_over_numpy_forward"] = t_set[0] / t_set[1]
                row["set_decisions_per_s_batched"] = max(set_batch.values())
                row["set_over_fixed"] = t_set[0] / t_one
            if m in LABEL_SIZES:
                n = label_configs if m <= 3 else max(16, label_configs // 8)
                cfg = DatasetConfig(n_uavs=m, n_samples=n, chunk_size=n, spot_check=0)
                t0 = time.perf_counter()
                generate_chunk(0, cfg, context)
                row["labelling_configs_per_s"] = n / (time.perf_counter() - t0)
            rows.append(row)
    return rows


if __name__ == "__main__":  # pragma: no cover
    import json

    print(json.dumps({"dcag": bench_dcag()}, indent=1))
