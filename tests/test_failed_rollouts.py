"""A failed rollout's metrics are NaN (its `ok` false) from `jarc.quarter_car_metrics`,
`jarc.cylinder_metrics` and a scenario's metrics alike, eager or under `jit`/`vmap`, so a frozen
trajectory's statistics (a force error of std 0) can never read as a good result; a healthy
rollout's metrics are unchanged, and a loss that selects by `ok` keeps a finite gradient.
Horizons of one sample and more give metrics (the indicator's window clipped to the run)."""

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jarc
from jarc.studies import cylinder, quarter_car


KEY = jax.random.key(0)
PLANT = jarc.QuarterCar()
CONTROLLER = jarc.OneStateARC.from_plant(PLANT)
GAINS = CONTROLLER.default_gains()
ROAD = jarc.SineRoad()


def _quarter_car(plant=PLANT, gains=GAINS, horizon=0.3):
    return jarc.simulate(plant, CONTROLLER, gains, ROAD, horizon=horizon, key=KEY)


def _all_nan_but(metrics, keep):
    bad = {k: float(v) for k, v in metrics.items() if k not in keep and not np.isnan(float(v))}
    assert not bad, f"a failed rollout's metrics must be NaN: {bad}"


def test_quarter_car_metrics_of_a_diverged_rollout_are_nan():
    # an actuator force disturbance of 1e12 N/s: the force leaves the envelope at once
    rollout = _quarter_car(plant=dataclasses.replace(PLANT, force_rate_disturbance=1e12))
    assert not bool(rollout.ok)
    metrics = jarc.quarter_car_metrics(rollout)
    _all_nan_but(metrics, ("ok", "failure_time"))
    assert float(metrics["ok"]) == 0.0
    assert float(metrics["failure_time"]) == pytest.approx(float(rollout.failure_time))
    # what the frozen trajectory would have reported: a perfect-looking 0
    assert float(jarc.metrics.force_error_std(rollout)) < 1e-12


def test_quarter_car_metrics_under_jit_with_a_nan_gain_are_nan():
    # inside jit the checks cannot see the NaN: the rollout fails at its first sample
    gains = dataclasses.replace(GAINS, p1=jnp.nan)
    metrics = jax.jit(lambda g: jarc.quarter_car_metrics(_quarter_car(gains=g)))(gains)
    assert float(metrics["ok"]) == 0.0
    _all_nan_but(metrics, ("ok", "failure_time"))


def test_a_healthy_rollout_keeps_its_metrics():
    rollout = _quarter_car()
    assert bool(rollout.ok)
    metrics = jarc.quarter_car_metrics(rollout)
    assert float(metrics["force_error_std"]) == float(jarc.metrics.force_error_std(rollout))
    assert all(np.isfinite(float(v)) for k, v in metrics.items() if k != "failure_time")


def test_cylinder_metrics_of_a_diverged_rollout_are_nan():
    scenario, gains = cylinder.make_scenario("etarc", horizon=0.2)
    bad = eqx.tree_at(lambda g: g.k1, gains, jnp.nan)

    def metrics(g):
        rollout = scenario.rollout(g, KEY)
        return jarc.cylinder_metrics(rollout, scenario.reference), rollout.ok

    out, ok = jax.jit(metrics)(bad)
    assert not bool(ok)
    _all_nan_but(out, ("ok",))
    good, ok = jax.jit(metrics)(gains)
    assert bool(ok) and np.isfinite(float(good["l2sq_mm2_s"]))


@pytest.mark.parametrize("custom", [False, True])
def test_a_scenario_s_metrics_of_a_diverged_member_are_nan(custom):
    scenario, gains = quarter_car.make_scenario("one_state", horizon=0.3)
    if custom:  # whatever a user's metric function returns
        scenario = dataclasses.replace(
            scenario, metrics=lambda s, r: {"mean_force": jnp.mean(r.states[:, 4])}
        )
    failing = eqx.tree_at(lambda s: s.plant.force_rate_disturbance, scenario, 1e12)
    values = failing.evaluate(gains, KEY)
    assert not bool(values["ok"])
    _all_nan_but(values, ("ok", "failure_time"))
    direct = jarc.metrics.quarter_car_scenario_metrics(failing, failing.rollout(gains, KEY))
    _all_nan_but(direct, ())


def test_a_loss_that_selects_by_ok_keeps_a_finite_gradient():
    scenario, gains = quarter_car.make_scenario("one_state", horizon=0.1)
    uncertainty = jarc.Uncertainty(
        {"plant.force_rate_disturbance": jarc.distributions.Choice([0.0, 1e12])}
    )
    member = jarc.extend.montecarlo_member(scenario, uncertainty, 3)

    def loss(g):
        _, values = jax.vmap(member, in_axes=(None, 0))(g, jnp.arange(8))
        ok = values["ok"]
        return jnp.sum(jnp.where(ok, values["force_error_std"], 0.0)) / jnp.sum(ok), ok

    (value, ok), grads = jax.value_and_grad(loss, has_aux=True)(gains)
    assert ok.any() and not ok.all()
    assert np.isfinite(float(value))
    assert all(np.all(np.isfinite(np.asarray(g))) for g in jax.tree_util.tree_leaves(grads))


@pytest.mark.parametrize("n", [1, 3, 21])
def test_rolling_std_of_a_series_shorter_than_its_window(n):
    x = np.random.default_rng(n).normal(size=n)
    expected = [np.std(x[max(0, k - 19) : k + 1]) for k in range(n)]
    np.testing.assert_allclose(jarc.control.rolling_std(jnp.asarray(x), 20), expected, atol=1e-12)


@pytest.mark.parametrize("samples", [1, 2])
def test_horizons_of_a_few_samples_give_metrics(samples):
    rollout = _quarter_car(horizon=samples / 2000.0)
    assert rollout.ts.shape == (samples,) and bool(rollout.ok)
    metrics = jarc.quarter_car_metrics(rollout)
    assert float(metrics["force_error_std"]) == pytest.approx(
        float(np.std(np.asarray(jarc.force_error(rollout)))), abs=1e-9
    )
    if samples == 1:  # the scenario's metrics too (its indicator over the settled samples)
        scenario, gains = quarter_car.make_scenario("one_state", horizon=samples / 2000.0)
        values = scenario.evaluate(gains, KEY)
        assert all(np.isfinite(float(v)) for k, v in values.items() if k != "failure_time")


def test_a_horizon_beyond_any_loop_is_a_clear_error():
    with pytest.raises(ValueError, match=r"horizon x sample_rate must be at most 2e\+09 samples"):
        jarc.extend.num_samples(1e308, 2000.0)
    with pytest.raises(ValueError, match=r"got horizon=3.0 s at sample_rate=1e\+308 Hz"):
        jarc.extend.num_samples(3.0, 1e308)
