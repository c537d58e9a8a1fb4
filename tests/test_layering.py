"""The layers, read from the source: every import of `jarc` and `tuning` (module level, inside
functions and under `TYPE_CHECKING` alike) points down the order below, nothing outside the
command line imports `tuning`, the studies, `tuning`, the examples and the benchmarks use the
public API only, and no two modules import each other through any chain (no import circle).

The order, bottom first (a module may import its own layer and the ones below):

    jarc._core -> jarc._signals -> jarc._plants -> jarc._control -> jarc._engine
    -> jarc._metrics -> jarc._montecarlo -> jarc._plots -> jarc (the public namespaces)
    -> jarc.studies -> tuning._core -> tuning.estimators -> tuning.search
    -> tuning.experiments, tuning.plots, tuning.io, tuning.identify -> tuning.papers
    -> tuning (its namespace) -> jarc.cli
"""

import ast
import pathlib

import pytest


ROOT = pathlib.Path(__file__).resolve().parents[1]

#: The layers, bottom first: each a tuple of module prefixes.
LAYERS = (
    ("jarc._core", "jarc._version"),
    ("jarc._signals",),
    ("jarc._plants",),
    ("jarc._control",),
    ("jarc._engine",),
    ("jarc._metrics",),
    ("jarc._montecarlo",),
    ("jarc._plots",),
    (
        "jarc",
        "jarc.control",
        "jarc.distributions",
        "jarc.extend",
        "jarc.io",
        "jarc.metrics",
        "jarc.plants",
        "jarc.plots",
        "jarc.runtime",
        "jarc.signals",
        "jarc.stability",
        "jarc.stats",
    ),
    ("jarc.studies",),
    ("tuning._core",),
    ("tuning.estimators",),
    ("tuning.search",),
    ("tuning.experiments", "tuning.plots", "tuning.io", "tuning.identify"),
    ("tuning.papers",),
    ("tuning",),
    ("jarc.cli", "jarc.__main__"),
)


def _module_name(path: pathlib.Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _modules(*packages) -> dict[str, pathlib.Path]:
    return {_module_name(f): f for p in packages for f in sorted((ROOT / p).rglob("*.py"))}


def _imports(name: str, path: pathlib.Path) -> list[tuple[str, int]]:
    """Every module `path` imports, absolute, with its line: `import a.b`, `from a import b`
    (as `a.b` and `a`), relative imports resolved against `name`."""
    is_package = path.name == "__init__.py"
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out += [(alias.name, node.lineno) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = name.split(".") if is_package else name.split(".")[:-1]
                base = base[: len(base) - (node.level - 1)]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module or ""
            out.append((module, node.lineno))
            out += [(f"{module}.{alias.name}", node.lineno) for alias in node.names]
    return out


def _layer(module: str) -> int | None:
    """The layer of a module of jarc or tuning (the longest prefix that matches), else None."""
    best, found = -1, None
    for index, prefixes in enumerate(LAYERS):
        for prefix in prefixes:
            if (module == prefix or module.startswith(prefix + ".")) and len(prefix) > best:
                best, found = len(prefix), index
    return found


def _resolve(target: str, known: dict) -> str | None:
    """The project module an import names (`from a import b` may name a function of `a`)."""
    while target and target not in known:
        target = target.rpartition(".")[0]
    return target or None


def _shown(path: pathlib.Path) -> str:
    return str(path.relative_to(ROOT)) if path.is_relative_to(ROOT) else str(path)


def _violations(known: dict) -> list[str]:
    found = []
    for name, path in known.items():
        here = _layer(name)
        for target, line in _imports(name, path):
            module = _resolve(target, known)
            if module is None or module == name:
                continue
            there = _layer(module)
            where = f"{_shown(path)}:{line}: {name} imports {module}"
            if here is None or there is None:
                continue
            if there > here:
                found.append(f"{where} (layer {there} above {here}: an upward import)")
            if module.startswith("tuning") and not name.startswith(("jarc.cli", "tuning")):
                found.append(f"{where} (only the command line imports tuning)")
            if name.startswith(("jarc.studies", "tuning")) and module.startswith("jarc._"):
                found.append(f"{where} (the studies and tuning use jarc's public API only)")
    return found


def test_every_import_points_down_the_layers():
    known = _modules("jarc", "tuning")
    assert not (violations := _violations(known)), "\n".join(violations)


def test_the_layering_check_fails_on_an_upward_import(tmp_path, monkeypatch):
    """The check itself can fail: a plant importing the engine is reported."""
    known = _modules("jarc", "tuning")
    fake = tmp_path / "quarter_car.py"
    fake.write_text(
        known["jarc._plants.quarter_car"].read_text() + "\nfrom .._engine import simulate\n"
    )
    monkeypatch.setitem(known, "jarc._plants.quarter_car", fake)
    assert any("jarc._engine" in v and "upward" in v for v in _violations(known))
    fake.write_text("import tuning\n")
    assert any("only the command line imports tuning" in v for v in _violations(known))


def test_the_layering_check_covers_tuning_s_own_layers(tmp_path, monkeypatch):
    """Inside `tuning` the layers point one way too: an estimator importing a search, or the
    generic core importing a paper, is reported."""
    known = _modules("jarc", "tuning")
    fake = tmp_path / "_pathwise.py"
    fake.write_text("from ..search import Adam\n")
    monkeypatch.setitem(known, "tuning.estimators._pathwise", fake)
    assert any("tuning.estimators._pathwise imports tuning.search" in v for v in _violations(known))
    fake.write_text("from ..papers import quarter_car\n")
    monkeypatch.setitem(known, "tuning._core.gains", fake)
    assert any("tuning._core.gains imports tuning.papers" in v for v in _violations(known))


@pytest.mark.parametrize("folder", ["examples", "benchmarks"])
def test_examples_and_benchmarks_use_the_public_api(folder):
    private = []
    for path in sorted((ROOT / folder).glob("*.py")):
        for target, line in _imports(path.stem, path):
            if target.startswith("jarc._") or target.startswith("tuning._"):
                private.append(f"{path.relative_to(ROOT)}:{line}: {target}")
    assert not private, "\n".join(private)


def _cycles(known: dict) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan)."""
    graph = {name: set() for name in known}
    for name, path in known.items():
        for target, _ in _imports(name, path):
            module = _resolve(target, known)
            # a package importing its own submodules is not a circle
            if module and module != name and not name.startswith(module + "."):
                if not (path.name == "__init__.py" and module.startswith(name + ".")):
                    graph[name].add(module)
    index, low, on, stack, components = {}, {}, set(), [], []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                components.append(sorted(component))

    for v in graph:
        if v not in index:
            visit(v)
    return components


def test_no_import_circles():
    assert not (cycles := _cycles(_modules("jarc", "tuning"))), cycles


def test_the_circle_check_finds_a_circle(tmp_path, monkeypatch):
    known = _modules("jarc", "tuning")
    fake = tmp_path / "triggers.py"
    fake.write_text("from .cylinder_arc import CylinderARCGains\n")
    monkeypatch.setitem(known, "jarc._control.triggers", fake)
    assert any("jarc._control.triggers" in c for c in _cycles(known))
