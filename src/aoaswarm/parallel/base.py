"""Interfaces of the scale-out layer: what a chunk function is, and what identifies a job.

A *job* is one function applied to a sequence of chunk arguments,
``results[i] = fn(chunk_args[i])``. Each chunk derives its random numbers from its own
arguments (a seed and the chunk's run indices, through ``SeedSequence.spawn``), so the result
of a chunk does not depend on where, when or next to what it runs. That is what makes serial,
local-cluster and multi-machine runs bit-identical and lets an interrupted job resume.

:class:`JobSignature` names a job for the on-disk :class:`~aoaswarm.parallel.store.ChunkStore`:
the function (``module:qualname``), a SHA-256 of the canonical encoding of its arguments, the
seed and the number of chunks. Two jobs with the same signature compute the same chunks.
"""

from __future__ import annotations

import dataclasses
import enum
import functools
import hashlib
import importlib
import math
import struct
from collections.abc import Callable, Mapping, Sequence
from pathlib import PurePath
from typing import Any

import numpy as np

ChunkFn = Callable[[Any], Any]
"""A chunk function: one argument (the chunk's description), one result."""


def function_name(fn: ChunkFn) -> str:
    """Return ``"module:qualname"`` of an importable top-level function.

    Worker processes (possibly on other machines) import the function by this name, so
    lambdas, nested functions, bound methods and functions of ``__main__`` are rejected.
    A :func:`functools.partial` of such a function is accepted; its name is the wrapped
    function's (its bound arguments enter the job's argument hash instead).

    Raises
    ------
    ValueError
        Naming ``fn`` when it cannot be imported by reference.
    """
    target = fn.func if isinstance(fn, functools.partial) else fn
    module = getattr(target, "__module__", None)
    qualname = getattr(target, "__qualname__", None)
    if not callable(target) or module is None or qualname is None:
        raise ValueError(f"`fn` must be a top-level function, got {type(target).__name__}")
    if module == "__main__" or "<" in qualname or "." in qualname:
        raise ValueError(
            f"`fn` must be an importable top-level function (workers import it by name), "
            f"got {module}:{qualname}"
        )
    try:
        found = getattr(importlib.import_module(module), qualname)
    except (ImportError, AttributeError):
        found = None
    if found is not target:
        raise ValueError(f"`fn`: {module}:{qualname} is not importable by that name")
    return f"{module}:{qualname}"


def _encode(obj: Any, out: list[bytes]) -> None:
    """Append a canonical, type-tagged byte encoding of ``obj`` to ``out``."""
    if obj is None or isinstance(obj, bool):
        out.append(b"N" if obj is None else (b"T" if obj else b"F"))
    elif isinstance(obj, int | np.integer):
        out.append(b"i" + str(int(obj)).encode() + b";")
    elif isinstance(obj, float | np.floating):
        x = float(obj)
        out.append(b"f" + (b"nan" if math.isnan(x) else struct.pack("<d", x)))
    elif isinstance(obj, str):
        raw = obj.encode()
        out.append(b"s" + str(len(raw)).encode() + b":" + raw)
    elif isinstance(obj, bytes):
        out.append(b"b" + str(len(obj)).encode() + b":" + obj)
    elif isinstance(obj, range):
        out.append(b"r" + f"{obj.start},{obj.stop},{obj.step};".encode())
    elif isinstance(obj, np.ndarray):
        if obj.dtype.hasobject:
            raise ValueError("`chunk_args`: object arrays cannot be hashed")
        out.append(b"a" + f"{obj.dtype.str}{obj.shape};".encode())
        out.append(np.ascontiguousarray(obj).tobytes())
    elif isinstance(obj, np.random.SeedSequence):
        _encode(("SeedSequence", obj.entropy, tuple(obj.spawn_key), obj.pool_size), out)
    elif isinstance(obj, enum.Enum):
        _encode((type(obj).__qualname__, obj.value), out)
    elif isinstance(obj, PurePath):
        _encode(("path", str(obj)), out)
    elif isinstance(obj, functools.partial):
        _encode((function_name(obj), obj.args, obj.keywords), out)
    elif callable(obj) and hasattr(obj, "__qualname__") and not isinstance(obj, type):
        _encode(("function", function_name(obj)), out)
    elif isinstance(obj, Mapping):
        items = sorted(obj.items(), key=lambda kv: repr(kv[0]))
        out.append(b"d" + str(len(items)).encode() + b";")
        for k, v in items:
            _encode(k, out)
            _encode(v, out)
    elif isinstance(obj, tuple | list):
        out.append(b"l" + str(len(obj)).encode() + b";")
        for v in obj:
            _encode(v, out)
    elif dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        fields = {f.name: getattr(obj, f.name) for f in dataclasses.fields(obj)}
        _encode(("dataclass", type(obj).__qualname__, fields), out)
    elif hasattr(obj, "model_dump") and hasattr(type(obj), "model_fields"):  # pydantic v2
        _encode(("model", type(obj).__qualname__, obj.model_dump(mode="json")), out)
    else:
        raise ValueError(
            f"`chunk_args`: cannot hash a {type(obj).__name__} for the job signature; use "
            "numbers, strings, arrays, tuples, dicts, dataclasses or pydantic models"
        )


def args_hash(obj: Any) -> str:
    """SHA-256 (hex) of the canonical encoding of ``obj``.

    Equal for equal values across processes and machines (no ``hash()`` randomization, no
    memory addresses): numbers by value (floats by their IEEE-754 bits), arrays by dtype,
    shape and bytes, dicts with sorted keys, dataclasses and pydantic models by their fields.
    """
    out: list[bytes] = []
    _encode(obj, out)
    return hashlib.sha256(b"".join(out)).hexdigest()


@dataclasses.dataclass(frozen=True)
class JobSignature:
    """What identifies a job in a :class:`~aoaswarm.parallel.store.ChunkStore` manifest.

    Attributes
    ----------
    function : str
        ``"module:qualname"`` of the chunk function.
    args_hash : str
        SHA-256 of the chunk arguments (and of a :func:`functools.partial`'s bound arguments).
    seed : int or None
        The job's root seed, recorded so that a refused resume can name it.
    n_chunks : int
        Number of chunks.
    """

    function: str
    args_hash: str
    seed: int | None
    n_chunks: int

    @classmethod
    def of(cls, fn: ChunkFn, chunk_args: Sequence, *, seed: int | None = None) -> JobSignature:
        """Signature of ``fn`` applied to ``chunk_args`` under root seed ``seed``."""
        bound = (fn.args, fn.keywords) if isinstance(fn, functools.partial) else None
        return cls(
            function=function_name(fn),
            args_hash=args_hash((bound, list(chunk_args))),
            seed=None if seed is None else int(seed),
            n_chunks=len(chunk_args),
        )

    def to_json(self) -> dict[str, Any]:
        """The signature as a JSON object."""
        return dataclasses.asdict(self)

    def mismatch(self, other: JobSignature) -> str | None:
        """Describe the first field in which ``other`` differs, or ``None`` if equal."""
        for f in dataclasses.fields(self):
            mine, theirs = getattr(self, f.name), getattr(other, f.name)
            if mine != theirs:
                return f"{f.name}: stored {theirs!r}, this job {mine!r}"
        return None
