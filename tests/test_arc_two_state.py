"""Two-state ARC (seed 1, Section 4.2; `docs/models/quarter_car.md#5-two-state-arc`)."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import high_frequency_force

import jarc


# the module fixture is expensive: its tests share one worker under `-n 2`


pytestmark = pytest.mark.xdist_group("arc_two_state")


jax.config.update("jax_enable_x64", True)

HORIZON = 0.5


@pytest.fixture(scope="module")
def plant():
    return jarc.QuarterCar()


@pytest.fixture(scope="module")
def rollouts(plant):
    one = jarc.OneStateARC.from_plant(plant)
    two = jarc.TwoStateARC.from_plant(plant)
    key = jax.random.key(0)
    r1 = jarc.simulate(plant, one, one.default_gains(), jarc.SineRoad(), horizon=HORIZON, key=key)
    r2 = jarc.simulate(plant, two, two.default_gains(), jarc.SineRoad(), horizon=HORIZON, key=key)
    return r1, r2


def test_defaults(plant):
    ctrl = jarc.TwoStateARC.from_plant(plant)
    g = ctrl.default_gains()
    assert float(g.p2) == 400.0 and float(g.delta) == 1e6 and float(g.eps2) == 15000.0
    assert float(g.valve_time_constant) == pytest.approx(0.0046)
    assert float(g.one_state.theta1_hat0) == pytest.approx(0.95 * float(plant.theta1))
    assert ctrl.model.rel_acceleration_bound == pytest.approx(414 * 0.1 * np.pi / 40)


def test_state_is_an_explicit_module(plant):
    ctrl = jarc.TwoStateARC.from_plant(plant)
    g = ctrl.default_gains()
    y = jnp.array([0.0, 0.0, 0.0, 0.0, 10.0])
    state = ctrl.init(g, y, None)
    _, new_state, _ = ctrl.step(g, state, y, None, jax.random.key(0))
    assert type(state) is type(new_state) is jarc.extend.TwoStateARCState
    assert float(state.spool) == 0.0 and state.filter.shape == (2,)
    # the estimate follows the commanded current through the ZOH of Eq. (4.2)
    assert float(new_state.spool) != 0.0


def test_alpha1_partials_match_finite_differences(plant):
    ctrl = jarc.TwoStateARC.from_plant(plant)
    g = ctrl.default_gains()
    point = (
        jnp.array(120.0),
        jnp.array(0.3),
        jnp.array(80.0),
        jnp.array(2.5e4),
        g.one_state.theta1_hat0,
    )
    auto = jax.jacfwd(lambda *a: ctrl.virtual_control(g, *a), argnums=(0, 1, 2, 3, 4))(*point)
    for i, step in enumerate([1e-3, 1e-6, 1e-3, 1e-1, 1e4]):
        up = list(point)
        dn = list(point)
        up[i] = up[i] + step
        dn[i] = dn[i] - step
        fd = (ctrl.virtual_control(g, *up) - ctrl.virtual_control(g, *dn)) / (2 * step)
        np.testing.assert_allclose(float(auto[i]), float(fd), rtol=1e-6, atol=1e-14)


def test_relative_acceleration_matches_plant(plant):
    ctrl = jarc.TwoStateARC.from_plant(plant)
    y = jnp.array([0.003, -0.2, 0.01, 0.1, 300.0, 1e-4])
    dy = plant.vector_field(0.0, y, jnp.array([0.0, 0.0, 0.0]))
    assert float(ctrl.model.relative_acceleration(y[:4], y[4])) == pytest.approx(
        float(dy[3] - dy[1]), rel=1e-12
    )


def test_closed_loop_stable_and_tracks(rollouts):
    r1, r2 = rollouts
    assert bool(r2.ok)
    for name in [
        "force_demand",
        "filtered_force_demand",
        "filtered_force_demand_rate",
        "force_error",
        "flow_command",
        "z2",
    ]:
        assert r2.signals[name].shape == r2.ts.shape
    std1 = float(jnp.std(jarc.force_error(r1)))
    std2 = float(jnp.std(jarc.force_error(r2)))
    print(f"force error std: one-state {std1:.1f} N, two-state {std2:.1f} N")
    assert std2 < std1


@pytest.mark.xfail(
    strict=True,
    reason="measured: at the default gains (delta=1e6, eps2=15000, p2=400) the two-state "
    "ARC has MORE 70-150 Hz force content than the one-state ARC (robust gain of step 2 large "
    "compared with the 2 kHz rate, current saturates); the paper's Fig. 8 claim is not reproduced",
)
def test_two_state_less_high_frequency_force(rollouts):
    r1, r2 = rollouts
    hf1, hf2 = high_frequency_force(r1), high_frequency_force(r2)
    print(f"70-150 Hz force rms: one-state {hf1:.3f} N, two-state {hf2:.3f} N")
    assert hf2 < hf1


def test_grad_finite_and_no_retrace(plant):
    ctrl = jarc.TwoStateARC.from_plant(plant)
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
    assert float(jnp.abs(grads.p2)) > 0
    g2 = eqx.tree_at(
        lambda x: (x.p2, x.delta, x.eps2),
        g,
        tuple(jnp.asarray(v, dtype=float) for v in (300.0, 2e6, 3e4)),
    )
    jax.grad(loss)(g2)


def test_validate_rejects_bad_gains(plant):
    ctrl = jarc.TwoStateARC.from_plant(plant)
    g = eqx.tree_at(lambda x: x.p2, ctrl.default_gains(), -1.0)
    with pytest.raises(ValueError, match="p2.*1/s"):
        ctrl.validate(g)
    g = eqx.tree_at(lambda x: x.valve_time_constant, ctrl.default_gains(), 0.0)
    with pytest.raises(ValueError, match="valve_time_constant"):
        jarc.simulate(plant, ctrl, g, jarc.SineRoad(), horizon=0.01, key=jax.random.key(0))
