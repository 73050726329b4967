"""Speed of the size-independent DCAG model: compiled forward pass vs onnxruntime.

:func:`bench_set_forward` times, in one process with interleaved rounds, onnxruntime's
``session.run`` (1 thread, feeds prepared) and :class:`~aoaswarm.planners.dcag._set_forward.
SetCompiledForward` (``out`` given) on the same random feature rows of the bundled model,
for each swarm size ``M`` (``K = M - 1`` neighbour slots) and batch ``B`` (runs): thread CPU
time per call, best of the rounds.

    OPENBLAS_NUM_THREADS=1 python -m aoaswarm.learning.setbench --json
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np


def _per_call(f, reps: int) -> float:
    t0 = time.thread_time()
    for _ in range(reps):
        f()
    return (time.thread_time() - t0) / reps


def bench_set_forward(
    *, sizes=(3, 8), batches=(1, 16, 256, 1024, 4096), rounds: int = 5, macs_per_round=2e8
) -> list[dict]:
    """Rows ``{n_uavs, batch, macs, ort_s, compiled_s, ratio, equal}`` (``ratio``:
    onnxruntime / compiled time; ``equal``: the two gave the same bits)."""
    import onnxruntime as ort

    from ..planners.dcag.setpolicy import SetPolicy, bundled_set_path

    path = bundled_set_path()
    pol = SetPolicy.load(path)
    cf = pol.compiled_forward()
    opts = ort.SessionOptions()
    opts.intra_op_num_threads, opts.inter_op_num_threads = 1, 1
    sess = ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])
    rng = np.random.default_rng(0)
    out = []
    for m in sizes:
        for b in batches:
            own = rng.normal(0.0, 1.0, (b, m, 5)).astype(np.float32)
            nbr = rng.normal(0.0, 1.0, (b, m, m - 1, 7)).astype(np.float32)
            mask = (rng.random((b, m, m - 1)) < 0.8).astype(np.float32)
            feeds = {
                "own": own.reshape(b * m, 5),
                "neighbours": nbr.reshape(b * m, m - 1, 7),
                "mask": mask.reshape(b * m, m - 1),
            }
            res = np.empty((b, m, cf.n_outputs), dtype=np.float32)
            macs = cf.macs(b * m, m - 1)
            reps = max(1, int(macs_per_round / rounds // macs))
            ref = sess.run(["logits"], feeds)[0]
            cf(own, nbr, mask, res)
            t_o = t_c = np.inf
            for _ in range(rounds):  # interleaved: both see the same load
                t_o = min(t_o, _per_call(lambda: sess.run(["logits"], feeds), reps))  # noqa: B023
                t_c = min(t_c, _per_call(lambda: cf(own, nbr, mask, res), reps))  # noqa: B023
            out.append(
                {
                    "n_uavs": m,
                    "batch": b,
                    "macs": macs,
                    "ort_s": t_o,
                    "compiled_s": t_c,
                    "ratio": t_o / t_c,
                    "compiled_gmac_s": macs / t_c / 1e9,
                    "ort_gmac_s": macs / t_o / 1e9,
                    "equal": bool(np.array_equal(res.reshape(b * m, -1), ref)),
                }
            )
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m aoaswarm.learning.setbench", description=__doc__)
    p.add_argument("--sizes", default="3,8")
    p.add_argument("--batches", default="1,16,256,1024,4096")
    p.add_argument("--rounds", type=int, default=5)
    p.add_argument("--json", action="store_true")
    a = p.parse_args(argv)
    rows = bench_set_forward(
        sizes=tuple(int(v) for v in a.sizes.split(",")),
        batches=tuple(int(v) for v in a.batches.split(",")),
        rounds=a.rounds,
    )
    if a.json:
        print(json.dumps(rows, indent=1))
    else:
        for r in rows:
            print(
                f"M={r['n_uavs']:2d} B={r['batch']:5d}  onnxruntime {r['ort_s'] * 1e6:9.1f} us"
                f"  compiled {r['compiled_s'] * 1e6:9.1f} us  ratio {r['ratio']:.2f}"
                f"  equal {r['equal']}"
            )
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
