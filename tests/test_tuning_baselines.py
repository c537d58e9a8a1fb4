"""The derivative-free baselines on a cheap analytic loss (`tuning.search.run` with the loss in
place of the validation rollouts, `helpers.AnalyticPrograms`): each finds a known minimum inside
the box, stays in the bounds, counts evaluations and rollouts, repeats itself for the same
seed, and names the field of a bad input."""

import math

import numpy as np
import pytest
from helpers import AnalyticPrograms

import tuning
from jarc.studies import quarter_car
from tuning.papers.quarter_car import FORCE_TRACKING, one_state_space
from tuning.search import CMAES, Budget, GridSearch, RandomSearch


SPACE = tuning.GainSpace.from_bounds({"p1": (20.0, 600.0), "eps11": (1e3, 1e6)})
LOWER = np.log([20.0, 1e3])
UPPER = np.log([600.0, 1e6])
MINIMUM = np.log([200.0, 5e4])  # inside the box
START = np.log([140.0, 15000.0])  # the paper's gains


def quadratic(z):
    """A bowl in log coordinates with its minimum 0.5 at MINIMUM; asserts every point it is
    given lies in the bounds."""
    z = np.asarray(z)
    assert z.shape == (2,)
    assert np.all(z >= LOWER - 1e-12) and np.all(z <= UPPER + 1e-12), z
    return 0.5 + float(np.sum(np.array([1.0, 0.3]) * (z - MINIMUM) ** 2))


def _problem(space=SPACE):
    """Seed 1's one-state quarter car with `space` (its start: the paper's gains); its rollouts
    never run here, the analytic loss scores every candidate."""
    scenario, gains = quarter_car.make_scenario("one_state", horizon=0.05)
    objective = tuning.Objective(terms=FORCE_TRACKING)
    return tuning.Problem(space, objective, scenario, quarter_car.default_uncertainty(), gains)


PROBLEM = _problem()


def search(method, loss=quadratic, *, members=1, problem=PROBLEM, **options):
    """`tuning.search.run` of `method` with `loss` as its validation loss on `members`
    validation members."""
    return tuning.run(
        method, problem, validation_members=members, programs=AnalyticPrograms(loss), **options
    )


def test_random_search_finds_the_minimum_and_counts():
    result = search(RandomSearch(candidates=400, seed=3), members=4)
    assert result.evaluations == 400 and result.rollouts == 1600
    assert len(result.history) == 400
    np.testing.assert_allclose(result.history[0]["z"], START)  # the start is candidate 0
    assert result.history[0]["loss"] == pytest.approx(quadratic(START))
    assert result.best_val_loss == min(h["loss"] for h in result.history)
    assert result.best_val_loss == pytest.approx(quadratic(result.z))
    assert result.best_val_loss < 0.5 + 0.05
    np.testing.assert_allclose(result.z, MINIMUM, atol=0.3)
    assert result.wall_time > 0
    again = search(RandomSearch(candidates=400, seed=3), members=4)
    np.testing.assert_array_equal(again.z, result.z)
    other = search(RandomSearch(candidates=400, seed=4))
    assert not np.array_equal(other.z, result.z)
    # without the start every candidate is drawn
    alone = search(RandomSearch(candidates=1, seed=3, include_start=False))
    assert alone.evaluations == 1 and not np.allclose(alone.z, START)


def test_cma_search_finds_the_minimum_within_the_budget():
    result = search(CMAES(seed=1), members=8, budget=Budget(evaluations=150))
    print(result.z, result.best_val_loss, result.evaluations)
    assert result.evaluations <= 150 and result.rollouts == 8 * result.evaluations
    assert result.best_val_loss == pytest.approx(0.5, abs=1e-4)
    np.testing.assert_allclose(result.z, MINIMUM, atol=0.03)
    again = search(CMAES(seed=1), budget=Budget(evaluations=150))
    np.testing.assert_array_equal(again.z, result.z)
    assert [h["loss"] for h in again.history] == [h["loss"] for h in result.history]
    # a budget that ends inside a generation is used exactly
    short = search(CMAES(seed=2), budget=Budget(evaluations=7))
    assert short.evaluations == 7


def test_cma_search_against_a_bound():
    # the minimum outside the box in p1: the search ends on the upper bound, never beyond
    def beyond(z):
        z = np.asarray(z)
        assert np.all(z >= LOWER) and np.all(z <= UPPER), z
        return float((z[0] - np.log(2000.0)) ** 2 + (z[1] - MINIMUM[1]) ** 2)

    result = search(CMAES(seed=5), beyond, budget=Budget(evaluations=200))
    assert result.z[0] == pytest.approx(UPPER[0], abs=1e-3)


def test_grid_search_covers_the_box():
    result = search(GridSearch(points_per_axis=9), members=2)
    assert result.evaluations == 81 and result.rollouts == 162
    zs = np.array([h["z"] for h in result.history])
    np.testing.assert_allclose(zs.min(axis=0), LOWER)
    np.testing.assert_allclose(zs.max(axis=0), UPPER)
    np.testing.assert_allclose(zs[:9, 0], LOWER[0])  # the first gain varies slowest
    step = (UPPER - LOWER) / 8
    assert np.all(np.abs(result.z - MINIMUM) <= step / 2 + 1e-12)


def test_non_finite_losses_are_never_the_best():
    def diverging(z):
        return math.nan if z[0] > MINIMUM[0] else quadratic(z)

    result = search(GridSearch(points_per_axis=5), diverging)
    assert math.isfinite(result.best_val_loss) and result.z[0] <= MINIMUM[0]
    result = search(CMAES(seed=1), diverging, budget=Budget(evaluations=60))
    assert math.isfinite(result.best_val_loss) and result.z[0] <= MINIMUM[0]


def test_bad_input_names_the_field():
    with pytest.raises(ValueError, match=r"RandomSearch.candidates must be an integer >= 1.*got 0"):
        RandomSearch(candidates=0)
    with pytest.raises(ValueError, match=r"Budget.evaluations must be an integer >= 1.*got 0"):
        Budget(evaluations=0)
    with pytest.raises(ValueError, match=r"CMAES.seed must be an integer >= 1.*got 0"):
        CMAES(seed=0)
    with pytest.raises(ValueError, match=r"CMAES.sigma0 must be finite and > 0.*got -0.1"):
        CMAES(sigma0=-0.1)
    with pytest.raises(ValueError, match=r"the start lies outside.*p1 = 9"):
        search(CMAES(seed=1), budget=Budget(evaluations=10), starts=np.array([9.0, 10.0]))
    three = _problem(one_state_space())
    with pytest.raises(ValueError, match=r"exactly 2 gains, got 3"):
        search(GridSearch(points_per_axis=3), problem=three)
    with pytest.raises(ValueError, match=r"GridSearch.points_per_axis must be an integer >= 2.*1"):
        GridSearch(points_per_axis=1)
