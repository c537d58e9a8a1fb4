"""Files every part of jarc writes: JSON-safe values, and JSON written atomically."""

import json
import math
import os
import pathlib

import numpy as np


def jsonable(x):
    """`x` with every integer as a Python int and every other number as a Python float
    (non-finite ones as strings: "inf", "nan"), so `json.dumps` writes strict JSON. Dicts,
    lists and tuples are converted entry by entry (keys as strings); anything else that is
    not a number becomes its `str`."""
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [jsonable(v) for v in x]
    if isinstance(x, bool | str) or x is None:
        return x
    if isinstance(x, int | np.integer):
        return int(x)
    try:
        value = float(x)
    except (TypeError, ValueError):
        return str(x)
    return value if math.isfinite(value) else str(value)


def write_json(path, payload, *, indent: int = 2) -> pathlib.Path:
    """Write `jsonable(payload)` to `path` atomically (a reader sees the whole file or the old
    one): a temporary file beside it, flushed and fsynced, moved into place. Returns the
    path."""
    path = pathlib.Path(path)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    try:
        with open(tmp, "w") as f:
            json.dump(jsonable(payload), f, indent=indent)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path
