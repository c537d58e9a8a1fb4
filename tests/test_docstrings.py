"""The docstrings read as written: no backslash that Python turns into a control character
(`"\\tau"` is a tab and `"\\varepsilon"` a vertical tab in a normal string) and no invalid
escape sequence (a `DeprecationWarning` today, an error later)."""

import ast
import pathlib
import warnings

import pytest


ROOT = pathlib.Path(__file__).resolve().parents[1]
FILES = sorted(
    p for d in ("jarc", "tuning", "benchmarks", "examples") for p in (ROOT / d).rglob("*.py")
)
CONTROL = {"\t": "\\t", "\x0b": "\\v", "\x0c": "\\f", "\x08": "\\b", "\x07": "\\a", "\r": "\\r"}


@pytest.mark.parametrize("path", FILES, ids=lambda p: str(p.relative_to(ROOT)))
def test_docstrings_hold_no_control_characters_and_no_invalid_escapes(path):
    source = path.read_text()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        tree = ast.parse(source, filename=str(path))  # an invalid escape raises here
    nodes = [tree] + [
        n
        for n in ast.walk(tree)
        if isinstance(n, ast.FunctionDef | ast.ClassDef | ast.AsyncFunctionDef)
    ]
    for node in nodes:
        doc = ast.get_docstring(node, clean=False)
        if doc is None:
            continue
        found = [name for char, name in CONTROL.items() if char in doc]
        assert not found, f"{path.name}: {getattr(node, 'name', 'module')} holds {found}"
