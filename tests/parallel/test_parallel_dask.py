"""run_chunks on real dask.distributed LocalClusters of 2 worker processes.

Most tests use the session's shared cluster (``scheduler`` fixture, conftest.py); two start
their own through ``workers=2``, the path the CLI takes; the ``workers=2`` kill test exercises
the scheduler-side retry of the clusters run_chunks starts. A timeout guards against a hung
cluster.
"""

from __future__ import annotations

import _toy_chunks as toy
import numpy as np
import pytest

from aoaswarm.parallel import ChunkStore, run_chunks, split_runs

distributed = pytest.importorskip("distributed")
dask = pytest.importorskip("dask")

pytestmark = pytest.mark.timeout(240)
# a client gathering a result from a worker that just died retries the connection until this
# timeout (30 s by default) before it reschedules the chunk; 5 s keeps the kill tests short
FAST_RECONNECT = {"distributed.comm.timeouts.connect": "5s"}


def _assert_same(got, want):
    assert len(got) == len(want)
    for g, w in zip(got, want, strict=True):
        assert list(g) == list(w)
        for k in w:
            assert g[k].dtype == w[k].dtype
            np.testing.assert_array_equal(g[k], w[k])


ARGS = [(3, r) for r in split_runs(60, 6)]


def test_existing_scheduler_matches_serial_in_chunk_order(scheduler):
    serial = run_chunks(toy.seeded_chunk, ARGS, progress=False)
    got = run_chunks(toy.seeded_chunk, ARGS, scheduler=scheduler, progress=False)
    _assert_same(got, serial)
    assert [int(g["runs"][0]) for g in got] == [r.start for _, r in ARGS]


def test_a_worker_killed_mid_job_still_gives_the_identical_result(tmp_path):
    serial = run_chunks(toy.seeded_chunk, ARGS, progress=False)
    args = [(3, r, str(tmp_path), 24) for _, r in ARGS]  # chunk 4 kills its worker once
    with dask.config.set(FAST_RECONNECT):
        got = run_chunks(toy.dying_chunk, args, workers=2, retries=2, progress=False)
    assert (tmp_path / "died-24").exists()  # a worker really died
    _assert_same(got, serial)


def test_killed_worker_on_an_existing_cluster_is_resubmitted(scheduler, tmp_path):
    serial = run_chunks(toy.seeded_chunk, ARGS, progress=False)
    args = [(3, r, str(tmp_path), 36) for _, r in ARGS]  # chunk 6 kills its worker once
    with dask.config.set(FAST_RECONNECT):
        got = run_chunks(toy.dying_chunk, args, scheduler=scheduler, retries=2, progress=False)
    assert (tmp_path / "died-36").exists()
    _assert_same(got, serial)


def test_a_task_that_keeps_failing_fails_the_job_and_keeps_finished_chunks(scheduler, tmp_path):
    ctl = tmp_path / "ctl"
    ctl.mkdir()
    (ctl / "stop-at").write_text("30")
    args = [(3, r, str(ctl)) for _, r in ARGS]
    with pytest.raises(RuntimeError, match="stopped at chunk starting 30"):
        run_chunks(
            toy.logged_chunk,
            args,
            scheduler=scheduler,
            retries=1,
            store=ChunkStore(tmp_path / "s"),
            seed=3,
            progress=False,
        )
    assert 5 not in ChunkStore(tmp_path / "s").finished()


def test_interrupted_job_resumed_on_dask_gives_the_uninterrupted_output(scheduler, tmp_path):
    ctl = tmp_path / "ctl"
    ctl.mkdir()
    args = [(3, r, str(ctl)) for _, r in ARGS]
    uninterrupted = run_chunks(
        toy.logged_chunk, args, store=ChunkStore(tmp_path / "a"), seed=3, progress=False
    )

    # the last chunk fails once 6 others have finished: the job stops part-way
    (ctl / "calls.log").unlink()
    (ctl / "stop-at").write_text("54 6")
    with pytest.raises(RuntimeError, match="stopped at chunk starting 54"):
        run_chunks(
            toy.logged_chunk,
            args,
            scheduler=scheduler,
            retries=0,
            store=ChunkStore(tmp_path / "b"),
            seed=3,
            progress=False,
        )
    before = set(ChunkStore(tmp_path / "b").finished())
    assert 9 not in before and len(before) >= 1

    (ctl / "stop-at").unlink()
    (ctl / "calls.log").unlink()
    resumed = run_chunks(
        toy.logged_chunk,
        args,
        scheduler=scheduler,
        store=ChunkStore(tmp_path / "b"),
        seed=3,
        progress=False,
    )
    _assert_same(resumed, uninterrupted)
    recomputed = sorted(int(x) // 6 for x in (ctl / "calls.log").read_text().split())
    assert recomputed == sorted(set(range(10)) - before)  # finished chunks were not recomputed

    with pytest.raises(ValueError, match="seed: stored 3, this job 4"):
        run_chunks(
            toy.logged_chunk,
            args,
            scheduler=scheduler,
            store=ChunkStore(tmp_path / "b"),
            seed=4,
            progress=False,
        )


def test_unreachable_scheduler_is_a_clear_error():
    with (
        dask.config.set({"distributed.comm.timeouts.connect": "1s"}),
        pytest.raises(ValueError, match="`scheduler`: cannot connect"),
    ):
        run_chunks(toy.seeded_chunk, ARGS[:1], scheduler="tcp://127.0.0.1:9", progress=False)
