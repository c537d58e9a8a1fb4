"""Chunked, resumable, multi-device and multi-process Monte Carlo evaluation of a scenario."""

import collections
import dataclasses
import hashlib
import json
import math
import os
import pathlib
import re
import time

import jax
import jax.numpy as jnp
import jax.tree_util as jtu
import numpy as np

from .._core.custom_types import Key
from .._engine.batch import batch_map
from .scenario import Scenario
from .statistics import summarize, worst_members
from .uncertainty import ROLLOUT_STREAM, Uncertainty


#: Members per device in one compiled call (128: 10,000 quarter-car members x 3 s took 40 s
#: on 2 cores against 47 s at 32, compile included). Every member is always computed in a vmap of this
#: width per device, whatever the chunk size, the member count or the number of devices: a
#: member's metrics are then bit-identical across all of them (measured: the same member's
#: force-error std inside vmaps of 2 and 4 members differs by 3e-14, since XLA vectorises the
#: time reductions differently per width; a fixed width removes that).
DEFAULT_BLOCK = 128


@dataclasses.dataclass
class MonteCarloResult:
    """The outcome of `jarc.montecarlo`: one row per member.

    - `index` (n,): member numbers; `draws[name]` (n,): the drawn parameters;
      `metrics[name]` (n,): the metrics (a failed member's entries are NaN: a frozen trajectory's
      metrics are never results); `ok` (n,) bool; `failure_time` (n,) s (inf when ok).
    - `summary`: `summarize` of the ok members (failure fraction with its Wilson interval,
      p50 / p90 / p99 / CVaR(0.9) per metric) plus `worst` members per metric.
    - `spec`: the specification (fingerprints of scenario and gains, the uncertainty, n, chunk,
      block, key); `seconds`: wall time of this call; `devices`, `processes`: what ran it.
    """

    index: np.ndarray
    draws: dict
    metrics: dict
    ok: np.ndarray
    failure_time: np.ndarray
    summary: dict
    spec: dict
    seconds: float
    devices: int
    processes: int

    def samples(self) -> dict[str, np.ndarray]:
        """Flat arrays for `np.savez`: `index`, `ok`, `failure_time`, `draw/<name>`,
        `metric/<name>`."""
        out = {"index": self.index, "ok": self.ok, "failure_time": self.failure_time}
        out.update({f"draw/{k}": v for k, v in self.draws.items()})
        out.update({f"metric/{k}": v for k, v in self.metrics.items()})
        return out


def _fingerprint_tree(tree, *, in_process: bool = False) -> str:
    """A hash of a pytree's structure and leaf bytes. Function addresses are removed, so the
    hash is the same in every process; with `in_process=True` they are kept, so two different
    functions of the same name never share a hash (the compiled-program cache)."""
    leaves, treedef = jtu.tree_flatten(tree)
    structure = str(treedef) if in_process else re.sub(r" at 0x[0-9a-f]+", "", str(treedef))
    h = hashlib.sha256(structure.encode())
    for leaf in leaves:
        if isinstance(leaf, jax.Array) and jnp.issubdtype(leaf.dtype, jax.dtypes.prng_key):
            leaf = jax.random.key_data(leaf)
        arr = np.asarray(leaf)
        h.update(str(arr.dtype).encode() + str(arr.shape).encode() + arr.tobytes())
    return h.hexdigest()[:16]


def _as_key(key) -> Key:
    if isinstance(key, int) and not isinstance(key, bool):
        return jax.random.key(key)
    return key


def _check_count(name: str, value, minimum: int, unit: str) -> int:
    if isinstance(value, bool) or int(value) != value or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r} {unit}")
    return int(value)


def _atomic_savez(path: pathlib.Path, arrays: dict) -> None:
    """Write `arrays` to `path` so that a reader sees the whole file or none (temp file, fsync,
    replace)."""
    tmp = path.with_name(path.name + f".tmp{os.getpid()}")
    with open(tmp, "wb") as f:
        np.savez(f, **arrays)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def _atomic_write_text(path: pathlib.Path, text: str) -> None:
    tmp = path.with_name(path.name + f".tmp{os.getpid()}")
    with open(tmp, "w") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def _load_chunk(path: pathlib.Path, expected: np.ndarray):
    """A finished chunk's arrays, or None if the file is missing, unreadable or not this chunk."""
    if not path.exists():
        return None
    try:
        with np.load(path) as data:
            arrays = {k: data[k] for k in data.files}
    except Exception:  # a file cut short by a kill is recomputed
        return None
    if "index" not in arrays or not np.array_equal(arrays["index"], expected):
        return None
    return arrays


def _compare_spec(old: dict, new: dict, where) -> None:
    differ = [k for k in sorted(set(old) | set(new)) if old.get(k) != new.get(k)]
    if differ:
        details = "; ".join(f"{k}: was {old.get(k)!r}, now {new.get(k)!r}" for k in differ)
        raise ValueError(
            f"cannot resume {where}: it holds a run of another specification ({details}). "
            "Use another --out directory, or run without resume to start over."
        )


def montecarlo_member(scenario: Scenario, uncertainty: Uncertainty, key):
    """The Monte Carlo's member function `fn(gains, i) -> (draw, values)`: member `i` of `key`
    (an integer index, traceable), its draw, its perturbed scenario and its rollout's metrics
    with `ok` and `failure_time` (`Scenario.evaluate`). `jax.vmap` or `jarc.batch_map` it over
    member indices; `jarc.montecarlo` does, in fixed-width blocks."""
    key = _as_key(key)

    def member(gains, i):
        member_key = jax.random.fold_in(key, i)
        draw = uncertainty.draw(member_key, scenario)
        s = uncertainty.apply(scenario, draw, member_key)
        return draw, s.evaluate(gains, jax.random.fold_in(member_key, ROLLOUT_STREAM))

    return member


def montecarlo(
    scenario: Scenario,
    uncertainty: Uncertainty,
    gains,
    *,
    n: int,
    key=0,
    chunk: int = 256,
    block: int = DEFAULT_BLOCK,
    out=None,
    resume: bool = False,
    devices=None,
    progress: bool = True,
) -> MonteCarloResult:
    """Evaluate `n` members of `scenario` under `uncertainty` with `gains`, in chunks.

    Member $i$ uses the key `fold_in(key, i)`: its draw (`uncertainty.draw`), its scenario
    (`uncertainty.apply`) and its rollout's own key (sensor noise). Members are computed in
    compiled calls of `block` members per device through `jarc.batch_map` over `devices`
    (default: this process's devices), so a member's numbers do not depend on the chunk size,
    on `n` or on the device count. A chunk (`chunk` members, the unit of progress and of disk
    writes) is padded at the end of the run; padded members are computed and dropped.

    With `out`, each finished chunk is written atomically to `out/chunks/`, with
    `out/spec.json`, and the merged members to `out/samples.npz` at the end; `resume=True` skips the chunks already there (a file cut short by a kill is
    recomputed) and fails, naming what differs, if `out` holds another specification.

    Under `jax.distributed.initialize` (one process per host), process $p$ of $P$ takes the
    chunks $c$ with $c \\bmod P = p$ and process 0 merges them once every process is done; `out`
    must then be a directory every process can write.

    A member that diverges counts as a failure with its draw recorded (`ok` False,
    `failure_time`); its metrics are NaN in the result and never enter a statistic.

    **Arguments:** `scenario` (a `jarc.Scenario`), `uncertainty` (a `jarc.Uncertainty`), `gains`
    (the controller's gains pytree), `n` (members >= 1), `key` (a key or an integer seed),
    `chunk` (members per chunk, >= 2), `block` (members per device per compiled call, >= 2),
    `out` (directory or None), `resume`, `devices`, `progress` (a progress bar over chunks).

    **Returns:** a `MonteCarloResult` (in every process; in a multi-process run process 0's holds
    all members and the others' only their own chunks' members).
    """
    start = time.perf_counter()
    n = _check_count("n", n, 1, "members")
    chunk = _check_count("chunk", chunk, 2, "members")
    block = _check_count("block", block, 2, "members per device")
    key = _as_key(key)
    devices = list(jax.local_devices() if devices is None else devices)
    width = block * len(devices)
    scenario.validate(gains)
    uncertainty.validate(scenario)
    spec = {
        "scenario": _fingerprint_tree(scenario),
        "scenario_name": scenario.name,
        "uncertainty": uncertainty.to_json(),
        "gains": _fingerprint_tree(gains),
        "n": n,
        "chunk": chunk,
        "block": block,
        "key": np.asarray(jax.random.key_data(key)).tolist(),
    }
    process, processes = jax.process_index(), jax.process_count()
    out_dir = None if out is None else pathlib.Path(out)
    if processes > 1 and out_dir is None:
        raise ValueError("a multi-process Monte Carlo needs out= (a directory all processes share)")
    if out_dir is not None:
        (out_dir / "chunks").mkdir(parents=True, exist_ok=True)
        spec_path = out_dir / "spec.json"
        if spec_path.exists():
            old = json.loads(spec_path.read_text())
            if resume:
                _compare_spec(old, spec, out_dir)
        if process == 0:
            _atomic_write_text(spec_path, json.dumps(spec, indent=2))

    run_block = _block_function(scenario, uncertainty, key, devices)

    num_chunks = math.ceil(n / chunk)
    mine = [c for c in range(num_chunks) if c % processes == process]
    bar = _progress(len(mine), progress and process == 0)
    results = {}
    for c in mine:
        index = np.arange(c * chunk, min((c + 1) * chunk, n))
        path = None if out_dir is None else out_dir / "chunks" / f"chunk_{c:06d}.npz"
        arrays = _load_chunk(path, index) if (path is not None and resume) else None
        if arrays is None:
            arrays = _run_chunk(run_block, gains, index, width, n)
            if path is not None:
                _atomic_savez(path, arrays)
        results[c] = arrays
        bar.update(1)
    bar.close()
    if processes > 1:
        from jax.experimental import multihost_utils

        multihost_utils.sync_global_devices("jarc.montecarlo: chunks written")
        if process == 0:
            for c in range(num_chunks):
                if c not in results:
                    index = np.arange(c * chunk, min((c + 1) * chunk, n))
                    arrays = _load_chunk(out_dir / "chunks" / f"chunk_{c:06d}.npz", index)
                    if arrays is None:
                        raise RuntimeError(f"chunk {c} is missing after every process finished")
                    results[c] = arrays
    if not results:
        raise RuntimeError(f"process {process} of {processes} had no chunk: use fewer processes")
    keys = results[min(results)]
    merged = {k: np.concatenate([results[c][k] for c in sorted(results)]) for k in keys}
    order = scenario.metric_order
    result = _result(merged, spec, time.perf_counter() - start, len(devices), processes, order)
    if out_dir is not None and process == 0:
        _atomic_savez(out_dir / "samples.npz", result.samples())
    return result


#: Compiled block functions of recent runs, by specification: a second run of the same scenario,
#: uncertainty and key (other gains, n or chunk: the gains are a traced argument) reuses the
#: compiled program instead of compiling again (about 4.6 s for the quarter car at 3 s).
_BLOCKS: "collections.OrderedDict" = collections.OrderedDict()
_MAX_BLOCKS = 8


def _block_function(scenario, uncertainty, key, devices):
    cache_key = (
        _fingerprint_tree(scenario, in_process=True),
        uncertainty.fingerprint(),
        _fingerprint_tree(key),
        tuple(d.id for d in devices),
    )
    if cache_key not in _BLOCKS:
        member = montecarlo_member(scenario, uncertainty, key)
        _BLOCKS[cache_key] = jax.jit(lambda g, idx: batch_map(member, g, idx, devices=devices))
        while len(_BLOCKS) > _MAX_BLOCKS:
            _BLOCKS.popitem(last=False)
    _BLOCKS.move_to_end(cache_key)
    return _BLOCKS[cache_key]


def _run_chunk(run_block, gains, index: np.ndarray, width: int, n: int) -> dict:
    """The members `index` in calls of `width` members, the last padded with member `n - 1`."""
    parts = []
    for startpos in range(0, len(index), width):
        ids = index[startpos : startpos + width]
        padded = np.concatenate([ids, np.full(width - len(ids), n - 1)])
        draw, values = run_block(gains, jnp.asarray(padded))
        take = slice(0, len(ids))
        part = {"index": ids}
        part.update({f"draw/{k}": np.asarray(v)[take] for k, v in draw.items()})
        part.update({f"value/{k}": np.asarray(v)[take] for k, v in values.items()})
        parts.append(part)
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


def _result(arrays: dict, spec: dict, seconds: float, devices: int, processes: int, order=None):
    ok = arrays["value/ok"].astype(bool)
    failure_time = arrays["value/failure_time"].astype(float)
    draws = {k[5:]: v for k, v in arrays.items() if k.startswith("draw/")}
    metrics = {
        k[6:]: np.where(ok, v.astype(float), np.nan)
        for k, v in arrays.items()
        if k.startswith("value/") and k not in ("value/ok", "value/failure_time")
    }
    if order is not None:
        metrics = {name: metrics[name] for name in order}
    summary = summarize(metrics, ok)
    summary["worst"] = {
        name: worst_members(values, ok, draws, k=5, failure_time=failure_time)
        for name, values in metrics.items()
    }
    return MonteCarloResult(
        index=arrays["index"],
        draws=draws,
        metrics=metrics,
        ok=ok,
        failure_time=failure_time,
        summary=summary,
        spec=spec,
        seconds=seconds,
        devices=devices,
        processes=processes,
    )


class _NoBar:
    def update(self, k):
        pass

    def close(self):
        pass


def _progress(total: int, show: bool):
    if not show:
        return _NoBar()
    from tqdm.auto import tqdm

    return tqdm(total=total, unit="chunk", desc="montecarlo")
