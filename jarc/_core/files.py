"""Files every part of jarc writes: JSON-safe values, files written atomically (a reader sees
the whole file or the old one, and a failed write leaves no temporary file behind), strict
JSON reading, and a directory lock that refuses a second writer."""

import json
import math
import os
import pathlib
import socket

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


def temporary_name(path: pathlib.Path) -> pathlib.Path:
    """The temporary file `atomic_write` writes beside `path` (a hidden name with the process
    id, so `is_temporary` recognises it and two writers never share one)."""
    return path.with_name(f".{path.name}.tmp{os.getpid()}")


def is_temporary(path: pathlib.Path) -> bool:
    """Whether `path` is a temporary file of `atomic_write` (of any process)."""
    name = pathlib.Path(path).name
    return name.startswith(".") and ".tmp" in name


def atomic_write(path, write) -> pathlib.Path:
    """Write a file atomically: `write(f)` fills a temporary file beside `path` (binary mode),
    which is flushed, fsynced and moved into place. On any error (a full disk, a file size
    limit) the temporary file is removed and an `OSError` naming `path` is raised (its
    `filename`), so the old file, if any, stays whole.

    **Returns:** the path written.
    """
    path = pathlib.Path(path)
    tmp = temporary_name(path)
    try:
        with open(tmp, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except OSError as err:
        raise OSError(err.errno, err.strerror or str(err), str(path)) from err
    finally:
        tmp.unlink(missing_ok=True)
    return path


def write_json(path, payload, *, indent: int = 2) -> pathlib.Path:
    """Write `jsonable(payload)` to `path` atomically (`atomic_write`: a reader sees the whole
    file or the old one, and a failed write leaves no temporary file). Returns the path."""
    text = json.dumps(jsonable(payload), indent=indent)
    return atomic_write(path, lambda f: f.write(text.encode()))


def _unique_keys(pairs):
    seen = {}
    for key, value in pairs:
        if key in seen:
            raise ValueError(f"the key {key!r} appears twice in one object")
        seen[key] = value
    return seen


def loads_strict(text: str, where: str):
    """Parse JSON `text` strictly: a `ValueError` starting with `where` (the file's path)
    for an empty text, malformed JSON (with its line and column), a key repeated within an
    object, or nesting too deep to read. (NaN and Infinity are read as floats, for the
    reader's own checks to name the field they stand in.)"""
    if not text.strip():
        raise ValueError(f"{where}: the file is empty (expected a JSON object)")
    try:
        return json.loads(text, object_pairs_hook=_unique_keys)
    except json.JSONDecodeError as err:
        raise ValueError(f"{where}: not valid JSON ({err})") from None
    except RecursionError:
        raise ValueError(f"{where}: nested too deeply to be a jarc file") from None
    except ValueError as err:
        raise ValueError(f"{where}: {err}") from None


def read_json(path, what: str = "file"):
    """The JSON document in `path`, read with `loads_strict`; a `ValueError` naming the path
    (and `what` it should be) when it cannot be read or parsed."""
    path = pathlib.Path(path)
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as err:
        raise ValueError(
            f"{path}: cannot read the {what} ({getattr(err, 'strerror', None) or err})"
        ) from None
    return loads_strict(text, str(path))


#: The lock file `DirectoryLock` holds inside a directory.
LOCK_NAME = ".jarc-lock"


class DirectoryLock:
    """An exclusive lock on a directory, held by one process (`fcntl.flock` on
    `<directory>/.jarc-lock`, which records the holder's process id and host). The operating
    system releases it when the holder exits, however it exits (`kill -9` included), so a
    killed run never leaves a stale lock. Where the file system has no locks (some network
    file systems) the lock is skipped.

    `acquire()` raises `ValueError` naming the directory and the holder when another process
    holds it; `release()` (or leaving a `with` block) gives it back.
    """

    def __init__(self, directory):
        self.directory = pathlib.Path(directory)
        self.path = self.directory / LOCK_NAME
        self._file = None

    def acquire(self) -> "DirectoryLock":
        try:
            import fcntl
        except ImportError:  # no flock on this platform: no lock
            return self
        self.directory.mkdir(parents=True, exist_ok=True)
        f = open(self.path, "a+")
        try:
            fcntl.flock(f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            f.seek(0)
            holder = f.read().strip() or "another process"
            f.close()
            raise ValueError(
                f"{self.directory} is in use by another run ({holder}): wait for it to "
                "finish, or use another output directory"
            ) from None
        except OSError:  # the file system has no locks (e.g. some NFS mounts)
            f.close()
            return self
        f.seek(0)
        f.truncate()
        f.write(f"process id {os.getpid()} on host {socket.gethostname()}\n")
        f.flush()
        self._file = f
        return self

    def release(self) -> None:
        if self._file is not None:
            self._file.close()  # closing the descriptor releases the flock
            self._file = None

    def __enter__(self):
        return self.acquire()

    def __exit__(self, *exc):
        self.release()
        return False
