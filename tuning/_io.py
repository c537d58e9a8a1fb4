"""Tuned gains on disk: JSON by dotted name, with the paper's values and the units."""

import json
import os
import pathlib

import jax.numpy as jnp

import jarc

from ._gains import get_gain, set_gain


FORMAT = "jarc-tuned-gains/1"


def save_gains(path, gains, space, paper_gains) -> pathlib.Path:
    """Write the tuned gains of `space` to `path` as JSON, atomically (a reader sees the whole
    file or the old one):

    ```json
    {"format": "jarc-tuned-gains/1", "gains": {"p1": {"value": 162.3, "paper": 140.0,
     "unit": "1/s", "low": 20.0, "high": 2000.0, "log": true}, ...}}
    ```

    **Arguments:** `path` (the file), `gains` (the tuned gains pytree), `space` (the
    `GainSpace` that was tuned), `paper_gains` (the start, e.g. the paper's gains). Each gain's
    `unit` is the one its field declares (`jarc.extend.unit_of(gains, name)`).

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
    document = {"format": FORMAT, "gains": entries}
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + f".tmp{os.getpid()}")
    with open(tmp, "w") as f:
        json.dump(document, f, indent=2)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    return path


def load_gains(path, like):
    """The gains pytree of a file written by `save_gains`: `like` (a gains pytree of the same
    controller, e.g. the paper's) with every gain of the file set to its tuned value.

    **Raises:** `ValueError` for a file of another format, a gain `like` does not have, or a
    gain whose unit in the file differs from the one its field in `like` declares
    (`jarc.extend.unit_of`: a file of another controller whose gain is named alike).
    """
    document = json.loads(pathlib.Path(path).read_text())
    if not isinstance(document, dict) or document.get("format") != FORMAT:
        raise ValueError(
            f"{path}: not a tuned-gains file (expected format {FORMAT!r}, got "
            f"{document.get('format') if isinstance(document, dict) else type(document).__name__!r}"
            "); write it with tuning.save_gains"
        )
    gains = like
    for name, entry in document["gains"].items():
        reference = get_gain(like, name)
        unit, stored = jarc.extend.unit_of(like, name), entry.get("unit", "")
        if unit and stored and unit != stored:
            raise ValueError(
                f"{path}: gain {name!r} is in {stored} in the file but in {unit} in the gains "
                f"it is loaded into ({type(like).__name__}); load it into the gains of the "
                "controller it was tuned for"
            )
        gains = set_gain(gains, name, jnp.asarray(entry["value"], dtype=reference.dtype))
    return gains
