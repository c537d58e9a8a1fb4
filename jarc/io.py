"""Files: JSON-safe values and JSON written atomically, as the command line, the studies and
the tuner write them."""

from ._core.files import jsonable as jsonable, write_json as write_json


__all__ = ["jsonable", "write_json"]
