"""The LQ weights through the differentiable Riccati solve (`jarc.control.LQRDesign`): the gain
and its derivative in the log weights against scipy's Riccati solver and finite differences of
it, the ill-posed weights, and a rollout against the one-state ARC with scipy's gain."""

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg

import jarc
from jarc.studies import quarter_car


def _model():
    a, b = jarc.QuarterCar().passive_matrices()
    return np.asarray(a), np.asarray(b)[:, :1]


def _scipy_gain(log_weights):
    """K of scipy's continuous Riccati solver, the reference (no jarc numerics)."""
    a, b = _model()
    w = np.exp(np.asarray(log_weights, dtype=float))
    p = scipy.linalg.solve_continuous_are(a, b, np.diag(w[:4]), np.array([[w[4]]]))
    return (b.T @ p / w[4]).ravel()


def _jarc_gain(log_weights):
    a, b = _model()
    w = jnp.exp(log_weights)
    k, _ = jarc.control.lqr_gain(
        jnp.asarray(a), jnp.asarray(b), jnp.diag(w[:4]), w[4:].reshape(1, 1)
    )
    return k[0]


@pytest.mark.parametrize(
    "weights",
    [
        (1e4, 1.0, 400.0, 100.0, 1e-5),  # Bryson's rule, the default
        (1e4, 1.0, 400.0, 100.0, 2.5e-7),
        (1e6, 1e2, 1e2, 1e4, 1.7e-8),  # corners of the tuning box
        (1e2, 1e-2, 1e6, 1.0, 1e-4),
    ],
)
def test_lq_gain_jacobian_in_log_weights_matches_scipy_finite_differences(weights):
    z = np.log(np.asarray(weights))
    np.testing.assert_allclose(np.asarray(_jarc_gain(jnp.asarray(z))), _scipy_gain(z), rtol=1e-8)
    jacobian = np.asarray(jax.jacfwd(_jarc_gain)(jnp.asarray(z)))
    reverse = np.asarray(jax.jacrev(_jarc_gain)(jnp.asarray(z)))
    h = 1e-5
    fd = np.stack(
        [(_scipy_gain(z + h * e) - _scipy_gain(z - h * e)) / (2 * h) for e in np.eye(5)], axis=1
    )
    scale = np.max(np.abs(fd), axis=1, keepdims=True)
    assert np.max(np.abs(jacobian - fd) / scale) < 1e-6
    assert np.max(np.abs(reverse - fd) / scale) < 1e-6
    # K depends on Q/R only: the five log-weight derivatives of each entry sum to 0
    assert np.all(np.abs(jacobian.sum(axis=1)) <= 1e-7 * scale.ravel())


def _design(horizon=0.2):
    scenario, paper = quarter_car.make_scenario("one_state", horizon=horizon)
    controller = jarc.control.LQRDesign.from_plant(scenario.plant, scenario.controller)
    gains = jarc.control.LQRDesignGains(inner=paper)
    return dataclasses.replace(scenario, controller=controller), gains, scenario, paper


@pytest.mark.parametrize(
    "field, value, message",
    [
        (
            "state_weights",
            [1e4, -1.0, 400.0, 100.0],
            r"state_weights\[1\] must be >= 0.*got -1 s\^2/m\^2",
        ),
        ("state_weights", [0.0, 0.0, 0.0, 0.0], r"all 0"),
        ("force_weight", 0.0, r"force_weight.*1/N\^2"),
        ("force_weight", -1e-6, r"force_weight.*1/N\^2"),
        ("state_weights", [1e4, np.nan, 400.0, 100.0], r"LQRDesignGains"),
    ],
)
def test_ill_posed_weights_are_clear_errors_before_work(field, value, message):
    scenario, gains, _, _ = _design()
    bad = eqx.tree_at(lambda g: getattr(g, field), gains, jnp.asarray(value))
    with pytest.raises(ValueError, match=message):
        scenario.validate(bad)


def test_rollout_equals_the_one_state_arc_with_scipys_gain():
    scenario, gains, one, paper = _design()
    z = np.log(np.concatenate([np.asarray(gains.state_weights), [float(gains.force_weight)]]))
    reference = eqx.tree_at(lambda g: g.lq_gain, paper, jnp.asarray(_scipy_gain(z)))
    key = jax.random.key(2)
    a, b = scenario.rollout(gains, key), one.rollout(reference, key)
    assert bool(a.ok) and bool(b.ok)
    np.testing.assert_allclose(np.asarray(a.states), np.asarray(b.states), rtol=1e-7, atol=1e-9)
