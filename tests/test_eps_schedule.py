"""The learned eps schedule (`jarc.control.EpsilonSchedule`): its monotone piecewise-linear map
against numpy.interp and finite differences, its bad input, and short rollouts against the
one-state ARC (a flat schedule is a constant eps) and against the schedule applied by numpy to
the recorded indicator."""

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jarc
from jarc.studies import quarter_car


KNOTS = (0.0, 2.5, 5.0, 7.5, 10.0, 20.0)


def test_schedule_matches_numpy_interp_and_is_monotone():
    rng = np.random.default_rng(0)
    for _ in range(5):
        start = float(rng.uniform(1e3, 5e4))
        increments = rng.uniform(0.0, 3e4, size=len(KNOTS) - 1)
        increments[rng.integers(len(increments))] = 0.0  # a flat segment is allowed
        values = start + np.concatenate([[0.0], np.cumsum(increments)])  # numpy, independent
        signal = np.concatenate([KNOTS, rng.uniform(-5.0, 30.0, size=200)])
        got = np.asarray(
            jax.vmap(lambda s: jarc.control.monotone_schedule(s, KNOTS, start, increments))(
                jnp.asarray(signal)
            )
        )
        np.testing.assert_allclose(got, np.interp(signal, KNOTS, values), rtol=1e-14)
        np.testing.assert_allclose(got[: len(KNOTS)], values, rtol=1e-14)  # at the knots
        order = np.argsort(signal)
        assert np.all(np.diff(got[order]) >= 0.0)


def test_schedule_gradient_matches_finite_differences():
    start, increments = 15000.0, np.array([500.0, 800.0, 4.2e4, 3e4, 600.0])
    signals = np.array([1.3, 6.1, 8.9, 14.0])  # inside segments, away from the kinks

    def f(theta):
        out = jax.vmap(lambda s: jarc.control.monotone_schedule(s, KNOTS, theta[0], theta[1:]))(
            jnp.asarray(signals)
        )
        return jnp.sum(out * jnp.arange(1.0, 5.0))

    theta = jnp.asarray(np.concatenate([[start], increments]))
    grad = np.asarray(jax.grad(f)(theta))
    h = 1e-3
    fd = np.array(
        [(f(theta.at[i].add(h)) - f(theta.at[i].add(-h))) / (2 * h) for i in range(theta.shape[0])]
    )
    np.testing.assert_allclose(grad, fd, rtol=1e-7, atol=1e-9)
    # and in the signal, between knots: the segment's slope
    slope = jax.grad(lambda s: jarc.control.monotone_schedule(s, KNOTS, start, increments))(8.9)
    assert float(slope) == pytest.approx(increments[3] / 2.5, rel=1e-12)


def test_knots_not_increasing_is_a_clear_error():
    inner = quarter_car.make_scenario("epsilon_adaptation", horizon=0.1)[0].controller.inner
    with pytest.raises(ValueError, match=r"EpsilonSchedule\.knots.*strictly increasing.*N"):
        jarc.control.EpsilonSchedule(inner, knots=(0.0, 5.0, 5.0, 10.0))
    with pytest.raises(ValueError, match=r"knot 2 = 1 N is not above knot 1 = 5 N"):
        jarc.control.EpsilonSchedule(inner, knots=(0.0, 5.0, 1.0, 10.0))
    with pytest.raises(ValueError, match="at least 2 knots"):
        jarc.control.EpsilonSchedule(inner, knots=(3.0,))


def test_bad_schedule_gains_are_clear_errors():
    scenario, _ = quarter_car.make_scenario("epsilon_adaptation", horizon=0.1)
    controller = jarc.control.EpsilonSchedule(scenario.controller.inner)
    gains = controller.default_gains()
    bad = eqx.tree_at(lambda g: g.eps_increments, gains, jnp.asarray([1.0, -2.0, 3.0, 4.0, 5.0]))
    with pytest.raises(ValueError, match=r"eps_increments must be >= 0.*entry 1 is -2 N\^2/s"):
        controller.validate(bad)
    short = eqx.tree_at(lambda g: g.eps_increments, gains, jnp.asarray([1.0, 2.0]))
    with pytest.raises(ValueError, match=r"shape \(5,\)"):
        controller.validate(short)
    zero = eqx.tree_at(lambda g: g.eps_start, gains, 0.0)
    with pytest.raises(ValueError, match="eps_start"):
        controller.validate(zero)


def _schedule_scenario(horizon):
    scenario, _ = quarter_car.make_scenario("epsilon_adaptation", horizon=horizon)
    controller = jarc.control.EpsilonSchedule(scenario.controller.inner)
    return dataclasses.replace(scenario, controller=controller), controller


def test_flat_schedule_is_the_constant_eps_one_state_arc():
    scenario, controller = _schedule_scenario(0.2)
    gains = eqx.tree_at(
        lambda g: (g.eps_start, g.eps_increments),
        controller.default_gains(),
        (jnp.asarray(30000.0), jnp.zeros(len(KNOTS) - 1)),
    )
    one = dataclasses.replace(scenario, controller=controller.inner)
    one_gains = quarter_car.with_design(controller.inner.default_gains(), eps=30000.0)
    key = jax.random.key(3)
    a, b = scenario.rollout(gains, key), one.rollout(one_gains, key)
    np.testing.assert_allclose(np.asarray(a.states), np.asarray(b.states), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(np.asarray(a.signals["epsilon"]), 30000.0, rtol=1e-15)


def test_rollout_applies_the_schedule_to_the_last_indicator():
    scenario, controller = _schedule_scenario(0.3)
    gains = controller.default_gains()
    large = eqx.tree_at(lambda s: s.exogenous.amplitude, scenario, 0.03)  # the large road
    rollout = large.rollout(gains, jax.random.key(0))
    assert bool(rollout.ok)
    ind = np.asarray(rollout.signals["indicator"])
    eps = np.asarray(rollout.signals["epsilon"])
    values = 15000.0 + np.concatenate([[0.0], np.cumsum(np.asarray(gains.eps_increments))])
    expected = np.interp(np.concatenate([[0.0], ind[:-1]]), KNOTS, values)
    np.testing.assert_allclose(eps, expected, rtol=1e-12)
    assert eps.max() > 16000.0  # the schedule is exercised above its flat start
