"""The documentation site (`docs/`, built by `mkdocs build --strict` in `.ci/run`):

- the API reference lists every public name of every namespace, and nothing else: each page of
  `docs/api/` against its namespace's `__all__` (the studies, which have none, by their public
  attributes);
- every Python block of every page runs, page by page in a fresh process, at a tiny horizon
  (each page's substitutions below must match the printed text, so the printed code is what
  runs), and the pages' checks hold;
- every `jarc ...` command line in a page or the README parses with the command line's own
  parser;
- every figure a page shows is one that `docs/scripts/make_figures.py` makes, and is there.
"""

import importlib
import importlib.util
import pathlib
import re
import shlex
import subprocess
import sys
import types

import pytest


ROOT = pathlib.Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
API = DOCS / "api"
STUDIES = {
    "jarc.studies.quarter_car": "studies_quarter_car.md",
    "jarc.studies.cylinder": "studies_cylinder.md",
}
#: Pages whose Python blocks are not run: the generated reference and the model sheets (which
#: hold equations, not code).
NOT_RUN = ("api", "models")


def sub_namespaces(name: str) -> list[str]:
    """The modules in `name`'s `__all__`, and theirs, depth first."""
    module = importlib.import_module(name)
    found = []
    for n in getattr(module, "__all__", ()):
        if isinstance(getattr(module, n), types.ModuleType):
            found += [f"{name}.{n}", *sub_namespaces(f"{name}.{n}")]
    return found


def namespaces() -> dict[str, str]:
    """Every namespace -> its page in `docs/api/`: `jarc`, each module in `jarc.__all__`, the
    two studies, `tuning` and its sub-namespaces (`tuning.search` on `tuning_search.md`,
    `tuning.papers.quarter_car` on `tuning_papers_quarter_car.md`, ...)."""
    import jarc

    modules = [n for n in jarc.__all__ if isinstance(getattr(jarc, n), types.ModuleType)]
    return {
        "jarc": "jarc.md",
        **{f"jarc.{n}": f"{n}.md" for n in modules},
        **STUDIES,
        "tuning": "tuning.md",
        **{n: n.replace(".", "_") + ".md" for n in sub_namespaces("tuning")},
    }


def public_names(name: str) -> set[str]:
    """`__all__` less the sub-namespaces, or (the studies) the attributes not starting with `_`
    that are not modules."""
    module = importlib.import_module(name)
    names = getattr(module, "__all__", None)
    if names is None:
        names = [n for n in vars(module) if not n.startswith("_")]
    return {n for n in names if not isinstance(getattr(module, n), types.ModuleType)}


def documented(name: str, page: pathlib.Path) -> set[str]:
    """The names a reference page documents: `::: <name>.<x>` directives, and for a
    sub-namespace the cross-references `[`x`][jarc.x]` (`[`x`][tuning.x]` in `tuning`'s) to the
    same object documented on the top-level page."""
    root = name.split(".")[0]
    top = importlib.import_module(root)
    text = page.read_text(encoding="utf-8")
    found = set(re.findall(rf"^::: {re.escape(name)}\.([A-Za-z_]\w*)\s*$", text, flags=re.M))
    module = importlib.import_module(name)
    for short, target in re.findall(rf"\[`([A-Za-z_]\w*)`\]\[{root}\.([A-Za-z_]\w*)\]", text):
        assert short == target, (page.name, short, target)
        assert getattr(module, short, None) is getattr(top, target), (page.name, short)
        found.add(short)
    return found


def test_every_namespace_has_a_reference_page_in_the_nav():
    pages = namespaces()
    assert {p.name for p in API.glob("*.md")} == set(pages.values())
    nav = (ROOT / "mkdocs.yml").read_text(encoding="utf-8")
    for page in pages.values():
        assert f"api/{page}" in nav, page


@pytest.mark.parametrize("name", sorted(namespaces()))
def test_the_reference_lists_exactly_the_public_names(name):
    page = API / namespaces()[name]
    listed, exported = documented(name, page), public_names(name)
    assert listed == exported, (name, sorted(listed ^ exported))


def test_the_top_level_pages_link_every_sub_namespace():
    # the jarc page links jarc's namespaces and the tuning page; the tuning page links tuning's
    texts = {root: (API / f"{root}.md").read_text(encoding="utf-8") for root in ("jarc", "tuning")}
    for name, page in namespaces().items():
        if name not in texts:
            root = "tuning" if name.startswith("tuning.") else "jarc"
            assert f"]({page})" in texts[root], (root, name)


# --- the pages' Python blocks ----------------------------------------------------------------

#: page -> (printed, quick) replacements: each `printed` must occur in the page's code.
QUICK = {
    "getting-started.md": (
        ("horizon=3.0", "horizon=0.05"),
        ("horizon=0.5", "horizon=0.05"),
        ("linspace(1e4, 1e5, 64)", "linspace(1e4, 1e5, 4)"),
    ),
    "concepts/engine.md": (("horizon=0.25", "horizon=0.01"),),
    "concepts/scenarios.md": (("horizon=1.0", "horizon=0.05"), ("settle=0.5", "settle=0.02")),
    "concepts/triggers.md": (("horizon=2.0", "horizon=0.05"),),
    "concepts/estimators.md": (
        ("horizon=1.0", "horizon=0.05"),
        ("space.to_vector(gains), 0, 4,", "space.to_vector(gains), 0, 1, points=2, pairs=1,"),
    ),
    "guides/differentiable-plant.md": (("horizon=2.0", "horizon=0.05"),),
    "guides/montecarlo.md": (("horizon=3.0", "horizon=0.2"), ("n=1000", "n=4, block=2")),
    "guides/several-machines.md": (("horizon=3.0", "horizon=0.02"), ("), 256)", "), 4)")),
    "guides/tuning.md": (
        ("horizon=1.0", "horizon=0.05"),
        ("steps=20)", "steps=2, members=2, validation_members=2)"),
        (
            "seed=0)",
            "seed=0, steps=1, members=4, validation_members=4, screen=0, baselines=(), "
            "heldout_horizon=0.05, heldout=4, test_members=2, stress_heldout=0, "
            "stress_members=0, margin=False)",
        ),
    ),
    "guides/pareto.md": (),
    "guides/summary-json.md": (),
}
#: page -> statements run after its blocks, in the same namespace.
CHECKS = {
    "getting-started.md": (
        "assert bool(batch.ok.all())",
        "assert set(vars(grads)) >= {'p1', 'eps11', 'lq_gain'}",
        "assert A.shape[0] == A.shape[1] == B.shape[0] and B.shape[1] == 3",
    ),
    "concepts/engine.md": (
        "assert abs(float(discrete.p1) - float(autodiff.p1)) <= 1e-8 * abs(float(autodiff.p1))",
        "assert bool(fast.ok) and bool(tight.ok)",
    ),
    "concepts/scenarios.md": ("assert set(draws) == set(uncertainty.names)",),
    "concepts/estimators.md": ("assert len(tuning.estimators.choose(report)) == space.size",),
    "guides/differentiable-plant.md": (
        "assert jnp.isfinite(cost) and jnp.isfinite(grad) and grad != 0",
    ),
    "guides/montecarlo.md": (
        "assert result.summary['n'] == 4",
        "import os; assert all(os.path.exists(p) for p in ('out/ecdf.png', 'out/failure_map.png'))",
    ),
    "guides/several-machines.md": (
        "import math; from jarc.runtime import usable_cores",
        "assert len(jax.devices()) == usable_cores()",
        "assert math.isfinite(float(value)) and float(value) > 0",
        "assert all(bool(jnp.all(jnp.isfinite(g))) for g in jax.tree_util.tree_leaves(grads))",
    ),
    "guides/tuning.md": ("assert result.best_val_loss <= result.start_val_loss",),
    # the table's weight 3 is dominated by weight 1, the other five points are the front
    "guides/pareto.md": ("assert sorted(front) == [0, 1, 2, 3, 4]",),
    "guides/summary-json.md": ("assert summary['paired']['heldout'][metric]",),
}
#: The pages that run in one process, in order (the summary page reads the tuning page's
#: files); every other page runs alone.
TOGETHER = (("guides/tuning.md", "guides/summary-json.md"),)
#: Runs in the slow set (`pytest -m slow`): the tuning page's `compare_designs` compiles the
#: gradient, the validation loss and three held-out sets even at a tiny size (428 s on the
#: 2-core machine at load 10, against 36-176 s for each of the other pages).
SLOW = {("guides/tuning.md", "guides/summary-json.md"), ("concepts/estimators.md",)}


def python_blocks(page: pathlib.Path) -> list[str]:
    return re.findall(r"^```python\n(.*?)^```", page.read_text(encoding="utf-8"), flags=re.S | re.M)


def pages_with_code() -> list[str]:
    return sorted(
        str(p.relative_to(DOCS))
        for p in DOCS.rglob("*.md")
        if p.relative_to(DOCS).parts[0] not in NOT_RUN and python_blocks(p)
    )


def runs() -> list:
    grouped = {page for group in TOGETHER for page in group}
    groups = list(TOGETHER) + [(p,) for p in pages_with_code() if p not in grouped]
    return [
        pytest.param(g, id="+".join(g), marks=[pytest.mark.slow] if g in SLOW else [])
        for g in groups
    ]


def test_every_page_with_code_is_run_and_has_its_settings():
    assert set(pages_with_code()) == set(QUICK), set(pages_with_code()) ^ set(QUICK)
    assert set(CHECKS) <= set(QUICK)


@pytest.mark.parametrize("group", runs())
def test_the_pages_python_blocks_run(group, tmp_path):
    program = []
    for page in group:
        code = "\n".join(python_blocks(DOCS / page))
        for printed, quick in QUICK[page]:
            assert printed in code, (page, printed)
            code = code.replace(printed, quick)
        program += [f"# --- {page}", code, *CHECKS.get(page, ())]
    script = tmp_path / "page.py"
    script.write_text("\n".join(program) + "\nprint('PAGE OK')\n", encoding="utf-8")
    out = subprocess.run(
        [sys.executable, str(script)],
        capture_output=True,
        text=True,
        timeout=600,
        cwd=tmp_path,  # the pages write under out/
        env={**_env(), "MPLBACKEND": "Agg"},
    )
    assert out.returncode == 0 and "PAGE OK" in out.stdout, out.stdout[-3000:] + out.stderr[-5000:]


def _env() -> dict:
    import os

    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    return env


# --- command lines ---------------------------------------------------------------------------


def command_lines() -> list[tuple[str, str]]:
    """`(file, line)` for every `jarc ...` command in a bash block of the pages and the README
    (continuations joined, comments dropped, each `&&` part on its own)."""
    found = []
    for path in [ROOT / "README.md", *sorted(DOCS.rglob("*.md"))]:
        text = path.read_text(encoding="utf-8")
        for block in re.findall(r"^```bash\n(.*?)^```", text, flags=re.S | re.M):
            for line in block.replace("\\\n", " ").splitlines():
                line = line.split(" #", 1)[0].strip()
                for part in line.split("&&"):
                    if part.strip().startswith("jarc "):
                        found.append((str(path.relative_to(ROOT)), part.strip()))
    return found


def test_the_pages_show_commands():
    assert len(command_lines()) >= 15


@pytest.mark.parametrize("where,line", command_lines())
def test_every_command_line_parses(where, line):
    from jarc.cli import _command_of, build_parser

    argv = shlex.split(line.replace("$RANK", "0"))[1:]
    try:
        args = build_parser(_command_of(argv)).parse_args(argv)
    except SystemExit as err:
        pytest.fail(f"{where}: `{line}` does not parse (exit {err.code})")
    assert callable(args.run), (where, line)


# --- figures ---------------------------------------------------------------------------------


def _figure_script():
    spec = importlib.util.spec_from_file_location(
        "make_figures", DOCS / "scripts" / "make_figures.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_every_figure_shown_is_made_by_the_script_and_is_there():
    figures = _figure_script().FIGURES
    shown = {
        (str(page.relative_to(DOCS)), name)
        for page in DOCS.rglob("*.md")
        for name in re.findall(r"!\[[^\]]*\]\((?:\.\./)*figures/([^)]+)\)", page.read_text())
    }
    assert shown, "no page shows a figure"
    for page, name in shown:
        assert name in figures, (
            f"{page} shows {name}, which docs/scripts/make_figures.py does not make"
        )
        assert (DOCS / "figures" / name).is_file(), f"{page}: docs/figures/{name} is missing"
    on_disk = {p.name for p in (DOCS / "figures").glob("*.png")}
    assert on_disk <= set(figures), sorted(on_disk - set(figures))
    assert {name for _, name in shown} == on_disk, sorted(on_disk ^ {n for _, n in shown})


def test_the_figures_are_small():
    sizes = {p.name: p.stat().st_size for p in (DOCS / "figures").glob("*.png")}
    assert sizes and max(sizes.values()) < 150_000, sizes
    assert sum(sizes.values()) < 2_000_000, sum(sizes.values())
