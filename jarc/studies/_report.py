"""Formatting shared by the reproduction reports: Markdown cells and the report's closing
sections (JSON-safe values are `jarc.io.jsonable`)."""

import math

from jarc.io import jsonable as jsonable


def format_value(x) -> str:
    """A compact Markdown cell: numbers to 4 significant digits, dicts and lists inline."""
    if isinstance(x, bool):
        return str(x)
    if isinstance(x, float | int):
        x = float(x)
        return "inf" if math.isinf(x) else ("nan" if math.isnan(x) else f"{x:.4g}")
    if isinstance(x, dict):
        return "{" + ", ".join(f"{k}: {format_value(v)}" for k, v in x.items()) + "}"
    if isinstance(x, list | tuple):
        return "[" + ", ".join(format_value(v) for v in x) + "]"
    return str(x)


def write_report(path, lines, timings: dict, figures) -> None:
    """Write `lines` plus the closing sections every reproduction report ends with (wall times
    in s on the machine that ran it, and the files written) to `path` as Markdown."""
    lines = list(lines) + ["", "## Timings (s, this machine)", ""]
    lines += [f"- {k}: {v:.1f}" for k, v in timings.items()]
    lines += ["", "## Files", ""] + [f"- `{f}`" for f in figures]
    path.write_text("\n".join(lines) + "\n")
