"""Seed 1's tuning problem on the two-state ARC and the epsilon adaptation: their default gain
spaces resolve on the controllers' gains with the paper's values inside, a short `tuning.tune`
run on each is finite and keeps the best validation point, and the pathwise gradient agrees
with the exact loss's slopes where the loss has one (elsewhere `choose` picks the smoothed
estimate). Horizons of 0.25 s keep the file fast."""

import jax
import numpy as np
import pytest

import tuning
from jarc.studies import quarter_car
from tuning._core import get_gain
from tuning.estimators import check_estimators, choose
from tuning.papers import quarter_car as seed1


HORIZON = 0.25  # s: settled metrics over the last half
CONTROLLERS = ("two-state", "eps-adaptive")

# The names each default space must hold: the dotted paths into TwoStateARCGains and
# EpsilonAdaptationGains (the adaptation's inner eps11/eps12 are driven by it, so left out).
NAMES = {
    "two-state": (
        "one_state.p1",
        "one_state.eps11",
        "one_state.eps12",
        "p2",
        "delta",
        "eps2",
    ),
    "eps-adaptive": ("inner.p1", "eta1", "eta2", "force_offset", "eps0"),
}


def _problem(controller, **objective_options):
    scenario, gains = quarter_car.make_scenario(controller, horizon=HORIZON)
    space = seed1.make_space(controller)
    objective = seed1.make_objective(controller, horizon=HORIZON, **objective_options)
    return scenario, gains, space, objective


# -- the spaces --------------------------------------------------------------------------


@pytest.mark.parametrize("controller", CONTROLLERS)
def test_space_resolves_and_holds_the_paper_gains(controller):
    scenario, gains = quarter_car.make_scenario(controller, horizon=HORIZON)
    space = seed1.make_space(controller)
    kind = quarter_car.MONTECARLO_CONTROLLERS[controller]
    assert seed1.make_space(kind) == space  # the study's kind names it too
    assert space.names == NAMES[controller]
    assert all(space.log) and all(space.units), space.units
    space.check(gains)  # every name reaches one number, and the paper's value is inside
    z = space.to_vector(gains)
    for name, value in zip(space.names, space.vector_to_values(z)):
        assert float(value) == pytest.approx(float(get_gain(gains, name)), rel=1e-12)
    # the paper's values lie within the box (eps0's 15000 is its lower bound: the clip's)
    lower, upper = space.coordinate_bounds()
    assert np.all(lower <= np.asarray(z)) and np.all(np.asarray(z) <= upper)
    strictly = [n for n, lo, zj, hi in zip(space.names, lower, z, upper) if lo < zj < hi]
    assert strictly == [n for n in space.names if n != "eps0"], strictly
    # every corner of the box is a valid design of the controller (validate checks e.g. that
    # eps0 lies in the adaptation's clip, after the round trip through log coordinates)
    for corner in (lower, upper):
        design = space.from_vector(jax.numpy.asarray(corner), gains)
        scenario.validate(design)
        space.check(design)


def test_cancellation_has_the_one_state_space_and_unknown_controllers_raise():
    scenario, gains = quarter_car.make_scenario("cancellation", horizon=HORIZON)
    space = seed1.make_space("cancellation")
    assert space == seed1.one_state_space()
    space.check(gains)
    with pytest.raises(ValueError, match="no default gain space.*'two-state'"):
        seed1.make_space("three-state")


# -- the loop ----------------------------------------------------------------------------


@pytest.mark.parametrize("controller", CONTROLLERS)
def test_short_tune_is_finite_and_keeps_the_best_validation_point(controller):
    scenario, gains, space, objective = _problem(controller, test_members=2)
    result = tuning.tune(
        tuning.Problem(space, objective, scenario, quarter_car.default_uncertainty(), gains),
        steps=3,
        members=2,
        validation_members=2,
        learning_rate=0.2,
        key=3,
    )
    print(controller, result.history, result.start_val_loss, result.best_val_loss)
    assert len(result.history) == 3 and result.skipped == 0 and result.traces == 1
    for record in result.history:
        assert np.isfinite(record["loss"]) and np.isfinite(record["grad_norm"])
        assert np.isfinite(record["val_loss"])
    # the best point's validation loss is the lowest seen, never above the start's
    assert np.isfinite(result.start_val_loss)
    seen = [result.start_val_loss] + [r["val_loss"] for r in result.history]
    assert result.best_val_loss == min(seen) <= result.start_val_loss
    assert seen[result.best_step] == result.best_val_loss
    # and the returned gains are that point, a valid design inside the space
    np.testing.assert_allclose(space.to_vector(result.gains), result.z, rtol=1e-12)
    space.check(result.gains)
    scenario.validate(result.gains)


# -- the pathwise gradient against the exact loss ----------------------------------------

# Measured with exactly these settings (0.25 s, 4 members of key 0, 4 sine-road test members,
# windows 0.05 and 0.2 of log gain): where the least-squares slopes of the two windows agree
# within 10 % the loss is linear at the scale of a 5-20 % change and has a slope; there the
# pathwise gradient is within 5 % of both (two-state delta 0.036 / 0.001, eps2 0.046 / 0.044;
# eps-adaptive inner.p1 0.012 / 0.014). A tolerance of 0.1 holds them to twice that. Elsewhere
# the two slopes differ by 29 % to a factor 2 or in sign, or are both exactly zero (eta2: in
# most of the 0.25 s runs eps is still rising at the end, so its rate of decrease hardly acts),
# no single number passes both windows, and `choose` must pick the smoothed estimate. The
# pathwise gradient of eps0 is ~1e-9: it starts at the adaptation's lower clip, which the
# first sample's decrease holds it to. (At 1 s and other keys, see
# benchmarks/gradient_check_controllers.py: with the sine-road test's indicator penalty active,
# the two-state's pathwise gradient grows as e^(120 t) and is useless on every coordinate.)
TOLERANCE = 0.1
PATHWISE = {"two-state": ("delta", "eps2"), "eps-adaptive": ("inner.p1",)}


@pytest.mark.slow  # 25-45 s per controller on 2 cores; benchmarks/gradient_check_controllers.py
@pytest.mark.parametrize("controller", CONTROLLERS)
def test_pathwise_gradient_follows_the_slopes_where_the_loss_has_one(controller):
    scenario, gains, space, objective = _problem(controller)
    loss = tuning.make_loss(
        tuning.Problem(space, objective, scenario, quarter_car.default_uncertainty(), gains)
    )
    report = check_estimators(
        loss, space.to_vector(gains), 0, 4, names=space.names, tolerance=TOLERANCE
    )
    choice = dict(zip(space.names, choose(report)))
    errors = dict(zip(space.names, report["relative_error"]["pathwise"]))
    for key in ("loss", "pathwise", "smoothed", "slopes", "reasons"):
        print(key, report[key])
    print(choice)
    assert np.isfinite(report["loss"]) and np.all(np.isfinite(report["pathwise"]))
    for name in space.names:
        if name in PATHWISE[controller]:
            assert max(errors[name]) < TOLERANCE, (name, errors[name])
            assert choice[name] == "pathwise", (name, report["reasons"])
        else:
            assert choice[name] == "smoothed", (name, errors[name])
