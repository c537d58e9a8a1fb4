"""The tuning package: gain spaces, objectives and risk, the pathwise gradient against finite
differences, failed members, the optax loop (it lowers the loss, compiles once) and the gains
file. Short horizons (0.25 s) and batches of 4 keep the file fast."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jarc
import tuning
from jarc.studies import quarter_car
from tuning._core import get_gain
from tuning.papers.quarter_car import FORCE_TRACKING, SATURATION, check_objective, one_state_space


HORIZON = 0.25  # s: settled metrics over the last half


@pytest.fixture(scope="module")
def setup():
    scenario, gains = quarter_car.make_scenario("one_state", horizon=HORIZON)
    return scenario, gains, quarter_car.default_uncertainty()


# -- gain space --------------------------------------------------------------------------


def test_gain_space_round_trip_and_projection(setup):
    _, gains, _ = setup
    space = tuning.GainSpace.from_bounds(
        {"p1": (20.0, 600.0), "eps11": (1e3, 1e6), "lq_gain[3]": (-1e4, 1e4)}, like=gains
    )
    assert space.log == (True, True, False)
    assert space.units == ("1/s", "N^2/s", "N s/m")  # as the gains' fields declare them
    z = space.to_vector(gains)
    np.testing.assert_allclose(z, [np.log(140.0), np.log(15000.0), 3e3], rtol=1e-12)
    moved = jax.jit(space.from_vector)(z + jnp.array([0.1, -0.2, 5.0]), gains)
    assert float(moved.p1) == pytest.approx(140.0 * np.exp(0.1), rel=1e-12)
    assert float(moved.eps11) == pytest.approx(15000.0 * np.exp(-0.2), rel=1e-12)
    np.testing.assert_allclose(moved.lq_gain, [4.6e4, -1.1e3, -2.5e3, 3005.0], rtol=1e-12)
    assert float(moved.eps12) == float(gains.eps12)  # untouched
    np.testing.assert_allclose(space.to_vector(moved), z + jnp.array([0.1, -0.2, 5.0]))
    far = space.project(z + jnp.array([10.0, -10.0, 1e6]))
    np.testing.assert_allclose(far, [np.log(600.0), np.log(1e3), 1e4], rtol=1e-12)
    np.testing.assert_array_equal(space.project(z), z)
    default = one_state_space()
    assert default.names == ("p1", "eps11", "eps12") and all(default.log)
    default.check(gains)


def test_gain_space_bad_input(setup):
    _, gains, _ = setup
    with pytest.raises(ValueError, match="unknown gain 'p9'"):
        tuning.GainSpace.from_bounds({"p9": (1.0, 2.0)}).to_vector(gains)
    with pytest.raises(ValueError, match=r"unknown gain 'p9': the gains \(ARCGains\) has no"):
        tuning.GainSpace.from_bounds({"p9": (1.0, 2.0)}, like=gains)
    with pytest.raises(ValueError, match=r"'p1'.*low = 600.0 1/s >= high = 20.0 1/s"):
        tuning.GainSpace.from_bounds({"p1": (600.0, 20.0)}, like=gains)
    with pytest.raises(ValueError, match=r"'p1' starts at 140 1/s, outside .*\[200, 600\] 1/s"):
        tuning.GainSpace.from_bounds({"p1": (200.0, 600.0)}).to_vector(gains)
    with pytest.raises(ValueError, match="log coordinates need positive bounds"):
        tuning.GainSpace.from_bounds({"lq_gain[1]": (-1e4, 1e4)}, log={"lq_gain[1]": True})
    with pytest.raises(ValueError, match="must name one number"):
        tuning.GainSpace.from_bounds({"lq_gain": (1.0, 2.0)}).to_vector(gains)


# -- objective ---------------------------------------------------------------------------


def test_objective_bad_input():
    with pytest.raises(ValueError, match="alpha must be in"):
        tuning.Objective(terms=FORCE_TRACKING, risk="cvar:1.5")
    with pytest.raises(ValueError, match="risk must be"):
        tuning.Objective(terms=FORCE_TRACKING, risk="worst")
    with pytest.raises(ValueError, match="scale must be finite and > 0"):
        tuning.Objective(terms=(("force_error_std", 0.0, 1.0),))
    with pytest.raises(ValueError, match="at least one member"):
        jarc.stats.cvar(jnp.arange(4.0), 0.9)
    space = tuning.GainSpace.from_bounds({"p1": (20.0, 600.0), "lq_gain[0]": (1e3, 1e6)})
    with pytest.raises(ValueError, match="degenerate"):
        check_objective(space, tuning.Objective(terms=FORCE_TRACKING, constraints=SATURATION))
    check_objective(
        space,
        tuning.Objective(
            terms=(("force_error_std", 100.0, 1.0), ("body_acceleration_rms", 1.0, 1.0)),
            constraints=SATURATION,
        ),
    )
    with pytest.raises(ValueError, match="at least one metric term"):
        tuning.Objective(terms=())


def _rockafellar_uryasev(x, alpha):
    """CVaR from its definition, v + E[(x - v)^+] / (1 - alpha), v the lower alpha-quantile
    (the smallest x_i with at least alpha n members at or below it)."""
    x = np.sort(np.asarray(x, dtype=float))
    n = len(x)
    v = x[min(n - 1, int(np.ceil(alpha * n - 1e-9)) - 1)]
    return v + np.sum(np.maximum(x - v, 0.0)) / ((1.0 - alpha) * n)


@pytest.mark.parametrize("alpha, n", [(0.9, 20), (0.75, 8), (0.8, 10), (0.7, 9)])
def test_one_cvar_in_jax_and_numpy(alpha, n):
    x = jax.random.normal(jax.random.key(n), (n,)) ** 2
    reference = _rockafellar_uryasev(x, alpha)
    traced = jax.jit(lambda x: jarc.stats.cvar(x, alpha))(x)
    assert float(traced) == pytest.approx(reference, rel=1e-12)
    assert float(jarc.stats.cvar(x, alpha)) == pytest.approx(reference, rel=1e-12)
    assert jarc.stats.cvar(np.asarray(x), alpha) == pytest.approx(reference, rel=1e-12)
    # its gradient goes to the tail only: the mean of the whole-number tail
    if (1 - alpha) * n == round((1 - alpha) * n):
        tail = round((1 - alpha) * n)
        grad = jax.grad(lambda x: jarc.stats.cvar(x, alpha))(x)
        worst = np.argsort(np.asarray(x))[-tail:]
        expected = np.zeros(n)
        expected[worst] = 1.0 / tail
        np.testing.assert_allclose(grad, expected, rtol=1e-12)


def test_objective_on_values():
    values = {
        "force_error_std": jnp.array([100.0, 200.0, 300.0, jnp.nan]),
        "indicator_mean": jnp.array([2.0, 3.0, 2.0, jnp.nan]),
        "current_saturation_fraction": jnp.array([0.0, 0.0, 0.0, 1.0], dtype=jnp.float32),
        "ok": jnp.array([True, True, True, False]),
    }
    objective = tuning.Objective(terms=FORCE_TRACKING, risk="cvar:0.5", constraints=SATURATION)
    # member losses 1, 2, 3 and the failure's 10; CVaR_0.5 = mean(10, 3) = 6.5; the paper's
    # saturation constraint counts the failure at its limit: (0 + 0 + 0 + 0.01) / 4 < 0.01, no
    # penalty
    assert float(objective(values)) == pytest.approx(6.5, rel=1e-12)
    report = objective.report(values)
    assert report["failures"] == 1 and report["failure_fraction"] == 0.25
    assert report["force_error_std"] == pytest.approx(200.0)
    loose = tuning.Objective(
        terms=FORCE_TRACKING, constraints=(tuning.Constraint("indicator_mean", 2.0, weight=4.0),)
    )
    # the failure now sits at the limit 2: indicator mean (2 + 3 + 2 + 2) / 4 = 2.25, so the
    # mean loss 4 plus the penalty 4 ((2.25 - 2) / 2)^2
    assert float(loose(values)) == pytest.approx((1 + 2 + 3 + 10) / 4 + 4 * (0.25 / 2) ** 2)
    grad = jax.grad(lambda v: objective({**values, "force_error_std": v}))(
        values["force_error_std"]
    )
    np.testing.assert_allclose(grad, [0.0, 0.0, 0.5 / 100.0, 0.0])


# -- the pathwise gradient ---------------------------------------------------------------


def test_pathwise_gradient_matches_finite_differences(setup):
    """The adjoint's gradient is the loss's derivative where the loss has one: with the
    sensor's ADC rounding off (48 bits), against a central difference. With the 12-bit ADC
    the pathwise gradient passes the rounding straight through, which biases it (measured at
    the paper's gains over 0.25 s, 16 members: eps11's derivative 6.8-7.5 % above the central
    differences at steps 0.05-0.1, p1's within 0.2 %); `check_estimators` judges that bias
    where it matters."""
    scenario, gains, uncertainty = setup
    scenario = dataclasses.replace(scenario, sensor=dataclasses.replace(scenario.sensor, bits=48))
    space = tuning.GainSpace.from_bounds({"p1": (20.0, 600.0), "eps11": (1e3, 1e6)})
    check = tuning.estimators.check_gradient(
        tuning.Problem(space, tuning.Objective(terms=FORCE_TRACKING), scenario, uncertainty, gains),
        0,
        4,
    )
    print(check)
    for name, error in zip(check["names"], check["relative_error"]):
        assert error < 0.02, (name, check)


def test_failed_member_gets_the_fixed_penalty_and_no_gradient(setup):
    scenario, gains, _ = setup
    # a 3 m sine road amplitude saturates the valve and fails the member within 5 ms
    uncertainty = jarc.Uncertainty({"exogenous.amplitude": jarc.distributions.Choice([0.01, 3.0])})
    space = tuning.GainSpace.from_bounds({"p1": (20.0, 600.0)})
    objective = tuning.Objective(terms=FORCE_TRACKING, failure_penalty=7.0)
    loss = tuning.make_loss(tuning.Problem(space, objective, scenario, uncertainty, gains))
    z = space.to_vector(gains)
    key = jax.random.key(0)

    @jax.jit
    def both(z, members):
        (value, values), grad = jax.value_and_grad(lambda z: loss(z, key, members), has_aux=True)(z)
        return value, values, grad

    value, values, grad = both(z, jnp.arange(4))
    ok = np.asarray(values["ok"])
    assert ok.any() and not ok.all(), ok
    expected = (np.sum(np.asarray(values["force_error_std"])[ok]) / 100.0 + 7.0 * np.sum(~ok)) / 4
    assert float(value) == pytest.approx(expected, rel=1e-12)
    assert np.all(np.isfinite(grad))
    # the gradient is the ok members' alone: the same members with the failures swapped for
    # copies of a passing member give n_ok / 4 of it back when rescaled to a batch of n_ok
    passing = np.flatnonzero(ok)
    assert len(passing) == 2, ok  # key 0: members 0 and 3 pass
    _, _, grad_ok = both(z, jnp.asarray(np.resize(passing, 4)))
    np.testing.assert_allclose(grad * 4 / len(passing), grad_ok, rtol=1e-8)


# -- the loop ----------------------------------------------------------------------------


def test_tune_lowers_the_loss_compiles_once_and_saves(setup, tmp_path):
    scenario, gains, uncertainty = setup
    space = tuning.GainSpace.from_bounds({"p1": (20.0, 600.0), "eps11": (1e3, 1e6)})
    objective = tuning.Objective(terms=FORCE_TRACKING)
    result = tuning.tune(
        tuning.Problem(space, objective, scenario, uncertainty, gains),
        steps=4,
        members=4,
        validation_members=4,
        learning_rate=0.2,
        key=1,
    )
    print(result.history, result.start_val_loss, result.best_val_loss, result.wall_time)
    assert result.traces == 1  # no retrace after the first step
    assert len(result.history) == 4 and result.skipped == 0
    assert result.best_val_loss < result.start_val_loss
    assert result.best_step >= 1
    space.check(result.gains)

    path = tuning.save_gains(tmp_path / "gains.json", result.gains, space, gains)
    loaded = tuning.load_gains(path, like=gains)
    for name in space.names:
        assert float(get_gain(loaded, name)) == float(get_gain(result.gains, name))
    assert float(loaded.eps12) == float(gains.eps12)
    with pytest.raises(ValueError, match="not a tuned-gains file"):
        (tmp_path / "other.json").write_text('{"format": "x"}')
        tuning.load_gains(tmp_path / "other.json", like=gains)


def test_tune_stops_after_non_finite_steps(setup):
    scenario, gains, uncertainty = setup
    space = tuning.GainSpace.from_bounds({"p1": (20.0, 600.0)})
    # failure_time is inf for every member that did not fail: every step's loss is infinite
    objective = tuning.Objective(terms=(("failure_time", 1.0, 1.0),))
    with pytest.raises(RuntimeError, match="3 tuning steps in a row"):
        tuning.tune(
            tuning.Problem(space, objective, scenario, uncertainty, gains),
            steps=5,
            members=2,
            validation_members=2,
            max_skipped=3,
        )
