"""Servo-valve cancellation and epsilon adaptation wrappers (seed 1, Sections 4.3-4.4)."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import high_frequency_force

import jarc


jax.config.update("jax_enable_x64", True)

HORIZON = 0.5


@pytest.fixture(scope="module")
def plant():
    return jarc.QuarterCar()


@pytest.fixture(scope="module")
def one(plant):
    return jarc.OneStateARC.from_plant(plant)


def test_states_are_explicit_modules(one):
    y = jnp.array([0.0, 0.0, 0.0, 0.0, 10.0])
    key = jax.random.key(0)
    for ctrl, state_type in [
        (one, jarc.extend.OneStateARCState),
        (jarc.ValveCancellation(one), jarc.extend.ValveCancellationState),
        (jarc.EpsilonAdaptation(one), jarc.extend.EpsilonAdaptationState),
    ]:
        g = ctrl.default_gains()
        state = ctrl.init(g, y, None)
        _, new_state, _ = ctrl.step(g, state, y, None, key)
        for s in (state, new_state):
            assert type(s) is state_type
            if state_type is not jarc.extend.OneStateARCState:
                assert type(s.inner) is jarc.extend.OneStateARCState
        assert jax.tree_util.tree_structure(new_state) == jax.tree_util.tree_structure(state)


def test_tustin_coefficients_match_continuous_filter(one):
    c = jarc.ValveCancellation(one)
    b0, b1, a1 = (float(v) for v in c.coefficients())
    assert (b0 + b1) / (1 + a1) == pytest.approx(1.0)  # DC gain 1
    assert (b0 - b1) / (1 - a1) == pytest.approx(3.0)  # Nyquist gain = speed-up


def test_cancellation_reduces_high_frequency_content(plant, one):
    key = jax.random.key(0)
    r1 = jarc.simulate(plant, one, one.default_gains(), jarc.SineRoad(), horizon=HORIZON, key=key)
    c = jarc.ValveCancellation(one)
    rc = jarc.simulate(plant, c, c.default_gains(), jarc.SineRoad(), horizon=HORIZON, key=key)
    assert bool(rc.ok)
    hf1, hfc = high_frequency_force(r1), high_frequency_force(rc)
    print(f"70-150 Hz force rms: one-state {hf1:.3f} N, with cancellation {hfc:.3f} N")
    assert hfc < hf1


def test_cancellation_flow_placement_and_two_state(plant):
    two = jarc.TwoStateARC.from_plant(plant)
    c = jarc.ValveCancellation(two, placement="flow")
    r = jarc.simulate(
        plant, c, c.default_gains(), jarc.SineRoad(), horizon=0.1, key=jax.random.key(0)
    )
    assert bool(r.ok)
    with pytest.raises(ValueError, match="placement"):
        jarc.ValveCancellation(two, placement="valve")


@pytest.fixture(scope="module")
def adapted(plant, one):
    ctrl = jarc.EpsilonAdaptation(one)
    r = jarc.simulate(
        plant,
        ctrl,
        ctrl.default_gains(),
        jarc.SineRoad(amplitude=0.05),
        horizon=HORIZON,
        key=jax.random.key(0),
    )
    return ctrl, r


def test_online_indicator_equals_offline(adapted):
    _, r = adapted
    online = np.asarray(r.signals["indicator"])
    offline = np.asarray(jarc.metrics.instability_indicator(r))
    np.testing.assert_allclose(online[20:], offline[20:], rtol=1e-9, atol=1e-9)


def test_epsilon_rises_when_indicator_exceeds_half_offset(adapted):
    _, r = adapted
    assert bool(r.ok)
    eps = np.asarray(r.signals["epsilon"])
    ind = np.asarray(r.signals["indicator"])
    print("eps every 0.05 s:", np.round(eps[::100]).tolist())
    assert eps[0] == 15000.0 and eps.max() > 15000.0
    assert np.all((eps >= 15000.0) & (eps <= 100000.0))
    up = (ind[:-1] > 5.0 + 1e-9) & (eps[:-1] < 100000.0)
    assert up.any()
    assert np.all(eps[1:][up] > eps[:-1][up])
    down = (ind[:-1] < 5.0 - 1e-9) & (eps[:-1] > 15000.0)
    assert np.all(eps[1:][down] < eps[:-1][down])


def test_adaptation_on_default_road_is_stable(plant, one):
    ctrl = jarc.EpsilonAdaptation(one)
    r = jarc.simulate(
        plant, ctrl, ctrl.default_gains(), jarc.SineRoad(), horizon=HORIZON, key=jax.random.key(0)
    )
    assert bool(r.ok)


def test_adaptation_wraps_two_state(plant):
    two = jarc.TwoStateARC.from_plant(plant)
    ctrl = jarc.EpsilonAdaptation(two)
    g = eqx.tree_at(lambda x: x.eps0, ctrl.default_gains(), 20000.0)
    state = ctrl.init(g, jnp.zeros(5), None)
    step = eqx.filter_jit(ctrl.step)
    _, _, sig = step(g, state, jnp.array([0.0, 0.0, 0.0, 0.0, 10.0]), None, jax.random.key(0))
    assert float(sig["epsilon"]) == 20000.0


def test_bad_input_raises(one):
    with pytest.raises(ValueError, match="window"):
        jarc.EpsilonAdaptation(one, window=1)
    with pytest.raises(ValueError, match="low must be < high"):
        jarc.EpsilonAdaptation(one, band=(150.0, 70.0))
    with pytest.raises(ValueError, match="Nyquist"):
        jarc.EpsilonAdaptation(jarc.OneStateARC.from_plant(jarc.QuarterCar(), sample_rate=250.0))
    ctrl = jarc.EpsilonAdaptation(one)
    g = eqx.tree_at(lambda x: (x.eps_min, x.eps_max), ctrl.default_gains(), (2e5, 1e5))
    with pytest.raises(ValueError, match="eps_min.*N\\^2/s"):
        ctrl.validate(g)
    with pytest.raises(ValueError, match="time_constant"):
        jarc.ValveCancellation(one, time_constant=-1.0).validate(one.default_gains())
    with pytest.raises(ValueError, match="OneStateARC or TwoStateARC.*EpsilonAdaptation"):
        jarc.ValveCancellation(jarc.EpsilonAdaptation(one), placement="flow")


def test_adaptation_needs_inner_gains_with_eps(one):
    nested = jarc.EpsilonAdaptation(jarc.EpsilonAdaptation(one))
    g = nested.default_gains()
    for call in (lambda: nested.validate(g), lambda: nested.init(g, jnp.zeros(5), None)):
        with pytest.raises(TypeError, match="eps11/eps12.*got EpsilonAdaptationGains"):
            call()


@pytest.mark.parametrize("wrapper", ["cancellation", "adaptation"])
def test_grad_finite_and_no_retrace(plant, one, wrapper):
    ctrl = jarc.ValveCancellation(one) if wrapper == "cancellation" else jarc.EpsilonAdaptation(one)
    road = jarc.SineRoad()

    @jax.jit
    @eqx.debug.assert_max_traces(max_traces=1)
    def loss(gains):
        r = jarc.simulate(plant, ctrl, gains, road, horizon=0.01, key=jax.random.key(1))
        return jnp.mean(jarc.force_error(r) ** 2)

    g = jax.tree_util.tree_map(jnp.asarray, ctrl.default_gains())
    grads = jax.grad(loss)(g)
    for leaf in jax.tree_util.tree_leaves(grads):
        assert np.all(np.isfinite(np.asarray(leaf)))
    if wrapper == "cancellation":
        assert float(grads.eps11) != 0.0
    else:
        # the adaptation drives the inner eps11/eps12: eps is tuned through eps0, eta1, ...
        assert float(grads.inner.eps11) == 0.0 and float(grads.inner.eps12) == 0.0
        assert float(grads.eps0) != 0.0 and float(grads.inner.p1) != 0.0
    p1 = (lambda x: x.p1) if wrapper == "cancellation" else (lambda x: x.inner.p1)
    # a strongly typed float64 like the converted defaults (a weak-typed jnp.array(150.0)
    # would be a different leaf type, hence a new trace)
    jax.grad(loss)(eqx.tree_at(p1, g, jnp.asarray(150.0, dtype=float)))
