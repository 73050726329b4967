"""Run ``aoaswarm`` in a fresh interpreter (what a user's shell does)."""

from __future__ import annotations

import os
import subprocess
import sys


def cli(*args, timeout=600, check=False, env=None):
    """Run ``aoaswarm ARGS``; returns the CompletedProcess (text, captured)."""
    return subprocess.run(
        [sys.executable, "-m", "aoaswarm.cli.main", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=timeout,
        check=check,
        env={**os.environ, "MPLBACKEND": "Agg", **(env or {})},
    )
