"""The README's tour runs as printed, and the README carries the two fresh-machine commands."""

import pathlib
import re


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
