"""The CLI's and benchmarks' own BLAS thread limit (issue 15 item 2)."""

import json
import os
import subprocess
import sys

from threadpoolctl import threadpool_info

from aoaswarm import _threads


def _blas_threads():
    return [p["num_threads"] for p in threadpool_info() if p["user_api"] == "blas"]


def test_a_user_choice_is_respected(monkeypatch):
    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "2")
    monkeypatch.setattr(_threads, "_state", {})
    before = _blas_threads()
    assert _threads.limit_blas_threads() == {"blas_threads": "2", "source": "environment"}
    assert _blas_threads() == before


def test_without_a_user_choice_blas_runs_in_one_thread(monkeypatch):
    for var in _threads.USER_VARIABLES:
        monkeypatch.setenv(var, "")
    monkeypatch.setattr(_threads, "_state", {})
    got = _threads.limit_blas_threads()
    try:
        assert got == {"blas_threads": 1, "source": "aoaswarm"}
        assert _blas_threads() and set(_blas_threads()) == {1}
        assert os.environ["OPENBLAS_NUM_THREADS"] == "1"  # for child processes
        assert _threads.thread_settings()["source"] == "aoaswarm"
    finally:
        _threads._state["limits"].restore_original_limits()


def test_installed_cli_bench_sets_its_own_limit():
    # as installed: no thread variable in the environment (the machine has 2 cores, so
    # OpenBLAS would otherwise start 2 threads)
    env = {k: v for k, v in os.environ.items() if k not in _threads.USER_VARIABLES}
    out = subprocess.run(
        [sys.executable, "-m", "aoaswarm.cli.main", "bench", "fisher", "--quick", "--json"],
        capture_output=True,
        text=True,
        env=env,
        check=True,
        timeout=300,
    )
    threads = json.loads(out.stdout)["fisher"]["threads"]
    assert threads["source"] == "aoaswarm"
    assert threads["blas"] and all(p["threads"] == 1 for p in threads["blas"])
