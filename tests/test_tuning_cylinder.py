"""Seed 2's tuning problem: the cylinder's gain space on the paper's gains, the training draws
that vary the plant, the load, the occupation and the reference, the objective's bad input,
and a short tuning run with a per-coordinate estimator."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import pathwise

import jarc
import tuning
from tuning.estimators import Pathwise, PerCoordinate, Smoothed
from tuning.papers import cylinder as seed2


HORIZON = 0.2  # s


@pytest.fixture(scope="module")
def problem():
    scenario, gains = seed2.make_scenario("etarc", horizon=HORIZON)
    return scenario, gains, seed2.training_uncertainty("etarc")


def test_the_space_resolves_on_the_paper_gains_inside_its_bounds(problem):
    _, gains, _ = problem
    space = seed2.make_space("etarc")
    assert space.names == ("k1", "K2", "K3", "trigger.sigma", "trigger.m")
    assert space.units == ("1/s", "1/s", "1/s", "-", "V")
    assert all(space.log)
    z = space.to_vector(gains)  # checks every name and bound
    np.testing.assert_allclose(np.exp(z), [60.0, 60.0, 60.0, 0.02, 0.02], rtol=1e-12)
    lower, upper = space.coordinate_bounds()
    assert np.all(lower < np.asarray(z)) and np.all(np.asarray(z) < upper)
    # the trigger decides which thresholds are tuned
    assert seed2.make_space("c1").names == ("k1", "K2", "K3", "trigger.m")
    assert seed2.make_space("arc").names == ("k1", "K2", "K3")
    narrow = seed2.make_space("etarc", bounds={"trigger.sigma": (0.01, 0.1)})
    assert narrow.lows[3] == 0.01 and narrow.highs[3] == 0.1


def test_the_scenario_starts_from_the_paper_experiment(problem):
    scenario, gains, _ = problem
    assert gains.trigger.sigma == pytest.approx(0.02) and gains.trigger.m == pytest.approx(0.02)
    np.testing.assert_allclose(np.asarray(gains.Gamma), np.asarray(jarc.control.TAMED_GAMMA))
    # the family's nominal member is the paper's Exp. 2 S-curve, and the trigger sees 80 %
    t = jnp.linspace(0.0, 5.0, 501)
    np.testing.assert_allclose(
        np.asarray(scenario.reference.derivatives(t)),
        np.asarray(jarc.SCurveReference.exp2().derivatives(t)),
        atol=1e-12,
    )
    assert float(scenario.controller.occupation(0.3)) == 80.0


def test_the_training_draws_validate_and_vary_the_reference(problem):
    scenario, gains, uncertainty = problem
    uncertainty.validate(scenario)
    assert {
        "reference.shape",
        "reference.amplitude",
        "reference.speed",
        "reference.dwell",
        "controller.occupation_schedule.level",
        "plant.mass",
        "exogenous.mean",
    } <= set(uncertainty.names)
    key = jax.random.key(5)
    draws = uncertainty.sample(key, 16, scenario)
    assert set(np.asarray(draws["reference.shape"]).tolist()) == {0.0, 1.0, 2.0}
    t = jnp.linspace(0.0, 4.0, 81)
    positions = []
    for i in range(2):
        member = {name: value[i] for name, value in draws.items()}
        applied = uncertainty.apply(scenario, member, jax.random.fold_in(key, i))
        positions.append(np.asarray(applied.reference(t)[0]))
        # each member starts at rest at its own reference's start, -L/2
        np.testing.assert_allclose(
            float(applied.initial_y0()[0]), -0.15 * float(member["reference.amplitude"])
        )
    assert np.max(np.abs(positions[0] - positions[1])) > 1e-3  # m: two different references
    # the whole batch is one vmap of montecarlo members: finite, and the occupation matters
    member = jarc.extend.montecarlo_member(scenario, uncertainty, key)
    _, values = jax.jit(lambda g: jarc.batch_map(member, g, jnp.arange(3)))(gains)
    assert bool(jnp.all(values["ok"]))
    for name in jarc.metrics.CYLINDER_METRICS:
        assert bool(jnp.all(jnp.isfinite(values[name]))), name
    # a rate-capped network's cap is drawn too
    capped, _ = seed2.make_scenario("etarc", network="ratecap:250", horizon=HORIZON)
    capped_draws = seed2.training_uncertainty("etarc", "ratecap:250")
    capped_draws.validate(capped)
    assert "controller.network.max_rate" in capped_draws.names


def test_bad_input_names_the_field_the_value_and_the_unit():
    with pytest.raises(ValueError, match=r"communication_weight .*>= 0 .*got -0\.5"):
        seed2.make_objective(communication_weight=-0.5)
    with pytest.raises(ValueError, match=r"rate_limit .*> 0 \(updates/s.*got 0"):
        seed2.make_objective(rate_limit=0.0)
    with pytest.raises(ValueError, match=r"rate_limit .*updates/s.*got -250"):
        seed2.make_objective(rate_limit=-250.0)
    with pytest.raises(ValueError, match=r"drop_limit must lie in \(0, 1\].*got 1\.5"):
        seed2.make_objective(drop_limit=1.5)
    with pytest.raises(ValueError, match=r"horizon .*\(s\), got 0"):
        seed2.make_objective(horizon=0.0)
    with pytest.raises(
        ValueError, match=r"trigger.sigma's bounds must lie in \(0, 1\) \(dimensionless\)"
    ):
        seed2.make_space("etarc", bounds={"trigger.sigma": (0.01, 1.2)})
    with pytest.raises(ValueError, match=r"trigger.sigma's bounds .*got \(0\.0, 0\.5\)"):
        seed2.make_space("etarc", bounds={"trigger.sigma": (0.0, 0.5)})
    with pytest.raises(
        ValueError, match=r"bounds name 'trigger.sigma', not a gain of the c1 design space"
    ):
        seed2.make_space("c1", bounds={"trigger.sigma": (0.01, 0.5)})
    for build in (
        seed2.make_space,
        seed2.training_uncertainty,
        seed2.make_scenario,
    ):
        with pytest.raises(ValueError, match=r"trigger must be one of .*got 'etarc2'"):
            build("etarc2")
    with pytest.raises(ValueError, match=r"network must be 'ideal', 'ratecap:RATE'"):
        seed2.training_uncertainty("etarc", "wifi")
    with pytest.raises(ValueError, match=r"network rate cap must be > 0, got 0.* updates/s"):
        seed2.make_scenario("etarc", network="ratecap:0")
    with pytest.raises(ValueError, match=r"occupation .*\[0, 100\] %, got 120"):
        seed2.make_scenario("etarc", occupation=120.0)
    with pytest.raises(ValueError, match=r"ReferenceFamily.shape must be 0 .*got 1\.5"):
        jarc.signals.ReferenceFamily(shape=1.5).validate()
    with pytest.raises(ValueError, match=r"ConstantOccupation.level must lie in \[0.0, 100.0\] %"):
        jarc.signals.ConstantOccupation(150.0)
    relax = jarc.control.SigmoidRelaxation(5e-3, straight_through=True)
    with pytest.raises(ValueError, match=r"relaxation: the time-triggered arc has no event"):
        seed2.make_scenario("arc", relaxation=relax)
    with pytest.raises(ValueError, match=r"relaxation must be a jarc.control.SigmoidRelaxation"):
        seed2.make_scenario("etarc", relaxation=5e-3)


def test_a_straight_through_scenario_runs_the_hard_trigger_and_prices_the_rate(problem):
    # the experiment of a differentiable trigger: the forward rollout is the hard one to the
    # bit, while the rate's pathwise gradient, exactly 0 through the hard decision, is not
    scenario, gains, uncertainty = problem
    relaxed, _ = seed2.make_scenario(
        "etarc",
        horizon=HORIZON,
        relaxation=jarc.control.SigmoidRelaxation(5e-3, straight_through=True),
    )
    space = seed2.make_space("etarc")
    hard = jarc.montecarlo(scenario, uncertainty, gains, n=2, key=3, progress=False)
    soft = jarc.montecarlo(relaxed, uncertainty, gains, n=2, key=3, progress=False)
    for metric in ("l2sq_mm2_s", "transmissions_per_s"):
        np.testing.assert_array_equal(hard.metrics[metric], soft.metrics[metric])
    rate_only = tuning.Objective(terms=(("transmissions_per_s", seed2.RATE_SCALE, 1.0),))
    _, hard_grad = pathwise(tuning.Problem(space, rate_only, scenario, uncertainty, gains), 3, 2)
    _, soft_grad = pathwise(tuning.Problem(space, rate_only, relaxed, uncertainty, gains), 3, 2)
    sigma = space.names.index("trigger.sigma")
    assert float(hard_grad[sigma]) == 0.0
    assert float(soft_grad[sigma]) < 0.0  # a larger relative threshold sends less


def test_the_objective_prices_tracking_and_communication():
    objective = seed2.make_objective(horizon=2.0, communication_weight=0.5, rate_limit=200.0)
    values = {
        "l2sq_mm2_s": jnp.array([2 * seed2.L2_SCALE_PER_S, 0.0]),
        "transmissions_per_s": jnp.array([seed2.RATE_SCALE, 300.0]),
        "drop_fraction": jnp.array([0.0, 0.5]),
        "ok": jnp.array([True, True]),
    }
    members = objective.member_losses(values)
    np.testing.assert_allclose(np.asarray(members), [1.5, 0.5 * 300.0 / seed2.RATE_SCALE])
    report = objective.report(values)
    mean_rate = (seed2.RATE_SCALE + 300.0) / 2
    penalty = 10.0 * ((mean_rate - 200.0) / 200.0) ** 2
    assert report["transmissions_per_s_penalty"] == pytest.approx(penalty)
    assert report["drop_fraction"] == pytest.approx(0.25)  # reported, weight 0
    assert report["loss"] == pytest.approx(float(np.mean(members)) + penalty)


def test_a_short_tune_is_finite_and_records_the_estimator_choice(problem):
    scenario, gains, uncertainty = problem
    space = seed2.make_space("etarc")
    objective = seed2.make_objective(horizon=HORIZON, communication_weight=0.1)
    # a per-coordinate step: K2 by the pathwise gradient, the others smoothed
    choice = ("smoothed", "pathwise", "smoothed", "smoothed", "smoothed")
    estimators = {"pathwise": Pathwise(), "smoothed": Smoothed(pairs=2)}
    result = tuning.tune(
        tuning.Problem(space, objective, scenario, uncertainty, gains),
        steps=2,
        members=2,
        validation_members=2,
        key=1,
        estimator=PerCoordinate(tuple(estimators[c] for c in choice)),
    )
    assert result.labels == choice
    assert len(result.history) == 2 and result.skipped == 0
    for record in result.history:
        assert math.isfinite(record["loss"]) and math.isfinite(record["grad_norm"])
        assert math.isfinite(record["val_loss"])
    assert np.all(np.isfinite(result.z))
    lower, upper = space.coordinate_bounds()
    assert np.all(lower <= result.z) and np.all(result.z <= upper)
    space.check(result.gains)
