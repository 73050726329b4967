"""Fixtures of the reproduction tests: one shared ``reproduce --tiny`` run and a Chromium.

The run is computed once per test session even with pytest-xdist: the first worker that
needs it builds it under a file lock in the session's shared temporary folder, the others
wait and reuse the result. Chromium is installed by ``make chromium`` (``make test`` runs
it), never by the tests.
"""

from __future__ import annotations

import contextlib
import json
import os
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))
import _browser
from _reproduce_cli import cli


@contextlib.contextmanager
def _locked(path: Path):
    try:
        from filelock import FileLock
    except ImportError:  # no xdist sharing without filelock: each worker computes its own
        yield
        return
    with FileLock(str(path) + ".lock"):
        yield


def _shared_dir(tmp_path_factory) -> Path:
    base = tmp_path_factory.getbasetemp()
    # under xdist every worker has its own basetemp below a common parent
    return base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base


@pytest.fixture(scope="session")
def tiny_run(tmp_path_factory):
    """``aoaswarm reproduce --tiny --out DIR --json``: (DIR, manifest, stdout JSON, stderr)."""
    shared = _shared_dir(tmp_path_factory)
    out = shared / "reproduce_tiny"
    done = shared / "reproduce_tiny.json"
    with _locked(done):
        if not done.is_file():
            proc = cli("reproduce", "--tiny", "--out", out, "--json")
            done.write_text(
                json.dumps({"rc": proc.returncode, "stdout": proc.stdout, "stderr": proc.stderr})
            )
    info = json.loads(done.read_text())
    assert info["rc"] == 0, info["stderr"][-4000:]
    manifest = json.loads((out / "manifest.json").read_text())
    return out, manifest, json.loads(info["stdout"]), info["stderr"]


@pytest.fixture(scope="session")
def chromium():
    """Path of the system Chromium (``make chromium`` installs Debian's)."""
    path = _browser.find_chromium()
    if path is None:
        pytest.skip("no Chromium for the browser check: run `make chromium` (root, apt-get)")
    try:
        import playwright  # noqa: F401
    except ImportError:
        pytest.skip("Playwright is not installed (pip install -e '.[test]')")
    return path
