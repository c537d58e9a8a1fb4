"""The README's ten-line tour runs as printed, the README carries the two fresh-machine commands
and stays short, and no example, benchmark or docs script imports a private module. (The API lists and
the longer examples moved to the site: `tests/test_docs.py`.)"""

import json
import pathlib
import re
import subprocess
import sys


README = pathlib.Path(__file__).resolve().parents[1] / "README.md"


def test_readme_tour_runs():
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)
    assert len(blocks) == 1, "the README has one Python block, the tour"
    assert len(blocks[0].strip().splitlines()) <= 13, "the tour is about ten lines"
    namespace: dict = {}
    exec(compile(blocks[0], str(README), "exec"), namespace)
    assert bool(namespace["batch"].ok.all())
    assert set(vars(namespace["grads"])) >= {"p1", "eps11", "lq_gain"}


def test_readme_has_the_two_commands_and_ci_runs_the_test_one():
    text = README.read_text()
    assert "pip install -e . && jarc tune quarter-car --out out/" in text  # the main job
    test_command = "python -m pytest"
    assert test_command in text
    ci = (README.parent / ".ci" / "run").read_text()
    assert test_command in ci
    assert "mkdocs build --strict" in ci and '".[test,docs]"' in ci  # CI builds the site


def test_readme_is_short_and_links_into_the_site():
    text = README.read_text()
    assert len(text.splitlines()) <= 150
    for target in re.findall(r"\]\((docs/[^)#]+)", text):
        assert (README.parent / target).is_file(), target


def test_no_example_benchmark_or_docs_script_imports_a_private_module():
    # examples, benchmarks and the docs' figure script use public names only (tests may import
    # private modules); a private module of jarc or tuning or of one of their packages (dunder
    # names such as __all__ are fine)
    root = README.parent
    pattern = re.compile(r"\b(?:jarc|tuning)(?:\.[A-Za-z]\w*)*\._(?!_)")
    offenders = [
        f"{path.relative_to(root)}:{i}"
        for folder in ("benchmarks", "examples", "docs/scripts")
        for path in sorted((root / folder).glob("*.py"))
        for i, line in enumerate(path.read_text().splitlines(), 1)
        if pattern.search(line)
    ]
    assert not offenders, offenders


def test_import_jarc_is_the_core_only():
    code = (
        "import sys, json; import jarc; "
        "print(json.dumps({'mpl': 'matplotlib' in sys.modules, "
        "'seeds': 'jarc.studies' in sys.modules, 'tuning': 'tuning' in sys.modules}))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True
    )
    assert json.loads(out.stdout.strip().splitlines()[-1]) == {
        "mpl": False,
        "seeds": False,
        "tuning": False,
    }
