"""`jarc.check_substeps`: the budget's arithmetic recomputed from the Monte Carlo's own members,
the choice (the fewest count that holds the budget with every larger one), and the input
errors."""

import math

import equinox as eqx
import jax
import numpy as np
import pytest

import jarc
from jarc.studies import quarter_car


MEMBERS, KEY = 8, 3


@pytest.fixture(scope="module")
def case():
    scenario, gains = quarter_car.make_scenario("one_state", horizon=0.1)
    return scenario, gains, quarter_car.default_uncertainty()


@pytest.fixture(scope="module")
def check(case):
    scenario, gains, uncertainty = case
    return jarc.check_substeps(
        scenario,
        uncertainty,
        gains,
        n=400,
        members=MEMBERS,
        candidates=(1, 2),
        reference=4,
        key=KEY,
    )


def _members(case, substeps):
    """The check's members as `jarc.montecarlo` gives them (the same members, the same
    program)."""
    scenario, gains, uncertainty = case
    unroll = scenario.integrator.unroll
    integrator = jarc.FixedStep(substeps=substeps, unroll=unroll)
    scenario = eqx.tree_at(lambda s: s.integrator, scenario, integrator)
    block = max(2, -(-MEMBERS // len(jax.local_devices())))
    return jarc.montecarlo(
        scenario, uncertainty, gains, n=MEMBERS, key=KEY, block=block, progress=False
    )


def test_the_share_is_the_bias_bound_and_the_scatter_against_the_sampling_error(case, check):
    reference = _members(case, 4)
    assert check.reference == 4 and check.n == 400 and check.members == MEMBERS
    for count, row in check.candidates.items():
        coarse = _members(case, count)
        assert row["ok_disagree"] == int(np.count_nonzero(coarse.ok != reference.ok))
        for name, got in row["metrics"].items():
            d = coarse.metrics[name] - reference.metrics[name]
            sampling = np.std(reference.metrics[name], ddof=1) / math.sqrt(400)
            bound = abs(np.mean(d)) + 2 * np.std(d, ddof=1) / math.sqrt(MEMBERS)
            share = math.hypot(bound, np.std(d, ddof=1) / math.sqrt(400))
            share = share / sampling if sampling > 0 else (0.0 if share == 0 else math.inf)
            assert got["bias"] == pytest.approx(np.mean(d), rel=1e-6, abs=1e-12), name
            assert got["sampling_error"] == pytest.approx(sampling, rel=1e-9, abs=1e-15), name
            assert got["share"] == pytest.approx(share, rel=1e-6, abs=1e-9), name
            assert got["passes"] == (got["share"] <= 0.5)
        assert row["passes"] == (
            row["ok_disagree"] == 0 and all(m["passes"] for m in row["metrics"].values())
        )


def test_the_choice_is_the_fewest_count_holding_the_budget_with_every_larger_one(check):
    # searched from the most substeps down, stopping at the first that fails
    tried = sorted(check.candidates)
    passing = [c for c in tried if check.candidates[c]["passes"]]
    if check.substeps is None:
        assert tried == [2] and not check.candidates[2]["passes"]
    else:
        assert passing == tried[tried.index(check.substeps) :] and passing[-1] == 2
        assert tried[0] == 1 or check.substeps == 1
    record = check.to_json()
    assert record["substeps"] == check.substeps and "fewest substeps" in record["rule"]
    assert record["step_s"] == (None if check.substeps is None else 5e-4 / check.substeps)


def test_a_budget_nothing_holds_gives_none(case):
    scenario, gains, uncertainty = case
    # an n so large that half its sampling error is below the members' round-off scatter
    check = jarc.check_substeps(
        scenario,
        uncertainty,
        gains,
        n=10**30,
        members=MEMBERS,
        candidates=(1, 2),
        reference=4,
        key=KEY,
    )
    assert check.substeps is None and sorted(check.candidates) == [2]


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(n=0), "n must be an integer >= 1, got 0 members"),
        (dict(n=10, members=4), "members must be an integer >= 8, got 4 members"),
        (dict(n=10, fraction=0.0), "fraction must be finite and > 0, got 0.0"),
        (dict(n=10, candidates=(0, 2)), "candidates must be an integer >= 1, got 0"),
        (dict(n=10, candidates=(2, 4), reference=4), "reference must exceed every candidate"),
    ],
)
def test_bad_settings_are_clear_errors(case, kwargs, message):
    scenario, gains, uncertainty = case
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
        jarc.check_substeps(scenario, uncertainty, gains, **kwargs)


def test_an_adaptive_integrator_is_refused(case):
    scenario, gains, uncertainty = case
    adaptive = eqx.tree_at(lambda s: s.integrator, scenario, jarc.Adaptive())
    with pytest.raises(TypeError, match="integrator=jarc.FixedStep"):
        jarc.check_substeps(adaptive, uncertainty, gains, n=10)


def test_the_command_line_records_a_check_of_its_own_run(case, monkeypatch):
    # `--substeps check`: the check's choice is the run's integrator and summary.json's record
    from jarc.cli import montecarlo as cli

    scenario, gains, uncertainty = case
    calls = []

    def fake_check(s, u, g, *, n, key):
        calls.append((n, key))
        return jarc.SubstepCheck(
            substeps=3, reference=40, n=n, fraction=0.5, members=64,
            sample_period=float(s.controller.sample_period), candidates={}, seconds=0.0,
        )  # fmt: skip

    monkeypatch.setattr(jarc, "check_substeps", fake_check)
    run, record = cli._integrator(
        scenario, gains, uncertainty, quarter_car, "one-state", 500, 7, "check"
    )
    assert calls == [(500, 7)]
    assert run.integrator.substeps == 3 and record["substeps"] == 3
    assert record["step_s"] == pytest.approx(5e-4 / 3)
    assert record["source"] == "jarc.check_substeps for this run"
    assert record["check"]["substeps"] == 3 and "fewest substeps" in record["check"]["rule"]
    # a forced count, and the study's own choice with the size it was checked for
    forced = cli._integrator(scenario, gains, uncertainty, quarter_car, "one-state", 5, 0, 4)
    assert forced[0].integrator.substeps == 4 and forced[1]["source"] == "--substeps"
    auto = cli._integrator(scenario, gains, uncertainty, quarter_car, "one-state", 20000, 0, "auto")
    assert auto[1]["substeps"] == quarter_car.CHECKED_SUBSTEPS["one_state"][2000.0]
    assert auto[1]["checked"] and "20000" in auto[1]["note"]
