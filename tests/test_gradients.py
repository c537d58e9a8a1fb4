"""Gradients of a closed-loop rollout cost against central finite differences (float64).

Cost: mean of e1^2 = (F_a - F_d')^2 over a 0.25 s rollout (500 samples at 2 kHz) of the default
quarter car + one-state ARC on `SineRoad()` (0.01 m, 5 Hz); sensor noise on with a fixed key,
sensor quantisation off, DAC off (both are piecewise constant: finite differences would see their
steps, autodiff their straight-through derivative), saturation on but not reached (max requested
current 10.8 mA < 30 mA, checked).

Differentiated: `ARCGains.p1`, `ARCGains.eps11`, `ARCGains.lq_gain[0]` and `[3]`, and two plant
parameters, `QuarterCar.bulk_modulus` and `QuarterCar.sprung_mass` (the controller's model is
kept at the nominal plant, so these are plant-uncertainty sensitivities).

FD step: relative step h = 1e-5 |x|, chosen by the sweep 1e-3 ... 1e-7 (measured: at 1e-3 and 1e-4
the p1 / lq_gain differences straddle kinks of the valve law (sign of x_sp and u_d) and are off by
up to 1.4e-3; 1e-5 gives <= 2e-9 for all six; 1e-6 and 1e-7 lose digits to round-off, up to 8e-8).
The test repeats the sweep over {1e-4, 1e-5, 1e-6}, prints it and asserts at 1e-5.
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jarc


# the module fixture is expensive: its tests share one worker under `-n 2`
pytestmark = pytest.mark.xdist_group("gradients")


HORIZON = 0.25  # s
FD_STEP = 1e-5  # relative
FD_SWEEP = (1e-4, 1e-5, 1e-6)
KEY = jax.random.key(1)

PLANT = jarc.QuarterCar()
CTRL = jarc.OneStateARC.from_plant(PLANT)
GAINS = CTRL.default_gains()
SENSOR = jarc.SensorChain.quarter_car(quantize=False)
DRIVER = jarc.CurrentDriver(dac=False)
ROAD = jarc.SineRoad()


def rollout(gains, plant, road=ROAD, key=KEY, adjoint=None):
    return jarc.simulate(
        plant,
        CTRL,
        gains,
        road,
        horizon=HORIZON,
        key=key,
        sensor=SENSOR,
        driver=DRIVER,
        adjoint=adjoint,
    )


def cost(gains, plant, adjoint=None):
    return jnp.mean(jarc.force_error(rollout(gains, plant, adjoint=adjoint)) ** 2)


cost_jit = jax.jit(cost)
grad_jit = jax.jit(jax.grad(cost, argnums=(0, 1)))


@pytest.fixture(scope="module")
def gradients():
    return grad_jit(GAINS, PLANT)


def _set_gain(name, index=None):
    if index is None:
        return lambda x: (eqx.tree_at(lambda g: getattr(g, name), GAINS, x), PLANT)
    return lambda x: (
        eqx.tree_at(lambda g: g.lq_gain, GAINS, GAINS.lq_gain.at[index].set(x)),
        PLANT,
    )


def _set_plant(name):
    return lambda x: (GAINS, eqx.tree_at(lambda p: getattr(p, name), PLANT, x))


CASES = {
    "p1": (_set_gain("p1"), GAINS.p1, lambda gg, gp: gg.p1),
    "eps11": (_set_gain("eps11"), GAINS.eps11, lambda gg, gp: gg.eps11),
    "lq_gain[0]": (_set_gain("lq_gain", 0), float(GAINS.lq_gain[0]), lambda gg, gp: gg.lq_gain[0]),
    "lq_gain[3]": (_set_gain("lq_gain", 3), float(GAINS.lq_gain[3]), lambda gg, gp: gg.lq_gain[3]),
    "bulk_modulus": (
        _set_plant("bulk_modulus"),
        PLANT.bulk_modulus,
        lambda gg, gp: gp.bulk_modulus,
    ),
    "sprung_mass": (_set_plant("sprung_mass"), PLANT.sprung_mass, lambda gg, gp: gp.sprung_mass),
}


def test_operating_point_is_unsaturated():
    r = rollout(GAINS, PLANT)
    assert bool(r.ok)
    peak = float(jnp.max(jnp.abs(r.requested_commands)))
    print(f"\nmax |requested current| = {peak * 1e3:.2f} mA (limit 30 mA)")
    assert peak < float(DRIVER.limit)


@pytest.mark.parametrize("name", list(CASES))
def test_grad_matches_central_differences(name, gradients):
    setter, x0, pick = CASES[name]
    ad = float(pick(*gradients))
    assert np.isfinite(ad) and ad != 0.0
    errors = {}
    for rel in FD_SWEEP:
        h = rel * abs(float(x0))
        fd = float((cost_jit(*setter(x0 + h)) - cost_jit(*setter(x0 - h))) / (2 * h))
        errors[rel] = abs(fd - ad) / abs(ad)
    print(f"\n{name}: autodiff {ad:.10e}; FD relative errors by step {errors}")
    assert errors[FD_STEP] <= 1e-4, errors


def test_vmap_grad_equals_stacked_grads():
    eps = jnp.array([8000.0, 15000.0, 30000.0, 60000.0])

    def with_eps(e):
        return eqx.tree_at(lambda g: (g.eps11, g.eps12), GAINS, (e, e))

    grad_gains = jax.grad(cost)
    batched = jax.jit(jax.vmap(lambda e: grad_gains(with_eps(e), PLANT)))(eps)
    singles = [grad_jit(with_eps(e), PLANT)[0] for e in eps]
    stacked = jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *singles)
    for b, s in zip(jax.tree_util.tree_leaves(batched), jax.tree_util.tree_leaves(stacked)):
        np.testing.assert_allclose(np.asarray(b), np.asarray(s), rtol=1e-10, atol=1e-300)
    # the members really differ
    assert len(set(np.asarray(batched.eps11).tolist())) == len(eps)


def test_jit_equals_eager():
    eager = cost(GAINS, PLANT)
    jitted = cost_jit(GAINS, PLANT)
    print(f"\neager {float(eager)!r} vs jit {float(jitted)!r}")
    np.testing.assert_allclose(float(jitted), float(eager), rtol=1e-12)


def test_jvp_matches_grad(gradients):
    """Forward mode works through the rollout (with `jarc.AutodiffAdjoint()`: the default discrete
    adjoint is reverse-only) and agrees with reverse mode on a mixed tangent."""
    zeros = lambda tree: jax.tree_util.tree_map(lambda x: jnp.zeros_like(jnp.asarray(x)), tree)
    tg = eqx.tree_at(
        lambda g: (g.p1, g.eps11, g.lq_gain),
        zeros(GAINS),
        (1.0, 10.0, jnp.array([100.0, 0.0, 0.0, 10.0])),
    )
    tp = eqx.tree_at(lambda p: p.bulk_modulus, zeros(PLANT), 1e5)
    forward = lambda g, p: cost(g, p, adjoint=jarc.AutodiffAdjoint())  # noqa: E731
    primal, tangent = jax.jit(lambda g, p, tg, tp: jax.jvp(forward, (g, p), (tg, tp)))(
        GAINS, PLANT, tg, tp
    )
    gg, gp = gradients
    expected = (
        gg.p1 * 1.0 + gg.eps11 * 10.0 + gg.lq_gain[0] * 100.0 + gg.lq_gain[3] * 10.0
    ) + gp.bulk_modulus * 1e5
    np.testing.assert_allclose(float(primal), float(cost_jit(GAINS, PLANT)), rtol=1e-12)
    np.testing.assert_allclose(float(tangent), float(expected), rtol=1e-9)


def test_no_recompilation_when_numbers_change():
    # Numeric fields are float64 array leaves (constructors convert Python numbers); a value
    # swapped in with `eqx.tree_at` is given as an array too, since a bare Python float is a
    # weakly typed leaf of another type, which is a new trace by JAX's rules.
    f64 = lambda x: np.asarray(x, dtype=float)

    @jax.jit
    @eqx.debug.assert_max_traces(max_traces=1)
    def run(gains, road, plant):
        return jnp.mean(jarc.force_error(rollout(gains, plant, road)) ** 2)

    values = [
        run(GAINS, ROAD, PLANT),
        run(eqx.tree_at(lambda g: g.p1, GAINS, f64(150.0)), ROAD, PLANT),
        run(
            eqx.tree_at(lambda g: (g.lq_gain, g.eps11), GAINS, (GAINS.lq_gain * 1.1, f64(2e4))),
            ROAD,
            PLANT,
        ),
        run(GAINS, jarc.SineRoad(amplitude=0.005), PLANT),
        run(GAINS, jarc.SineRoad(amplitude=0.02, frequency=3.0), PLANT),
        run(GAINS, ROAD, eqx.tree_at(lambda p: p.bulk_modulus, PLANT, f64(5e7))),
        run(GAINS, ROAD, jarc.QuarterCar(sprung_mass=260.0, tyre_stiffness=1.2e5)),
    ]
    values = np.asarray(values)
    assert np.all(np.isfinite(values))
    assert len(set(values.tolist())) == len(values)  # every call computed something new


def test_equinox_filters_see_every_numeric_field():
    """Numeric fields are array leaves, so `eqx.filter_grad` differentiates them and
    `eqx.filter_jit` traces them (a Python-float field would be static for both)."""
    leaves = jax.tree_util.tree_leaves(eqx.filter(PLANT, eqx.is_inexact_array))
    assert len(leaves) == len(jax.tree_util.tree_leaves(PLANT))
    grads = eqx.filter_grad(lambda g: cost(g, PLANT))(GAINS)
    assert grads.p1 is not None and np.isfinite(float(grads.p1))
