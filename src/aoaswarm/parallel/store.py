"""On-disk store of finished chunk results, so an interrupted job resumes where it stopped.

Layout of a store directory::

    manifest.json          job signature (function, args hash, seed, n_chunks) + versions
    chunk-000000.npz       one file per finished chunk, written atomically
    chunk-000001.parquet
    ...

Formats, chosen by the result's type (never pickle, so a store is safe to read and
portable across Python versions):

==============================================  ============  ==================================
result type                                     file          read back as
==============================================  ============  ==================================
``dict[str, numpy.ndarray]`` (no object dtype)  ``.npz``      the same dict, exact dtypes/values
``xarray.Dataset``                              ``.xr.npz``   the dataset (:mod:`.codecs`)
``pyarrow.Table``                               ``.parquet``  the table, schema metadata kept
JSON values (dict / list / str / number)        ``.json``     the JSON value (tuples -> lists)
==============================================  ============  ==================================

Any other type goes through the store's ``encode`` / ``decode`` pair (e.g.
:func:`~aoaswarm.parallel.codecs.dataclass_to_arrays`).

A file is written to a temporary name in the same directory, flushed to disk and renamed
(``os.replace``, atomic on POSIX and Windows), so a crash leaves either the whole chunk or no
chunk, never a torn one.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import re
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError
from .base import JobSignature
from .codecs import arrays_to_xarray, xarray_to_arrays

MANIFEST = "manifest.json"
_FORMAT_VERSION = 1
_CHUNK_RE = re.compile(r"^chunk-(\d{6,})\.(npz|xr\.npz|parquet|json)$")
_EXTENSIONS = ("npz", "xr.npz", "parquet", "json")


class ChunkStore:
    """Finished chunk results of one job in ``directory`` (created on :meth:`bind`).

    Parameters
    ----------
    directory : str or os.PathLike
        Where the manifest and chunk files live. One job per directory.
    encode, decode : callable, optional
        For chunk results of another type (a dataclass, say): ``encode(result)`` returns one
        of the storable types of the table above and ``decode(stored)`` rebuilds the result.
        Both run in the calling process, so the chunk function stays unchanged.

    Examples
    --------
    >>> store = ChunkStore(tmp_path / "job")                      # doctest: +SKIP
    >>> run_chunks(fn, args, store=store, seed=7)                  # doctest: +SKIP
    """

    def __init__(
        self,
        directory: str | os.PathLike,
        *,
        encode: Callable[[Any], Any] | None = None,
        decode: Callable[[Any], Any] | None = None,
    ) -> None:
        self.directory = Path(directory)
        self.encode = encode
        self.decode = decode
        self._signature: JobSignature | None = None

    def __repr__(self) -> str:
        return f"ChunkStore({str(self.directory)!r})"

    # -- manifest -------------------------------------------------------------------------
    @property
    def signature(self) -> JobSignature | None:
        """The job signature in the manifest, or ``None`` if there is none yet."""
        path = self.directory / MANIFEST
        if not path.exists():
            return None
        try:
            data = json.loads(path.read_text())
            return JobSignature(**data["job"])
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise InputError(f"`store`: {path} is not a chunk-store manifest ({exc})") from None

    def bind(self, signature: JobSignature) -> None:
        """Attach the store to a job: write the manifest, or check that it is the same job.

        Raises
        ------
        ValueError
            If the directory already holds chunks of a different job (the message names the
            first differing field: function, args_hash, seed or n_chunks).
        """
        stored = self.signature
        if stored is None:
            if self.directory.exists() and not self.directory.is_dir():
                raise InputError(f"`store`: {self.directory} exists and is not a directory")
            if self.finished():
                raise InputError(f"`store`: {self.directory} holds chunk files but no manifest")
            from .. import __version__

            self.directory.mkdir(parents=True, exist_ok=True)
            manifest = {
                "format": _FORMAT_VERSION,
                "aoaswarm_version": __version__,
                "job": signature.to_json(),
            }
            raw = _json_bytes(manifest)
            _atomic_write(self.directory / MANIFEST, lambda p: p.write_bytes(raw))
        else:
            why = signature.mismatch(stored)
            if why is not None:
                raise InputError(
                    f"`store`: {self.directory} holds a different job ({why}); refusing to "
                    "resume it: use another directory, or delete this one to start over"
                )
        self._signature = signature

    # -- chunks ---------------------------------------------------------------------------
    def finished(self) -> list[int]:
        """Indices of the chunks on disk, sorted."""
        if not self.directory.is_dir():
            return []
        found = (_CHUNK_RE.match(p.name) for p in self.directory.iterdir())
        return sorted({int(m.group(1)) for m in found if m})

    def has(self, index: int) -> bool:
        """Whether chunk ``index`` is on disk."""
        return self._path_of(index) is not None

    def save(self, index: int, result: Any) -> Path:
        """Write chunk ``index`` atomically in the format of its type; return the file path."""
        if self._signature is None:
            raise ValueError("`store`: bind(signature) before saving chunks")
        ext, write = _writer(self.encode(result) if self.encode is not None else result)
        path = self.directory / f"chunk-{int(index):06d}.{ext}"
        _atomic_write(path, write)
        return path

    def load(self, index: int) -> Any:
        """Read chunk ``index`` back (see the table in the module docstring)."""
        path = self._path_of(index)
        if path is None:
            raise InputError(f"`index`: chunk {index} is not in {self.directory}")
        stored = _read(path)
        return self.decode(stored) if self.decode is not None else stored

    def clear(self) -> None:
        """Delete the manifest and every chunk file (and the directory if then empty)."""
        if not self.directory.is_dir():
            return
        for p in self.directory.iterdir():
            if _CHUNK_RE.match(p.name) or p.name == MANIFEST or ".tmp-" in p.name:
                p.unlink()
        with contextlib.suppress(OSError):
            self.directory.rmdir()
        self._signature = None

    def _path_of(self, index: int) -> Path | None:
        for ext in _EXTENSIONS:
            p = self.directory / f"chunk-{int(index):06d}.{ext}"
            if p.exists():
                return p
        return None


# -- formats ----------------------------------------------------------------------------------
def _writer(result: Any):
    """``(extension, write(path))`` for ``result``; ValueError for unsupported types."""
    if isinstance(result, dict) and result and all(isinstance(k, str) for k in result):
        if all(isinstance(v, np.ndarray) for v in result.values()):
            bad = [k for k, v in result.items() if v.dtype.hasobject]
            if bad:
                raise ValueError(f"chunk result: array {bad[0]!r} has object dtype")
            return "npz", lambda p: _write_npz(p, result)
    if type(result).__name__ == "Dataset" and type(result).__module__.startswith("xarray"):
        arrays = xarray_to_arrays(result)
        return "xr.npz", lambda p: _write_npz(p, arrays)
    if type(result).__name__ == "Table" and type(result).__module__.startswith("pyarrow"):

        def write_parquet(p):
            import pyarrow.parquet as pq

            pq.write_table(result, str(p))

        return "parquet", write_parquet
    try:
        raw = _json_bytes(result)
    except (TypeError, ValueError):
        raise ValueError(
            f"chunk result of type {type(result).__name__} cannot be stored: return a dict of "
            "numpy arrays, an xarray.Dataset, a pyarrow.Table or JSON values (or give the "
            "store an `encode`)"
        ) from None
    return "json", lambda p: p.write_bytes(raw)


def _write_npz(path: Path, arrays: dict[str, np.ndarray]) -> None:
    # numpy's own .npz layout (one .npy per key in a zip), written without pickle and
    # without np.savez's reserved keyword names
    with zipfile.ZipFile(path, mode="w", compression=zipfile.ZIP_STORED, allowZip64=True) as zf:
        for key, arr in arrays.items():
            with zf.open(key + ".npy", mode="w", force_zip64=True) as member:
                np.lib.format.write_array(member, np.asanyarray(arr), allow_pickle=False)


def _read(path: Path) -> Any:
    ext = path.name.split(".", 1)[1]
    if ext == "xr.npz":
        with np.load(path, allow_pickle=False) as z:
            return arrays_to_xarray({k: z[k] for k in z.files})
    if ext == "npz":
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    if ext == "parquet":
        import pyarrow.parquet as pq

        return pq.read_table(path)
    return json.loads(path.read_text())


def _json_bytes(value: Any) -> bytes:
    def check(v):
        if isinstance(v, float) and not math.isfinite(v):
            raise ValueError("non-finite float")
        if isinstance(v, dict):
            for k, x in v.items():
                if not isinstance(k, str):
                    raise TypeError("non-string key")
                check(x)
        elif isinstance(v, list | tuple):
            for x in v:
                check(x)
        elif not (v is None or isinstance(v, bool | int | float | str)):
            raise TypeError(type(v).__name__)

    check(value)
    return json.dumps(value, indent=1, sort_keys=True).encode()


def _atomic_write(path: Path, write) -> None:
    """``write(tmp)`` to a temporary file beside ``path``, fsync it, rename it to ``path``."""
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        write(tmp)
        fd = os.open(tmp, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, path)
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
