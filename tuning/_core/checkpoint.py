"""Checkpoints of the tuning loop: the loop state on disk, written atomically, checked on load.

A checkpoint of step $t$ is two files in the checkpoint directory: `step-<t>.eqx`, the state's
array leaves (`eqx.tree_serialise_leaves`), and `step-<t>.json`, its manifest: the format, the
step, the sha256 of the `.eqx` payload, the problem's fingerprint and the loop's history. Each
is written to a temporary file, fsynced and moved into place with `os.replace`, the manifest
last, so a checkpoint without its manifest was never finished. The last two are kept: a
checkpoint cut short or corrupted (unreadable manifest, payload hash mismatch, wrong leaves)
is never loaded, and the one before it is used instead, with a warning."""

import hashlib
import io
import json
import os
import pathlib
import re
import warnings

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

import jarc


FORMAT = "jarc-tuning-checkpoint/1"
KEEP = 2
_MANIFEST = re.compile(r"^step-(\d+)\.json$")


def tree_fingerprint(tree) -> str:
    """A short hash of a pytree's structure (function addresses removed, so equal trees built in
    different processes agree) and of its leaves' dtypes, shapes and bytes."""
    leaves, treedef = jax.tree_util.tree_flatten(tree)
    digest = hashlib.sha256(re.sub(r" at 0x[0-9a-f]+", "", str(treedef)).encode())
    for leaf in leaves:
        if isinstance(leaf, jax.Array) and jnp.issubdtype(leaf.dtype, jax.dtypes.prng_key):
            leaf = jax.random.key_data(leaf)
        array = np.asarray(leaf)
        digest.update(f"{array.dtype}{array.shape}".encode() + array.tobytes())
    return digest.hexdigest()[:16]


def problem_fingerprint(
    problem,
    *,
    key,
    steps: int,
    members: int,
    validation_members: int,
    optimizer: str,
    patience: int,
    max_skipped: int,
) -> dict:
    """What a checkpoint must agree with to be resumed, as a flat dict of JSON values: the
    space (names, bounds, coordinates), the objective (its terms, risk, constraints, failure
    penalty and its certification's test), the scenario and base gains (`tree_fingerprint`),
    the uncertainty (`jarc.Uncertainty.fingerprint`), the key's data, the loop's sizes and the
    optimiser."""
    space, objective = problem.space, problem.objective
    constraints = [[c.metric, c.limit, c.risk, c.weight] for c in objective.constraints]
    tests = [
        {
            "scenario": tree_fingerprint(test.scenario),
            "uncertainty": test.uncertainty.fingerprint(),
            "members": test.members,
            "constraints": [[c.metric, c.limit, c.risk, c.weight] for c in test.constraints],
            "barriers": [[b.metric, b.limit, b.weight, b.temperature] for b in test.barriers],
            "failure_penalty": test.failure_penalty,
        }
        for test in objective.certifications
    ]
    certification = None if not tests else tests[0] if len(tests) == 1 else tests
    return {
        "space.names": list(space.names),
        "space.lows": list(space.lows),
        "space.highs": list(space.highs),
        "space.log": list(space.log),
        "objective.terms": [list(t) for t in objective.terms],
        "objective.risk": objective.risk,
        "objective.constraints": constraints,
        "objective.failure_penalty": objective.failure_penalty,
        "objective.certification": certification,
        "objective.barriers": [
            [b.metric, b.limit, b.weight, b.temperature] for b in objective.barriers
        ],
        "scenario": tree_fingerprint(problem.scenario),
        "base_gains": tree_fingerprint(problem.base_gains),
        "uncertainty": problem.uncertainty.fingerprint(),
        "key": np.asarray(jax.random.key_data(key)).tolist(),
        "steps": steps,
        "members": members,
        "validation_members": validation_members,
        "optimizer": optimizer,
        "patience": patience,
        "max_skipped": max_skipped,
    }


def _json_sha256(value) -> str:
    return hashlib.sha256(json.dumps(value, sort_keys=True).encode()).hexdigest()


def _write_atomically(path: pathlib.Path, data: bytes) -> None:
    """`jarc.io.atomic_write`: on a full disk no temporary file is left and the `OSError`
    names `path`."""
    jarc.io.atomic_write(path, lambda f: f.write(data))


def _fsync_directory(directory: pathlib.Path) -> None:
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:  # not every platform opens directories
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _steps_on_disk(directory: pathlib.Path) -> list[int]:
    """The steps with a manifest in `directory`, newest first."""
    if not directory.is_dir():
        return []
    found = (_MANIFEST.match(p.name) for p in directory.iterdir())
    return sorted((int(m.group(1)) for m in found if m), reverse=True)


def _paths(directory: pathlib.Path, step: int) -> tuple[pathlib.Path, pathlib.Path]:
    return directory / f"step-{step:06d}.eqx", directory / f"step-{step:06d}.json"


def save_checkpoint(directory, step: int, arrays, loop: dict, fingerprint: dict) -> pathlib.Path:
    """Write the checkpoint of step `step` to `directory` atomically, then remove all but the
    last `KEEP` checkpoints there. `arrays` (a pytree of arrays: the point, the optimiser state)
    goes to the payload; `loop` (JSON values: counters, losses, the history; Python floats
    round-trip exactly through JSON) to the manifest.

    **Returns:** the manifest's path.
    """
    directory = pathlib.Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    buffer = io.BytesIO()
    eqx.tree_serialise_leaves(buffer, arrays)
    payload = buffer.getvalue()
    payload_path, manifest_path = _paths(directory, step)
    manifest = {
        "format": FORMAT,
        "step": step,
        "payload": payload_path.name,
        "payload_sha256": hashlib.sha256(payload).hexdigest(),
        "fingerprint": fingerprint,
        "loop": loop,
        "loop_sha256": _json_sha256(loop),
    }
    _write_atomically(payload_path, payload)
    _write_atomically(manifest_path, json.dumps(manifest, indent=1).encode())
    _fsync_directory(directory)
    for old in _steps_on_disk(directory)[KEEP:]:
        for path in reversed(_paths(directory, old)):  # the manifest first: never half a pair
            path.unlink(missing_ok=True)
    return manifest_path


def clear_checkpoints(directory) -> None:
    """Remove every checkpoint in `directory` (a fresh run's start)."""
    directory = pathlib.Path(directory)
    for step in _steps_on_disk(directory):
        for path in reversed(_paths(directory, step)):
            path.unlink(missing_ok=True)


def _differences(saved: dict, current: dict) -> list[str]:
    names = sorted(set(saved) | set(current))
    return [
        f"{name} ({saved.get(name, '<absent>')!r} in the checkpoint, "
        f"{current.get(name, '<absent>')!r} now)"
        for name in names
        if saved.get(name) != current.get(name)
    ]


def load_checkpoint(directory, like, fingerprint: dict):
    """The newest sound checkpoint in `directory`: `(step, arrays, loop)`, `arrays` shaped
    like `like` and `loop` as saved; None when there is none (or none is sound).

    A checkpoint whose manifest cannot be read, whose payload is missing, cut short or fails
    its sha256, or whose leaves do not fit `like` is skipped with a `UserWarning` and the one
    before it is tried.

    **Raises:** `ValueError` naming the differing entries when a sound checkpoint is of another
    problem (`fingerprint` differs).
    """
    directory = pathlib.Path(directory)
    for step in _steps_on_disk(directory):
        payload_path, manifest_path = _paths(directory, step)
        try:
            manifest = json.loads(manifest_path.read_text())
            if manifest.get("format") != FORMAT or manifest.get("step") != step:
                raise ValueError(f"not a {FORMAT} manifest of step {step}")
            payload = payload_path.read_bytes()
            digest = hashlib.sha256(payload).hexdigest()
            if digest != manifest["payload_sha256"]:
                raise ValueError(
                    f"{payload_path.name} has sha256 {digest[:12]}..., the manifest says "
                    f"{manifest['payload_sha256'][:12]}... (cut short or corrupted)"
                )
            saved_fingerprint, loop = manifest["fingerprint"], manifest["loop"]
            if not isinstance(saved_fingerprint, dict) or not isinstance(loop, dict):
                raise ValueError("the manifest's fingerprint or loop is not an object")
            if _json_sha256(loop) != manifest["loop_sha256"]:
                raise ValueError("the manifest's loop state fails its sha256 (corrupted)")
        except (OSError, ValueError, KeyError, TypeError, AttributeError) as err:
            warnings.warn(
                f"tuning checkpoint {manifest_path} is unreadable or corrupt ({err}); "
                "falling back to the previous checkpoint",
                stacklevel=3,
            )
            continue
        differences = _differences(saved_fingerprint, fingerprint)
        if differences:
            raise ValueError(
                f"{directory} holds a checkpoint of a different tuning problem: "
                + "; ".join(differences)
                + ". Resume with the same settings, or start afresh in another directory "
                "(jarc tune: another --out, or --overwrite)"
            )
        try:
            arrays = eqx.tree_deserialise_leaves(io.BytesIO(payload), like)
        except Exception as err:  # noqa: BLE001 - any failure to decode means "not loadable"
            warnings.warn(
                f"tuning checkpoint {payload_path} does not decode ({type(err).__name__}: "
                f"{err}); falling back to the previous checkpoint",
                stacklevel=3,
            )
            continue
        return step, arrays, loop
    return None


def share_checkpoint(load, like):
    """`load()` (`load_checkpoint` of a directory, run in process 0 only) in every process of
    a `jax.distributed` run: process 0's answer, `(step, arrays, loop)` or None, sent as bytes
    by JAX collectives, so the other processes need not see the checkpoint directory.

    **Returns:** process 0's answer, `arrays` shaped like `like`.

    **Raises:** the `ValueError` of `load` in process 0, and a `ValueError` saying so in the
    others (a checkpoint of another problem).
    """
    from jax.experimental import multihost_utils

    data, error = b"", None
    if jax.process_index() == 0:
        try:
            found = load()
        except ValueError as err:
            error = err
        else:
            if found is not None:
                step, arrays, loop = found
                buffer = io.BytesIO()
                eqx.tree_serialise_leaves(buffer, arrays)
                header = json.dumps({"step": step, "loop": loop}).encode()
                data = len(header).to_bytes(8, "little") + header + buffer.getvalue()
    size = -1 if error is not None else len(data)
    size = int(multihost_utils.broadcast_one_to_all(np.asarray(size, dtype=np.int32)))
    if error is not None:
        raise error
    if size < 0:
        raise ValueError(
            "process 0 could not resume from its checkpoint directory (its error says why)"
        )
    if size == 0:
        return None
    local = np.frombuffer(data, dtype=np.uint8) if data else np.zeros(size, dtype=np.uint8)
    data = np.asarray(multihost_utils.broadcast_one_to_all(local)).tobytes()
    length = int.from_bytes(data[:8], "little")
    header = json.loads(data[8 : 8 + length])
    arrays = eqx.tree_deserialise_leaves(io.BytesIO(data[8 + length :]), like)
    return header["step"], arrays, header["loop"]
