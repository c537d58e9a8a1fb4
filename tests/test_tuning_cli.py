"""Checkpoints of the tuning loop (an interrupted run resumes bit-identically, a corrupt
checkpoint falls back to the previous one, another problem is refused) and `jarc tune
quarter-car` (a tiny run's files, and bad input before any work)."""

import json
import os
import pathlib
import re
import subprocess
import sys
import warnings

import numpy as np
import pytest

import tuning
from jarc.cli import main
from jarc.studies import quarter_car
from tuning._core import get_gain
from tuning.papers.quarter_car import FORCE_TRACKING, one_state_space


HORIZON = 0.25  # s
STEPS = 4
ROOT = pathlib.Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def problem():
    scenario, gains = quarter_car.make_scenario("one_state", horizon=HORIZON)
    space = tuning.GainSpace.from_bounds({"p1": (20.0, 600.0), "eps11": (1e3, 1e6)})
    objective = tuning.Objective(terms=FORCE_TRACKING)
    return tuning.Problem(space, objective, scenario, quarter_car.default_uncertainty(), gains)


def _tune(problem, checkpoint_dir=None, resume=False, checkpoint_every=5, **kwargs):
    options = dict(steps=STEPS, members=2, validation_members=2, learning_rate=0.2, key=3)
    if checkpoint_dir is not None:
        options["checkpoints"] = tuning.Checkpoints(
            checkpoint_dir, every=checkpoint_every, resume=resume
        )
    return tuning.tune(problem, **{**options, **kwargs})


@pytest.fixture(scope="module")
def uninterrupted(problem):
    return _tune(problem)


def _assert_same_run(result, reference):
    np.testing.assert_array_equal(result.z, reference.z)
    assert result.history == reference.history  # floats compared exactly
    assert result.best_step == reference.best_step
    assert result.best_val_loss == reference.best_val_loss
    assert result.start_val_loss == reference.start_val_loss
    assert (result.skipped, result.stopped) == (reference.skipped, reference.stopped)


def test_an_interrupted_run_resumes_bit_identically(problem, uninterrupted, tmp_path):
    def interrupt_after_two(record):
        if record["step"] == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        _tune(problem, checkpoint_dir=tmp_path, callback=interrupt_after_two)
    # checkpoint_every=5 wrote nothing before the interrupt: the interrupt wrote step 2
    assert sorted(p.name for p in tmp_path.glob("step-*")) == [
        "step-000002.eqx",
        "step-000002.json",
    ]
    seen = []
    resumed = _tune(problem, checkpoint_dir=tmp_path, resume=True, callback=seen.append)
    assert resumed.resumed_from == 2 and [r["step"] for r in seen] == [3, 4]
    _assert_same_run(resumed, uninterrupted)
    # the end wrote step 4; resuming a finished run returns it without another step
    again = _tune(problem, checkpoint_dir=tmp_path, resume=True, callback=seen.append)
    assert again.resumed_from == STEPS and len(seen) == 2
    _assert_same_run(again, uninterrupted)


@pytest.mark.slow  # ~60 s on 2 cores
def test_a_corrupt_checkpoint_falls_back_to_the_previous_one(problem, uninterrupted, tmp_path):
    _tune(problem, checkpoint_dir=tmp_path, checkpoint_every=1)
    manifests = sorted(p.name for p in tmp_path.glob("step-*.json"))
    assert manifests == ["step-000003.json", "step-000004.json"]  # the last two kept
    newest = tmp_path / "step-000004.eqx"
    newest.write_bytes(newest.read_bytes()[:-9])  # cut short, as by a kill mid-write
    with pytest.warns(UserWarning, match=r"step-000004.json is unreadable or corrupt.*sha256"):
        resumed = _tune(problem, checkpoint_dir=tmp_path, resume=True, checkpoint_every=1)
    assert resumed.resumed_from == 3
    _assert_same_run(resumed, uninterrupted)

    # a garbled manifest is skipped too, and with no sound checkpoint left the run starts afresh
    for path in tmp_path.glob("step-*.json"):
        path.write_text("{not json")
    with pytest.warns(UserWarning, match="unreadable or corrupt"):
        fresh = _tune(problem, checkpoint_dir=tmp_path, resume=True)
    assert fresh.resumed_from is None
    _assert_same_run(fresh, uninterrupted)


def test_resuming_a_different_problem_is_refused(problem, tmp_path):
    space, scenario = problem.space, problem.scenario
    uncertainty, gains = problem.uncertainty, problem.base_gains
    _tune(problem, steps=1, checkpoint_dir=tmp_path)
    with pytest.raises(ValueError, match=r"different tuning problem: members \(2 in the"):
        _tune(problem, steps=1, members=3, checkpoint_dir=tmp_path, resume=True)
    with pytest.raises(ValueError, match=r"objective.risk \('mean' .*'cvar:0.5' now\)"):
        other = tuning.Objective(terms=FORCE_TRACKING, risk="cvar:0.5")
        tuning.tune(
            tuning.Problem(space, other, scenario, uncertainty, gains),
            steps=1,
            members=2,
            validation_members=2,
            learning_rate=0.2,
            key=3,
            checkpoints=tuning.Checkpoints(tmp_path, resume=True),
        )
    longer, _ = quarter_car.make_scenario("one_state", horizon=2 * HORIZON)
    with pytest.raises(ValueError, match=r"different tuning problem: scenario \("):
        _tune(
            problem.replace(scenario=longer),
            steps=1,
            checkpoint_dir=tmp_path,
            resume=True,
        )
    with pytest.raises(ValueError, match=r"uncertainty \("):
        nominal = type(uncertainty).nominal()
        _tune(
            problem.replace(uncertainty=nominal),
            steps=1,
            checkpoint_dir=tmp_path,
            resume=True,
        )
    with pytest.raises(ValueError, match=r"key \("):
        _tune(problem, steps=1, key=4, checkpoint_dir=tmp_path, resume=True)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the same problem resumes without a warning
        assert _tune(problem, steps=1, checkpoint_dir=tmp_path, resume=True).resumed_from == 1


# -- jarc tune quarter-car ---------------------------------------------------------------

TINY = [
    "--steps",
    "2",
    "--members",
    "2",
    "--validation-members",
    "2",
    "--heldout",
    "4",
    "--test-members",
    "2",
    "--horizon",
    "0.2",
    "--heldout-horizon",
    "0.2",
    "--baselines",
    "random",
    "--baseline-evaluations",
    "2",
    "--risk",
    "mean",
    "--screen",
    "2",
    # the gradient search alone (the refinement's compiles and the margins are the library's
    # tests, tests/test_tuning_stability.py), and the stress set held out at two members; the
    # smoothed estimator's forward rollouts (the reverse pass's compile, most of this command's
    # time, is the library's tests/test_tuning.py)
    "--estimator",
    "smoothed",
    "--pairs",
    "1",
    "--method",
    "adam",
    "--starts",
    "1",
    "--no-margin",
    "--stress-members",
    "0",
    "--stress-heldout",
    "2",
]


def test_jarc_tune_quarter_car_writes_its_files(tmp_path):
    out = tmp_path / "tune"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    command = [sys.executable, "-m", "jarc.cli", "tune", "quarter-car", *TINY, "--out", str(out)]
    done = subprocess.run(command, cwd=tmp_path, env=env, capture_output=True, text=True)
    print(done.stdout, done.stderr)
    assert done.returncode == 0, done.stderr
    assert re.search(r"force_error_std mean \(N\) +[\d.]+ +[\d.]+", done.stdout)
    for name in ("gains.json", "history.jsonl", "summary.json", "samples.npz"):
        assert (out / name).is_file(), name
    for name in ("loss.png", "anytime.png", "heldout_ecdf.png", "before_after.png"):
        assert (out / name).stat().st_size > 10_000, name
    assert sorted(p.name for p in (out / "checkpoints").glob("*.json")) == ["step-000002.json"]
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["baseline"]) == set(summary["tuned"]) == set(summary["random"])
    for key in (
        "force_error_std_mean",
        "force_error_std_cvar90",
        "failure_fraction",
        "within_limits",
        "test_within_limits",
        "test_indicator_mean_mean",
        "shifted_force_error_std_mean",
        "validation_loss",
        "rollouts",
        "seconds",
    ):
        assert key in summary["tuned"], key
    assert summary["baseline"]["gains"] == {"p1": 140.0, "eps11": 15000.0, "eps12": 15000.0}
    held = 4 + 2 + 4 + 2  # random roads, the sine-road test, the shifted set, the stress set
    assert summary["baseline"]["rollouts"] == held  # the held-out members alone
    # 3 screened candidates (the paper's and 2 random), 2 steps of the smoothed estimator with
    # one antithetic pair (3 rollouts of each member: the point and the pair) and 3
    # validations, each on its members plus the 4 of the sine-road test
    assert summary["tuned"]["rollouts"] == held + 3 * (2 + 4) + 2 * 3 * (2 + 4) + 3 * (2 + 4)
    assert summary["tuning"]["screened"] == 3
    assert summary["random"]["rollouts"] == held + 2 * (2 + 4)
    assert summary["random"]["evaluations"] == 2
    assert summary["tuning"]["steps_taken"] == 2 and summary["tuning"]["traces"] == 1
    assert isinstance(summary["tuned"]["heldout_members"], int)
    paired = summary["paired"]["heldout"]["force_error_std"]
    assert set(summary["paired"]) == {"heldout", "stress"}
    assert summary["paired"]["stress"]["force_error_std"]["tuned - paper"]["pairs"] == 2
    for key in ("stress_failures_where_paper_holds", "stress_spectral_radius_max_p90"):
        assert key in summary["tuned"], key
    assert set(paired) == {"tuned - paper", "tuned - random"}
    assert paired["tuned - paper"]["pairs"] == 4
    assert summary["heldout"]["test"] == {
        "members": 2,
        "horizon_s": 0.2,
        "prefix": "test_",
        "description": "the paper's sine-road test, the plant's spread",
    }
    history = [json.loads(line) for line in (out / "history.jsonl").read_text().splitlines()]
    assert [r["step"] for r in history] == [1, 2]
    samples = np.load(out / "samples.npz")
    assert samples["baseline/metric/force_error_std"].shape == (4,)
    assert samples["tuned/metric/force_error_std"].shape == (4,)
    # the same held-out members: the same draws for both
    np.testing.assert_array_equal(
        samples["baseline/draw/plant.sprung_mass"], samples["tuned/draw/plant.sprung_mass"]
    )
    _, paper = quarter_car.make_scenario("one_state", horizon=0.2)
    space = one_state_space()
    loaded = tuning.load_gains(out / "gains.json", like=paper)
    for name in space.names:
        assert float(get_gain(loaded, name)) == summary["tuned"]["gains"][name]


@pytest.mark.parametrize(
    "args, message",
    [
        (
            ["--gains", "p1,p9"],
            r"--gains: unknown gain\(s\) \['p9'\] for one-state; choose from p1, eps11",
        ),
        (["--controller", "pid"], r"unknown 'pid'; choose from one-state"),
        (["--baselines", "random,bayes"], r"--baselines: unknown \['bayes'\]"),
        (["--baselines", "grid"], r"grid needs exactly 2 tuned gains \(a plane.*got 3"),
        (["--estimator", "adjoint"], r"--estimator must be pathwise, smoothed or auto"),
        (["--pairs", "0"], r"--pairs must be an integer >= 1, got 0"),
        (["--test-members", "0"], r"--test-members must be an integer >= 1"),
        (["--baseline-evaluations", "0"], r"--baseline-evaluations must be an integer >= 1"),
        (["--screen", "-1"], r"--screen must be an integer >= 0, got -1 candidates"),
        (["--fixed-members"], r"--fixed-members: adam draws its members anew; use --method lm"),
        (
            ["--num-processes", "2", "--heldout", "2"],
            r"--heldout 2 members cannot give each of --num-processes 2 processes a chunk of at "
            r"least 2 members; give --heldout >= 3",
        ),
        (
            ["--num-processes", "3", "--heldout", "8", "--test-members", "4"],
            r"--test-members 4 members cannot give each of --num-processes 3 .* >= 5",
        ),
        (["--steps", "0"], r"--steps must be an integer >= 1, got 0"),
        (["--members", "-1"], r"--members must be an integer >= 1, got -1"),
        (["--validation-members", "0"], r"--validation-members must be an integer >= 1"),
        (["--heldout", "0"], r"--heldout must be an integer >= 1"),
        (["--learning-rate", "0"], r"--learning-rate must be finite and > 0, got 0.0"),
        (["--learning-rate", "nan"], r"--learning-rate must be finite and > 0, got nan"),
        (["--horizon", "-1"], r"--horizon must be finite and > 0, got -1.0 s"),
        (["--risk", "cvar:1.5"], r"--risk: .*alpha must be in \(0, 1\)"),
        (["--risk", "cvar:0"], r"--risk: .*alpha must be in \(0, 1\)"),
        (["--risk", "worst"], r"--risk: risk must be 'mean'"),
        (["--risk", "cvar:0.9"], r"CVaR tail .* --members 2 holds less than one member"),
    ],
)
def test_jarc_tune_bad_input_is_exit_2_before_any_work(tmp_path, capsys, args, message):
    out = tmp_path / "tune"
    code = main(["tune", "quarter-car", *TINY, "--out", str(out), *args])
    err = capsys.readouterr().err
    assert code == 2
    assert err.startswith("jarc: error: ") and re.search(message, err), err
    assert not out.exists()  # nothing ran: no checkpoint, no file, not even --out


def _summary_numbers(path) -> dict:
    """summary.json without its wall times (a rerun's differ by nature)."""

    def strip(tree):
        if isinstance(tree, dict):
            return {
                k: strip(v)
                for k, v in tree.items()
                if not k.endswith("seconds") and k != "resumed_from"
            }
        if isinstance(tree, list):
            return [strip(v) for v in tree]
        return tree

    return strip(json.loads(pathlib.Path(path).read_text()))


@pytest.mark.slow  # three runs of jarc tune: ~3 min on 2 cores
def test_a_run_killed_by_sigkill_resumes_to_the_same_files(tmp_path):
    """`kill -9` mid-tuning, then `--resume`: gains.json byte for byte and summary.json's
    numbers (all but wall times) equal an uninterrupted run's with the same seed."""
    import signal
    import time

    args = [
        "--steps",
        "60",
        "--members",
        "2",
        "--validation-members",
        "2",
        "--heldout",
        "4",
        "--test-members",
        "2",
        "--horizon",
        "0.1",
        "--heldout-horizon",
        "0.1",
        "--baselines",
        "random",
        "--baseline-evaluations",
        "2",
        "--risk",
        "mean",
        "--checkpoint-every",
        "2",
        "--no-progress",
        "--seed",
        "3",
    ]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    command = [sys.executable, "-m", "jarc", "tune", "quarter-car", *args]
    whole, cut = tmp_path / "whole", tmp_path / "cut"
    subprocess.run(
        [*command, "--out", str(whole)], env=env, check=True, capture_output=True, timeout=900
    )
    victim = subprocess.Popen(
        [*command, "--out", str(cut)], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    deadline = time.monotonic() + 600
    try:
        while not list((cut / "checkpoints").glob("step-*.json")):
            assert victim.poll() is None, "the run ended before its first checkpoint"
            assert time.monotonic() < deadline
            time.sleep(0.005)
        victim.send_signal(signal.SIGKILL)
    finally:
        victim.kill()
        victim.wait()
    saved = sorted(p.name for p in (cut / "checkpoints").glob("step-*.json"))
    assert saved and saved[-1] != "step-000060.json", saved  # killed mid-tuning
    assert not (cut / "gains.json").exists()
    resumed = subprocess.run(
        [*command, "--out", str(cut), "--resume"],
        env=env,
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert resumed.returncode == 0, resumed.stderr
    assert "resumed from the checkpoint of step" in resumed.stdout
    assert (cut / "gains.json").read_bytes() == (whole / "gains.json").read_bytes()
    assert _summary_numbers(cut / "summary.json") == _summary_numbers(whole / "summary.json")
