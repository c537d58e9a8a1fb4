"""The README's tour and its batch-splitting example run as printed, and the README carries
the two fresh-machine commands."""

import json
import math
import pathlib
import re
import subprocess
import sys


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
    assert "jarc simulate quarter-car" in text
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
