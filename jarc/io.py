"""Files: JSON-safe values, files written atomically, strict JSON reading and a directory lock,
as the command line, the studies and the tuner write and read them."""

from ._core.files import (
    DirectoryLock as DirectoryLock,
    atomic_write as atomic_write,
    jsonable as jsonable,
    read_json as read_json,
    write_json as write_json,
)


__all__ = ["DirectoryLock", "atomic_write", "jsonable", "read_json", "write_json"]
