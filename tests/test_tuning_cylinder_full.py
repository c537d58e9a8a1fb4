"""The cylinder's whole ARC design as a tuning space: k1, K2, K3, w2, the 7 adaptation rates
and the trigger's thresholds in log coordinates, its bad input before any work, and a short
tune whose estimator check judges the adaptation rates like the rest."""

import math

import jax
import numpy as np
import pytest

import jarc
import tuning
from tuning.papers import cylinder as seed2


def test_the_full_space_holds_the_whole_design_around_the_paper_gains():
    space = seed2.make_space("etarc", space="full")
    gammas = tuple(f"Gamma[{i}]" for i in range(7))
    assert space.names == ("k1", "K2", "K3", "w2", *gammas, "trigger.sigma", "trigger.m")
    assert space.size == 13 and all(space.log)
    assert space.units[3] == "N^2 s^2/m^2" and set(space.units[4:11]) == {"theta_i/(s tau_i)"}
    # the time trigger: no thresholds
    assert seed2.make_space("arc", space="full").names == ("k1", "K2", "K3", "w2", *gammas)
    # every rate's box is 1e-4 to 10 times its printed entry, and the start (the tamed Gamma,
    # the paper's w2 = 1e8) lies strictly inside every box
    printed = np.asarray(jarc.control.PAPER_GAMMA)
    np.testing.assert_allclose(space.lows[4:11], 1e-4 * printed, rtol=1e-12)
    np.testing.assert_allclose(space.highs[4:11], 10.0 * printed, rtol=1e-12)
    assert (space.lows[3], space.highs[3]) == (1e6, 1e10)
    _, gains = seed2.make_scenario("etarc")
    z = np.asarray(space.to_vector(gains))
    lower, upper = (np.asarray(b) for b in space.coordinate_bounds())
    assert np.all(lower < z) and np.all(z < upper)
    np.testing.assert_allclose(np.exp(z[4:11]), jarc.control.TAMED_GAMMA, rtol=1e-12)
    assert math.exp(z[3]) == pytest.approx(1e8)
    # a point of the space writes each rate into its own entry of Gamma
    step = np.r_[np.zeros(4), np.arange(7) * 0.1, 0.0, 0.0]
    moved = space.from_vector(space.project(z + step), gains)
    np.testing.assert_allclose(
        np.asarray(moved.Gamma), np.asarray(jarc.control.TAMED_GAMMA) * np.exp(np.arange(7) * 0.1)
    )
    # the design space is unchanged
    assert seed2.make_space("etarc").names == ("k1", "K2", "K3", "trigger.sigma", "trigger.m")


def test_full_space_bad_input_names_the_gain_the_value_and_the_unit():
    with pytest.raises(ValueError, match=r"space must be one of \('design', 'full'\), got 'all'"):
        seed2.make_space("etarc", space="all")
    with pytest.raises(ValueError, match=r"'eps1', not a gain of the etarc full space"):
        seed2.make_space("etarc", space="full", bounds={"eps1": (1e-3, 1.0)})
    with pytest.raises(ValueError, match=r"'Gamma\[7\]', not a gain"):
        seed2.make_space("etarc", space="full", bounds={"Gamma[7]": (1e-6, 1e-3)})
    with pytest.raises(
        ValueError, match=r"'Gamma\[1\]' must be positive.*\(0\.0, 0\.001\) theta_i/\(s tau_i\)"
    ):
        seed2.make_space("etarc", space="full", bounds={"Gamma[1]": (0.0, 1e-3)})
    with pytest.raises(ValueError, match=r"'w2' must be positive.*\(-1\.0, .*N\^2 s\^2/m\^2"):
        seed2.make_space("arc", space="full", bounds={"w2": (-1.0, 1e9)})
    with pytest.raises(ValueError, match=r"'K2' must be positive.*\(0\.0, 100\.0\) 1/s"):
        seed2.make_space("etarc", bounds={"K2": (0.0, 100.0)})
    with pytest.raises(ValueError, match=r"'w2', not a gain of the etarc design space"):
        seed2.make_space("etarc", bounds={"w2": (1e6, 1e9)})
    # the problem checks its space before any probe runs
    with pytest.raises(ValueError, match=r"space must be one of"):
        seed2.make_problem(space="wide", key=jax.random.key(0))


@pytest.mark.slow  # ~520 s on 2 busy cores: the estimator check of 13 gains
def test_a_short_full_space_tune_judges_every_rate_by_the_estimator_check():
    problem = seed2.make_problem(
        horizon=0.2, rate_limit=None, certify=0, key=jax.random.key(3), space="full"
    )
    result = tuning.tune(
        problem,
        steps=2,
        members=2,
        validation_members=2,
        key=1,
        estimator=tuning.estimators.Auto(pairs=2, points=3),
    )
    assert len(result.labels) == 13
    assert set(result.labels) <= {"pathwise", "smoothed"}
    assert len(result.history) == 2
    for record in result.history:
        assert math.isfinite(record["loss"]) and math.isfinite(record["grad_norm"])
    lower, upper = problem.space.coordinate_bounds()
    assert np.all(lower <= result.z) and np.all(result.z <= upper)
    problem.space.check(result.gains)
