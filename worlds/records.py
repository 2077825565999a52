"""Frozen records and the strict JSON every file of the project is written with.

A record is a frozen dataclass around read-only arrays (:func:`frozen_array`). JSON goes
out through :func:`write_json` / :func:`dumps`: dataclasses, tuples, numpy scalars and
arrays become plain JSON types, and a non-finite float (NaN, infinity) becomes ``null``,
so strict parsers (``JSON.parse``, ``jq``, Python's ``json.loads`` with a
``parse_constant`` that raises) read every file: the ``NaN`` token is never written.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray


def frozen_array(values: ArrayLike, dtype: Any = float) -> NDArray:
    """A read-only copy of ``values``, for arrays held by frozen records."""
    out = np.array(values, dtype=dtype)
    out.setflags(write=False)
    return out


def jsonable(value: Any) -> Any:
    """``value`` as plain JSON types; non-finite floats become ``None``.

    Dataclass instances become objects of their fields, mappings objects with string
    keys, tuples, lists and arrays lists, numpy scalars Python numbers, paths strings.

    Raises:
        TypeError: A value with no JSON form.
    """
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: jsonable(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, Mapping):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, np.ndarray):
        return [jsonable(v) for v in value.tolist()]
    if isinstance(value, list | tuple):
        return [jsonable(v) for v in value]
    if isinstance(value, bool | np.bool_):
        return bool(value)
    if isinstance(value, int | np.integer):
        return int(value)
    if isinstance(value, float | np.floating):
        x = float(value)
        return x if math.isfinite(x) else None
    if value is None or isinstance(value, str):
        return value
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"no JSON form for {type(value).__name__}: {value!r}")


def dumps(value: Any, indent: int | None = 2) -> str:
    """Strict JSON text of ``value`` (see :func:`jsonable`)."""
    return json.dumps(jsonable(value), indent=indent, allow_nan=False)


def write_json(path: str | Path, value: Any) -> Path:
    """Write ``value`` as strict, indented JSON with a final newline; returns the path."""
    out = Path(path)
    out.write_text(dumps(value) + "\n")
    return out
