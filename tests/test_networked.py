"""NetworkedController (Eq. 36 actuator hold over a lossy network), its statistics, bad input."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jarc
from jarc import NetworkedController
from jarc.metrics import inter_event_times, network_summary
from jarc.signals import LoadForce
from jarc.studies.cylinder import CylinderSetup, initial_state, make_driver, make_reference


def _rollout(network, trigger=None, ack=False, horizon=0.4, key=0):
    trigger = jarc.AdjustableTrigger() if trigger is None else trigger
    plant = jarc.SingleRodCylinder.true_plant()
    ref, load = make_reference(2), LoadForce()
    ctrl = NetworkedController(jarc.CylinderARC(trigger=trigger), network, ack=ack)
    return jarc.simulate(
        plant,
        ctrl,
        jarc.CylinderARCGains.exp2("tamed"),
        load,
        horizon=horizon,
        key=jax.random.key(key),
        sensor=jarc.SensorChain.ideal((0, 1, 2, 3)),
        driver=make_driver(),
        reference=ref,
        y0=initial_state(plant, ref, load),
    )


@pytest.fixture(scope="module")
def lossy():
    # 100 Hz cap: a time-triggered law (1 kHz) loses ~90 % of its packets.
    return _rollout(jarc.RateCap(max_rate=100.0, rate_window=0.1), trigger=jarc.TimeTrigger())


def test_held_value_is_the_last_delivered(lossy):
    sig = {k: np.asarray(v) for k, v in lossy.signals.items()}
    sent_value = sig["command"]  # the inner controller's sent value after each sample
    delivered = sig["delivered"].astype(bool)
    expected, held = np.zeros_like(sent_value), 0.0
    for k in range(sent_value.size):
        if delivered[k]:
            held = sent_value[k]
        expected[k] = held
    assert delivered.sum() < 0.5 * delivered.size  # the cap bites
    np.testing.assert_array_equal(sig["held_command"], expected)
    applied = np.clip(expected, -10.0, 10.0)
    np.testing.assert_array_equal(np.asarray(lossy.commands[:, 0]), applied)


def test_drops_are_counted(lossy):
    sig = {
        k: np.asarray(v).astype(bool)
        for k, v in lossy.signals.items()
        if k in ("transmit", "delivered", "dropped")
    }
    np.testing.assert_array_equal(sig["dropped"], sig["transmit"] & ~sig["delivered"])
    s = network_summary(lossy.signals["transmit"], lossy.signals["delivered"], 1e-3)
    assert int(s["drops"]) == int(sig["dropped"].sum()) > 0
    assert int(s["transmissions"]) == sig["transmit"].size  # time-triggered: every sample
    assert int(s["deliveries"]) == int(sig["delivered"].sum())


def test_ack_changes_the_trigger_reference():
    inner = jarc.CylinderARC(trigger=jarc.AbsoluteThresholdTrigger.c1())
    gains = jarc.CylinderARCGains.exp1("tamed")
    plant = jarc.SingleRodCylinder()
    y = plant.equilibrium_state(-0.15)
    ref = tuple(jnp.asarray(r) for r in make_reference(1)(0.5))
    outs = {}
    for ack in (False, True):
        ctrl = NetworkedController(inner, jarc.IdealNetwork(), ack=ack)
        state = ctrl.init(gains, y, ref)
        # controller believes it sent 1 V, the actuator holds -1 V (a dropped packet)
        state = eqx.tree_at(
            lambda s: (
                s.inner.trigger.sent_command,
                s.inner.trigger.num_transmissions,
                s.actuator_command,
            ),
            state,
            (jnp.asarray(1.0), jnp.asarray(3, dtype=jnp.int32), jnp.asarray(-1.0)),
        )
        _, _, sig = ctrl.step(gains, state, y, ref, jax.random.key(0))
        outs[ack] = sig
    mu = float(outs[False]["mu"])
    assert float(outs[False]["trigger_error"]) == pytest.approx(1.0 - mu)
    assert float(outs[True]["trigger_error"]) == pytest.approx(-1.0 - mu)


def test_the_network_occupation_reaches_the_trigger():
    """The trigger's epsilon_j (Eq. 37) follows the occupation the network reports, latched at
    the events: 20 % before 0.1 s, 80 % after; the network state is a `NetworkState`."""
    schedule = jarc.signals.OccupationSchedule((0.0, 0.1), (20.0, 80.0))
    r = _rollout(jarc.IdealNetwork(occupation_schedule=schedule), horizon=0.2)
    occupation = np.asarray(r.signals["occupation"])
    epsilon = np.asarray(r.signals["epsilon"])
    transmit = np.asarray(r.signals["transmit"], dtype=bool)
    t = np.asarray(r.ts)
    np.testing.assert_array_equal(occupation, np.where(t >= 0.1 - 1e-12, 80.0, 20.0))
    switch = np.nonzero(transmit & (t >= 0.1 - 1e-12))[0][0]  # first event at 80 %
    np.testing.assert_allclose(epsilon[:switch], 0.2)
    np.testing.assert_allclose(epsilon[switch:], 0.8)
    ctrl = NetworkedController(jarc.CylinderARC(trigger=jarc.AdjustableTrigger()))
    state = ctrl.init(jarc.CylinderARCGains.exp2(), None, None)
    assert isinstance(state.network, jarc.extend.NetworkState)
    assert isinstance(state.inner.trigger, jarc.extend.TriggerState)


def test_inter_event_statistics_match_numpy():
    rng = np.random.default_rng(0)
    flags = rng.random(5000) < 0.07
    flags[:3] = [True, True, False]
    dt = 1e-3
    s = {k: float(v) for k, v in network_summary(jnp.asarray(flags), None, dt).items()}
    gaps = np.diff(np.nonzero(flags)[0]) * dt
    assert s["transmissions"] == flags.sum() and s["drops"] == 0
    assert s["inter_event_min_s"] == pytest.approx(gaps.min())
    assert s["inter_event_mean_s"] == pytest.approx(gaps.mean())
    assert s["inter_event_p1_s"] == pytest.approx(np.percentile(gaps, 1.0))
    assert s["transmissions_per_s"] == pytest.approx(flags.sum() / 5.0)
    # masked: intervals whose closing event lies in the second half
    mask = np.arange(5000) >= 2500
    sm = network_summary(jnp.asarray(flags), None, dt, jnp.asarray(mask))
    idx = np.nonzero(flags)[0]
    closing = idx[1:] >= 2500
    assert float(sm["inter_event_mean_s"]) == pytest.approx(gaps[closing].mean())
    # vmappable
    batch = jax.vmap(lambda f: network_summary(f, None, dt)["inter_event_min_s"])(
        jnp.stack([jnp.asarray(flags), jnp.asarray(flags[::-1])])
    )
    assert np.allclose(np.asarray(batch), gaps.min())
    assert np.isnan(np.asarray(inter_event_times(jnp.asarray(flags), dt))[0])


def _raises(fn, *words):
    with pytest.raises(ValueError) as info:
        fn()
    for w in words:
        assert w in str(info.value), (w, str(info.value))


def test_bad_input_names_field_value_and_unit():
    g = jarc.CylinderARCGains.exp2()
    _raises(lambda: jarc.signals.OccupationSchedule((0.0,), (120.0,)), "occupation", "120", "%")
    ctrl = jarc.CylinderARC()
    y = jarc.SingleRodCylinder().equilibrium_state(0.0)
    ref = (0.0, 0.0, 0.0, 0.0)
    state = ctrl.init(g, y, ref)
    _raises(lambda: ctrl.step(g, state, y, ref, None, occupation=-5.0), "occupation", "-5", "%")
    _raises(lambda: jarc.RateCap(max_rate=0.0), "max_rate", "0", "updates/s")
    _raises(lambda: jarc.RateCap(max_rate=-3.0), "max_rate", "-3", "updates/s")
    bad_bounds = eqx.tree_at(lambda x: x.theta_min, g, g.theta_min.at[1].set(5.0))
    _raises(bad_bounds.validate, "theta_min", "5.0", "1/s")
    bad_hat = eqx.tree_at(lambda x: x.theta_hat0, g, g.theta_hat0.at[4].set(3e9))
    _raises(bad_hat.validate, "theta_hat0", "3000000000", "Pa")
    et = jarc.CylinderARC(trigger=jarc.AdjustableTrigger())
    for sigma in (0.0, 1.0, 1.5):
        _raises(
            lambda: et.validate(eqx.tree_at(lambda x: x.trigger.sigma, g, sigma)),
            "sigma",
            repr(sigma),
            "dimensionless",
        )
    _raises(lambda: eqx.tree_at(lambda x: x.trigger.m, g, 0.0).validate(), "trigger.m", "0", "V")
    _raises(
        lambda: eqx.tree_at(lambda x: x.trigger.m, g, -0.1).validate(), "trigger.m", "-0.1", "V"
    )
    bad_gamma = eqx.tree_at(lambda x: x.Gamma, g, g.Gamma.at[2].set(-1e-3))
    _raises(bad_gamma.validate, "Gamma", "-1.e-03", "theta_i/(s tau_i)")
    plant = jarc.SingleRodCylinder.true_plant()
    _raises(lambda: plant.check_state(jnp.array([0.3, 0.0, 1e6, 1e6])), "position", "0.3", "m")
    _raises(
        lambda: plant.check_state(jnp.array([0.0, 0.0, 4.5e6, 1e6])),
        "chamber_1_pressure",
        "4500000",
        "Pa",
    )
    _raises(
        lambda: plant.check_state(jnp.array([0.0, 0.0, 1e6, -1.0])),
        "chamber_2_pressure",
        "-1.0",
        "Pa",
    )
    plant.check_state(plant.equilibrium_state(0.1))  # a good state passes
    _raises(
        lambda: NetworkedController(ctrl, jarc.RateCap(sample_period=1e-4)),
        "sample_period",
        "0.0001",
        "s",
    )
    _raises(lambda: CylinderSetup(rate_cap=0.0), "rate_cap", "updates/s")
    _raises(lambda: CylinderSetup(exp2_occupation=150.0), "exp2_occupation", "150", "%")


def test_the_controller_says_whether_its_events_are_differentiable():
    # what the scenario's metrics ask (the rate's derivative) instead of looking into the wrapper
    relaxed = jarc.AdjustableTrigger(relaxation=jarc.control.SigmoidRelaxation(5e-3))
    for trigger, expected in [
        (jarc.TimeTrigger(), False),
        (jarc.AdjustableTrigger(), False),
        (jarc.AbsoluteThresholdTrigger.c1(), False),
        (relaxed, True),
        (jarc.AbsoluteThresholdTrigger.c2(jarc.control.SigmoidRelaxation(5e-3)), True),
    ]:
        assert trigger.differentiable_events is expected
        inner = jarc.CylinderARC(trigger=trigger)
        assert inner.differentiable_events is expected
        assert jarc.NetworkedController(inner).differentiable_events is expected
    assert jarc.OneStateARC.from_plant(jarc.QuarterCar()).differentiable_events is False
