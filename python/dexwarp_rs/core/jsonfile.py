"""The tools' JSON reports, written as strict JSON (RFC 8259) that any parser reads.

Python's ``json`` writes NaN and ±inf as bare ``NaN`` / ``Infinity``, which strict parsers (JavaScript,
``jq``, serde) reject; a rate over an empty group or a diverged episode's trace is exactly such a value. Every
tool writes through ``write_json``: non-finite floats become ``null``, numpy arrays and scalars plain JSON
types, and the file appears atomically (a half-written report never replaces a good one).
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["jsonable", "write_json"]


def jsonable(value: Any) -> Any:
    """``value`` as plain JSON types: dicts (keys as strings), lists (from tuples and numpy arrays), numpy
    scalars as Python ones, non-finite floats as None."""
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist())
    if isinstance(value, np.generic):
        return jsonable(value.item())
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def write_json(obj: Any, path: str | os.PathLike[str], indent: int = 2) -> Path:
    """``jsonable(obj)`` written to ``path`` (parent folders made, atomically); returns the path."""
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.tmp")
    tmp.write_text(json.dumps(jsonable(obj), indent=indent, allow_nan=False) + "\n")
    os.replace(tmp, out)
    return out
