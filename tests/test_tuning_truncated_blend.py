"""The short-window (truncated) pathwise gradient (`tuning.estimators.Pathwise(window=)`) and
the inverse-variance blend of pathwise and smoothed estimates (`Blend`): the adjoint's window
against the full derivative and against finite differences, the blend's weights against an
independent computation, its unbiasedness and variance on a synthetic problem with a known
answer, its variances against the members' own gradients, and the per-coordinate estimator
taking each gain from its own."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import pathwise

import jarc
import tuning
from jarc.studies import quarter_car
from tuning.estimators import Auto, Blend, Pathwise, PerCoordinate, Smoothed, blend, choose
from tuning.estimators._pathwise import member_pathwise
from tuning.estimators._smoothed import smoothed_parts
from tuning.papers.quarter_car import FORCE_TRACKING, one_state_space


HORIZON = 0.25  # s
MEMBERS = 4


@pytest.fixture(scope="module")
def one_state():
    """Seed 1's one-state quarter car over 0.25 s, force tracking under the mean, no
    constraint: the loss is the mean of the members' losses (a stable loop)."""
    scenario, gains = quarter_car.make_scenario("one_state", horizon=HORIZON)
    objective = tuning.Objective(terms=FORCE_TRACKING)
    return tuning.Problem(
        one_state_space(),
        objective,
        scenario,
        quarter_car.default_uncertainty(),
        gains,
    )


# --- the adjoint's window ----------------------------------------------------------------


def test_window_is_checked_before_any_work():
    for adjoint in (jarc.DiscreteAdjoint, jarc.AutodiffAdjoint):
        with pytest.raises(ValueError, match=r"Adjoint.window must be an integer >= 1.*got 0"):
            adjoint(window=0)
        assert adjoint(window=5).window == 5 and adjoint().window is None
    with pytest.raises(ValueError, match=r"Pathwise.window must be finite and > 0.*-1"):
        Pathwise(window=-1.0)
    with pytest.raises(ValueError, match=r"Blend.second.pairs must be an integer >= 2.*got 1"):
        Blend(second=Smoothed(pairs=1))
    with pytest.raises(ValueError, match=r"Blend.confidence must be finite and > 0"):
        Blend(confidence=0.0)
    with pytest.raises(ValueError, match=r"Blend.first must be a Pathwise estimator"):
        Blend(first=Smoothed())


def test_window_must_be_whole_samples(one_state):
    # 2 kHz: 0.0101 s is 20.2 samples
    with pytest.raises(ValueError, match=r"whole number >= 1 of controller samples.*20.2 samples"):
        one_state.windowed(0.0101)
    with pytest.raises(ValueError, match=r"whole number >= 1 of controller samples.*20.2 samples"):
        Pathwise(window=0.0101).check(one_state)  # a run's check, before any work


def test_truncated_equals_pathwise_for_a_window_at_least_the_horizon(one_state):
    value, full = pathwise(one_state, 0, MEMBERS)
    for window in (HORIZON, 2 * HORIZON):
        tvalue, truncated = pathwise(one_state, 0, MEMBERS, window=window)
        assert float(tvalue) == float(value)
        np.testing.assert_allclose(truncated, full, rtol=1e-12, atol=0.0)


def test_truncated_bias_is_small_on_a_stable_loop_and_grows_as_the_window_shrinks(one_state):
    # central differences of the exact loss, h = 0.1 in log gain (check_gradient); the
    # third gain (eps12) has a slope too small to judge (9e-5 against a pathwise 2.7e-4)
    check = tuning.estimators.check_gradient(one_state, 0, MEMBERS)
    fd = np.asarray(check["finite_difference"][:2])
    errors = {}
    for window in (0.05, 0.01):
        value, truncated = pathwise(one_state, 0, MEMBERS, window=window)
        assert float(value) == pytest.approx(check["loss"], rel=1e-12)
        errors[window] = np.abs(np.asarray(truncated[:2]) - fd) / np.abs(fd)
    print("finite differences", fd, "relative errors", errors)
    # a 50 ms window holds the one-state loop's memory: within the check's tolerance
    assert np.all(errors[0.05] < 0.2), errors
    # a 10 ms window cuts what the loop remembers: the bias grows
    assert np.all(errors[0.01] > errors[0.05]), errors


# --- the blend ---------------------------------------------------------------------------


def test_blend_weights_follow_the_variances():
    rng = np.random.default_rng(3)
    gp, gs = rng.normal(size=50), rng.normal(size=50)
    vp, vs = rng.uniform(0.01, 2.0, size=50), rng.uniform(0.01, 2.0, size=50)
    grad, alpha = blend(gp, vp, gs, vs, confidence=1.0)
    # independently: weights proportional to 1/v, normalised; zero where the estimates differ
    # by more than one standard deviation of their difference
    wp, ws = 1.0 / vp, 1.0 / vs
    expected = wp / (wp + ws)
    expected[np.abs(gp - gs) > np.sqrt(vp + vs)] = 0.0
    assert 0 < np.count_nonzero(expected) < 50  # both cases occur
    np.testing.assert_allclose(alpha, expected, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(grad, expected * gp + (1 - expected) * gs, rtol=1e-12)
    # a pathwise estimate that exploded gets no weight, and no NaN gets through
    grad, alpha = blend(
        np.array([np.inf, np.nan, 1.0]), np.array([1.0, 1.0, np.inf]), np.ones(3), np.ones(3)
    )
    np.testing.assert_array_equal(alpha, [0.0, 0.0, 0.0])
    np.testing.assert_array_equal(grad, [1.0, 1.0, 1.0])
    with pytest.raises(ValueError, match=r"confidence must be finite and > 0"):
        blend(gp, vp, gs, vs, confidence=-1.0)


def test_blend_of_two_unbiased_estimates_is_unbiased_with_lower_variance():
    # two unbiased estimates of a known gradient g with known variances, blended with the
    # variances each draw estimates for itself from its own samples (as the estimator does)
    g = np.array([1.0, -0.5, 2.0])
    sp, ss = np.array([0.3, 1.0, 0.1]), np.array([0.6, 0.2, 0.1])  # per-sample std
    n, trials = 16, 4000
    rng = np.random.default_rng(11)
    p = g + sp * rng.normal(size=(trials, n, 3))
    s = g + ss * rng.normal(size=(trials, n, 3))
    gp, gs = p.mean(axis=1), s.mean(axis=1)
    vp, vs = p.var(axis=1, ddof=1) / n, s.var(axis=1, ddof=1) / n
    blended, _ = jax.vmap(lambda *a: blend(*a, confidence=4.0))(gp, vp, gs, vs)
    blended = np.asarray(blended)
    # unbiased: the mean over the trials within 4 standard errors of g
    se = blended.std(axis=0) / np.sqrt(trials)
    assert np.all(np.abs(blended.mean(axis=0) - g) < 4 * se), (blended.mean(axis=0), g, se)
    # the optimum's variance is 1 / (1/v_p + 1/v_s); the blend, with estimated weights, is
    # within 15 % of it and below both estimates' own
    var_p, var_s = sp**2 / n, ss**2 / n
    optimum = 1.0 / (1.0 / var_p + 1.0 / var_s)
    measured = blended.var(axis=0)
    print("blend variance", measured, "optimum", optimum, "pathwise", var_p, "smoothed", var_s)
    assert np.all(measured < np.minimum(var_p, var_s))
    assert np.all(measured < 1.15 * optimum)


def test_smoothed_variance_is_the_known_one_on_a_quadratic():
    # for a quadratic the antithetic pair's estimate is eps eps^T g exactly: per pair, the
    # variance of coordinate j is g_j^2 + |g|^2 (Gaussian eps), over K pairs its mean's
    A = jnp.array([[2.0, 0.5, 0.0], [0.5, 1.0, -0.3], [0.0, -0.3, 3.0]])
    b = jnp.array([1.0, -2.0, 0.5])
    loss = lambda z, key, members: (0.5 * z @ A @ z + b @ z, {})
    z = jnp.array([0.3, -1.0, 2.0])
    g = np.asarray(A @ z + b)
    pairs = 20000
    grad, variance = smoothed_parts(
        loss, z, jax.random.key(0), jnp.arange(1), 0.1, jax.random.key(5), pairs
    )
    known = (g**2 + g @ g) / pairs
    print("variance", np.asarray(variance), "known", known)
    np.testing.assert_allclose(variance, known, rtol=0.1)
    assert np.all(np.abs(np.asarray(grad) - g) < 4 * np.sqrt(known))


def test_pathwise_variance_from_the_members_own_gradients(one_state):
    key = jax.random.key(0)
    indices = jnp.arange(MEMBERS)
    value, grad, variance = jax.jit(lambda z: member_pathwise(one_state, z, key, indices))(
        one_state.start
    )
    full_value, full = pathwise(one_state, key, indices)
    assert float(value) == pytest.approx(float(full_value), rel=1e-12)
    np.testing.assert_allclose(grad, full, rtol=1e-9)
    # independently: each member's gradient on its own (member i of the key is the same
    # member in any batch), the mean's variance over the members
    each = np.stack([np.asarray(pathwise(one_state, key, jnp.array([i]))[1]) for i in range(4)])
    np.testing.assert_allclose(each.mean(axis=0), full, rtol=1e-9)
    np.testing.assert_allclose(variance, each.var(axis=0, ddof=1) / MEMBERS, rtol=1e-8)
    # the estimator's own variance is the same (Pathwise(variance=True))
    loss = tuning.make_loss(one_state)
    estimate = jax.jit(lambda z: Pathwise()(loss, z, key, indices, variance=True))(one_state.start)
    np.testing.assert_allclose(estimate.variance, variance, rtol=1e-12)
    np.testing.assert_allclose(estimate.grad, grad, rtol=1e-12)


@pytest.fixture(scope="module")
def estimate(one_state):
    """`estimate(estimator)`: the estimator's estimate at the start on members 0-3 of key 0,
    its smoothed perturbations drawn from key 1, compiled (each estimator once)."""
    loss = tuning.make_loss(one_state)
    key, members, noise = jax.random.key(0), jnp.arange(MEMBERS), jax.random.key(1)
    done = {}

    def run(estimator):
        if estimator not in done:
            done[estimator] = jax.jit(lambda z: estimator(loss, z, key, members, noise=noise))(
                one_state.start
            )
        return done[estimator]

    return run


def test_blend_estimator_on_the_quarter_car(one_state, estimate):
    value, grad, _, parts = estimate(Blend())
    full_value, full = pathwise(one_state, 0, MEMBERS)
    smoothed = estimate(Smoothed()).grad  # the same perturbations (key 1)
    assert float(value) == pytest.approx(float(full_value), rel=1e-12)
    np.testing.assert_allclose(parts["pathwise"], full, rtol=1e-9)
    np.testing.assert_allclose(parts["smoothed"], smoothed, rtol=1e-9)
    expected, alpha = blend(
        parts["pathwise"], parts["pathwise_variance"], parts["smoothed"], parts["smoothed_variance"]
    )
    np.testing.assert_allclose(grad, expected, rtol=1e-12)
    np.testing.assert_allclose(parts["alpha"], alpha, rtol=1e-12)
    print("alpha", np.asarray(alpha), "blend", np.asarray(grad), "pathwise", np.asarray(full))
    assert np.all(np.isfinite(grad))


def test_per_coordinate_takes_the_truncated_and_blended_coordinates(one_state, estimate):
    # p1 from the truncated gradient, eps11 from the blend, eps12 from the pathwise gradient,
    # which is the blend's own pathwise part (one reverse pass, not two)
    truncated, blended = Pathwise(window=0.05), Blend()
    mixed = PerCoordinate((truncated, blended, Pathwise()))
    assert mixed.rollouts_per_member() == 1 + (1 + 2 * 8)
    assert mixed.labels(3) == ("truncated", "blend", "pathwise")
    value, grad = estimate(mixed)[:2]
    _, full = pathwise(one_state, 0, MEMBERS)
    windowed = estimate(truncated).grad
    assert not np.allclose(windowed, full, rtol=1e-3)  # the three estimates differ
    assert not np.allclose(estimate(blended).grad, full, rtol=1e-3)
    expected = [windowed[0], estimate(blended).grad[1], estimate(blended).parts["pathwise"][2]]
    np.testing.assert_allclose(grad, expected, rtol=1e-9)
    np.testing.assert_allclose(grad[2], full[2], rtol=1e-9)
    assert float(value) == pytest.approx(float(estimate(blended).value), rel=1e-12)
    with pytest.raises(ValueError, match=r"PerCoordinate.estimators must be .*got 'pathwise'"):
        PerCoordinate(("pathwise", "blend"))
    with pytest.raises(ValueError, match=r"PerCoordinate names 2 estimators for a space of 3"):
        PerCoordinate((truncated, blended)).check(one_state)


def test_choose_prefers_first_order_then_falls_back():
    report = {"passes": [["pathwise", "truncated"], ["truncated", "smoothed"], ["smoothed"], []]}
    assert choose(report) == ("pathwise", "truncated", "smoothed", "smoothed")
    assert choose(report, fallback="blend") == ("pathwise", "truncated", "blend", "blend")


def test_levenberg_marquardt_refuses_the_estimators_it_cannot_compute(one_state):
    # Levenberg-Marquardt takes the residuals' Jacobian; the trust region takes every
    # estimator (tests/test_tuning_search.py)
    for estimator in (Pathwise(window=0.05), Smoothed(), Blend()):
        with pytest.raises(ValueError, match="LevenbergMarquardt takes the residuals"):
            tuning.refine(
                one_state,
                method=tuning.search.LevenbergMarquardt(),
                estimator=estimator,
                steps=1,
            )


@pytest.mark.slow
def test_tune_with_auto_checks_and_uses_the_new_estimators(one_state):
    result = tuning.tune(
        one_state,
        steps=2,
        members=MEMBERS,
        validation_members=MEMBERS,
        estimator=Auto(window=0.05, blend=True),
    )
    report = result.estimator_report
    assert report["estimators"] == ["pathwise", "smoothed", "truncated", "blend"]
    assert len(report["truncated"]) == len(report["blend"]) == 3
    # the choice follows the check: pathwise where it passed, else truncated, else the blend
    assert result.labels == choose(report, fallback="blend")
    assert result.estimator.labels(3) == result.labels  # the resolved estimator, kept
    assert all(r["skipped"] is False for r in result.history)
    assert np.isfinite(result.best_val_loss) and result.best_val_loss <= result.start_val_loss


@pytest.mark.slow
def test_truncated_is_finite_where_the_pathwise_tangent_explodes():
    # the two-state quarter car over 1 s on the validation members of seed 0's tuning key
    # (benchmarks/estimators_barrier.py): the pathwise gradient was measured at 1e65-1e68
    # there, the linearised loop expanding along a member's trajectory
    problem = tuning.papers.quarter_car.make_problem("two-state", horizon=1.0)
    _, key = jax.random.split(tuning.experiments.experiment_keys(0)[0])
    _, full = pathwise(problem, key, MEMBERS)
    _, truncated = pathwise(problem, key, MEMBERS, window=0.025)
    full, truncated = np.asarray(full), np.asarray(truncated)
    print("pathwise", full, "truncated", truncated)
    assert np.linalg.norm(full) > 1e20  # the case: the tangent exploded
    assert np.all(np.isfinite(truncated))
    assert np.linalg.norm(truncated) < 1e-10 * np.linalg.norm(full)
