"""Exact, pickle-free conversions of chunk results to ``dict[str, numpy.ndarray]`` and back.

Two shapes of result cover the project's jobs:

- an :class:`xarray.Dataset` (simulation results): every variable's values, dims and attrs,
  the dataset attrs, and which variables are coordinates, with a JSON header under the key
  ``"__xarray__"``;
- a flat dataclass of arrays and Python scalars (dataset chunks): arrays as they are, scalars
  as 0-d arrays restored with ``.item()``, ``None`` fields listed by name.

Values and dtypes survive bit for bit (numeric, bool and string arrays); JSON attributes come
back as JSON types (a tuple becomes a list).
"""

from __future__ import annotations

import dataclasses
import json
from typing import Any

import numpy as np

XARRAY_KEY = "__xarray__"
_SCALARS_KEY = "__scalars__"
_NONE_KEY = "__none__"


def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    if isinstance(value, np.generic):
        return value.item()
    if value is None or isinstance(value, bool | int | float | str):
        return value
    raise ValueError(f"chunk result: attribute of type {type(value).__name__} is not JSON")


def _plain(values: np.ndarray, name: str) -> np.ndarray:
    """``values`` without object dtype (an object array of strings becomes a str array)."""
    if not values.dtype.hasobject:
        return values
    if all(isinstance(v, str) for v in values.reshape(-1)):
        return values.astype(str)
    raise ValueError(f"chunk result: variable {name!r} holds Python objects")


def xarray_to_arrays(ds) -> dict[str, np.ndarray]:
    """Flatten an :class:`xarray.Dataset` into npz-storable arrays (see the module doc)."""
    header: dict[str, Any] = {"attrs": _jsonable(dict(ds.attrs)), "variables": []}
    arrays: dict[str, np.ndarray] = {}
    for i, (name, var) in enumerate(ds.variables.items()):
        key = f"v{i:04d}"
        arrays[key] = _plain(np.asarray(var.values), str(name))
        header["variables"].append(
            {
                "name": str(name),
                "key": key,
                "dims": [str(d) for d in var.dims],
                "attrs": _jsonable(dict(var.attrs)),
                "coord": name in ds.coords,
            }
        )
    arrays[XARRAY_KEY] = np.array(json.dumps(header))
    return arrays


def arrays_to_xarray(arrays: dict[str, np.ndarray]):
    """Inverse of :func:`xarray_to_arrays`."""
    import xarray as xr

    header = json.loads(str(arrays[XARRAY_KEY][()]))
    coords, data = {}, {}
    for v in header["variables"]:
        var = xr.Variable(tuple(v["dims"]), arrays[v["key"]], attrs=v["attrs"])
        (coords if v["coord"] else data)[v["name"]] = var
    return xr.Dataset(data, coords=coords, attrs=header["attrs"])


def dataclass_to_arrays(obj: Any) -> dict[str, np.ndarray]:
    """Flatten a dataclass whose fields are arrays, Python/numpy scalars, strings or ``None``."""
    if not dataclasses.is_dataclass(obj) or isinstance(obj, type):
        raise ValueError(f"chunk result: expected a dataclass instance, got {type(obj).__name__}")
    arrays: dict[str, np.ndarray] = {}
    scalars, nones = [], []
    for f in dataclasses.fields(obj):
        v = getattr(obj, f.name)
        if isinstance(v, np.ndarray):
            arrays[f.name] = _plain(v, f.name)
        elif v is None:
            nones.append(f.name)
        elif isinstance(v, bool | int | float | str | np.generic):
            arrays[f.name] = np.asarray(v)
            scalars.append(f.name)
        else:
            raise ValueError(
                f"chunk result: field {f.name!r} of type {type(v).__name__} is neither an "
                "array nor a scalar"
            )
    arrays[_SCALARS_KEY] = np.array(scalars, dtype=str)
    arrays[_NONE_KEY] = np.array(nones, dtype=str)
    return arrays


def dataclass_from_arrays(cls: type, arrays: dict[str, np.ndarray]) -> Any:
    """Inverse of :func:`dataclass_to_arrays` for the dataclass type ``cls``."""
    scalars = set(arrays[_SCALARS_KEY].tolist())
    kwargs: dict[str, Any] = dict.fromkeys(arrays[_NONE_KEY].tolist())
    for key, value in arrays.items():
        if key not in (_SCALARS_KEY, _NONE_KEY):
            kwargs[key] = value.item() if key in scalars else value
    return cls(**kwargs)
