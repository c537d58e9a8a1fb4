"""The search layer's contracts: every estimator through the trust region's refinement and the
Pareto sweep, what each estimator costs per member and what a run counts of it, the race's one
rule for compilation and its matched budgets, the driver's budget, seeds and checks, and the
papers' study configs refusing a bad setting, by its field, before any JAX work."""

import contextlib
import math
import re
import time

import jax
import jax.monitoring
import numpy as np
import pytest
from helpers import AnalyticPrograms

import tuning
from jarc.cli import main
from jarc.studies import quarter_car
from tuning.estimators import Auto, Blend, Pathwise, PerCoordinate, Smoothed
from tuning.experiments import HeldoutSet, experiment_keys
from tuning.papers import cylinder as seed2, quarter_car as seed1
from tuning.search import (
    CMAES,
    AbstractSearch,
    Adam,
    Budget,
    Context,
    GridSearch,
    LevenbergMarquardt,
    RandomSearch,
    TrustRegion,
)


HORIZON = 0.01  # s: 20 samples of the 2 kHz controller
WINDOW = 0.005  # s: 10 samples
MEMBERS = 2
TUNING_KEY, HELDOUT_KEY = experiment_keys(0)


@pytest.fixture(scope="module")
def tiny():
    """Seed 1's one-state quarter car over 10 ms: p1 and eps11, force tracking alone (no
    certification: a validation evaluation is its validation members)."""
    scenario, gains = quarter_car.make_scenario("one_state", horizon=HORIZON)
    space = tuning.GainSpace.from_bounds({"p1": (20.0, 600.0), "eps11": (1e3, 1e6)}, like=gains)
    objective = tuning.Objective(terms=seed1.FORCE_TRACKING)
    return tuning.Problem(space, objective, scenario, quarter_car.default_uncertainty(), gains)


# --- what an estimator costs -----------------------------------------------------------------


def test_each_estimator_counts_its_forward_rollouts_per_member():
    smoothed, other = Smoothed(pairs=3), Smoothed(pairs=2)
    assert Pathwise().rollouts_per_member() == 1  # one reverse pass
    assert Pathwise(window=WINDOW).rollouts_per_member() == 1
    assert smoothed.rollouts_per_member() == 2 * 3 + 1  # the pairs and the point itself
    assert Blend(second=smoothed).rollouts_per_member() == 1 + 2 * 3  # no separate point
    # each distinct estimator once, however many gains take it
    mixed = PerCoordinate((Pathwise(), smoothed, Pathwise(), smoothed, other))
    assert mixed.rollouts_per_member() == 1 + 7 + 5
    # a Pathwise equal to a Blend's first takes the blend's own reverse pass
    shared = PerCoordinate((Pathwise(), Blend(second=smoothed), Pathwise()))
    assert shared.rollouts_per_member() == 1 + 2 * 3
    # a windowed one is another reverse pass
    apart = PerCoordinate((Pathwise(window=WINDOW), Blend(second=smoothed)))
    assert apart.rollouts_per_member() == 1 + (1 + 2 * 3)
    with pytest.raises(ValueError, match="Auto costs what the estimator it resolves to"):
        Auto().rollouts_per_member()


@pytest.mark.parametrize(
    "estimator",
    [Pathwise(window=WINDOW), Smoothed(), Blend(), PerCoordinate((Pathwise(), Smoothed())), Auto()],
    ids=["truncated", "smoothed", "blend", "per-coordinate", "auto"],
)
def test_levenberg_marquardt_refuses_a_non_pathwise_estimator(tiny, estimator):
    with pytest.raises(ValueError, match="LevenbergMarquardt takes the residuals' forward-mode"):
        tuning.refine(tiny, method=LevenbergMarquardt(), estimator=estimator, steps=1)


# --- every estimator through refine and pareto_sweep -----------------------------------------

ESTIMATORS = {
    "pathwise": Pathwise(),
    "truncated": Pathwise(window=WINDOW),
    "smoothed": Smoothed(pairs=2),
    "blend": Blend(second=Smoothed(pairs=2)),
    "per-coordinate": PerCoordinate((Pathwise(window=WINDOW), Smoothed(pairs=2))),
    "auto": Auto(pairs=2, points=3, window=WINDOW, blend=True),
}


#: The cases of the default run (each compiles a refinement or two tunings: 25-60 s on 2 idle
#: cores); `pytest -m slow` runs every estimator through both.
DEFAULT_RUN = {"refine": ("blend",), "pareto": ("per-coordinate",)}


def _cases(kind):
    return [
        pytest.param(name, marks=[] if name in DEFAULT_RUN[kind] else [pytest.mark.slow])
        for name in ESTIMATORS
    ]


@pytest.mark.parametrize("name", [n for n in ESTIMATORS if n != "auto"])
def test_every_estimator_sets_up_a_refinement_and_a_tune(tiny, name):
    # what the trust region and Adam (each weight of a Pareto sweep) do with an estimator
    # before anything compiles: check it on the problem, keep it, label the gains, put its
    # settings in the checkpoints' fingerprint, name the programs to compile
    estimator = ESTIMATORS[name]
    context = Context(tiny, key=TUNING_KEY, validation_members=MEMBERS)
    for search in (
        TrustRegion(estimator=estimator, steps=1, members=MEMBERS),
        Adam(estimator=estimator, steps=1, members=MEMBERS),
    ):
        state = search.init(context, None)
        assert state["estimator"] == estimator and state["report"] is None
        assert state["labels"] == estimator.labels(2)
        fingerprint = state["fingerprint"]
        assert fingerprint["estimator"] == list(estimator.labels(2))
        assert {k: fingerprint[k] for k in estimator.fingerprint()} == estimator.fingerprint()
        assert len(search.programs(context, state)) == 2


def _resolved(result, estimator):
    """The estimator the run kept: itself, or for `Auto` the one its check chose."""
    if isinstance(estimator, Auto):
        assert result.estimator_report is not None
        assert not isinstance(result.estimator, Auto)
        assert result.labels == tuning.estimators.choose(result.estimator_report, fallback="blend")
    else:
        assert result.estimator == estimator and result.estimator_report is None
    assert result.labels == result.estimator.labels(2)
    return result.estimator


@pytest.mark.parametrize("name", _cases("refine"))
def test_refine_takes_every_estimator(tiny, name):
    estimator = ESTIMATORS[name]
    result = tuning.refine(
        tiny,
        method=TrustRegion(radius=0.2),
        estimator=estimator,
        steps=1,
        members=MEMBERS,
        validation_members=MEMBERS,
        key=TUNING_KEY,
    )
    assert result.search == "trust-region" and len(result.history) == 1
    record = result.history[0]
    assert math.isfinite(record["loss"]) and math.isfinite(record["grad_norm"]), record
    assert result.best_val_loss <= result.start_val_loss
    kept = _resolved(result, estimator)
    # one start, one step: its training members' rollouts and two validations (start, proposal)
    assert result.evaluations == 2
    training = MEMBERS * kept.rollouts_per_member()
    assert result.rollouts == training + result.evaluations * MEMBERS


@pytest.fixture(scope="module")
def heldout(tiny):
    return HeldoutSet(
        "heldout",
        tiny.scenario,
        tiny.uncertainty,
        2,
        HELDOUT_KEY,
        metrics=("force_error_std", "current_saturation_fraction"),
    )


@pytest.mark.parametrize("name", _cases("pareto"))
def test_pareto_sweep_takes_every_estimator(tiny, heldout, name):
    # both weights score the same objective (the sweep's machinery is under test, not the
    # front); the second weight runs the first's estimator, resolved
    estimator = ESTIMATORS[name]
    front = tuning.pareto_sweep(
        tiny,
        [0.0, 1.0],
        lambda weight: tiny.objective,
        heldout,
        axes=("force_error_std", "current_saturation_fraction"),
        steps=1,
        patience=1,
        members=MEMBERS,
        validation_members=MEMBERS,
        learning_rate=0.1,
        warm_start_rate=1.0,
        estimator=estimator,
    )
    assert [p["weight"] for p in front.points] == [0.0, 1.0]
    first, second = front.results
    kept = _resolved(first, estimator)
    assert second.estimator == kept and second.labels == first.labels
    assert second.estimator_report is None  # checked once, at the first weight
    for result in front.results:
        assert len(result.history) == 1 and not result.history[0]["skipped"]
        assert math.isfinite(result.best_val_loss)
    for point in front.points:
        assert math.isfinite(point["force_error_std_mean"])


@pytest.mark.parametrize("name", ["truncated", "blend"])
def test_tune_counts_the_training_rollouts_of_its_estimator(tiny, name):
    # the counts the previous release left at 0 for the truncated and blended estimates
    estimator = ESTIMATORS[name]
    result = tuning.tune(
        tiny,
        steps=1,
        members=MEMBERS,
        validation_members=MEMBERS,
        key=TUNING_KEY,
        learning_rate=0.1,
        patience=1,
        estimator=estimator,
    )
    assert len(result.history) == 1 and result.evaluations == 2  # the start and the step
    training = len(result.history) * MEMBERS * estimator.rollouts_per_member()
    assert training > 0
    assert result.rollouts == training + result.evaluations * MEMBERS


# --- the race --------------------------------------------------------------------------------


class Toy(AbstractSearch):
    """A search of cheap Python steps whose one program stands for a slow compilation: its
    first call sleeps `compile_s`, every call `step_s` (a compiled step's run). `steps=None`:
    no end of its own. Every `init` is recorded in `inits`."""

    name = "toy"

    def __init__(self, steps=3, compile_s=0.0, step_s=0.02):
        self.steps, self.compile_s, self.step_s = steps, compile_s, step_s
        self.inits = []

    def init(self, context, starts):
        self.inits.append(context)
        compiled = []

        def program(z):
            if not compiled:
                time.sleep(self.compile_s)
                compiled.append(True)
            time.sleep(self.step_s)
            return float(np.sum(np.asarray(z) ** 2))

        # no JAX work on the clock but the program's (problem.start would run eager ops)
        return {"program": program, "z": np.zeros(context.problem.space.size), "step": 0}

    def programs(self, context, state):
        return ((state["program"], (state["z"],)),)

    def step(self, context, state):
        loss = state["program"](state["z"])
        context.count(1)
        return {**state, "step": state["step"] + 1, "loss": loss}

    def stopped(self, state):
        return "steps" if self.steps is not None and state["step"] >= self.steps else None

    def best(self, state):
        return state["z"], state.get("loss", math.inf)

    def finite(self):
        return self.steps is not None

    def result(self, context, state):
        return {"start_val_loss": None, "best_step": state["step"], "history": []}


class Bare(AbstractSearch):
    """A search of the abstract methods alone: two steps at the start."""

    def init(self, context, starts):
        return {"z": np.zeros(context.problem.space.size), "step": 0}

    def step(self, context, state):
        context.count(1)
        return {**state, "step": state["step"] + 1}

    def stopped(self, state):
        return "steps" if state["step"] >= 2 else None

    def best(self, state):
        return state["z"], 1.0


COMPILE_S = 0.3  # s


def test_the_race_charges_every_search_s_compilation_alike(tiny):
    slow, quick = Toy(compile_s=COMPILE_S), Toy()
    off = tuning.race({"slow": slow, "quick": quick}, tiny, compile="before")
    # before: every search's program runs once before its clock starts
    for result in off.values():
        assert result.compile_time > 0.0 and result.wall_time < COMPILE_S, result
    assert off["slow"].compile_time >= COMPILE_S
    on = tuning.race({"slow": Toy(compile_s=COMPILE_S), "quick": Toy()}, tiny, compile="clock")
    # on the clock: the slow compilation is in the slow search's wall time, and nothing is
    # taken off any clock
    assert on["slow"].wall_time >= COMPILE_S and on["quick"].wall_time < COMPILE_S
    assert all(r.compile_time == 0.0 for r in on.values())
    for results in (off, on):
        assert all(r.evaluations == 3 and len(r.times) == 3 for r in results.values())


def second_budget(first) -> str:
    return re.escape(f"{first.wall_time:.1f} s")


def test_a_matched_budget_gives_the_second_search_the_first_s_seconds(tiny):
    lines = []
    results = tuning.race(
        {"first": Toy(steps=5, step_s=0.05), "second": Toy(steps=None, step_s=0.01)},
        tiny,
        budgets={"second": Budget(match="first")},
        log=lines.append,
    )
    first, second = results["first"], results["second"]
    assert second.stopped == "budget" and first.stopped == "steps"
    # a step never starts once the seconds are spent: at most one step (and the loop) beyond
    assert first.wall_time <= second.wall_time <= first.wall_time + 0.2, (first, second)
    assert second.evaluations > 5
    # the log names the matched search and the seconds it was given
    assert any(re.search(rf"\bsecond\b.*{second_budget(first)}", line) for line in lines), lines


def test_an_unmatchable_budget_is_refused_before_any_work(tiny):
    searches = {"a": Toy(), "b": Toy()}
    with pytest.raises(ValueError, match=r"'b' matches the budget of 'c', which is not one of"):
        tuning.race(searches, tiny, budgets={"b": Budget(match="c")})
    with pytest.raises(ValueError, match=r"a budget for 'c', which is not one of the searches"):
        tuning.race(searches, tiny, budgets={"c": Budget(seconds=1.0)})
    endless = {"b": Toy(), "a": Toy(steps=None)}
    with pytest.raises(ValueError, match=r"'b' matches 'a', which has no end of its own"):
        tuning.race(endless, tiny, budgets={"b": Budget(match="a")})
    with pytest.raises(ValueError, match=r"'a' \(Toy\) has no end of its own"):
        tuning.race({"a": Toy(steps=None)}, tiny)
    with pytest.raises(ValueError, match=r"matches another search of a race"):
        tuning.run(searches["a"], tiny, budget=Budget(match="b"))
    with pytest.raises(ValueError, match=r"Budget.match takes the budget of another search"):
        Budget(seconds=1.0, match="a")
    assert all(not s.inits for s in [*searches.values(), *endless.values()])


# --- the driver ------------------------------------------------------------------------------


def _bowl(z):
    return float(np.sum((np.asarray(z) - 5.0) ** 2))


@pytest.mark.parametrize(
    "search",
    [
        RandomSearch(candidates=50),
        RandomSearch(candidates=50, batch=4),
        CMAES(seed=1, batch=4),
        GridSearch(points_per_axis=5),
    ],
    ids=["random", "random-batch", "cma-batch", "grid"],
)
def test_a_budget_of_evaluations_stops_a_black_box_search_exactly(tiny, search):
    result = tuning.run(
        search, tiny, budget=Budget(evaluations=7), programs=AnalyticPrograms(_bowl)
    )
    assert result.evaluations == 7 and len(result.history) == 7
    assert result.rollouts == 7 * 16  # the default validation members
    assert result.best_val_loss == min(h["loss"] for h in result.history)


def test_random_search_with_the_same_seed_draws_the_same_candidates(tiny):
    def candidates(seed):
        search = RandomSearch(candidates=20, seed=seed)
        result = tuning.run(search, tiny, programs=AnalyticPrograms(_bowl))
        return np.array([h["z"] for h in result.history])

    same, again, other = candidates(5), candidates(5), candidates(6)
    np.testing.assert_array_equal(same, again)
    np.testing.assert_array_equal(same[0], other[0])  # the start, candidate 0, both times
    assert not np.allclose(same[1:], other[1:])
    lower, upper = tiny.space.coordinate_bounds()
    assert np.all(same >= lower) and np.all(same <= upper)


def test_a_callback_that_cannot_be_called_is_refused_before_any_work(tiny):
    toy = Toy()
    with pytest.raises(ValueError, match=r"callback must be callable .*got 3"):
        tuning.run(toy, tiny, callback=3)
    with pytest.raises(ValueError, match=r"compile must be one of"):
        tuning.run(toy, tiny, compile="later")
    with pytest.raises(ValueError, match=r"checkpoints must be a tuning.Checkpoints"):
        tuning.run(toy, tiny, checkpoints="somewhere")
    assert not toy.inits
    seen = []
    result = tuning.run(toy, tiny, callback=seen.append)
    assert result.search == "toy" and result.stopped == "steps"
    assert len(result.anytime) == 3 and seen == []  # a toy has no records to report


def test_a_search_of_the_abstract_methods_alone_runs(tiny):
    # every other method of the interface has a default: its result's fields too
    result = tuning.run(Bare(), tiny, validation_members=3)
    assert result.search == "search" and result.stopped == "steps"
    assert result.evaluations == 2 and result.rollouts == 2 * 3
    assert result.best_val_loss == 1.0 and len(result.anytime) == 2


# --- the papers' study configs ---------------------------------------------------------------


@contextlib.contextmanager
def no_jax_work():
    """Fails when anything is traced or compiled inside (JAX's own compilation events)."""
    events = []

    def listener(name, *args, **kwargs):
        if name.startswith("/jax/core/compile/"):
            events.append(name)

    jax.monitoring.register_event_duration_secs_listener(listener)
    try:
        yield
    finally:
        jax.monitoring.unregister_event_duration_listener(listener)
    assert not events, events


BAD_CONFIGS = [
    (seed1.Config, {"steps": 0}, "steps", r"steps must be an integer >= 1, got 0 \(optimiser"),
    (
        seed1.Config,
        {"learning_rate": math.nan},
        "learning_rate",
        r"must be finite and > 0, got nan",
    ),
    (seed1.Config, {"learning_rate": -1.0}, "learning_rate", r"finite and > 0, got -1.0 \(rel"),
    (seed1.Config, {"screen": -1}, "screen", r"screen must be an integer >= 0, got -1 candidates"),
    (seed1.Config, {"baselines": "random,bayes"}, "baselines", r"baselines: unknown \['bayes'\]"),
    (seed1.Config, {"baselines": "grid"}, "baselines", r"grid needs exactly 2 tuned gains.*got 3"),
    (
        seed1.Config,
        {"method": "lm", "estimator": "smoothed"},
        "method",
        r"method lm takes the residuals' forward-mode Jacobian.*--estimator smoothed",
    ),
    (seed1.Config, {"screen": 0, "starts": 2}, "starts", r"starts > 1 needs a screen"),
    (
        seed1.Config,
        {"risk": "cvar:0.9", "members": 4},
        "risk",
        r"risk cvar:0.9: the CVaR tail \(1 - 0.9\) x --members 4 holds less than one member",
    ),
    (
        seed1.Config,
        {"controller": "eps-schedule", "knots": "2.5"},
        "knots",
        r"knots '2.5': a single value is a count of knots, a whole number >= 2",
    ),
    (seed1.Config, {"controller": "pid"}, "controller", r"controller: unknown 'pid'; choose"),
    (seed2.Config, {"trigger": "etarc2"}, "trigger", r"trigger: unknown 'etarc2'; choose from"),
    (
        seed2.Config,
        {"bounds": "trigger.sigma=lots"},
        "bounds",
        r"bounds: 'trigger.sigma=lots' is not NAME=LOW:HIGH",
    ),
    (seed2.Config, {"steps": 0}, "steps", r"steps must be an integer >= 1, got 0"),
]


@pytest.mark.parametrize(
    "config, settings, field, message",
    BAD_CONFIGS,
    ids=[f"{c.owner}-{'-'.join(s)}" for c, s, _, _ in BAD_CONFIGS],
)
def test_a_study_config_refuses_a_bad_setting_by_its_field(config, settings, field, message):
    with no_jax_work(), pytest.raises(tuning.ConfigError) as error:
        config(**settings)
    assert isinstance(error.value, ValueError) and error.value.field == field
    shown = str(error.value)
    assert shown.startswith(f"{config.owner}.{field}"), shown
    assert re.search(message, shown), shown


@pytest.mark.parametrize(
    "system, config, settings, flags",
    [
        (
            "quarter-car",
            seed1.Config,
            {"controller": "eps-schedule", "knots": "2.5"},
            ["--controller", "eps-schedule", "--knots", "2.5"],
        ),
        (
            "cylinder",
            seed2.Config,
            {"bounds": "trigger.sigma=lots"},
            ["--bounds", "trigger.sigma=lots"],
        ),
    ],
    ids=["quarter-car-knots", "cylinder-bounds"],
)
def test_the_command_line_shows_the_config_s_message_under_the_flag(
    tmp_path, capsys, system, config, settings, flags
):
    with pytest.raises(tuning.ConfigError) as error:
        config(**settings)
    flag = "--" + error.value.field.replace("_", "-")
    out = tmp_path / "out"
    assert main(["tune", system, *flags, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.strip() == f"jarc: error: {error.value.shown(flag)}", err
    assert not out.exists()
