"""The derivative-free baselines on a cheap analytic loss: each finds a known minimum inside the
box, stays in the bounds, counts evaluations and rollouts, repeats itself for the same seed,
and names the field of a bad input."""

import math

import numpy as np
import pytest

import tuning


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


def test_random_search_finds_the_minimum_and_counts():
    result = tuning.random_search(quadratic, SPACE, candidates=400, key=3, z0=START, members=4)
    assert result.evaluations == 400 and result.rollouts == 1600
    assert len(result.history) == 400
    np.testing.assert_allclose(result.history[0]["z"], START)  # the start is candidate 0
    assert result.history[0]["loss"] == pytest.approx(quadratic(START))
    assert result.best_loss == min(h["loss"] for h in result.history)
    assert result.best_loss == pytest.approx(quadratic(result.best_z))
    assert result.best_loss < 0.5 + 0.05
    np.testing.assert_allclose(result.best_z, MINIMUM, atol=0.3)
    assert result.seconds > 0
    again = tuning.random_search(quadratic, SPACE, candidates=400, key=3, z0=START, members=4)
    np.testing.assert_array_equal(again.best_z, result.best_z)
    other = tuning.random_search(quadratic, SPACE, candidates=400, key=4, z0=START)
    assert not np.array_equal(other.best_z, result.best_z)
    # without a start every candidate is drawn
    alone = tuning.random_search(quadratic, SPACE, candidates=1, key=3)
    assert alone.evaluations == 1 and not np.allclose(alone.best_z, START)


def test_cma_search_finds_the_minimum_within_the_budget():
    result = tuning.cma_search(quadratic, SPACE, START, budget_evaluations=150, seed=1, members=8)
    print(result.best_z, result.best_loss, result.evaluations)
    assert result.evaluations <= 150 and result.rollouts == 8 * result.evaluations
    assert result.best_loss == pytest.approx(0.5, abs=1e-4)
    np.testing.assert_allclose(result.best_z, MINIMUM, atol=0.03)
    again = tuning.cma_search(quadratic, SPACE, START, budget_evaluations=150, seed=1)
    np.testing.assert_array_equal(again.best_z, result.best_z)
    assert [h["loss"] for h in again.history] == [h["loss"] for h in result.history]
    # a budget that ends inside a generation is used exactly
    short = tuning.cma_search(quadratic, SPACE, START, budget_evaluations=7, seed=2)
    assert short.evaluations == 7


def test_cma_search_against_a_bound():
    # the minimum outside the box in p1: the search ends on the upper bound, never beyond
    def beyond(z):
        z = np.asarray(z)
        assert np.all(z >= LOWER) and np.all(z <= UPPER), z
        return float((z[0] - np.log(2000.0)) ** 2 + (z[1] - MINIMUM[1]) ** 2)

    result = tuning.cma_search(beyond, SPACE, START, budget_evaluations=200, seed=5)
    assert result.best_z[0] == pytest.approx(UPPER[0], abs=1e-3)


def test_grid_search_covers_the_box():
    result = tuning.grid_search(quadratic, SPACE, points_per_axis=9, members=2)
    assert result.evaluations == 81 and result.rollouts == 162
    zs = np.array([h["z"] for h in result.history])
    np.testing.assert_allclose(zs.min(axis=0), LOWER)
    np.testing.assert_allclose(zs.max(axis=0), UPPER)
    np.testing.assert_allclose(zs[:9, 0], LOWER[0])  # the first gain varies slowest
    step = (UPPER - LOWER) / 8
    assert np.all(np.abs(result.best_z - MINIMUM) <= step / 2 + 1e-12)


def test_non_finite_losses_are_never_the_best():
    def diverging(z):
        return math.nan if z[0] > MINIMUM[0] else quadratic(z)

    result = tuning.grid_search(diverging, SPACE, points_per_axis=5)
    assert math.isfinite(result.best_loss) and result.best_z[0] <= MINIMUM[0]
    result = tuning.cma_search(diverging, SPACE, START, budget_evaluations=60, seed=1)
    assert math.isfinite(result.best_loss) and result.best_z[0] <= MINIMUM[0]


def test_bad_input_names_the_field():
    with pytest.raises(ValueError, match=r"candidates must be an integer >= 1.*got 0"):
        tuning.random_search(quadratic, SPACE, candidates=0, key=0)
    with pytest.raises(ValueError, match=r"budget_evaluations must be an integer >= 1.*got 0"):
        tuning.cma_search(quadratic, SPACE, START, budget_evaluations=0, seed=1)
    with pytest.raises(ValueError, match=r"seed must be an integer >= 1.*got 0"):
        tuning.cma_search(quadratic, SPACE, START, budget_evaluations=10, seed=0)
    with pytest.raises(ValueError, match=r"sigma0 must be > 0.*got -0.1"):
        tuning.cma_search(quadratic, SPACE, START, budget_evaluations=10, sigma0=-0.1, seed=1)
    with pytest.raises(ValueError, match=r"z0 lies outside.*p1 = 9"):
        tuning.cma_search(quadratic, SPACE, np.array([9.0, 10.0]), budget_evaluations=10, seed=1)
    three = tuning.GainSpace.default_one_state()
    with pytest.raises(ValueError, match=r"exactly 2 gains, got 3"):
        tuning.grid_search(quadratic, three, points_per_axis=3)
    with pytest.raises(ValueError, match=r"points_per_axis must be an integer >= 2.*got 1"):
        tuning.grid_search(quadratic, SPACE, points_per_axis=1)
