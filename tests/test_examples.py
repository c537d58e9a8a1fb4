"""Every script in `examples/` runs at a tiny horizon in a fresh process, exits 0 and prints
what it shows; `examples/README.md` names each of them."""

import os
import pathlib
import re
import subprocess
import sys

import pytest


ROOT = pathlib.Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"
HORIZON = "0.05"  # s: a whole number of sample periods at the examples' sample rates
NUMBER = r"([-+]?\d[\d.]*(?:e[-+]?\d+)?)"


def _check_differentiable_plant(out: str) -> None:
    autodiff = re.search(rf"dJ/dc_sky by jax\.grad through diffeqsolve = {NUMBER}", out)
    finite_difference = re.search(rf"dJ/dc_sky by central finite difference\s+= {NUMBER}", out)
    assert autodiff and finite_difference, out
    grad, fd = float(autodiff.group(1)), float(finite_difference.group(1))
    assert grad != 0.0 and abs(grad - fd) <= 1e-3 * abs(fd), out


def _check_what_if_batch(out: str) -> None:
    rows = re.findall(rf"^\s+{NUMBER}\s+{NUMBER}\s+([01])\s+(.+)$", out, flags=re.M)
    assert len(rows) == 12, out
    for *_, ok, result in rows:
        # a good member shows its std, a diverged one when it failed, never a metric
        assert re.fullmatch(NUMBER, result) if ok == "1" else result.startswith("diverged"), out
    assert re.search(r"\d+ of 12 members ok; all values finite: True", out), out


def _check_tune_p1_eps(out: str) -> None:
    losses = [float(v) for v in re.findall(rf"^\s+\d+\s+{NUMBER}\s", out, flags=re.M)]
    assert len(losses) >= 2, out
    assert losses[-1] < losses[0], out


def _check_montecarlo_ecdf(out: str) -> None:
    assert re.search(r"failures \d+/64: .*95% interval \[", out), out
    assert re.search(rf"force_error_std cvar90: {NUMBER} N", out), out


def _check_tune_two_gains(out: str) -> None:
    loss = re.search(rf"validation loss {NUMBER} -> {NUMBER} \(step (\d+) of (\d+)", out)
    assert loss, out
    start, best = float(loss.group(1)), float(loss.group(2))
    assert best <= start and int(loss.group(4)) >= 1, out  # best by validation, the start included
    assert re.search(rf"^p1: 140 -> {NUMBER} 1/s$", out, flags=re.M), out
    assert re.search(rf"^eps11: 15000 -> {NUMBER} N\^2/s$", out, flags=re.M), out


def _check_pareto_two_thresholds(out: str) -> None:
    rows = re.findall(
        rf"^\s+([\d.]+)\s+{NUMBER}\s+{NUMBER}\s+{NUMBER}\s+{NUMBER}$", out, flags=re.M
    )
    assert [float(r[0]) for r in rows] == [0.0, 0.3, 3.0], out
    points = [(float(r[3]), float(r[4])) for r in rows]
    front = re.search(r"non-dominated: \[([^\]]*)\]", out)
    assert front and front.group(1), out
    weights = [float(w) for w in front.group(1).split(",")]
    for w in weights:  # no tuned point is better in both coordinates than a front point
        x, y = points[[0.0, 0.3, 3.0].index(w)]
        assert not any(a <= x and b <= y and (a < x or b < y) for a, b in points), out
    assert re.search(rf"hypervolume against 1.1x the paper design: {NUMBER}", out), out


# what each example must print; an example without an entry must exit 0 and print something
CHECKS = {
    "differentiable_plant.py": _check_differentiable_plant,
    "what_if_batch.py": _check_what_if_batch,
    "tune_p1_eps.py": _check_tune_p1_eps,
    "montecarlo_ecdf.py": _check_montecarlo_ecdf,
    "tune_two_gains.py": _check_tune_two_gains,
    "pareto_two_thresholds.py": _check_pareto_two_thresholds,
}
SCRIPTS = sorted(p.name for p in EXAMPLES.glob("*.py"))


def test_the_documented_examples_exist_and_the_readme_names_every_script():
    assert set(CHECKS) <= set(SCRIPTS)
    readme = (EXAMPLES / "README.md").read_text()
    for name in SCRIPTS:
        assert f"`{name}`" in readme, name


#: Examples whose run is long (~60 s on 2 cores): `pytest -m slow`.
SLOW_EXAMPLES = {"pareto_two_thresholds.py"}


@pytest.mark.parametrize(
    "name",
    [pytest.param(n, marks=[pytest.mark.slow] if n in SLOW_EXAMPLES else []) for n in SCRIPTS],
)
def test_example_runs(name):
    env = dict(os.environ, MPLBACKEND="Agg")
    # the examples import this checkout's jarc, whatever is installed
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    result = subprocess.run(
        [sys.executable, str(EXAMPLES / name), "--horizon", HORIZON],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=ROOT,
        env=env,
    )
    assert result.returncode == 0, result.stderr[-4000:]
    assert result.stdout.strip(), result.stderr[-4000:]
    CHECKS.get(name, lambda out: None)(result.stdout)
