"""Randomness from explicit keys, input validation, and diverging batch members.

Divergence behaviour measured (0.25 s, default plant and gains, `SineRoad()`, key 3):

- default hardware (30 mA saturation + 12-bit DAC): eps = 1e-12 and eps = 1e-300 do *not*
  diverge. Both are floored at `EPS_FLOOR` = 1e-9 N^2/s inside the law, so they behave
  identically: the robust gain is huge, the requested current reaches ~7e12 A, the driver clips
  it to +-30 mA (bang-bang), and the saturated loop stays bounded: `ok = True`, std(e1) = 592 N
  (vs 193 N at eps = 15000).
- `CurrentDriver(saturate=False, dac=False)`: eps = 1e-12 and 1e-300 diverge at the first sample
  (requested 6.1e4 A, the spool leaves the envelope |x_sp| <= 100 K_sv): `ok = False`,
  `failure_time = 0`. eps = 316 N^2/s diverges later, at t = 0.1665 s. eps = 15000 and 30000 stay
  good.
"""

import math
import re

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jarc


HORIZON = 0.25
PLANT = jarc.QuarterCar()
CTRL = jarc.OneStateARC.from_plant(PLANT)
GAINS = CTRL.default_gains()
ROAD = jarc.SineRoad()
FREE_DRIVER = jarc.CurrentDriver(saturate=False, dac=False)


def _leaves_equal(a, b):
    la, lb = jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)
    assert len(la) == len(lb)
    return all(np.array_equal(np.asarray(x), np.asarray(y)) for x, y in zip(la, lb))


# --- randomness -------------------------------------------------------------------------------


def test_same_key_bit_identical_different_key_different_noise():
    run = jax.jit(lambda key: jarc.simulate(PLANT, CTRL, GAINS, ROAD, horizon=0.1, key=key))
    a, b = run(jax.random.key(7)), run(jax.random.key(7))
    assert _leaves_equal(a, b)
    c = run(jax.random.key(8))
    assert not np.array_equal(np.asarray(a.measurements), np.asarray(c.measurements))
    assert not np.array_equal(np.asarray(a.states), np.asarray(c.states))
    # eager (non-jit) run with the same key: the same bits again
    d = jarc.simulate(PLANT, CTRL, GAINS, ROAD, horizon=0.1, key=jax.random.key(7))
    assert np.array_equal(np.asarray(a.measurements), np.asarray(d.measurements))
    # noise off: the key no longer matters (the controller uses no randomness)
    quiet = jarc.SensorChain.quarter_car(noise=False)
    e = jarc.simulate(PLANT, CTRL, GAINS, ROAD, horizon=0.1, key=jax.random.key(7), sensor=quiet)
    f = jarc.simulate(PLANT, CTRL, GAINS, ROAD, horizon=0.1, key=jax.random.key(8), sensor=quiet)
    assert np.array_equal(np.asarray(e.states), np.asarray(f.states))


# --- validation -------------------------------------------------------------------------------


def _simulate(plant=PLANT, ctrl=CTRL, gains=GAINS, road=ROAD, **kwargs):
    kwargs.setdefault("horizon", 0.01)
    return jarc.simulate(plant, ctrl, gains, road, key=jax.random.key(0), **kwargs)


def _assert_message(err, field, value, unit):
    msg = str(err.value)
    assert field in msg, msg
    assert re.search(value, msg), msg
    assert unit in msg, msg


PLANT_CASES = [
    ("sprung_mass", 0.0, "kg"),
    ("unsprung_mass", -40.0, "kg"),
    ("suspension_stiffness", 0.0, "N/m"),
    ("tyre_stiffness", -1.0, "N/m"),
    ("piston_area", 0.0, "m^2"),
    ("chamber_volume", -1.16e-4, "m^3"),
    ("bulk_modulus", 0.0, "Pa"),
    ("servo_valve_time_constant", 0.0, "s"),
    ("supply_pressure", -1.0, "Pa"),
]


@pytest.mark.parametrize("field, value, unit", PLANT_CASES)
def test_non_physical_plant_raises(field, value, unit):
    plant = eqx.tree_at(lambda p: getattr(p, field), PLANT, value)
    with pytest.raises(ValueError) as err:
        _simulate(plant=plant)
    _assert_message(err, f"QuarterCar.{field}", re.escape(repr(value)), unit)
    # the same message straight from the plant
    with pytest.raises(ValueError, match=re.escape(f"QuarterCar.{field}")):
        plant.validate()


@pytest.mark.parametrize("rate", [0.0, -2000.0])
def test_non_positive_sample_rate_raises(rate):
    with pytest.raises(ValueError) as err:
        jarc.OneStateARC.from_plant(PLANT, sample_rate=rate)
    _assert_message(err, "sample_rate", re.escape(repr(rate)), "Hz")


@pytest.mark.parametrize("horizon", [0.0, -1.0])
def test_non_positive_horizon_raises(horizon):
    with pytest.raises(ValueError) as err:
        _simulate(horizon=horizon)
    _assert_message(err, "horizon", re.escape(repr(horizon)), " s")


def test_horizon_not_whole_number_of_samples_raises():
    with pytest.raises(ValueError) as err:
        _simulate(horizon=0.00125)  # 2.5 samples at 2 kHz
    _assert_message(err, "horizon", r"0\.00125", " s")
    assert "whole number of sample periods" in str(err.value)


@pytest.mark.parametrize("substeps", [0, -3, 2.5])
def test_bad_substeps_raises(substeps):
    with pytest.raises(ValueError) as err:
        _simulate(integrator=jarc.FixedStep(substeps=substeps))
    _assert_message(err, "substeps", re.escape(str(substeps)), "substeps per sample")


@pytest.mark.parametrize(
    "road, field, unit",
    [
        (jarc.SineRoad(amplitude=math.nan), "SineRoad.amplitude", "m"),
        (jarc.SineRoad(amplitude=math.inf), "SineRoad.amplitude", "m"),
        (jarc.SineRoad(frequency=math.nan), "SineRoad.frequency", "Hz"),
        (jarc.SineRoad(phase=math.inf), "SineRoad.phase", "rad"),
        (jarc.signals.BumpRoad(height=math.nan), "BumpRoad.height", "m"),
    ],
)
def test_non_finite_road_raises(road, field, unit):
    with pytest.raises(ValueError) as err:
        _simulate(road=road)
    _assert_message(err, field, r"nan|inf", unit)


@pytest.mark.parametrize(
    "gains, field, unit",
    [
        (jarc.ARCGains(p1=math.inf), "ARCGains.p1", "1/s"),
        (jarc.ARCGains(p1=math.nan), "ARCGains.p1", "1/s"),
        (jarc.ARCGains(eps11=math.inf), "ARCGains.eps11", "N^2/s"),
        (
            jarc.ARCGains(lq_gain=jnp.array([4.6e4, jnp.nan, -2.5e3, 3e3])),
            "ARCGains.lq_gain",
            "N/m, N s/m, N/m, N s/m",
        ),
    ],
)
def test_non_finite_gain_raises(gains, field, unit):
    with pytest.raises(ValueError) as err:
        _simulate(gains=gains)
    _assert_message(err, field, r"nan|inf", unit)


def test_validation_is_skipped_for_traced_leaves():
    """Under jit the checks cannot see values; they must not raise on tracers."""
    out = jax.jit(lambda amp: _simulate(road=jarc.SineRoad(amplitude=amp)).ok)(0.01)
    assert bool(out)


# --- diverging batch members ------------------------------------------------------------------


def _with_eps(eps, lq_gain=None):
    gains = GAINS if lq_gain is None else eqx.tree_at(lambda g: g.lq_gain, GAINS, lq_gain)
    return eqx.tree_at(lambda g: (g.eps11, g.eps12), gains, (eps, eps))


def _rollout(eps, driver, lq_gain=None):
    return jarc.simulate(
        PLANT,
        CTRL,
        _with_eps(eps, lq_gain),
        ROAD,
        horizon=HORIZON,
        key=jax.random.key(3),
        driver=driver,
    )


def _metrics(r):
    e1 = jarc.force_error(r)
    return {
        "std_e1": jnp.std(e1),
        "mean_sq_e1": jnp.mean(e1**2),
        "max_force": jnp.max(jnp.abs(r.states[:, 4])),
        "ok": r.ok,
        "failure_time": r.failure_time,
    }


def test_absurd_eps_with_default_hardware_is_bounded_by_saturation():
    eps = jnp.array([15000.0, 1e-12, 1e-300])
    driver = jarc.CurrentDriver()
    rollouts = jax.jit(jax.vmap(lambda e: _rollout(e, driver)))(eps)
    ok = np.asarray(rollouts.ok)
    std = np.asarray(jnp.std(jarc.force_error(rollouts), axis=-1))
    peak_request = np.asarray(jnp.max(jnp.abs(rollouts.requested_commands), axis=(1, 2)))
    peak_command = np.asarray(jnp.max(jnp.abs(rollouts.commands), axis=(1, 2)))
    print(
        f"\ndefault hardware, eps {np.asarray(eps)}: ok {ok}, std(e1) {std} N, "
        f"max requested {peak_request} A, max applied {peak_command} A"
    )
    assert np.all(ok)  # the 30 mA saturation bounds the loop: no divergence
    np.testing.assert_allclose(peak_command[1:], float(driver.limit), rtol=1e-12)
    assert np.all(peak_request[1:] > 1e3)  # the law asks for absurd currents
    assert std[1] > 2 * std[0]  # bang-bang chatter degrades tracking
    # both absurd eps values sit below EPS_FLOOR, so they are the same run
    assert np.array_equal(np.asarray(rollouts.states[1]), np.asarray(rollouts.states[2]))


EPS_BATCH = jnp.array([15000.0, 30000.0, 316.0, 1e-12, 1e-300])
GOOD = np.array([True, True, False, False, False])


@pytest.fixture(scope="module")
def free_batch():
    return jax.jit(jax.vmap(lambda e: _metrics(_rollout(e, FREE_DRIVER))))(EPS_BATCH)


def test_diverging_members_are_flagged(free_batch):
    ok = np.asarray(free_batch["ok"])
    failure_time = np.asarray(free_batch["failure_time"])
    print(
        f"\nunsaturated driver, eps {np.asarray(EPS_BATCH)}: ok {ok}, "
        f"failure_time {failure_time} s, std(e1) {np.asarray(free_batch['std_e1'])} N"
    )
    np.testing.assert_array_equal(ok, GOOD)
    assert np.all(np.isinf(failure_time[GOOD]))
    assert np.all(np.isfinite(failure_time[~GOOD]))
    assert 0.0 < failure_time[2] < HORIZON  # eps = 316: diverges mid-run
    np.testing.assert_array_equal(failure_time[3:], 0.0)  # absurd eps: the first sample
    for name, value in free_batch.items():
        assert np.all(np.isfinite(np.asarray(value)) | (name == "failure_time")), name


def test_good_members_equal_their_unbatched_runs(free_batch):
    single = jax.jit(lambda e: _metrics(_rollout(e, FREE_DRIVER)))
    rollout_single = jax.jit(lambda e: _rollout(e, FREE_DRIVER))
    batched_rollouts = jax.jit(jax.vmap(lambda e: _rollout(e, FREE_DRIVER)))(EPS_BATCH)
    for i in np.flatnonzero(GOOD):
        alone = single(EPS_BATCH[i])
        for name in ("std_e1", "mean_sq_e1", "max_force"):
            np.testing.assert_allclose(
                float(free_batch[name][i]), float(alone[name]), rtol=1e-12, err_msg=name
            )
        r = rollout_single(EPS_BATCH[i])
        # rounding-level agreement (vmap may fuse differently), relative to each state's scale
        scale = np.max(np.abs(np.asarray(r.states)), axis=0)
        err = np.max(np.abs(np.asarray(batched_rollouts.states[i]) - np.asarray(r.states)), axis=0)
        assert np.all(err <= 1e-12 * scale), err / scale


def test_masked_gradient_is_finite_and_ignores_bad_members():
    """grad of the mean over good members of mean(e1^2) w.r.t. the shared LQ gain."""

    def member_cost(lq_gain, eps):
        r = _rollout(eps, FREE_DRIVER, lq_gain)
        return jnp.mean(jarc.force_error(r) ** 2), r.ok

    def masked_mean(lq_gain, eps):
        costs, ok = jax.vmap(member_cost, in_axes=(None, 0))(lq_gain, eps)
        return jnp.sum(jnp.where(ok, costs, 0.0)) / jnp.sum(ok), ok

    grad_fn = jax.jit(jax.value_and_grad(masked_mean, has_aux=True))
    (value, ok), grad = grad_fn(GAINS.lq_gain, EPS_BATCH)
    np.testing.assert_array_equal(np.asarray(ok), GOOD)
    assert np.all(np.isfinite(np.asarray(grad))), grad
    (value_good, ok_good), grad_good = grad_fn(GAINS.lq_gain, EPS_BATCH[GOOD])
    assert np.all(np.asarray(ok_good))
    print(f"\nmasked grad {np.asarray(grad)} vs good-only grad {np.asarray(grad_good)}")
    np.testing.assert_allclose(float(value), float(value_good), rtol=1e-12)
    np.testing.assert_allclose(np.asarray(grad), np.asarray(grad_good), rtol=1e-10, atol=1e-14)
