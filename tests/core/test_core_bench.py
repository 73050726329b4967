"""Benchmark framework and the fisher benchmark (keys and sanity, not speed)."""

import inspect
import json

import pytest

from aoaswarm.cli.main import main
from aoaswarm.experiments import bench

KEYS = {
    "receiver_evals_per_s",
    "receiver_evals_per_cpu_s",
    "receiver_evals_per_s_unchecked",
    "seconds",
    "configs",
    "receivers",
    "chunk",
    "reference",
    "reference_receiver_evals_per_s",
    "speedup_vs_reference",
    "max_rel_diff_vs_reference",
    "target_receiver_evals_per_s",
    "meets_target",
    "load_avg_1min",
    "public_kernel",
    "public_kernel_first_call",
    "compiled_receiver_evals_per_s",
    "compiled_receiver_evals_per_cpu_s",
    "chunked_receiver_evals_per_s",
    "chunked_receiver_evals_per_cpu_s",
    "numpy_one_pass_receiver_evals_per_s",
    "public_over_chunked",
    "compiled_over_chunked",
    "compiled_over_chunked_cpu",
    "compiled_equals_chunked",
    "compiled_target_receiver_evals_per_s",
    "compiled_meets_target",
    "threads",
}


def test_registry_entries_resolve_and_accept_their_quick_arguments():
    assert "fisher" in bench.BENCHMARKS
    for name in bench.BENCHMARKS:
        fn = bench.resolve(name)
        inspect.signature(fn).bind(**bench.QUICK.get(name, {}))  # TypeError if not accepted
    with pytest.raises(ValueError, match="unknown benchmark 'nope'"):
        bench.resolve("nope")


def test_fisher_bench_small_run_agrees_with_reference():
    out = bench.bench_fisher(
        configs=3000, reference_configs=1000, repeats=1, receivers=5, scaling=False, startup=False
    )
    assert set(out) == KEYS
    assert out["compiled_equals_chunked"]
    assert out["configs"] == 3000 and out["receivers"] == 5
    assert out["receiver_evals_per_s"] > 0 and out["speedup_vs_reference"] > 0
    # the fast kernel and the trigonometric matrix inverse agree (cond(J) of these scenes is
    # modest, so eps * cond << 1e-9)
    assert out["max_rel_diff_vs_reference"] < 1e-9
    json.dumps(out)


def test_bench_cli_quick_json(capsys):
    assert main(["bench", "fisher", "--quick", "--json"]) == 0
    captured = capsys.readouterr()
    got = json.loads(captured.out)
    assert set(got) == {"fisher"} and set(got["fisher"]) == KEYS
    assert isinstance(got["fisher"]["receiver_evals_per_s"], float)
    assert "bench fisher" in captured.err  # progress on stderr, not stdout


def test_bench_cli_all_and_human_output(capsys, monkeypatch):
    # keep 'all' to the fisher entry so the test does not run other subsystems' benchmarks
    monkeypatch.setattr(bench, "BENCHMARKS", {"fisher": bench.BENCHMARKS["fisher"]})
    assert main(["bench", "all", "--quick"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("fisher:") and "receiver_evals_per_s:" in out


def test_bench_cli_unknown_name_exits_2(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["bench", "nope"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "NAME" in err


@pytest.mark.slow
def test_fisher_scaling_table_and_startup_cost():
    rows = bench.fisher_scaling(receivers=3, batches=(1, 100), budget_s=0.001)
    assert [r["configs"] for r in rows] == [1, 100]
    for r in rows:
        assert all(r[k] > 0 for k in ("public", "numpy", "chunked", "compiled"))
    start = bench.fisher_startup()
    # compiling takes longer than loading the cache; both are real, positive times
    assert 0 < start["cached_s"] < start["compile_s"]
