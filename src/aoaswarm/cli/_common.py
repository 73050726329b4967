"""Shared CLI helpers: one-line errors with exit status 2, point parsing, JSON output."""

from __future__ import annotations

import argparse
import json
import math
import re
import sys

import numpy as np

from .._jsonutil import jsonable
from ..errors import InputError


class UsageError(InputError):
    """Bad command-line input; printed as one line, exit status 2."""


#: largest coordinate [m] accepted on the command line (squares stay far from overflow)
MAX_COORDINATE_M = 1e9

#: values such as "-9600,-5000" or "-1.5e3,2" are values, not options
_NEGATIVE_VALUE = re.compile(r"^-(\d|\.\d)[\d.,eE+-]*$")


class Parser(argparse.ArgumentParser):
    """ArgumentParser whose errors are one line on stderr and exit status 2, and which lets
    negative coordinates (``--sensors -9600,-5000``) follow an option."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = _NEGATIVE_VALUE

    def error(self, message):  # argparse API
        self.exit(2, f"{self.prog}: error: {message}\n")

    def parse_known_args(self, args=None, namespace=None):  # argparse API
        ns, extra = super().parse_known_args(args, namespace)
        for a in self._actions:  # "--opt=--" reaches a one-value option as a list
            if isinstance(a, argparse._StoreAction) and a.nargs is None:
                if isinstance(getattr(ns, a.dest, None), list):
                    self.error(f"argument {'/'.join(a.option_strings)}: expected one value")
        return ns, extra


#: largest value of a positive number / count typed on the command line
MAX_POSITIVE = 1e12
MAX_COUNT = 10**9


def _one_value(text, option: str) -> str:
    # argparse hands "--opt=--" over as a list
    if not isinstance(text, str):
        raise UsageError(f"{option}: expected one value, got {text!r}")
    return text


def parse_positive(text: str, option: str, *, integer: bool = False, unit: str = ""):
    """Parse a finite positive number <= 1e12 (or integer in 1..1e9); errors name ``option``
    and ``unit``."""
    u = f" [{unit}]" if unit else ""
    text = _one_value(text, option)
    try:
        v = int(text) if integer else float(text)
    except ValueError:
        kind = "a positive integer" if integer else "a number"
        raise UsageError(f"{option}: expected {kind}{u}, got {text!r}") from None
    if not math.isfinite(v) or v <= 0:
        raise UsageError(f"{option}: must be finite and positive{u}, got {text!r}")
    if v > (MAX_COUNT if integer else MAX_POSITIVE):
        top = f"{MAX_COUNT:g}" if integer else f"{MAX_POSITIVE:g}"
        raise UsageError(f"{option}: must be at most {top}{u}, got {text!r}")
    return v


def add_noise_options(p, *, variance_term: bool = True) -> None:
    """``--a``, ``--snr0``, ``--r0`` of the paper's noise model (and ``--no-variance-term``)."""
    g = p.add_argument_group("noise model (paper eq. 2)")
    g.add_argument("--a", default="0.01", help="path-loss constant a (paper: 0.01)")
    g.add_argument("--snr0", default="10", help="minimum SNR, linear (our default 10)")
    g.add_argument("--r0", default="1000", help="range [m] of the variance floor (default 1000)")
    if variance_term:
        g.add_argument(
            "--no-variance-term",
            action="store_true",
            help="drop the information carried by the range-dependent variance",
        )


def add_scaleout_options(p, *, resume_help: str | None = None) -> None:
    """``--workers N`` and ``--scheduler ADDRESS`` (and ``--resume`` where chunks are kept)."""
    p.add_argument("--workers", type=int, default=1, help="worker processes (scale-out)")
    p.add_argument("--scheduler", help="address of a Dask scheduler (scale-out)")
    if resume_help:
        p.add_argument("--resume", action="store_true", help=resume_help)


def noise_from_args(args):
    """The :class:`~aoaswarm.RangeDependentNoise` of :func:`add_noise_options`' values."""
    from ..core.noise import RangeDependentNoise

    return RangeDependentNoise(
        a=parse_positive(args.a, "--a", unit="path-loss constant, dimensionless"),
        snr0=parse_positive(args.snr0, "--snr0", unit="linear SNR"),
        r0=parse_positive(args.r0, "--r0", unit="m"),
    )


def parse_point(text: str, *, option: str) -> tuple[float, float]:
    """Parse ``"X,Y"`` into two finite floats; errors name ``option``."""
    parts = _one_value(text, option).split(",")
    if len(parts) != 2:
        raise UsageError(f"{option}: expected X,Y, got {text!r}")
    try:
        x, y = (float(p) for p in parts)
    except ValueError:
        raise UsageError(f"{option}: malformed number in {text!r}") from None
    if not (math.isfinite(x) and math.isfinite(y)):
        raise UsageError(f"{option}: coordinates must be finite, got {text!r}")
    if max(abs(x), abs(y)) > MAX_COORDINATE_M:
        raise UsageError(
            f"{option}: coordinates must lie within +-{MAX_COORDINATE_M:g} m, got {text!r}"
        )
    return x, y


def parse_points(texts, *, option: str) -> np.ndarray:
    """Parse a list of ``"X,Y"`` strings into an ``(M, 2)`` array."""
    return np.array([parse_point(t, option=option) for t in texts], dtype=np.float64)


def parse_floats(text: str, *, option: str) -> np.ndarray:
    """Parse ``"a,b,c"`` into finite floats."""
    text = _one_value(text, option)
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
