"""The tuner that sees the instability edge: the loss as residuals, barriers whose gradient
reaches failed members, the saturation count's straight-through gradient, the step control
that keeps only better and stable points, and the baselines at their strongest."""

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import AnalyticPrograms

import jarc
import tuning
from jarc.studies import quarter_car
from tuning._core import risk_statistic, risk_weights, set_gain
from tuning.experiments import experiment_keys
from tuning.papers.quarter_car import FORCE_TRACKING, SATURATION
from tuning.search import (
    CMAES,
    IPOP,
    Adam,
    Budget,
    Context,
    LevenbergMarquardt,
    RandomSearch,
    Screened,
    TrustRegion,
)
from tuning.search._refine import _held, _levenberg_step, _one_step, _step_key


def _values(n=6, seed=0):
    key = jax.random.key(seed)
    a, b, c = jax.random.split(key, 3)
    return {
        "force_error_std": 50.0 + 100.0 * jax.random.uniform(a, (n,)),
        "current_saturation_fraction": 0.03 * jax.random.uniform(b, (n,)),
        "stability_margin": 7.0 + 4.0 * jax.random.uniform(c, (n,)),
        "ok": jnp.arange(n) != 2,  # member 2 failed
    }


@pytest.mark.parametrize("risk", ["mean", "cvar:0.5", "cvar:0.75", "blend:0.3:0.5"])
def test_the_residuals_square_to_the_loss(risk):
    test = tuning.Certification(
        scenario=None,
        uncertainty=None,
        members=3,
        constraints=(tuning.Constraint("current_saturation_fraction", 0.005),),
        barriers=(tuning.Barrier("stability_margin", 8.0, 0.2, 0.5),),
        failure_penalty=5.0,
    )
    objective = tuning.Objective(
        terms=FORCE_TRACKING,
        risk=risk,
        constraints=(tuning.Constraint("current_saturation_fraction", 0.01),),
        barriers=(tuning.Barrier("stability_margin", 8.0, 0.1, 0.5),),
        certification=(test, test),
    )
    values, certified = _values(), (_values(3, 1), _values(3, 2))
    loss = objective(values, certified)
    r = objective.residuals(values, certified)
    assert float(jnp.sum(r**2)) == pytest.approx(float(loss), rel=1e-12)
    x = jax.random.normal(jax.random.key(3), (8,)) ** 2
    assert float(risk_weights(x, risk) @ x) == pytest.approx(
        float(risk_statistic(x, risk)), rel=1e-12
    )


def test_a_failed_members_barrier_gradient_points_away_from_failure():
    objective = tuning.Objective(
        terms=FORCE_TRACKING,
        constraints=SATURATION,
        barriers=(tuning.Barrier("stability_margin", 8.0, 0.1, 0.5),),
    )
    values = _values()

    def loss(margins):
        return objective({**values, "stability_margin": margins})

    grad = jax.grad(loss)(values["stability_margin"])
    assert np.all(np.isfinite(grad))
    assert float(grad[2]) > 0.0  # the failed member: a lower margin lowers the loss
    # without the barrier its loss is the failure price alone, with no gradient at all
    plain = tuning.Objective(terms=FORCE_TRACKING, constraints=SATURATION)
    assert (
        float(
            jax.grad(lambda f: plain({**values, "force_error_std": f}))(values["force_error_std"])[
                2
            ]
        )
        == 0.0
    )
    # a non-finite margin adds nothing and no NaN
    bad = values["stability_margin"].at[4].set(jnp.nan)
    assert np.isfinite(float(loss(bad))) and np.all(np.isfinite(jax.grad(loss)(bad)))
    with pytest.raises(ValueError, match=r"temperature must be finite and > 0"):
        tuning.Barrier("stability_margin", 8.0, 1.0, 0.0)


def test_the_saturation_count_keeps_its_value_and_gains_a_gradient():
    scenario, paper = quarter_car.make_scenario("one_state", horizon=0.1)
    gains = dataclasses.replace(paper, p1=jnp.asarray(1500.0), eps11=1e3, eps12=1e3)

    def fractions(gains):
        r = scenario.rollout(gains, jax.random.key(0))
        return (
            jarc.metrics.current_saturation_fraction(r),
            jarc.metrics.current_saturation_fraction(r, temperature=None),
        )

    soft, hard = jax.jit(fractions)(gains)
    assert 0.05 < float(hard) < 1.0
    assert float(soft) == float(hard)  # the value is the count's, to the bit
    grad = jax.jit(jax.grad(lambda g: fractions(g)[0]))(gains)
    hard_grad = jax.jit(jax.grad(lambda g: fractions(g)[1]))(gains)
    assert float(grad.eps11) != 0.0 and float(hard_grad.eps11) == 0.0


def _fake(proposals, val, failures=None, worst=None, over=None):
    """`propose` and `validate` of one step that return what the test says."""
    K = len(val)
    failures = np.zeros(K, int) if failures is None else np.asarray(failures)
    worst = np.zeros(K) if worst is None else np.asarray(worst)
    over = np.zeros(K, int) if over is None else np.asarray(over)

    def propose(z, scale, step):
        return np.asarray(proposals), np.ones(K), np.ones(K), np.ones(K, bool)

    def validate(z):
        return np.asarray(val), failures, worst, over

    return propose, validate


def _loop(K, current=1.0):
    return {
        "step": 0,
        "start_val": [current] * K,
        "current_val": [current] * K,
        "current_failures": [0] * K,
        "current_worst": [7.5] * K,
        "current_over": [0] * K,
        "best_step": [0] * K,
        "accepted": [0] * K,
        "since_best": [0] * K,
        "active": [True] * K,
        "history": [],
        "stopped": None,
    }


def test_a_step_is_kept_only_when_it_is_better_and_stable():
    z = np.zeros((4, 2))
    arrays = {"z": z, "best_z": z, "scale": np.full(4, 0.2)}
    proposals = np.ones((4, 2))
    # start 0 better; 1 worse; 2 better but a validation member fails; 3 better but over the margin
    propose, validate = _fake(
        proposals,
        [0.5, 1.5, 0.4, 0.3],
        failures=[0, 0, 1, 0],
        worst=[7.6, 7.6, 7.6, 9.0],
        over=[0, 0, 0, 1],
    )
    method = TrustRegion(radius=0.2, patience=3)
    step = {"propose": propose, "validate": validate, "margin": ("m", 8.0)}
    arrays, loop = _one_step({**step, "arrays": arrays, "loop": _loop(4)}, method)
    assert loop["history"][0]["accepted"] == [True, False, False, False]
    np.testing.assert_array_equal(arrays["z"][0], proposals[0])
    np.testing.assert_array_equal(arrays["z"][1:], z[1:])
    assert loop["current_val"] == [0.5, 1.0, 1.0, 1.0]
    np.testing.assert_allclose(arrays["scale"], [0.3, 0.1, 0.1, 0.1])
    # Levenberg-Marquardt: the damping falls on acceptance, rises on rejection
    lm = LevenbergMarquardt(damping=1e-2, patience=3)
    arrays = {"z": z, "best_z": z, "scale": np.full(4, 1e-2)}
    arrays, loop = _one_step({**step, "arrays": arrays, "loop": _loop(4)}, lm)
    np.testing.assert_allclose(arrays["scale"], [1e-2 / 3, 4e-2, 4e-2, 4e-2])
    with pytest.raises(ValueError, match=r"TrustRegion.radius must be a finite number > 0"):
        TrustRegion(radius=0.0)
    with pytest.raises(ValueError, match=r"increase and decrease must be > 1"):
        LevenbergMarquardt(increase=1.0)


@pytest.fixture(scope="module")
def tiny_problem():
    # the CVaR (weights 0 outside the tail: the Jacobian's 0/0 the default run once hit); the
    # margin's acceptance is `test_a_step_is_kept_only_when_it_is_better_and_stable`'s
    return tuning.papers.quarter_car.make_problem(
        "one-state", horizon=0.05, risk="cvar:0.5", test_members=2
    )


@pytest.mark.parametrize(
    "method",
    [
        LevenbergMarquardt(),
        # the trust region's compile is the gradient's (tested by tune); ~2 min on 2 cores
        pytest.param(TrustRegion(radius=0.3), marks=pytest.mark.slow),
    ],
    ids=["lm", "trust"],
)
def test_refine_keeps_better_and_stable_points_from_several_starts(tiny_problem, method):
    starts = np.stack([tiny_problem.start, tiny_problem.start + np.array([0.4, 0.8, 0.8])])
    result = tuning.refine(
        tiny_problem, method=method, starts=starts, steps=3, members=2, validation_members=2
    )
    assert result.traces == 1 and len(result.starts) == 2 and len(result.times) == 3
    for start in result.starts:
        assert start["best_val_loss"] <= start["start_val_loss"]
        assert start["validation_failures"] == 0
    # the kept point's validation loss is the validation loss of its gains
    val_loss = Context(tiny_problem, key=0, validation_members=2).programs.one()
    assert val_loss(result.z) == pytest.approx(result.best_val_loss, rel=1e-9)
    accepted = [r["val_loss"] for r in result.history if r["accepted"]]
    assert accepted == sorted(accepted, reverse=True)  # every kept step lowered it


def test_with_adjoint_reaches_every_rollout_and_keeps_the_certifications_shape():
    adjoint = jarc.AutodiffAdjoint(False)
    one = tuning.papers.quarter_car.make_problem("one-state", horizon=0.05)  # one certification
    two = tuning.papers.quarter_car.make_problem("one-state", horizon=0.05, stress_members=1)
    for problem in (one, two):
        swapped = problem.with_adjoint(adjoint)
        assert swapped.scenario.adjoint is adjoint and problem.scenario.adjoint is None
        assert type(swapped.objective.certification) is type(problem.objective.certification)
        assert len(swapped.objective.certifications) == len(problem.objective.certifications)
        assert all(t.scenario.adjoint is adjoint for t in swapped.objective.certifications)
        assert swapped.space == problem.space and swapped.uncertainty is problem.uncertainty


def test_compile_first_keeps_the_steps_and_takes_compilation_off_the_clock(tiny_problem):
    kwargs = dict(steps=2, members=2, validation_members=2, key=3)
    plain = tuning.refine(tiny_problem, **kwargs)
    first = tuning.refine(tiny_problem, compile_first=True, **kwargs)
    np.testing.assert_array_equal(first.z, plain.z)  # the same steps, bit for bit
    assert [r["val_loss"] for r in first.history] == [r["val_loss"] for r in plain.history]
    assert first.traces == 1 and plain.compile_time == 0.0
    # a step at 0.05 s x 2 members takes milliseconds, its compilation seconds
    assert first.compile_time > 10 * first.times[0]
    assert plain.times[0] > 0.5 * first.compile_time
    adam = tuning.tune(tiny_problem, compile_first=True, **kwargs)
    assert adam.traces == 1 and adam.compile_time > 10 * adam.times[0]


def test_a_batched_screen_picks_the_start_the_one_point_screen_picks(tiny_problem):
    screen = RandomSearch(candidates=6, seed=2, batch=4)  # two calls, the second padded
    comparison = tuning.compare_designs(
        tiny_problem,
        (),
        searches={"tuned": Screened(Adam(steps=1, members=2, learning_rate=0.2), screen=screen)},
        validation_members=2,
        compile="before",
    )
    assert comparison.timing["tuner_compile_s"] > 0.0
    tuning_key, _ = experiment_keys(0)  # compare_designs' validation members
    one_at_a_time = tuning.run(
        RandomSearch(candidates=6, seed=2), tiny_problem, key=tuning_key, validation_members=2
    )
    np.testing.assert_array_equal(comparison.screen.z, one_at_a_time.z)
    np.testing.assert_allclose(
        [h["loss"] for h in comparison.screen.history],
        [h["loss"] for h in one_at_a_time.history],
        rtol=1e-9,
    )


def test_the_batched_validation_loss_is_the_scalar_one(tiny_problem):
    programs = Context(tiny_problem, key=1, validation_members=2).programs
    one, many = programs.one(), programs.batched(2)
    Z = np.stack([tiny_problem.start, tiny_problem.start + 0.3, tiny_problem.start - 0.2])
    np.testing.assert_allclose(many(Z), [one(z) for z in Z], rtol=1e-10)


def test_cma_restarts_widen_the_population_and_use_the_batch():
    # the analytic loss of three gains in (0.1, 10) scores the candidates (the problem's
    # rollouts never run), from gains of 5
    names = ("p1", "eps11", "eps12")
    space = tuning.GainSpace.from_bounds({n: (0.1, 10.0) for n in names})
    scenario, gains = quarter_car.make_scenario("one_state", horizon=0.05)
    for name in names:
        gains = set_gain(gains, name, jnp.asarray(5.0))
    objective = tuning.Objective(terms=FORCE_TRACKING)
    problem = tuning.Problem(space, objective, scenario, quarter_car.default_uncertainty(), gains)
    target = np.log([2.0, 0.5, 3.0])

    def rastrigin(z):
        z = np.asarray(z) - target
        return float(np.sum(z**2 + 3.0 * (1.0 - np.cos(6.0 * np.pi * z))))

    budget = Budget(evaluations=3000)
    plain = tuning.run(CMAES(seed=3), problem, budget=budget, programs=AnalyticPrograms(rastrigin))
    batched = AnalyticPrograms(rastrigin)
    strong = tuning.run(
        CMAES(seed=3, restart=IPOP(restarts=5), batch=16), problem, budget=budget, programs=batched
    )
    # a deceptive landscape: the first run stops on pycma's tolerances in a local minimum,
    # well inside the budget, and the restarts use the rest
    assert plain.evaluations < 3000 and strong.evaluations == 3000
    # pycma's first population in 3 dimensions is 4 + 3 ln 3 -> 7; a restart doubles it
    assert max(batched.calls) >= 14
    assert all("seconds" in h for h in strong.history)
    assert strong.best_val_loss <= plain.best_val_loss + 1e-12
    assert math.isfinite(strong.best_val_loss)


@pytest.mark.parametrize("risk", ["mean", "cvar:0.75", "blend:0.3:0.5"])
def test_the_residuals_jacobian_is_finite_where_the_tail_weights_are_zero(risk):
    """Forward mode through the residuals: the members outside a CVaR's tail (weight 0) and
    barriers far below their limits give zero rows, not NaN (a Levenberg-Marquardt step
    takes this Jacobian)."""
    objective = tuning.Objective(
        terms=FORCE_TRACKING,
        risk=risk,
        constraints=SATURATION,
        barriers=(tuning.Barrier("stability_margin", 8.0, 0.1, 0.05),),
    )
    base = _values(8)

    def residuals(x):
        return objective.residuals({**base, "force_error_std": x})

    J = jax.jacfwd(residuals)(base["force_error_std"])
    assert np.all(np.isfinite(np.asarray(J)))
    # the members' rows: d r_i / d x_i = sqrt(w_i) / (2 sqrt(l_i)) / 100 where w_i > 0
    weights = risk_weights(objective.member_losses(base), risk)
    kept = np.asarray(weights) > 0
    diagonal = np.diag(np.asarray(J)[:8])
    assert np.all(diagonal[kept & np.asarray(base["ok"])] > 0.0)
    assert np.all(diagonal[~kept] == 0.0)


def test_levenberg_marquardt_holds_a_coordinate_pressed_against_its_bound():
    # a linear least-squares problem whose unconstrained optimum lies above the box in
    # coordinate 0: at that bound the step must leave coordinate 0 and solve for the others
    # with it fixed (the reduced least-squares problem, by numpy's lstsq), not the full
    # Gauss-Newton step clipped afterwards
    rng = np.random.default_rng(0)
    J = rng.normal(size=(12, 3))
    optimum = np.array([2.0, -0.5, 0.3])
    b = J @ optimum
    lower, upper = np.full(3, -1.0), np.full(3, 1.0)
    z = np.array([1.0, 0.2, -0.4])  # coordinate 0 at its upper bound
    r = J @ z - b
    method = LevenbergMarquardt(floor=1e-12, max_step=10.0)
    step = np.asarray(_levenberg_step(J, r, z, 1e-12, lower, upper, method))
    assert step[0] == 0.0
    reduced, *_ = np.linalg.lstsq(J[:, 1:], b - J[:, 0] * z[0], rcond=None)
    np.testing.assert_allclose(z[1:] + step[1:], reduced, rtol=1e-6)
    # the clipped full step lands elsewhere: the test can tell the two apart
    full = np.clip(z + np.linalg.lstsq(J, -r, rcond=None)[0], lower, upper)
    assert np.max(np.abs(full[1:] - reduced)) > 1e-2
    # inside the box (no bound active) the step is the Gauss-Newton step itself
    inside = np.array([0.5, 0.2, -0.4])
    step = np.asarray(_levenberg_step(J, J @ inside - b, inside, 1e-12, lower, upper, method))
    np.testing.assert_allclose(inside + step, optimum, rtol=1e-6)
    # a bound whose descent direction points inward holds nothing
    held = np.asarray(_held(np.array([1.0, -1.0]), np.array([1.0, -1.0]), -1.0, 1.0))
    assert not held.any()
    held = np.asarray(_held(np.array([1.0, -1.0]), np.array([-1.0, 1.0]), -1.0, 1.0))
    assert held.all()


def test_fixed_members_reuse_the_first_steps_key():
    key = jax.random.key(3)
    data = lambda k: jax.random.key_data(k).tolist()
    assert data(_step_key(key, 5, False)) == data(_step_key(key, 1, False))
    assert data(_step_key(key, 5, True)) != data(_step_key(key, 4, True))
    assert data(_step_key(key, 1, True)) == data(_step_key(key, 1, False))
