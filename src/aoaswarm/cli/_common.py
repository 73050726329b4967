"""Shared CLI helpers: one-line errors with exit status 2, point parsing, JSON output."""

from __future__ import annotations

import argparse
import json
import math
import sys

import numpy as np

from .._jsonutil import jsonable


class UsageError(ValueError):
    """Bad command-line input; printed as one line, exit status 2."""


class Parser(argparse.ArgumentParser):
    """ArgumentParser whose errors are one line on stderr and exit status 2."""

    def error(self, message):  # argparse API
        self.exit(2, f"{self.prog}: error: {message}\n")


def parse_point(text: str, *, option: str) -> tuple[float, float]:
    """Parse ``"X,Y"`` into two finite floats; errors name ``option``."""
    parts = text.split(",")
    if len(parts) != 2:
        raise UsageError(f"{option}: expected X,Y, got {text!r}")
    try:
        x, y = (float(p) for p in parts)
    except ValueError:
        raise UsageError(f"{option}: malformed number in {text!r}") from None
    if not (math.isfinite(x) and math.isfinite(y)):
        raise UsageError(f"{option}: coordinates must be finite, got {text!r}")
    return x, y


def parse_points(texts, *, option: str) -> np.ndarray:
    """Parse a list of ``"X,Y"`` strings into an ``(M, 2)`` array."""
    return np.array([parse_point(t, option=option) for t in texts], dtype=np.float64)


def parse_floats(text: str, *, option: str) -> np.ndarray:
    """Parse ``"a,b,c"`` into finite floats."""
    try:
        vals = np.array([float(p) for p in text.split(",")], dtype=np.float64)
    except ValueError:
        raise UsageError(f"{option}: malformed number in {text!r}") from None
    if not np.all(np.isfinite(vals)):
        raise UsageError(f"{option}: values must be finite, got {text!r}")
    return vals


def emit_json(obj) -> None:
    """Print one JSON object on stdout."""
    sys.stdout.write(json.dumps(jsonable(obj)) + "\n")
