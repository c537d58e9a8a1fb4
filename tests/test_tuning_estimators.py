"""The smoothed gradient estimator: exact on a quadratic up to its known sampling error, zero
for a constant, the same sign as the pathwise gradient on seed 1's quarter car, the
per-coordinate estimator taking each gain from its own, and the check of both against
least-squares slopes with the per-coordinate choice it leads to."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import tuning
from jarc.studies import quarter_car
from tuning.estimators import Pathwise, PerCoordinate, Smoothed, check_estimators, choose
from tuning.estimators._smoothed import smoothed_loss_and_grad
from tuning.papers.quarter_car import FORCE_TRACKING, SATURATION, one_state_space


HORIZON = 0.25  # s, as in test_tuning.py
MEMBERS = 4

A = jnp.array([[2.0, 0.5, 0.0], [0.5, 1.0, -0.3], [0.0, -0.3, 3.0]])
B = jnp.array([1.0, -2.0, 0.5])


KEY, ONE = jax.random.key(0), jnp.arange(1)  # the quadratic ignores them


def quadratic_loss(z, key, members):
    # the members and key are ignored: a deterministic loss with gradient A z + B
    return 0.5 * z @ A @ z + B @ z, {}


@pytest.fixture(scope="module")
def qc_case():
    scenario, gains = quarter_car.make_scenario("one_state", horizon=HORIZON)
    space = one_state_space()
    objective = tuning.Objective(terms=FORCE_TRACKING, constraints=SATURATION)
    loss = tuning.make_loss(
        tuning.Problem(space, objective, scenario, quarter_car.default_uncertainty(), gains)
    )
    return space, loss, space.to_vector(gains)


def test_smoothed_gradient_of_a_quadratic():
    z = jnp.array([0.3, -1.0, 2.0])
    true = A @ z + B
    pairs = 4000
    value, grad = Smoothed(pairs=pairs, sigma=0.1)(
        quadratic_loss, z, KEY, ONE, noise=jax.random.key(7)
    )[:2]
    assert float(value) == pytest.approx(float(quadratic_loss(z, None, None)[0]), rel=1e-12)
    # antithetic differences cancel the quadratic term exactly: the estimate is (E^T E / K) g
    eps = jax.random.normal(jax.random.key(7), (pairs, 3), dtype=z.dtype)
    np.testing.assert_allclose(grad, eps.T @ (eps @ true) / pairs, rtol=1e-9)
    # and its sampling error is that of a linear loss: variance (g_j^2 + |g|^2) / K
    std = np.sqrt((np.asarray(true) ** 2 + float(true @ true)) / pairs)
    print("smoothed", np.asarray(grad), "true", np.asarray(true), "std", std)
    assert np.all(np.abs(np.asarray(grad - true)) < 4 * std)
    # same smoothing key, same estimate
    _, again = Smoothed(pairs=pairs, sigma=0.1)(
        quadratic_loss, z, KEY, ONE, noise=jax.random.key(7)
    )[:2]
    np.testing.assert_array_equal(again, grad)
    # the compiled form (the check's) is the same estimate
    _, compiled = smoothed_loss_and_grad(
        quadratic_loss, z, 0, 1, pairs=pairs, sigma=0.1, smoothing_key=7
    )
    np.testing.assert_allclose(compiled, grad, rtol=1e-12)


def test_smoothed_gradient_of_a_constant_is_zero():
    constant = lambda z, key, members: (jnp.asarray(3.0) + 0.0 * jnp.sum(z), {})
    value, grad = Smoothed(pairs=5)(constant, jnp.zeros(3), KEY, ONE, noise=jax.random.key(1))[:2]
    assert float(value) == 3.0
    np.testing.assert_array_equal(grad, np.zeros(3))


def test_per_coordinate_takes_each_coordinate_from_its_estimator():
    z = jnp.array([0.3, -1.0, 2.0])
    noise = jax.random.key(3)
    smoothed = Smoothed(pairs=2, sigma=0.1)
    mixed = PerCoordinate((Pathwise(), smoothed, Pathwise()))(
        quadratic_loss, z, KEY, ONE, noise=noise
    )
    exact = Pathwise()(quadratic_loss, z, KEY, ONE)
    alone = smoothed(quadratic_loss, z, KEY, ONE, noise=noise)
    np.testing.assert_allclose(exact.grad, A @ z + B, rtol=1e-12)
    # two pairs: the smoothed estimate is far from the exact one, so the test can tell them apart
    assert np.all(np.abs(np.asarray(alone.grad - exact.grad)) > 1e-3)
    np.testing.assert_array_equal(mixed.grad, [exact.grad[0], alone.grad[1], exact.grad[2]])
    assert float(mixed.value) == float(alone.value)  # the exact loss of the members
    with pytest.raises(ValueError, match="'finite_difference'"):
        PerCoordinate(("finite_difference",))
    with pytest.raises(ValueError, match="2 estimators for a space of 3 gains"):
        PerCoordinate((Pathwise(), smoothed))(quadratic_loss, jnp.ones(3), KEY, ONE)


def test_bad_input_names_the_field():
    z = jnp.zeros(3)
    with pytest.raises(ValueError, match=r"Smoothed.pairs must be an integer >= 1.*got 0"):
        Smoothed(pairs=0)
    with pytest.raises(ValueError, match=r"Smoothed.sigma must be finite and > 0, got -0.1 \(.*z"):
        Smoothed(sigma=-0.1)
    with pytest.raises(ValueError, match=r"pairs must be an integer >= 1.*got 0"):
        smoothed_loss_and_grad(quadratic_loss, z, 0, 1, pairs=0, smoothing_key=0)
    with pytest.raises(ValueError, match=r"points must be an integer >= 2.*got 1"):
        check_estimators(quadratic_loss, z, 0, 1, points=1)
    with pytest.raises(ValueError, match=r"each window must be finite and > 0.*got 0.0"):
        check_estimators(quadratic_loss, z, 0, 1, windows=(0.0, 0.1))


def test_check_estimators_on_a_quadratic_passes_both():
    # a quadratic's least-squares slope on a symmetric window is its gradient exactly
    report = check_estimators(
        quadratic_loss, jnp.array([0.3, -1.0, 2.0]), 0, 1, pairs=4000, sigma=0.1
    )
    true = np.asarray(A @ jnp.array([0.3, -1.0, 2.0]) + B)
    np.testing.assert_allclose(report["slopes"], np.stack([true, true], axis=1), rtol=1e-10)
    np.testing.assert_allclose(report["pathwise"], true, rtol=1e-12)
    assert report["passes"] == [["pathwise", "smoothed"]] * 3
    assert choose(report) == ("pathwise",) * 3


def test_smoothed_and_pathwise_on_the_quarter_car(qc_case):
    space, loss, z = qc_case
    value, smoothed = smoothed_loss_and_grad(
        loss, z, 0, MEMBERS, pairs=32, sigma=0.05, smoothing_key=1
    )
    pathwise = jax.jit(jax.grad(lambda z: loss(z, jax.random.key(0), jnp.arange(MEMBERS))[0]))(z)
    print("loss", float(value), "smoothed", np.asarray(smoothed), "pathwise", np.asarray(pathwise))
    assert np.isfinite(float(value)) and np.all(np.isfinite(smoothed))
    assert np.sign(smoothed[0]) == np.sign(pathwise[0]) != 0  # p1


def test_check_estimators_on_the_quarter_car(qc_case):
    space, loss, z = qc_case
    report = check_estimators(loss, z, 0, MEMBERS, names=space.names)
    for key in ("names", "slopes", "pathwise", "smoothed", "passes", "reasons"):
        print(key, report[key])
    assert report["names"] == ["p1", "eps11", "eps12"]
    assert len(report["slopes"]) == 3 and all(len(s) == 2 for s in report["slopes"])
    choice = choose(report)
    assert len(choice) == 3 and set(choice) <= {"pathwise", "smoothed"}
    for passed, reason, chosen in zip(report["passes"], report["reasons"], choice):
        # every estimator either passed or says why not, and pathwise wins where it passed
        assert set(passed) | set(reason) == {"pathwise", "smoothed"}
        assert not set(passed) & set(reason)
        assert chosen == ("pathwise" if "pathwise" in passed else "smoothed")
    # p1's slope is clear and the pathwise gradient follows it (0.25 s, 4 members)
    assert "pathwise" in report["passes"][0], report["reasons"][0]
    # the chosen estimators per gain compute the report's estimates again: the check's smoothed
    # estimate is Smoothed() with the perturbations of key 0, its pathwise one Pathwise()
    candidates = {"pathwise": Pathwise(), "smoothed": Smoothed()}
    chosen = PerCoordinate(tuple(candidates[c] for c in choice))
    key, members = jax.random.key(0), jnp.arange(MEMBERS)
    mixed = jax.jit(lambda z: chosen(loss, z, key, members, noise=jax.random.key(0)))(z)
    expected = [report[c][j] for j, c in enumerate(choice)]
    np.testing.assert_allclose(mixed.grad, expected, rtol=1e-8)
    assert float(mixed.value) == pytest.approx(report["loss"], rel=1e-12)
