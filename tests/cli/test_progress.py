"""Progress policy (issue 17 item 4): live bars on a terminal, rare lines in a log file."""

from __future__ import annotations

import io
import json
import time

from aoaswarm import _progress
from aoaswarm.cli.main import build_parser, main


class _Tty(io.StringIO):
    def isatty(self):
        return True


def _redraws(text: str) -> int:
    return len([s for s in text.replace("\r", "\n").split("\n") if s.strip()])


def test_file_stderr_gets_few_lines(monkeypatch):
    err = io.StringIO()
    monkeypatch.setattr("sys.stderr", err)
    bar = _progress.progress_bar(total=400, desc="x")
    assert bar.mininterval == _progress.FILE_INTERVAL_S
    t0 = time.perf_counter()
    for _ in range(400):
        time.sleep(0.001)
        bar.update(1)
    bar.close()
    assert time.perf_counter() - t0 < _progress.FILE_INTERVAL_S  # so at most start + end
    assert _redraws(err.getvalue()) <= 2
    assert "400/400" in err.getvalue()


def test_terminal_keeps_tqdm_default_rate(monkeypatch):
    tty = _Tty()
    monkeypatch.setattr("sys.stderr", tty)
    bar = _progress.progress_bar(total=400, desc="x")
    assert bar.mininterval == 0.1
    for _ in range(400):
        time.sleep(0.001)
        bar.update(1)
    bar.close()
    assert _redraws(tty.getvalue()) >= 3


#: commands without progress output (they write nothing to stderr on success, tested below)
SILENT = {
    "crlb": ["--sensors", "0,0", "1000,0", "--emitter", "500,5000"],
    "geometry": ["--ranges", "1000,2000,3000"],
    "map": ["--sensors", "0,0", "1000,0", "--resolution", "8"],
    "locate": ["--sensors", "0,0", "1000,0", "--bearings", "1.0,2.0"],
}


def test_every_command_with_progress_has_quiet():
    sub = build_parser()._subparsers._group_actions[0].choices
    for name in sub:
        opts = {o for a in sub[name]._actions for o in a.option_strings}
        assert "--quiet" in opts or name in SILENT, name


def test_commands_without_quiet_write_nothing_to_stderr(tmp_path, capsys):
    for name, argv in SILENT.items():
        extra = ["--out", str(tmp_path / "m.png")] if name == "map" else []
        assert main([name, *argv, *extra]) == 0, name
        assert capsys.readouterr().err == "", name


def test_bench_quiet_silences_the_progress_lines(capsys):
    assert main(["bench", "estimators", "--quick", "--json"]) == 0
    assert "bench estimators" in capsys.readouterr().err
    assert main(["bench", "estimators", "--quick", "--json", "--quiet"]) == 0
    cap = capsys.readouterr()
    assert cap.err == "" and "estimators" in json.loads(cap.out)
