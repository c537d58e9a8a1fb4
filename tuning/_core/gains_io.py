"""Tuned gains on disk: JSON by dotted name, with the paper's values, the units and the bounds,
checked entry by entry when read back."""

import json
import math
import pathlib

import jax.numpy as jnp
import numpy as np

import jarc

from .gains import _ROUNDING, get_gain, set_gain


FORMAT = "jarc-tuned-gains/1"
#: The fields of one gain's entry in the file.
ENTRY_FIELDS = ("value", "paper", "unit", "low", "high", "log")


def save_gains(path, gains, space, paper_gains) -> pathlib.Path:
    """Write the tuned gains of `space` to `path` as JSON, atomically (a reader sees the whole
    file or the old one; on a full disk no temporary file is left):

    ```json
    {"format": "jarc-tuned-gains/1", "names": ["p1", ...], "gains": {"p1": {"value": 162.3,
     "paper": 140.0, "unit": "1/s", "low": 20.0, "high": 2000.0, "log": true}, ...}}
    ```

    **Arguments:** `path` (the file), `gains` (the tuned gains pytree), `space` (the
    `GainSpace` that was tuned), `paper_gains` (the start, e.g. the paper's gains). Each gain's
    `unit` is the one its field declares (`jarc.extend.unit_of(gains, name)`); `names` lists
    the space's gains, so a reader can tell when one is missing.

    **Returns:** the path written.
    """
    path = pathlib.Path(path)
    entries = {}
    for name, low, high, log in zip(space.names, space.lows, space.highs, space.log):
        entries[name] = {
            "value": float(get_gain(gains, name)),
            "paper": float(get_gain(paper_gains, name)),
            "unit": jarc.extend.unit_of(gains, name),
            "low": low,
            "high": high,
            "log": log,
        }
    document = {"format": FORMAT, "names": list(space.names), "gains": entries}
    path.parent.mkdir(parents=True, exist_ok=True)
    text = json.dumps(document, indent=2)
    return jarc.io.atomic_write(path, lambda f: f.write(text.encode()))


def _is_number(value) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _entry(where: str, name: str, entry, like, space) -> float:
    """One gain's checked value (see `load_gains`)."""
    if not isinstance(entry, dict):
        raise ValueError(
            f"{where}: gain {name!r} must be an object with {list(ENTRY_FIELDS)}, got {entry!r}"
        )
    unknown = sorted(set(entry) - set(ENTRY_FIELDS))
    missing = [f for f in ENTRY_FIELDS if f not in entry]
    if unknown or missing:
        raise ValueError(
            f"{where}: gain {name!r} must have exactly the fields {list(ENTRY_FIELDS)}"
            + (f"; unknown {unknown}" if unknown else "")
            + (f"; missing {missing}" if missing else "")
        )
    try:
        get_gain(like, name)
    except ValueError as err:
        raise ValueError(f"{where}: {err} ({type(like).__name__})") from None
    declared = jarc.extend.unit_of(like, name)
    unit = entry["unit"]
    if not isinstance(unit, str):
        raise ValueError(f"{where}: gain {name!r}: unit must be a string, got {unit!r}")
    if unit != declared:
        raise ValueError(
            f"{where}: gain {name!r} is in {unit or 'no unit'!s} in the file but in "
            f"{declared or 'no unit'} in the gains it is loaded into ({type(like).__name__}); "
            "load it into the gains of the controller it was tuned for"
        )
    shown = f" {unit}" if unit else ""
    for field in ("value", "paper", "low", "high"):
        v = entry[field]
        if not _is_number(v) or not math.isfinite(v):
            raise ValueError(
                f"{where}: gain {name!r}: {field} must be a finite number ({unit or 'no unit'}),"
                f" got {v!r}"
            )
    if not isinstance(entry["log"], bool):
        raise ValueError(f"{where}: gain {name!r}: log must be true or false, got {entry['log']!r}")
    value, low, high = float(entry["value"]), float(entry["low"]), float(entry["high"])
    if not low < high:
        raise ValueError(
            f"{where}: gain {name!r}: low = {low!r}{shown} must be below high = {high!r}{shown}"
        )
    if entry["log"] and low <= 0:
        raise ValueError(
            f"{where}: gain {name!r}: a gain in log coordinates needs low > 0, got {low!r}{shown}"
        )
    if space is not None:
        i = space.names.index(name)
        file_box = (low, high, entry["log"])
        space_box = (space.lows[i], space.highs[i], space.log[i])
        if file_box != space_box:
            raise ValueError(
                f"{where}: gain {name!r}: the file's bounds [{low!r}, {high!r}]{shown} (log "
                f"{entry['log']}) are not the space's [{space.lows[i]!r}, "
                f"{space.highs[i]!r}]{shown} (log {space.log[i]}): it was tuned in another space"
            )
        if space.units[i] and space.units[i] != unit:
            raise ValueError(
                f"{where}: gain {name!r} is in {unit} in the file but in {space.units[i]} in "
                "the space"
            )
    slack = _ROUNDING * max(abs(low), abs(high))
    if not low - slack <= value <= high + slack:
        raise ValueError(
            f"{where}: gain {name!r} = {value!r}{shown} lies outside its bounds [{low!r}, "
            f"{high!r}]{shown}"
        )
    return value


def load_gains(path, like, *, space=None):
    """The gains pytree of a file written by `save_gains`: `like` (a gains pytree of the same
    controller, e.g. the paper's) with every gain of the file set to its tuned value.

    The file is checked before anything is set, entry by entry: it is strict JSON (no key
    twice in one object, no NaN / Infinity), of the format `FORMAT`, its `gains` an object
    holding every gain its `names` list (and, with `space`, exactly the space's gains), each
    with exactly the fields of `ENTRY_FIELDS`; `value`, `paper`, `low` and `high` finite
    numbers (not booleans), `low < high` (and `low > 0` in log coordinates), the value inside
    its bounds, the unit the one the field of `like` declares (`jarc.extend.unit_of`) and,
    with `space`, the bounds and units the space's.

    **Arguments:** `path` (the file), `like` (the gains to load into), `space` (optional: the
    `GainSpace` the file must be for).

    **Raises:** `ValueError` naming the file, the gain, the field and the value.
    """
    where = str(path)
    document = jarc.io.read_json(path, "tuned-gains file")
    if not isinstance(document, dict) or document.get("format") != FORMAT:
        got = document.get("format") if isinstance(document, dict) else type(document).__name__
        raise ValueError(
            f"{where}: not a tuned-gains file (expected format {FORMAT!r}, got {got!r}); write "
            "it with tuning.save_gains"
        )
    unknown = sorted(set(document) - {"format", "names", "gains"})
    if unknown:
        raise ValueError(
            f"{where}: unknown keys {unknown} (a tuned-gains file has format, names, gains)"
        )
    entries = document.get("gains")
    if not isinstance(entries, dict):
        raise ValueError(f"{where}: 'gains' must be an object {{name: entry}}, got {entries!r}")
    names = document.get("names", list(entries))
    if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
        raise ValueError(f"{where}: 'names' must be a list of gain names, got {names!r}")
    if not entries:
        listed = names or (list(space.names) if space is not None else [])
        raise ValueError(
            f"{where}: 'gains' is empty: the file holds no tuned gain"
            + (f" (it lists {listed})" if listed else "")
        )
    expected = list(space.names) if space is not None else names
    missing = [n for n in expected if n not in entries]
    if missing:
        raise ValueError(
            f"{where}: gain(s) {missing} missing from 'gains' (the file lists {names}"
            + (f", the space {list(space.names)}" if space is not None else "")
            + "); a tuned-gains file holds every tuned gain"
        )
    extra = [n for n in entries if n not in expected]
    if extra:
        raise ValueError(
            f"{where}: gain(s) {extra} in 'gains' are not "
            + ("the space's" if space is not None else "in its 'names'")
            + f" ({expected})"
        )
    values = {name: _entry(where, name, entries[name], like, space) for name in expected}
    gains = like
    for name, value in values.items():
        dtype = jnp.asarray(get_gain(like, name)).dtype
        gains = set_gain(gains, name, jnp.asarray(np.asarray(value), dtype=dtype))
    return gains
