"""The discrete adjoint of FusedRK4 (`adjoint=jarc.DiscreteAdjoint()`, the default for the
quarter car).

References are independent of the code under test: JAX reverse-mode autodiff of the same
scheme (`integrate_fixed` with `FusedRK4`, and `adjoint=jarc.AutodiffAdjoint()` in
`simulate`), and the
autodiff VJP of the vector field for the hand-written `QuarterCar.vector_field_vjp`.
"""

import diffrax
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import max_relative_error

import jarc


def test_quarter_car_vjp_matches_autodiff():
    """Random states, including x_sp = 0 (sign kink) and a force beyond A_p P_s (pressure drop
    <= 0, where the flow and its derivative are clamped to 0)."""
    plant = jarc.QuarterCar()
    rng = np.random.default_rng(0)
    scale = np.array([0.01, 0.3, 0.02, 0.3, 2000.0, 5e-4])
    cases = {"random": 0, "spool zero": 0, "drop <= 0": 0}
    worst = dict.fromkeys(cases, 0.0)
    hand_vjp = jax.jit(lambda y, u, v: plant.vector_field_vjp(0.0, y, u, v))
    auto_vjp = jax.jit(
        lambda y, u, v: jarc.extend.AbstractPlant.vector_field_vjp(plant, 0.0, y, u, v)
    )
    for trial in range(60):
        y = rng.normal(size=6) * scale
        kind = ("random", "spool zero", "drop <= 0")[trial % 3]
        if kind == "spool zero":
            y[5] = 0.0
        elif kind == "drop <= 0":
            y[4] = np.sign(y[5]) * float(plant.max_force) * rng.uniform(1.01, 1.5)
        u = rng.normal(size=3) * np.array([0.01, 0.01, 0.3])
        v = rng.normal(size=6)
        hand, auto = hand_vjp(y, u, v), auto_vjp(y, u, v)
        for h, a in zip(hand, auto):
            worst[kind] = max(worst[kind], max_relative_error(h, a))
    print(f"\nQuarterCar.vector_field_vjp vs autodiff, worst relative: {worst}")
    assert jarc.QuarterCar.has_hand_written_vjp()
    assert max(worst.values()) <= 1e-13


class _Duffing(jarc.extend.AbstractPlant):
    """A forced Duffing oscillator with a hand-written VJP, to test the adjoint apart from the
    quarter car: x'' = -c x' - k x - a x^3 + b u cos(w t)."""

    stiffness: jax.Array
    cubic: jax.Array
    damping: float = 0.3
    gain: float = 2.0
    omega: float = 5.0
    state_names = ("x", "v")
    input_names = ("u",)
    num_commands = 1

    def vector_field(self, t, y, u):
        x, v = y[0], y[1]
        force = self.gain * u[0] * jnp.cos(self.omega * t)
        return jnp.stack([v, -self.damping * v - self.stiffness * x - self.cubic * x**3 + force])

    def vector_field_vjp(self, t, y, u, g):
        x = y[0]
        y_bar = jnp.stack(
            [-(self.stiffness + 3.0 * self.cubic * x**2) * g[1], g[0] - self.damping * g[1]]
        )
        u_bar = jnp.stack([self.gain * jnp.cos(self.omega * t) * g[1]])
        return y_bar, u_bar

    def outputs(self, t, y, u):
        return {}

    def envelope_ok(self, y):
        return jnp.all(jnp.isfinite(y))

    def check_state(self, y):
        pass  # any finite state

    def validate(self):
        pass


def _duffing_parts(plant):
    def vf(p, t, y, args):
        return p.vector_field(t, y, args)

    def vjp(p, t, y, args, g):
        return p.vector_field_vjp(t, y, args, g)

    return vf, vjp


@pytest.mark.parametrize("substeps", [1, 7])
def test_rk4_adjoint_equals_autodiff_of_the_same_scheme(substeps):
    """State, held input and parameter cotangents, with a time-dependent field and t0 != 0."""
    plant = _Duffing(stiffness=jnp.asarray(4.0), cubic=jnp.asarray(1.5))
    vf, vjp = _duffing_parts(plant)
    t0, dt = jnp.asarray(0.37), 0.013
    y0, u = jnp.array([0.4, -0.2]), jnp.array([0.8])
    weights = jnp.array([1.3, -0.7])

    def adjoint_cost(p, y0, u):
        y1 = jarc.extend.rk4_adjoint_integrate(vf, vjp, dt, substeps, p, t0, y0, u)
        return jnp.sum(weights * y1**2)

    def autodiff_cost(p, y0, u):
        term = diffrax.ODETerm(lambda t, y, a: p.vector_field(t, y, a))
        y1 = jarc.extend.integrate_fixed(jarc.extend.FusedRK4(), term, t0, dt, y0, u, substeps)
        return jnp.sum(weights * y1**2)

    args = (plant, y0, u)
    va, ga = jax.jit(jax.value_and_grad(adjoint_cost, argnums=(0, 1, 2)))(*args)
    vr, gr = jax.jit(jax.value_and_grad(autodiff_cost, argnums=(0, 1, 2)))(*args)
    np.testing.assert_allclose(float(va), float(vr), rtol=1e-15)
    errors = {
        "stiffness": max_relative_error(ga[0].stiffness, gr[0].stiffness),
        "cubic": max_relative_error(ga[0].cubic, gr[0].cubic),
        "y0": max_relative_error(ga[1], gr[1]),
        "u": max_relative_error(ga[2], gr[2]),
    }
    print(f"\nsubsteps {substeps}: adjoint vs autodiff relative errors {errors}")
    assert max(errors.values()) <= 1e-13
    # only the state differentiated (parameters closed over): same state cotangent
    grad_y0 = jax.jit(jax.grad(lambda y: adjoint_cost(plant, y, u)))
    np.testing.assert_allclose(np.asarray(grad_y0(y0)), np.asarray(gr[1]), rtol=1e-13)
    # vmapped over the initial state
    ys = jnp.stack([y0, 2.0 * y0, -y0])
    batched = jax.jit(jax.vmap(jax.grad(lambda y: adjoint_cost(plant, y, u))))(ys)
    reference = jax.jit(jax.grad(lambda y: autodiff_cost(plant, y, u)))
    singles = jnp.stack([reference(y) for y in ys])
    np.testing.assert_allclose(np.asarray(batched), np.asarray(singles), rtol=1e-13)


def _duffing_costs(substeps=3, dt=0.013):
    """`(adjoint, autodiff)` costs of one interval as functions of (stiffness, t0, y0, u)."""
    weights = jnp.array([1.3, -0.7])

    def adjoint_cost(k, t0, y0, u):
        params = _Duffing(stiffness=k, cubic=jnp.asarray(1.5))
        vf, vjp = _duffing_parts(params)
        y1 = jarc.extend.rk4_adjoint_integrate(vf, vjp, dt, substeps, params, t0, y0, u)
        return jnp.sum(weights * y1**2)

    def autodiff_cost(k, t0, y0, u):
        p = _Duffing(stiffness=k, cubic=jnp.asarray(1.5))
        term = diffrax.ODETerm(lambda t, y, a: p.vector_field(t, y, a))
        return jnp.sum(
            weights
            * jarc.extend.integrate_fixed(jarc.extend.FusedRK4(), term, t0, dt, y0, u, substeps)
            ** 2
        )

    return adjoint_cost, autodiff_cost


@pytest.mark.parametrize("batched", ["y0", "u", "params", "t0", "y0 u", "all"])
def test_rk4_adjoint_under_vmap(batched):
    """The adjoint's batch-last `vmap` rule, for each set of batched operands: values and the
    cotangents of (stiffness, y0, u) equal autodiff of the same scheme member by member."""
    adjoint_cost, autodiff_cost = _duffing_costs()
    n = 3
    members = {
        "params": jnp.array([4.0, 2.5, 7.0]),
        "t0": jnp.array([0.37, 0.0, 1.1]),
        "y0": jnp.array([[0.4, -0.2], [0.8, 0.1], [-0.3, 0.5]]),
        "u": jnp.array([[0.8], [-0.4], [1.7]]),
    }
    shared = {
        "params": jnp.asarray(4.0),
        "t0": jnp.asarray(0.37),
        "y0": members["y0"][0],
        "u": members["u"][0],
    }
    names = ("params", "t0", "y0", "u")
    on = set(names) if batched == "all" else set(batched.split())
    operands = [members[k] if k in on else shared[k] for k in names]
    axes = tuple(0 if k in on else None for k in names)
    value_grad = jax.value_and_grad(adjoint_cost, argnums=(0, 2, 3))
    values, grads = jax.jit(jax.vmap(value_grad, in_axes=axes))(*operands)
    reference = jax.jit(jax.value_and_grad(autodiff_cost, argnums=(0, 2, 3)))
    for m in range(n):
        member = [members[k][m] if k in on else shared[k] for k in names]
        v, g = reference(*member)
        np.testing.assert_allclose(float(values[m]), float(v), rtol=1e-14)
        for got, want in zip(grads, g):
            np.testing.assert_allclose(np.asarray(got[m]), np.asarray(want), rtol=1e-12, atol=1e-15)
    # an unbatched parameter's cotangent through a batch: the sum of the members'
    if "params" not in on:
        total = jax.jit(
            jax.grad(lambda k: jnp.sum(jax.vmap(adjoint_cost, in_axes=axes)(k, *operands[1:])))
        )(shared["params"])
        want = sum(
            reference(
                shared["params"], *[members[k][m] if k in on else shared[k] for k in names[1:]]
            )[1][0]
            for m in range(n)
        )
        np.testing.assert_allclose(float(total), float(want), rtol=1e-12)


def test_rk4_adjoint_under_nested_vmap():
    """vmap over initial states of vmap over inputs (the rule runs at the inner level; the outer
    level batches its body): values and state cotangents equal autodiff member by member."""
    adjoint_cost, autodiff_cost = _duffing_costs()
    k, t0 = jnp.asarray(4.0), jnp.asarray(0.2)
    ys = jnp.array([[0.4, -0.2], [0.8, 0.1]])
    us = jnp.array([[0.8], [-0.4], [1.7]])
    value_grad = jax.value_and_grad(adjoint_cost, argnums=(2, 3))
    inner = jax.vmap(value_grad, in_axes=(None, None, None, 0))
    values, (gy, gu) = jax.jit(jax.vmap(inner, in_axes=(None, None, 0, None)))(k, t0, ys, us)
    reference = jax.jit(jax.value_and_grad(autodiff_cost, argnums=(2, 3)))
    for i in range(2):
        for j in range(3):
            v, (ry, ru) = reference(k, t0, ys[i], us[j])
            np.testing.assert_allclose(float(values[i, j]), float(v), rtol=1e-14)
            np.testing.assert_allclose(np.asarray(gy[i, j]), np.asarray(ry), rtol=1e-12)
            np.testing.assert_allclose(np.asarray(gu[i, j]), np.asarray(ru), rtol=1e-12)


PLANT = jarc.QuarterCar()
KEY = jax.random.key(3)


def _cost(controller, gains, plant, sensor, adjoint, horizon=0.05):
    r = jarc.simulate(
        plant,
        controller,
        gains,
        jarc.SineRoad(),
        horizon=horizon,
        key=KEY,
        sensor=sensor,
        adjoint=adjoint,
    )
    return jnp.mean(jarc.force_error(r) ** 2)


def test_simulate_discrete_adjoint_equals_autodiff():
    """Every leaf of the gains, the plant and the sensor chain (lag, noise level), default
    sensors and driver (noise, 12-bit ADC/DAC, saturation). The controller does not enter the
    integrator's adjoint (the one-state ARC stands for all)."""
    ctrl = jarc.OneStateARC.from_plant(PLANT)
    gains = ctrl.default_gains()
    sensor = jarc.SensorChain.quarter_car()

    def grad(adjoint):
        cost = lambda g, p, s: _cost(ctrl, g, p, s, adjoint)  # noqa: E731
        return jax.jit(jax.grad(cost, argnums=(0, 1, 2)))(gains, PLANT, sensor)

    discrete, autodiff = grad(jarc.DiscreteAdjoint()), grad(jarc.AutodiffAdjoint())
    flat_d = jax.tree_util.tree_flatten_with_path(discrete)[0]
    flat_a = jax.tree_util.tree_leaves(autodiff)
    worst, nonzero = 0.0, 0
    for (path, d), a in zip(flat_d, flat_a):
        if np.any(np.asarray(a) != 0):
            nonzero += 1
            err = max_relative_error(d, a)
            assert err <= 1e-11, (jax.tree_util.keystr(path), err)
            worst = max(worst, err)
        else:
            np.testing.assert_array_equal(np.asarray(d), 0.0)
    print(f"\n{nonzero} non-zero gradient leaves, worst relative difference {worst:.1e}")
    assert nonzero >= 20


def test_adjoint_choice_and_errors():
    ctrl = jarc.OneStateARC.from_plant(PLANT)
    gains = ctrl.default_gains()
    sensor = jarc.SensorChain.quarter_car()
    cost = lambda g, adjoint: _cost(ctrl, g, PLANT, sensor, adjoint, horizon=0.005)  # noqa: E731
    tangent = jax.tree_util.tree_map(jnp.zeros_like, gains)
    # the default takes the discrete adjoint for the quarter car: reverse mode only (forward
    # mode through jarc.AutodiffAdjoint() is tested in test_gradients.py::test_jvp_matches_grad)
    with pytest.raises(TypeError, match="custom_vjp"):
        jax.jit(lambda g, t: jax.jvp(lambda g: cost(g, None), (g,), (t,)))(gains, tangent)
    with pytest.raises(ValueError, match="checkpoint must be"):
        jarc.simulate(
            PLANT,
            ctrl,
            gains,
            jarc.SineRoad(),
            horizon=0.005,
            key=KEY,
            adjoint=jarc.AutodiffAdjoint(checkpoint="stages"),
        )
    # a string is not an option object (the strings of earlier versions included)
    with pytest.raises(TypeError, match="adjoint must be"):
        cost(gains, "backsolve")
    with pytest.raises(ValueError, match=r"FixedStep\(solver=FusedRK4\(\)\) only"):
        jarc.simulate(
            PLANT,
            ctrl,
            gains,
            jarc.SineRoad(),
            horizon=0.005,
            key=KEY,
            integrator=jarc.Adaptive(),
            adjoint=jarc.DiscreteAdjoint(),
        )


class _QuarterCarWithoutVJP(jarc.QuarterCar):
    """A user plant as one would import it: the vector field only, no written-out VJP."""

    vector_field_vjp = jarc.extend.AbstractPlant.vector_field_vjp


def test_plant_without_hand_written_vjp_takes_the_discrete_adjoint():
    """The default (`adjoint=None`) runs the discrete adjoint with the autodiff VJP at the stage
    points for a plant that writes out no VJP (reverse mode only, so `jvp` raises), and its
    gradient equals `adjoint=jarc.AutodiffAdjoint()` to round-off."""
    plant = _QuarterCarWithoutVJP()
    assert not plant.has_hand_written_vjp()
    ctrl = jarc.OneStateARC.from_plant(plant)
    gains = ctrl.default_gains()
    sensor = jarc.SensorChain.quarter_car()
    tangent = jax.tree_util.tree_map(jnp.zeros_like, gains)
    cost = lambda g, adjoint: _cost(ctrl, g, plant, sensor, adjoint, horizon=0.02)  # noqa: E731
    with pytest.raises(TypeError, match="custom_vjp"):
        jax.jit(lambda g, t: jax.jvp(lambda g: cost(g, None), (g,), (t,)))(gains, tangent)
    auto = jax.jit(jax.grad(lambda g: cost(g, None)))(gains)
    reference = jax.jit(jax.grad(lambda g: cost(g, jarc.AutodiffAdjoint())))(gains)
    leaves = zip(jax.tree_util.tree_leaves(auto), jax.tree_util.tree_leaves(reference))
    worst = max(max_relative_error(a, b) for a, b in leaves if np.any(np.asarray(b) != 0))
    print(
        f"\nplant without a written VJP, default vs autodiff gradient: worst relative {worst:.1e}"
    )
    assert worst <= 1e-11
    # under vmap over initial states (the batch-last rule with the autodiff VJP)
    y0s = plant.equilibrium()[None, :] + jnp.array([[0.0] * 6, [1e-3, 0.0, 2e-3, 0.0, 50.0, 0.0]])

    def cost_y0(y0, adjoint):
        r = jarc.simulate(
            plant,
            ctrl,
            gains,
            jarc.SineRoad(),
            horizon=0.02,
            key=KEY,
            sensor=sensor,
            y0=y0,
            adjoint=adjoint,
        )
        return jnp.mean(jarc.force_error(r) ** 2)

    batched = jax.jit(jax.vmap(jax.grad(lambda y: cost_y0(y, None))))(y0s)
    single = jax.jit(jax.grad(lambda y: cost_y0(y, jarc.AutodiffAdjoint())))
    for y0, got in zip(y0s, batched):
        assert max_relative_error(got, single(y0)) <= 1e-11


def test_discrete_path_forward_equals_autodiff_path():
    """Switching `adjoint` changes the forward numbers by round-off only (the discrete loop
    steps exactly `dt`, `FusedRK4` in `integrate_fixed` takes `(s + dt) - s`)."""
    ctrl = jarc.OneStateARC.from_plant(PLANT)
    runs = {
        name: jax.jit(
            lambda g, adjoint=adjoint: (
                jarc.simulate(
                    PLANT, ctrl, g, jarc.SineRoad(), horizon=0.05, key=KEY, adjoint=adjoint
                ).states
            )
        )(ctrl.default_gains())
        for name, adjoint in (
            ("discrete", jarc.DiscreteAdjoint()),
            ("autodiff", jarc.AutodiffAdjoint()),
        )
    }
    d, a = np.asarray(runs["discrete"]), np.asarray(runs["autodiff"])
    scale = np.max(np.abs(a), axis=0)
    error = np.max(np.abs(d - a), axis=0) / scale
    print(f"\nforward, discrete vs autodiff path, relative per state: {error}")
    assert np.all(error <= 1e-13)


@pytest.mark.parametrize("valve_lag", [False, True])
def test_cylinder_vjp_matches_autodiff(valve_lag):
    """Random states across the pressure clips (below P_r, above P_s), zero velocity and zero
    command (kinks), saturated commands, with the time-varying leakage on."""
    plant = jarc.SingleRodCylinder(
        valve_lag=valve_lag, leakage_flow_1=2e-6, leakage_flow_2=1e-6, leakage_ripple_fraction=0.3
    )
    assert jarc.SingleRodCylinder.has_hand_written_vjp()
    hand = jax.jit(lambda t, y, u, v: plant.vector_field_vjp(t, y, u, v))
    auto = jax.jit(lambda t, y, u, v: jarc.extend.AbstractPlant.vector_field_vjp(plant, t, y, u, v))
    ps, pr = float(plant.supply_pressure), float(plant.return_pressure)
    rng = np.random.default_rng(2)
    worst = 0.0
    for trial in range(40):
        y = [rng.uniform(-0.3, 0.3), rng.normal() * 0.3]
        y += list(rng.uniform(pr - 1e6, ps + 1e6, size=2))
        y += [rng.normal() * 8.0] if valve_lag else []
        y, u = np.array(y), np.array([rng.normal() * 8.0, rng.normal() * 100.0])
        if trial % 4 == 1:
            y[1] = 0.0
        if trial % 4 == 3:
            u[0] = 0.0
            if valve_lag:
                y[4] = 0.0
        t, v = rng.uniform(0.0, 5.0), rng.normal(size=plant.num_states)
        for h, a in zip(hand(t, y, u, v), auto(t, y, u, v)):
            worst = max(worst, max_relative_error(h, a))
    print(f"\nSingleRodCylinder(valve_lag={valve_lag}) VJP vs autodiff, worst relative {worst:.1e}")
    assert worst <= 1e-13


def test_cylinder_rollout_discrete_adjoint_equals_autodiff():
    """Seed 2's Exp. 2 loop (ARC with its 7 adapted parameters), 50 ms: gradient of the
    tracking cost w.r.t. every gain leaf, and the plant's bulk modulus."""
    from jarc.studies.cylinder import initial_state, make_driver, make_reference

    plant = jarc.SingleRodCylinder.true_plant()
    reference, load = make_reference(2), jarc.signals.LoadForce()
    ctrl = jarc.CylinderARC()
    gains = jarc.CylinderARCGains.exp2("tamed")
    y0 = initial_state(plant, reference, load)

    def grad(adjoint):
        def cost(g, p):
            r = jarc.simulate(
                p,
                ctrl,
                g,
                load,
                horizon=0.05,
                key=KEY,
                sensor=jarc.SensorChain.ideal((0, 1, 2, 3)),
                driver=make_driver(),
                reference=reference,
                y0=y0,
                validate=False,
                adjoint=adjoint,
            )
            return jnp.mean((r.states[:, 0] - reference(r.ts)[0]) ** 2)

        return jax.jit(jax.grad(cost, argnums=(0, 1)))(gains, plant)

    discrete, autodiff = grad(jarc.DiscreteAdjoint()), grad(jarc.AutodiffAdjoint())
    pairs = list(zip(jax.tree_util.tree_leaves(discrete), jax.tree_util.tree_leaves(autodiff)))
    worst = max(max_relative_error(d, a) for d, a in pairs if np.any(np.asarray(a) != 0))
    print(f"\ncylinder rollout gradient, discrete vs autodiff: worst relative {worst:.1e}")
    assert worst <= 1e-10
    assert float(discrete[1].bulk_modulus) != 0.0
