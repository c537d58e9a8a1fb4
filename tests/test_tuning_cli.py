"""Checkpoints of the tuning loop (an interrupted run resumes bit-identically, a corrupt
checkpoint falls back to the previous one, another problem is refused) and `jarc tune
quarter-car` (a tiny run's files, and bad input before any work)."""

import warnings

import numpy as np
import pytest

import tuning
from jarc.seeds import seed1


HORIZON = 0.25  # s
STEPS = 4


@pytest.fixture(scope="module")
def problem():
    scenario, gains = seed1.make_scenario("one_state", horizon=HORIZON)
    space = tuning.GainSpace.from_bounds({"p1": (20.0, 600.0), "eps11": (1e3, 1e6)})
    return space, tuning.Objective(constraints=()), scenario, seed1.default_uncertainty(), gains


def _tune(problem, **kwargs):
    options = dict(steps=STEPS, members=2, validation_members=2, learning_rate=0.2, key=3)
    return tuning.tune(*problem, **{**options, **kwargs})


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
    space, objective, scenario, uncertainty, gains = problem
    _tune(problem, steps=1, checkpoint_dir=tmp_path)
    with pytest.raises(ValueError, match=r"different tuning problem: members \(2 in the"):
        _tune(problem, steps=1, members=3, checkpoint_dir=tmp_path, resume=True)
    with pytest.raises(ValueError, match=r"objective.risk \('mean' .*'cvar:0.5' now\)"):
        other = tuning.Objective(risk="cvar:0.5", constraints=())
        tuning.tune(
            space, other, scenario, uncertainty, gains, steps=1, members=2,
            validation_members=2, learning_rate=0.2, key=3, checkpoint_dir=tmp_path, resume=True,
        )  # fmt: skip
    longer, _ = seed1.make_scenario("one_state", horizon=2 * HORIZON)
    with pytest.raises(ValueError, match=r"different tuning problem: scenario \("):
        _tune((space, objective, longer, uncertainty, gains), steps=1, checkpoint_dir=tmp_path,
              resume=True)  # fmt: skip
    with pytest.raises(ValueError, match=r"uncertainty \("):
        nominal = type(uncertainty).nominal()
        _tune((space, objective, scenario, nominal, gains), steps=1, checkpoint_dir=tmp_path,
              resume=True)  # fmt: skip
    with pytest.raises(ValueError, match=r"key \("):
        _tune(problem, steps=1, key=4, checkpoint_dir=tmp_path, resume=True)
    with pytest.raises(ValueError, match="resume=True needs a checkpoint_dir"):
        _tune(problem, resume=True)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the same problem resumes without a warning
        assert _tune(problem, steps=1, checkpoint_dir=tmp_path, resume=True).resumed_from == 1
