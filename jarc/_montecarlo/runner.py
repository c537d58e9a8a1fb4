"""Chunked, resumable, multi-device and multi-process Monte Carlo evaluation of a scenario."""

import collections
import dataclasses
import hashlib
import json
import math
import pathlib
import re
import time

import jax
import jax.numpy as jnp
import jax.tree_util as jtu
import numpy as np

from .._core.custom_types import Key
from .._core.files import DirectoryLock, atomic_write, is_temporary, read_json
from .._engine.batch import batch_map
from .scenario import Scenario
from .statistics import summarize, worst_members
from .uncertainty import ROLLOUT_STREAM, Uncertainty


#: Members per device in one compiled call (128: 10,000 quarter-car members x 3 s took 40 s
#: on 2 cores against 47 s at 32, compile included). Every member is always computed in a vmap of this
#: width per device, whatever the chunk size or the member count: a member's metrics are then
#: bit-identical across both (measured: the same member's force-error std inside vmaps of 2 and
#: 4 members differs by 3e-14, since XLA vectorises the time reductions differently per width;
#: a fixed width removes that). Across device counts XLA compiles another program: 1 and 2 CPU
#: devices agree to 6e-14 relative on the quarter car, 6e-11 on the cylinder's l2sq_mm2_s.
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
    """Write `arrays` to `path` so that a reader sees the whole file or none (`atomic_write`:
    temp file, fsync, replace; on a full disk the temporary file is removed and the `OSError`
    names `path`)."""
    atomic_write(path, lambda f: np.savez(f, **arrays))


def _spec_text(spec: dict) -> str:
    return json.dumps(spec, sort_keys=True, separators=(",", ":"))


def spec_fingerprint(spec: dict) -> str:
    """A short hash of a specification's canonical JSON: what every chunk file carries."""
    return hashlib.sha256(_spec_text(spec).encode()).hexdigest()[:16]


def _load_chunk(path: pathlib.Path, expected: np.ndarray, spec: dict, where):
    """A finished chunk's arrays, or None if the file is missing, unreadable (cut short by a
    kill, a flipped bit: recomputed) or holds other members.

    **Raises:** `ValueError` naming the file and what differs when it is a sound chunk of
    another specification (or of none: a file this version of jarc did not write), so a
    resumed run never merges another run's numbers."""
    if not path.exists():
        return None
    try:
        with np.load(path) as data:
            arrays = {k: data[k] for k in data.files}
    except Exception:  # a file cut short by a kill is recomputed
        return None
    if "spec" not in arrays:
        raise ValueError(
            f"cannot resume {where}: {path.name} carries no specification fingerprint (not a "
            "chunk of this run); remove it, or use another output directory"
        )
    try:
        saved = json.loads(str(arrays.pop("spec")))
    except ValueError:
        return None
    if spec_fingerprint(saved) != spec_fingerprint(spec):
        _compare_spec(saved, spec, where, what=f"{path.name} was written by another run")
        raise ValueError(f"cannot resume {where}: {path.name} was written by another run")
    if "index" not in arrays or not np.array_equal(arrays["index"], expected):
        return None
    return arrays


def _compare_spec(
    old: dict, new: dict, where, what: str = "it holds a run of another specification"
) -> None:
    if not isinstance(old, dict):
        old = {}
    differ = [k for k in sorted(set(old) | set(new)) if old.get(k) != new.get(k)]
    if differ:
        details = "; ".join(
            f"{k}: was {old.get(k, '<absent>')!r}, now {new.get(k)!r}" for k in differ
        )
        raise ValueError(
            f"cannot resume {where}: {what} ({details}). Resume with the same settings, or "
            "use another output directory"
        )


def _run_files(out_dir: pathlib.Path) -> list[pathlib.Path]:
    """The files of a run in `out_dir`: its spec, its chunks, its merged samples."""
    chunks = out_dir / "chunks"
    found = [out_dir / "spec.json", out_dir / "samples.npz"]
    found = [p for p in found if p.exists()]
    if chunks.is_dir():
        found += sorted(p for p in chunks.iterdir() if p.name.startswith("chunk_"))
    return found


def _remove_temporary(out_dir: pathlib.Path) -> None:
    """Temporary files left by a killed run (the lock is held: no other writer has any)."""
    for folder in (out_dir, out_dir / "chunks"):
        if folder.is_dir():
            for p in folder.iterdir():
                if is_temporary(p) or re.search(r"\.tmp\d+$", p.name):
                    p.unlink(missing_ok=True)


def _claim(out_dir: pathlib.Path, spec: dict, resume: bool, overwrite: bool) -> DirectoryLock:
    """Take `out_dir` for this run (process 0): the lock, then the specification, written once.

    A directory holding a run is continued only with `resume` (its `spec.json` must equal
    `spec`, naming what differs) and replaced only with `overwrite`; a fresh directory gets
    `spec.json` before any chunk. Chunks without a `spec.json` are never resumed."""
    lock = DirectoryLock(out_dir).acquire()
    try:
        (out_dir / "chunks").mkdir(parents=True, exist_ok=True)
        _remove_temporary(out_dir)
        spec_path = out_dir / "spec.json"
        existing = _run_files(out_dir)
        if existing and overwrite:
            for p in existing:
                p.unlink(missing_ok=True)
            existing = []
        if existing and not resume:
            names = ", ".join(str(p.relative_to(out_dir)) for p in existing[:3])
            more = f" and {len(existing) - 3} more" if len(existing) > 3 else ""
            raise ValueError(
                f"{out_dir} holds a Monte Carlo run already ({names}{more}): resume it "
                "(resume=True, jarc: --resume), replace it (overwrite=True, jarc: "
                "--overwrite) or use another output directory"
            )
        if spec_path.exists():
            try:
                old = read_json(spec_path, "specification of the run")
                if not isinstance(old, dict) or "key" not in old:
                    raise ValueError(f"{spec_path}: not a Monte Carlo specification")
            except ValueError as err:
                raise ValueError(
                    f"cannot resume {out_dir}: {err}; replace the run (overwrite=True, jarc: "
                    "--overwrite) or use another output directory"
                ) from None
            _compare_spec(old, spec, out_dir)
        elif existing:
            raise ValueError(
                f"cannot resume {out_dir}: it holds chunks but no spec.json, so nothing says "
                "which run wrote them; replace them (overwrite=True, jarc: --overwrite) or use "
                "another output directory"
            )
        else:
            atomic_write(spec_path, lambda f: f.write(json.dumps(spec, indent=2).encode()))
    except BaseException:
        lock.release()
        raise
    return lock


def _share_claim(claim) -> None:
    """Run `claim()` in process 0 of a multi-process run and tell every process how it went
    (JAX collectives), so no process writes a chunk into a directory process 0 refused."""
    from jax.experimental import multihost_utils

    error = None
    if jax.process_index() == 0:
        try:
            claim()
        except ValueError as err:
            error = err
    failed = int(multihost_utils.broadcast_one_to_all(np.asarray(error is not None, np.int32)))
    if error is not None:
        raise error
    if failed:
        raise ValueError("process 0 refused the output directory (its error says why)")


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
    overwrite: bool = False,
    devices=None,
    progress: bool = True,
) -> MonteCarloResult:
    """Evaluate `n` members of `scenario` under `uncertainty` with `gains`, in chunks.

    Member $i$ uses the key `fold_in(key, i)`: its draw (`uncertainty.draw`), its scenario
    (`uncertainty.apply`) and its rollout's own key (sensor noise). Members are computed in
    compiled calls of `block` members per device through `jarc.batch_map` over `devices`
    (default: this process's devices), so a member's numbers do not depend on the chunk size
    or on `n`; across device counts they agree to round-off, not bit for bit (measured, 1
    against 2 CPU devices: 6e-14 relative on the quarter car, 6e-11 on the cylinder's
    `l2sq_mm2_s`). A chunk (`chunk` members, the unit of
    progress and of disk writes) is padded at the end of the run; padded members are computed
    and dropped.

    With `out`, the run takes the directory: a lock (`out/.jarc-lock`, released when the
    process exits, however it exits) refuses a second writer; `out/spec.json` is written once,
    before any chunk; each finished chunk is written atomically to `out/chunks/` carrying the
    specification that made it; the merged members go to `out/samples.npz` at the end. A
    directory that holds a run already is refused unless `resume=True` (skip the finished
    chunks: a file cut short by a kill is recomputed; another specification in `spec.json`
    or in any chunk is refused naming what differs, as are chunks without a `spec.json`) or
    `overwrite=True` (remove that run's files first).

    Under `jax.distributed.initialize` (one process per host), process $p$ of $P$ takes the
    chunks $c$ with $c \\bmod P = p$ and process 0 merges them once every process is done; `out`
    must then be a directory every process can write.

    A member that diverges counts as a failure with its draw recorded (`ok` False,
    `failure_time`); its metrics are NaN in the result and never enter a statistic.

    **Arguments:** `scenario` (a `jarc.Scenario`), `uncertainty` (a `jarc.Uncertainty`), `gains`
    (the controller's gains pytree), `n` (members >= 1), `key` (a key or an integer seed in
    [0, 2^63)), `chunk` (members per chunk, >= 2), `block` (members per device per compiled
    call, >= 2), `out` (directory or None), `resume`, `overwrite`, `devices`, `progress` (a
    progress bar over chunks).

    **Returns:** a `MonteCarloResult` (in every process; in a multi-process run process 0's holds
    all members and the others' only their own chunks' members).

    **Raises:** `ValueError` naming the argument for bad settings, and for a directory this
    run may not write (above); `OSError` naming the file when a write fails (a full disk),
    with no temporary file left behind.
    """
    start = time.perf_counter()
    n = _check_count("n", n, 1, "members")
    chunk = _check_count("chunk", chunk, 2, "members")
    block = _check_count("block", block, 2, "members per device")
    if resume and overwrite:
        raise ValueError("montecarlo: resume=True and overwrite=True contradict each other")
    key = _as_key(key)
    devices = list(jax.local_devices() if devices is None else devices)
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
    spec = json.loads(_spec_text(spec))  # JSON values, as a chunk's copy reads back
    process, processes = jax.process_index(), jax.process_count()
    out_dir = None if out is None else pathlib.Path(out)
    if processes > 1 and out_dir is None:
        raise ValueError("a multi-process Monte Carlo needs out= (a directory all processes share)")
    lock = None
    if out_dir is not None:
        if out_dir.exists() and not out_dir.is_dir():
            raise ValueError(f"out {out_dir}: exists and is not a directory")

        def claim():
            nonlocal lock
            lock = _claim(out_dir, spec, resume, overwrite)

        if processes == 1:
            claim()
        else:
            _share_claim(claim)
    try:
        result = _evaluate(
            scenario, uncertainty, gains, key, devices, spec, out_dir, resume, progress
        )
        result.seconds = time.perf_counter() - start
        if out_dir is not None and process == 0:
            _atomic_savez(out_dir / "samples.npz", result.samples())
    finally:
        if lock is not None:
            lock.release()
    return result


def _evaluate(scenario, uncertainty, gains, key, devices, spec, out_dir, resume, progress):
    """The chunks of `montecarlo` (this process's, written to `out_dir/chunks` when given),
    then in process 0 all of them merged into a `MonteCarloResult`."""
    n, chunk = spec["n"], spec["chunk"]
    width = spec["block"] * len(devices)
    process, processes = jax.process_index(), jax.process_count()
    run_block = _block_function(scenario, uncertainty, key, devices)

    def chunk_path(c):
        return None if out_dir is None else out_dir / "chunks" / f"chunk_{c:06d}.npz"

    num_chunks = math.ceil(n / chunk)
    mine = [c for c in range(num_chunks) if c % processes == process]
    bar = _progress(len(mine), progress and process == 0)
    results = {}
    stamp = {"spec": np.asarray(_spec_text(spec))}
    for c in mine:
        index = np.arange(c * chunk, min((c + 1) * chunk, n))
        path = chunk_path(c)
        arrays = _load_chunk(path, index, spec, out_dir) if (path is not None and resume) else None
        if arrays is None:
            arrays = _run_chunk(run_block, gains, index, width, n)
            if path is not None:
                _atomic_savez(path, {**arrays, **stamp})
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
                    arrays = _load_chunk(chunk_path(c), index, spec, out_dir)
                    if arrays is None:
                        raise RuntimeError(f"chunk {c} is missing after every process finished")
                    results[c] = arrays
    if not results:
        raise RuntimeError(f"process {process} of {processes} had no chunk: use fewer processes")
    keys = results[min(results)]
    merged = {k: np.concatenate([results[c][k] for c in sorted(results)]) for k in keys}
    order = scenario.metric_order
    return _result(merged, spec, 0.0, len(devices), processes, order)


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
