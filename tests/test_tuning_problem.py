"""Seed 1's tuning problem as `jarc tune` runs it: the certification (the paper's instability
test on its own sine road) inside the loss, the estimators of the loop, the validation loss
the baselines share, the wall-time budget of the searches and the paired bootstrap."""

import json
import os
import pathlib
import subprocess
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import AnalyticPrograms, pathwise

import jarc
import tuning
from jarc.studies import quarter_car
from tuning._core import CERTIFICATION_STREAM, set_gain
from tuning.estimators import Auto, Pathwise, PerCoordinate, Smoothed, choose
from tuning.experiments import paired_difference
from tuning.papers import quarter_car as seed1
from tuning.search import CMAES, Budget, Context, RandomSearch


ROOT = pathlib.Path(__file__).resolve().parents[1]
HORIZON = 0.25  # s


@pytest.fixture(scope="module")
def setup():
    scenario, gains = quarter_car.make_scenario("one_state", horizon=HORIZON)
    return scenario, gains, quarter_car.default_uncertainty()


def _with(gains, **values):
    for name, value in values.items():
        gains = set_gain(gains, name, jnp.asarray(value, dtype=float))
    return gains


def test_the_certification_runs_its_own_members_inside_the_loss(setup):
    scenario, gains, uncertainty = setup
    space = tuning.GainSpace.from_bounds({"p1": (20.0, 2000.0)})
    tight = tuning.Certification(
        scenario=scenario,
        uncertainty=seed1.test_uncertainty(),
        members=3,
        constraints=(tuning.Constraint("indicator_mean", 0.2, weight=5.0),),
    )
    plain = tuning.Objective(terms=seed1.FORCE_TRACKING)
    certified = tuning.Objective(terms=seed1.FORCE_TRACKING, certification=tight)
    key = jax.random.key(4)
    z = space.to_vector(gains)
    base = tuning.make_loss(tuning.Problem(space, plain, scenario, uncertainty, gains))
    loss = tuning.make_loss(tuning.Problem(space, certified, scenario, uncertainty, gains))
    (value, values), grad = jax.jit(
        jax.value_and_grad(lambda z: loss(z, key, jnp.arange(2)), has_aux=True)
    )(z)
    (plain_value, _), plain_grad = jax.jit(
        jax.value_and_grad(lambda z: base(z, key, jnp.arange(2)), has_aux=True)
    )(z)
    test = values["certification"]
    assert test["indicator_mean"].shape == (3,)
    # the test's members are montecarlo members of their own stream of the loss's key
    member = jarc.extend.montecarlo_member(
        scenario, tight.uncertainty, jax.random.fold_in(key, CERTIFICATION_STREAM)
    )
    _, direct = jax.vmap(member, in_axes=(None, 0))(gains, jnp.arange(3))
    np.testing.assert_allclose(test["indicator_mean"], direct["indicator_mean"], rtol=1e-10)
    # and priced by the hinge-squared penalty on their mean, on top of the plain loss
    mean = float(np.mean(direct["indicator_mean"]))
    assert mean > 0.2  # sensor noise alone gives ~0.8 N: the limit of 0.2 N is violated
    assert float(value) == pytest.approx(float(plain_value) + 5.0 * ((mean - 0.2) / 0.2) ** 2)
    assert float(grad[0]) != pytest.approx(float(plain_grad[0]), rel=1e-3)  # it has a slope
    with pytest.raises(ValueError, match="has a certification: pass its values"):
        certified({k: v for k, v in values.items() if k != "certification"})
    with pytest.raises(ValueError, match="Certification.members must be an integer >= 1"):
        tuning.Certification(scenario, tight.uncertainty, members=0, constraints=tight.constraints)
    with pytest.raises(ValueError, match="at least one Constraint"):
        tuning.Certification(scenario, tight.uncertainty, members=2)


def test_the_paper_test_passes_the_paper_gains_and_fails_an_unstable_design():
    """The paper's criterion on its own road: Ind < 2.5 N with the paper's gains (Fig. 16);
    p1 = 1500 1/s at eps = 3e4 (p1 Ts = 0.75 against the valve lag) fails it: over these four
    members one oscillates (Ind 183 N) and the others sit at 2.1-3.3 N, the paper's gains at
    1.1-1.4 N (measured at 1 s); which members oscillate depends on the drawn valve lag."""
    objective = seed1.make_objective(horizon=1.0, test_members=4)
    test = objective.certification
    _, design = quarter_car.make_scenario("one_state", horizon=1.0)
    key = jax.random.key(0)
    stable = test.values(design, key)
    unstable = test.values(_with(design, p1=1500.0, eps11=3e4, eps12=3e4), key)
    print(stable["indicator_mean"], unstable["indicator_mean"])
    assert float(test.penalty(stable)) == 0.0
    assert float(jnp.mean(stable["indicator_mean"])) < seed1.INDICATOR_LIMIT
    assert float(jnp.mean(unstable["indicator_mean"])) > 4 * seed1.INDICATOR_LIMIT
    assert float(jnp.max(unstable["indicator_mean"])) > 50.0  # an oscillating member
    assert float(test.penalty(unstable)) > 10.0


def test_validation_loss_is_the_one_tune_selects_by(setup):
    scenario, gains, uncertainty = setup
    space = tuning.GainSpace.from_bounds({"p1": (20.0, 2000.0), "eps11": (1e3, 1e6)})
    objective = seed1.make_objective(horizon=HORIZON, test_members=2)
    result = tuning.tune(
        tuning.Problem(space, objective, scenario, uncertainty, gains),
        steps=1,
        members=2,
        validation_members=3,
        key=5,
    )
    val_loss = Context(
        tuning.Problem(space, objective, scenario, uncertainty, gains),
        key=5,
        validation_members=3,
    ).programs.one()
    assert val_loss(space.to_vector(gains)) == result.start_val_loss
    assert val_loss(result.z) == result.history[0]["val_loss"]


@pytest.mark.slow  # five short tuning runs: ~40-70 s on 2 cores
def test_smoothed_and_per_coordinate_estimators_in_the_loop(setup):
    scenario, gains, uncertainty = setup
    space = tuning.GainSpace.from_bounds({"p1": (20.0, 2000.0), "eps11": (1e3, 1e6)})
    objective = tuning.Objective(terms=seed1.FORCE_TRACKING)
    problem = tuning.Problem(space, objective, scenario, uncertainty, gains)
    common = dict(steps=3, members=2, validation_members=2, learning_rate=0.2, key=2)
    smoothed = tuning.tune(problem, estimator=Smoothed(pairs=2), **common)
    assert smoothed.labels == ("smoothed", "smoothed") and smoothed.traces == 1
    assert smoothed.estimator == Smoothed(pairs=2)
    assert smoothed.best_val_loss < smoothed.start_val_loss
    mixed = tuning.tune(problem, estimator=PerCoordinate((Pathwise(), Smoothed(pairs=2))), **common)
    assert mixed.labels == ("pathwise", "smoothed")
    # step t's members are those of fold_in(train_key, t), train_key = split(key)[0]: the
    # loop's first pathwise step is the pathwise estimate on them
    first = tuning.tune(problem, **{**common, "steps": 1})
    step_key = jax.random.fold_in(jax.random.split(jax.random.key(2))[0], 1)
    value, grad = pathwise(problem, step_key, 2)
    assert first.history[0]["loss"] == pytest.approx(float(value), rel=1e-12)
    assert first.history[0]["grad_norm"] == pytest.approx(float(jnp.linalg.norm(grad)), rel=1e-9)
    assert mixed.history[0]["loss"] == first.history[0]["loss"]  # the exact loss either way
    auto = tuning.tune(problem, estimator=Auto(pairs=2), **common)
    assert auto.estimator_report is not None and len(auto.labels) == 2
    assert auto.labels == choose(auto.estimator_report)


def test_estimator_options_are_checked_when_made(setup):
    scenario, gains, uncertainty = setup
    space = tuning.GainSpace.from_bounds({"p1": (20.0, 2000.0), "eps11": (1e3, 1e6)})
    objective = tuning.Objective(terms=seed1.FORCE_TRACKING)
    problem = tuning.Problem(space, objective, scenario, uncertainty, gains)
    with pytest.raises(
        ValueError, match=r"Adam.estimator must be a tuning.estimators .*'smoothed'"
    ):
        tuning.tune(problem, estimator="smoothed")
    with pytest.raises(
        ValueError, match=r"PerCoordinate names 1 estimators for a space of 2 gains"
    ):
        tuning.tune(problem, estimator=PerCoordinate((Pathwise(),)))
    with pytest.raises(ValueError, match=r"PerCoordinate.estimators must be .*Pathwise, Smoothed"):
        PerCoordinate(("adjoint", "smoothed"))
    with pytest.raises(ValueError, match=r"Smoothed.pairs must be an integer >= 1.*got 0"):
        Smoothed(pairs=0)
    with pytest.raises(ValueError, match=r"sigma must be finite and > 0.*-0.1"):
        Auto(sigma=-0.1)
    with pytest.raises(ValueError, match=r"Auto.points must be an integer >= 2.*got 1"):
        Auto(points=1)
    with pytest.raises(ValueError, match=r"Checkpoints.every must be an integer >= 1.*got 0"):
        tuning.Checkpoints("somewhere", every=0)
    with pytest.raises(ValueError, match=r"checkpoints must be a tuning.Checkpoints"):
        tuning.tune(problem, checkpoints="somewhere")


@pytest.mark.slow  # ~45 s on 2 cores
def test_tune_compiles_its_step_once_on_two_devices(tmp_path):
    """Over two CPU devices the step's outputs carry the batch split's layout; the loop keeps
    its state on the host, so step 2 reuses step 1's program."""
    script = tmp_path / "two_devices.py"
    script.write_text(
        "import jax\n"
        "jax.config.update('jax_enable_x64', True)\n"
        "import jarc\n"
        "jarc.use_cpu_devices(2)\n"
        "import tuning\n"
        "from jarc.studies import quarter_car\n"
        "scenario, gains = quarter_car.make_scenario('one_state', horizon=0.05)\n"
        "objective = tuning.papers.quarter_car.make_objective(horizon=0.05, test_members=2)\n"
        "problem = tuning.Problem(tuning.papers.quarter_car.make_space(), objective, scenario,\n"
        "                         quarter_car.default_uncertainty(), gains)\n"
        "result = tuning.tune(problem, steps=3, members=4, validation_members=4)\n"
        "print(len(jax.devices()), result.traces)\n"
    )
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    done = subprocess.run(
        [sys.executable, str(script)], capture_output=True, text=True, env=env, timeout=600
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.split()[-2:] == ["2", "1"], done.stdout


def test_searches_stop_when_their_wall_time_is_spent(setup):
    scenario, gains, uncertainty = setup
    space = tuning.GainSpace.from_bounds({"p1": (20.0, 2000.0), "eps11": (1e3, 1e6)})
    objective = tuning.Objective(terms=seed1.FORCE_TRACKING)
    problem = tuning.Problem(space, objective, scenario, uncertainty, gains)

    def slow(z):
        time.sleep(0.05)
        return float(np.sum((np.asarray(z) - 5.0) ** 2))

    def search(method, budget, **options):
        return tuning.run(
            method, problem, budget=budget, programs=AnalyticPrograms(slow), **options
        )

    found = search(RandomSearch(candidates=1000, include_start=False), Budget(seconds=0.3))
    assert 3 <= found.evaluations <= 10 and found.wall_time < 1.0
    assert found.stopped == "budget"
    cma = search(CMAES(seed=1), Budget(evaluations=1000, seconds=0.3), starts=np.array([5.0, 9.6]))
    assert 3 <= cma.evaluations <= 10
    assert search(RandomSearch(candidates=2), Budget(seconds=100)).evaluations == 2
    with pytest.raises(ValueError, match=r"Budget.seconds must be finite and > 0"):
        Budget(seconds=0)


def test_paired_difference():
    rng = np.random.default_rng(0)
    b = rng.lognormal(4.0, 0.5, 200)  # a metric with member-to-member spread
    a = b - 10.0 + rng.normal(0.0, 1.0, 200)  # 10 better on every member, little noise
    ok = np.ones(200, dtype=bool)
    p = paired_difference(a, b, ok, ok)
    assert p["pairs"] == 200
    assert p["mean_difference"] == pytest.approx(np.mean(a - b))
    # pairing cancels the spread: the interval is about +-2 * 1 / sqrt(200), not the metric's
    assert p["mean_ci_low"] < p["mean_difference"] < p["mean_ci_high"]
    assert p["mean_ci_high"] - p["mean_ci_low"] < 0.4
    assert p["cvar_difference"] == pytest.approx(jarc.stats.cvar(a, 0.9) - jarc.stats.cvar(b, 0.9))
    assert p["cvar_ci_high"] < 0.0
    assert p == paired_difference(a, b, ok, ok)  # same seed, same interval
    # a failed member of either design is left out of the pairs
    failed = ok.copy()
    failed[:5] = False
    assert paired_difference(a, b, failed, ok)["pairs"] == 195
    none = paired_difference(a[:5], b[:5], failed[:5], ok[:5])
    assert none["pairs"] == 0 and none["mean_difference"] is None
    with pytest.raises(ValueError, match="resamples must be an integer >= 100"):
        paired_difference(a, b, ok, ok, resamples=10)
    json.dumps(p)  # JSON-ready
