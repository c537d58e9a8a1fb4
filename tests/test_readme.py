"""The README's tour and its batch-splitting example run as printed, and the README carries
the two fresh-machine commands."""

import json
import math
import pathlib
import re
import subprocess
import sys
import types


README = pathlib.Path(__file__).resolve().parents[1] / "README.md"


def test_readme_tour_runs():
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)
    assert blocks, "README has no python block"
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


def test_readme_batch_split_over_cpu_devices_runs():
    # the Performance section's example, in a fresh process as it needs, with a shorter horizon
    # and batch so the check stays quick
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)
    (code,) = [b for b in blocks if "jarc.use_cpu_devices()" in b]
    for printed, quick in (("horizon=3.0", "horizon=0.02"), ("), 256)", "), 4)")):
        assert printed in code
        code = code.replace(printed, quick)
    code += (
        "\nimport json\nfrom jarc import usable_cores\n"
        "print(json.dumps({'devices': len(jax.devices()), 'cores': usable_cores(), "
        "'value': float(value), "
        "'grads': [float(x) for x in jax.tree_util.tree_leaves(grads)[1:]]}))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=300, check=True
    )
    res = json.loads(out.stdout.strip().splitlines()[-1])
    assert res["devices"] == res["cores"]
    assert math.isfinite(res["value"]) and res["value"] > 0
    assert len(res["grads"]) == 7 and all(math.isfinite(g) for g in res["grads"])


def _listed_names(section: str) -> set[str]:
    text = README.read_text()
    body = text.split(f"## {section}\n", 1)[1].split("\n## ", 1)[0]
    return set(re.findall(r"`([A-Za-z_][A-Za-z0-9_]*)`", body))


def test_readme_lists_exactly_the_public_api():
    """One line per namespace, `- `jarc.<ns>` (...): `A`, `B`.`, equal to its `__all__`."""
    import importlib

    import jarc

    text = README.read_text()
    body = text.split("## The public API\n", 1)[1].split("\n## ", 1)[0]
    lines = {
        m.group(1): set(re.findall(r"`([A-Za-z_][A-Za-z0-9_]*)`", m.group(2)))
        for m in re.finditer(r"^- `(jarc(?:\.[a-z]+)?)`[^:]*:(.*)$", body, flags=re.M)
    }
    modules = [n for n in jarc.__all__ if isinstance(getattr(jarc, n), types.ModuleType)]
    namespaces = {"jarc"} | {f"jarc.{n}" for n in modules}
    assert set(lines) == namespaces, set(lines) ^ namespaces
    for name, listed in lines.items():
        exported = set(importlib.import_module(name).__all__)
        if name == "jarc":
            exported -= set(modules)
        assert listed == exported, (name, sorted(listed ^ exported))


def test_readme_lists_exactly_the_tuning_api():
    import tuning

    text = README.read_text()
    body = text.split("### The `tuning` API\n", 1)[1].split("\n## ", 1)[0]
    listed = set(re.findall(r"`([A-Za-z_][A-Za-z0-9_]*)`", body)) - {"tuning"}
    assert listed == set(tuning.__all__), listed ^ set(tuning.__all__)


def test_nothing_outside_the_package_imports_a_private_module():
    root = README.parent
    # a private module of jarc or of one of its packages (dunder names such as __all__ are fine)
    pattern = re.compile(r"\bjarc(?:\.[A-Za-z]\w*)*\._(?!_)")
    offenders = [
        f"{path.relative_to(root)}:{i}"
        for folder in ("tests", "benchmarks", "examples")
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


def test_readme_montecarlo_example_runs(tmp_path):
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)
    (code,) = [b for b in blocks if "jarc.montecarlo(" in b]
    for printed, quick in (
        ("horizon=3.0", "horizon=0.2"),
        ("n=1000", "n=4, block=2"),
        ('out="out/mc"', f"out={str(tmp_path)!r}"),
    ):
        assert printed in code
        code = code.replace(printed, quick)
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=300, check=True
    )
    fraction, cvar = out.stdout.split()
    assert float(fraction) == 0.0 and cvar == "None"  # 4 members: too few for a CVaR(0.9) tail
    assert (tmp_path / "samples.npz").exists()
