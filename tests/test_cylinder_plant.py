import jax


jax.config.update("jax_enable_x64", True)

import math  # noqa: E402

import equinox as eqx  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
import scipy.integrate  # noqa: E402

from jarc import SingleRodCylinder  # noqa: E402
from jarc._plants.cylinder import smooth_sign, smooth_sign_derivative  # noqa: E402
from jarc.signals import LoadForce  # noqa: E402


# --- the numbers of docs/models/cylinder.md#12-parameters, written out independently of the plant
# code
NOMINAL = dict(
    D=0.040,
    d=0.025,
    Ps=4.0e6,
    Pr=0.0,
    M=70.0,
    Bf=50.0,
    Af=98.0,
    beta=1e9,
    V01=4.14e-4,
    V02=2.91e-4,
    kqv=2.7e-8,
    D1=0.0,
    D2=0.0,
    ripple=0.0,
    ripple_hz=1.0,
)
TRUE = dict(NOMINAL, M=75.0, Bf=150.0, Af=60.0, beta=8e8, D1=3e-8, D2=3e-8, ripple=0.1)


def numpy_rhs(t, y, command, force, p):
    """Eqs. (1)-(5) of Chen et al. 2025, re-implemented in plain NumPy/math."""
    x, v, p1, p2 = y
    a1 = math.pi * p["D"] ** 2 / 4
    a2 = math.pi * (p["D"] ** 2 - p["d"] ** 2) / 4
    u = min(max(command, -10.0), 10.0)
    ps, pr = p["Ps"], p["Pr"]
    p1c, p2c = min(max(p1, pr), ps), min(max(p2, pr), ps)
    if u >= 0:
        q1 = p["kqv"] * u * math.sqrt(ps - p1c)
        q2 = p["kqv"] * u * math.sqrt(p2c - pr)
    else:
        q1 = p["kqv"] * u * math.sqrt(p1c - pr)
        q2 = p["kqv"] * u * math.sqrt(ps - p2c)
    ripple = 1 + p["ripple"] * math.sin(2 * math.pi * p["ripple_hz"] * t)
    leak1, leak2 = p["D1"] * ripple, p["D2"] * ripple
    v1, v2 = p["V01"] + a1 * x, p["V02"] - a2 * x
    friction = p["Bf"] * v + p["Af"] * (2 / math.pi) * math.atan(1000 * v)
    dv = (a1 * p1 - a2 * p2 - friction + force) / p["M"]
    dp1 = p["beta"] / v1 * (-a1 * v + q1 + leak1)
    dp2 = p["beta"] / v2 * (a2 * v - q2 - leak2)
    return np.array([v, dv, dp1, dp2])


def command_sequence(n):
    """Steps then a chirp, one value per 1 ms interval (V)."""
    t = np.arange(n) * 1e-3
    u = np.where(t < 0.05, 3.0, -4.0)
    chirp = 2.5 * np.sin(2 * np.pi * (5.0 + 150.0 * (t - 0.1)) * (t - 0.1))
    u = np.where(t >= 0.1, chirp, u)
    u = np.where(t >= 0.25, 12.0, u)  # beyond the saturation: exercises the hard clip
    return u


def rk4_rollout(plant, y0, commands, forces, dt=1e-3, substeps=10):
    """A tiny fixed-step RK4 in `lax.scan`, `substeps` per held interval."""
    h = dt / substeps

    def interval(y, inputs):
        k, u, force = inputs
        inp = jnp.stack([u, force])

        def sub(y, i):
            t = k * dt + i * h
            f = lambda tt, yy: plant.vector_field(tt, yy, inp)
            k1 = f(t, y)
            k2 = f(t + h / 2, y + h / 2 * k1)
            k3 = f(t + h / 2, y + h / 2 * k2)
            k4 = f(t + h, y + h * k3)
            return y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4), None

        y, _ = jax.lax.scan(sub, y, jnp.arange(substeps))
        return y, y

    ks = jnp.arange(len(commands))
    _, ys = jax.lax.scan(interval, y0, (ks, jnp.asarray(commands), jnp.asarray(forces)))
    return jnp.concatenate([y0[None], ys])


def test_true_plant_matches_the_documented_values():
    p = SingleRodCylinder.true_plant()
    assert p.mass == 75.0 and p.viscous_friction_coefficient == 150.0
    assert p.coulomb_friction_coefficient == 60.0 and p.bulk_modulus == 8e8
    assert p.leakage_flow_1 == 3e-8 and p.leakage_flow_2 == 3e-8
    assert SingleRodCylinder.true_plant(mass=80.0).mass == 80.0
    t = np.linspace(0, 4, 9)
    np.testing.assert_allclose(
        LoadForce().force(t), -50 + 20 * np.sin(2 * np.pi * 0.5 * t), atol=1e-12
    )


@pytest.mark.parametrize("which", ["nominal", "true"])
def test_vector_field_matches_numpy(which):
    plant = SingleRodCylinder() if which == "nominal" else SingleRodCylinder.true_plant()
    params = NOMINAL if which == "nominal" else TRUE
    y = np.array([0.03, -0.12, 1.7e6, 2.1e6])
    for t, u, f in [(0.0, 2.0, 0.0), (0.3, -7.0, -40.0), (0.7, 15.0, 10.0), (0.1, 0.0, 5.0)]:
        ours = plant.vector_field(t, jnp.asarray(y), jnp.array([u, f]))
        np.testing.assert_allclose(ours, numpy_rhs(t, y, u, f, params), rtol=1e-12, atol=1e-9)


# (plant, command amplitude scale, Coulomb friction override, bound, measured when written)
RK4_CASES = [
    # moderate: steps of 0.75/-1 V, 0.6 V chirp through the 46 Hz resonance, 3 V hold.
    # The error is set by the steep friction shape S'(0) = 637 s/m: each velocity reversal
    # happens within ~1e-4 s, i.e. one RK4 substep. Measured 6.4e-6 (nominal), 4.4e-6 (true).
    ("nominal", 0.25, None, 2e-5),
    ("true", 0.25, None, 2e-5),
    # the same without Coulomb friction: smooth except a brief P1 touch of Pr. Measured 1.4e-7.
    ("nominal", 0.25, 0.0, 5e-7),
    # aggressive: 3/-4 V steps, 2.5 V chirp, 12 V (saturated). The pressures leave [Pr, Ps]
    # (cavitation/overpressure are not modelled: the clipped roots are non-smooth), so RK4
    # is first order there. Measured 5.9e-5 (nominal), 2.2e-4 (true).
    ("nominal", 1.0, None, 3e-4),
    ("true", 1.0, None, 1e-3),
]


@pytest.mark.parametrize("which, amplitude, coulomb, bound", RK4_CASES)
def test_rk4_matches_scipy_radau(which, amplitude, coulomb, bound):
    """Held-per-1-ms steps and chirp: JAX RK4 (10 substeps per ms) vs `solve_ivp` Radau
    (rtol 1e-10) on the independent NumPy model. Error = max over time and states of
    |difference| / scale with scale (0.25 m, 0.3 m/s, Ps, Ps)."""
    plant = SingleRodCylinder() if which == "nominal" else SingleRodCylinder.true_plant()
    params = dict(NOMINAL if which == "nominal" else TRUE)
    if coulomb is not None:
        plant = eqx.tree_at(lambda p: p.coulomb_friction_coefficient, plant, coulomb)
        params["Af"] = coulomb
    n = 300
    commands = command_sequence(n)
    commands = np.where(commands > 10.0, commands, amplitude * commands)
    if amplitude < 1.0:
        commands = np.minimum(commands, 3.0)
    forces = (
        np.zeros(n) if which == "nominal" else np.asarray(LoadForce().force(np.arange(n) * 1e-3))
    )
    y0 = np.asarray(plant.equilibrium_state(0.0))
    scale = np.array([0.25, 0.3, 4e6, 4e6])
    ref = [y0]
    y = y0
    for k in range(n):
        sol = scipy.integrate.solve_ivp(
            lambda t, yy: numpy_rhs(t, yy, commands[k], forces[k], params),
            (k * 1e-3, (k + 1) * 1e-3),
            y,
            method="Radau",
            rtol=1e-10,
            atol=1e-12 * scale,
        )
        assert sol.success
        y = sol.y[:, -1]
        ref.append(y)
    ref = np.array(ref)
    ours = np.asarray(jax.jit(rk4_rollout)(plant, jnp.asarray(y0), commands, forces))
    err = np.max(np.abs(ours - ref) / scale)
    print(f"{which} amplitude={amplitude} Af={coulomb}: RK4-vs-Radau scaled error {err:.2e}")
    assert err < bound
    # the sequence really exercised the plant: motion both ways and large pressure swings
    assert ref[:, 1].max() > 0.05 and ref[:, 1].min() < -0.05
    assert np.ptp(ref[:, 2]) > 1e6


def _residual(plant, command, z):
    y = jnp.concatenate([jnp.zeros(1), z])
    dy = plant.vector_field(0.0, y, jnp.stack([command, jnp.zeros(())]))
    return dy[1:] / jnp.array([1.0, 1e9, 1e9])


@jax.jit
def _newton(plant, command, z):
    def body(z, _):
        r = _residual(plant, command, z)
        jac = jax.jacfwd(lambda zz: _residual(plant, command, zz))(z)
        return z - jnp.linalg.solve(jac, r), None

    z, _ = jax.lax.scan(body, z, None, length=60)
    return z, _residual(plant, command, z)


def _steady_state(plant, command):
    """Newton on (v, P1, P2) for dv = dP1 = dP2 = 0 at x = 0 (x keeps moving, but the
    steady state does not depend on the volumes)."""
    sign = 1.0 if command > 0 else -1.0
    z, residual = _newton(plant, jnp.asarray(command), jnp.array([0.3 * sign, 2.0e6, 2.0e6]))
    assert np.max(np.abs(residual)) < 1e-12
    return z


def test_steady_no_load_velocity_closed_form():
    """`docs/models/cylinder.md#13-derived-quantities` (friction-free, F_L = 0): v_ext =
    kqv*10*sqrt(Ps/(1+alpha^3))/A1 and v_ret = sqrt(alpha)*v_ext."""
    plant = SingleRodCylinder(viscous_friction_coefficient=0.0, coulomb_friction_coefficient=0.0)
    a1 = math.pi * 0.04**2 / 4
    alpha = (0.04**2 - 0.025**2) / 0.04**2
    v_ext = 2.7e-8 * 10 * math.sqrt(4e6 / (1 + alpha**3)) / a1
    v_ret = math.sqrt(alpha) * v_ext
    ext = _steady_state(plant, 10.0)
    ret = _steady_state(plant, -10.0)
    assert float(ext[0]) == pytest.approx(v_ext, rel=1e-10)
    assert float(ret[0]) == pytest.approx(-v_ret, rel=1e-10)
    assert float(ext[1]) == pytest.approx(alpha**3 * 4e6 / (1 + alpha**3), rel=1e-9)
    # beyond the saturation: same speed
    assert float(_steady_state(plant, 25.0)[0]) == pytest.approx(v_ext, rel=1e-10)
    # The formula gives 0.388 / 0.303 m/s (docs/models/cylinder.md#13-derived-quantities; earlier
    # notes rounded them to 0.385 / 0.30).
    assert v_ext == pytest.approx(0.388, abs=5e-4)
    assert v_ret == pytest.approx(0.303, abs=5e-4)


_linearize = jax.jit(lambda plant, y, u: plant.linearize(y, u))


def test_hydraulic_natural_frequency_from_linearize():
    """`docs/models/cylinder.md#13-derived-quantities`: omega_h^2 = beta (A1^2/V1 + A2^2/V2)/M ~
    8.3e4 (288 rad/s) at mid-stroke."""
    a1 = math.pi * 0.04**2 / 4
    a2 = math.pi * (0.04**2 - 0.025**2) / 4
    omega_h = math.sqrt(1e9 * (a1**2 / 4.14e-4 + a2**2 / 2.91e-4) / 70.0)
    assert omega_h == pytest.approx(288.0, rel=5e-3)
    frictionless = SingleRodCylinder(
        viscous_friction_coefficient=0.0, coulomb_friction_coefficient=0.0
    )
    a, b = _linearize(frictionless, frictionless.equilibrium_state(0.0), jnp.zeros(2))
    eig = np.linalg.eigvals(np.asarray(a))
    assert np.max(np.abs(eig.imag)) == pytest.approx(omega_h, rel=1e-10)
    assert np.max(np.abs(eig.real)) < 1e-6
    assert float(frictionless.hydraulic_natural_frequency(0.0)) == pytest.approx(omega_h)
    # With friction the pair is overdamped (S'(0) = 2000/pi is steep) but its product of
    # eigenvalues is still omega_h^2; two eigenvalues are 0 (position, and a pressure mode).
    plant = SingleRodCylinder()
    a, _ = _linearize(plant, plant.equilibrium_state(0.0), jnp.zeros(2))
    eig = np.linalg.eigvals(np.asarray(a))
    nonzero = eig[np.abs(eig) > 1e-6]
    assert len(nonzero) == 2
    assert np.prod(nonzero).real == pytest.approx(omega_h**2, rel=1e-9)
    damping = (50.0 + 98.0 * 2000 / math.pi) / 70.0
    assert -np.sum(nonzero).real == pytest.approx(damping, rel=1e-9)
    # input column at u = 0: dP/du = +-beta/V kqv sqrt(drop)
    p1 = 4e6 * a2 / (a1 + a2)
    assert float(b[2, 0]) == pytest.approx(1e9 / 4.14e-4 * 2.7e-8 * math.sqrt(4e6 - p1))


@jax.jit
def _all_derivatives(plant, y, u):
    a, b = plant.linearize(y, u)
    ja = jax.jacrev(lambda yy: plant.vector_field(0.0, yy, u))(y)
    grads = jax.grad(lambda p: jnp.sum(p.vector_field(0.0, y, u)))(plant)
    return a, b, ja, grads


@pytest.mark.parametrize("command", [0.0, 5.0, -5.0, 10.0, 30.0])
@pytest.mark.parametrize(
    "pressures", [(4e6, 0.0), (0.0, 4e6), (4e6, 4e6), (0.0, 0.0), (4.5e6, -1e5)]
)
def test_gradients_finite_at_kinks(command, pressures):
    a, b, ja, grads = _all_derivatives(
        SingleRodCylinder(), jnp.array([0.01, 0.0, *pressures]), jnp.array([command, 0.0])
    )
    assert np.all(np.isfinite(a)) and np.all(np.isfinite(b))
    assert np.all(np.isfinite(ja))
    # every numeric field is a leaf: jax.grad reaches all of them
    leaves = jax.tree_util.tree_leaves(grads)
    assert len(leaves) == 20 and all(np.all(np.isfinite(leaf)) for leaf in leaves)


def test_rollout_gradient_finite_through_rails():
    """A rollout that drives a chamber to a rail (u = 10 V held, pressures at Ps/Pr) keeps
    finite parameter gradients."""
    n = 20
    commands = np.full(n, 10.0)
    forces = np.full(n, -3000.0)

    def loss(plant):
        ys = rk4_rollout(plant, plant.equilibrium_state(0.0), commands, forces)
        return jnp.sum(ys[:, 0]) + 1e-9 * jnp.sum(ys[:, 2])

    plant = SingleRodCylinder()
    grads = jax.jit(jax.grad(loss))(plant)
    for leaf in jax.tree_util.tree_leaves(grads):
        assert np.all(np.isfinite(leaf))
    assert float(grads.bulk_modulus) != 0.0


def test_saturation_lag_outputs_envelope():
    plant = SingleRodCylinder()
    y = plant.equilibrium_state(0.1)
    np.testing.assert_allclose(
        plant.vector_field(0.0, y, jnp.array([50.0, 0.0])),
        plant.vector_field(0.0, y, jnp.array([10.0, 0.0])),
    )
    assert float(plant.load_force(y)) == pytest.approx(0.0, abs=1e-9)
    y_loaded = plant.equilibrium_state(0.0, external_force=-50.0)
    assert float(plant.load_force(y_loaded)) == pytest.approx(50.0)
    assert float(plant.vector_field(0.0, y_loaded, jnp.array([0.0, -50.0]))[1]) == pytest.approx(
        0.0, abs=1e-12
    )
    out = plant.outputs(0.0, y, jnp.array([2.0, 0.0]))
    assert set(out) >= {"load_force", "acceleration", "flow_1", "flow_2"}
    assert float(out["flow_1"]) > 0 and float(out["flow_2"]) > 0
    assert bool(plant.envelope_ok(y))
    assert not bool(plant.envelope_ok(y.at[0].set(0.6)))
    assert not bool(plant.envelope_ok(y.at[2].set(jnp.nan)))
    assert not bool(plant.envelope_ok(y.at[3].set(1e7)))
    assert len(plant.state_names) == 4 and plant.num_commands == 1

    lagged = SingleRodCylinder(valve_lag=True)
    assert len(lagged.state_names) == 5 and lagged.state_names[4].startswith("valve_spool")
    y5 = lagged.equilibrium_state(0.0)
    assert y5.shape == (5,)
    dy = lagged.vector_field(0.0, y5, jnp.array([20.0, 0.0]))
    tau = 1 / (2 * math.pi * 35)
    assert float(dy[4]) == pytest.approx(10.0 / tau)  # saturated input drives the lag
    assert float(dy[2]) == 0.0  # the valve has not opened yet
    np.testing.assert_allclose(
        lagged.vector_field(0.0, y5.at[4].set(3.0), jnp.array([3.0, 0.0]))[:4],
        plant.vector_field(0.0, y5[:4], jnp.array([3.0, 0.0])),
    )


def test_smooth_sign():
    v = jnp.linspace(-0.01, 0.01, 11)
    np.testing.assert_allclose(smooth_sign(v), 2 / np.pi * np.arctan(1000 * np.asarray(v)))
    np.testing.assert_allclose(jax.vmap(jax.grad(smooth_sign))(v), smooth_sign_derivative(v))


@pytest.mark.parametrize(
    "field, value, match",
    [
        ("mass", 0.0, "mass"),
        ("bulk_modulus", -1.0, "bulk_modulus"),
        ("bore_diameter", 0.0, "bore_diameter"),
        ("rod_diameter", 0.05, "rod_diameter"),
        ("supply_pressure", 0.0, "supply_pressure"),
        ("dead_volume_1", 0.0, "dead_volume_1"),
        ("dead_volume_2", 1e-5, "dead_volume_2"),
        ("return_pressure", 5e6, "return_pressure"),
        ("viscous_friction_coefficient", -1.0, "viscous_friction"),
        ("valve_flow_gain_1", 0.0, "valve_flow_gain_1"),
        ("command_limit", 0.0, "command_limit"),
        ("leakage_flow_1", float("nan"), "leakage_flow_1"),
    ],
)
def test_validation(field, value, match):
    plant = SingleRodCylinder(**{field: value})
    with pytest.raises(ValueError, match=match):
        plant.validate()


def test_validation_message_names_unit_and_skips_tracers():
    with pytest.raises(ValueError, match=r"mass must be > 0, got -3.0 kg"):
        SingleRodCylinder(mass=-3.0).validate()
    SingleRodCylinder().validate()
    SingleRodCylinder.true_plant().validate()
    jax.jit(lambda m: (SingleRodCylinder(mass=m).validate(), m)[1])(-1.0)  # traced: skipped


def _leaves_equal(a, b) -> bool:
    """Every leaf of two pytrees of the same structure equal, bit for bit."""
    leaves_a, leaves_b = jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)
    return len(leaves_a) == len(leaves_b) and all(
        np.array_equal(np.asarray(x), np.asarray(y), equal_nan=True)
        for x, y in zip(leaves_a, leaves_b)
    )


def test_a_plant_brings_its_own_sensor_and_driver():
    """`jarc.simulate` without a sensor or a driver runs the plant's own: for the cylinder the
    ideal 4-channel sensors and the +-10 V saturation its study uses, for the quarter car
    `SensorChain.quarter_car()` and `CurrentDriver()`, bit for bit."""
    import jarc
    from jarc.studies import cylinder

    plant, load = SingleRodCylinder.true_plant(), LoadForce()
    reference = jarc.SCurveReference.exp2()
    controller = jarc.CylinderARC(trigger=jarc.AdjustableTrigger())
    gains = jarc.CylinderARCGains.exp2()
    y0 = cylinder.initial_state(plant, reference, load)
    run = lambda **kw: jarc.simulate(
        plant,
        controller,
        gains,
        load,
        horizon=0.05,
        key=jax.random.key(0),
        reference=reference,
        y0=y0,
        integrator=jarc.FixedStep(substeps=4),
        **kw,
    )
    default = run()
    assert _leaves_equal(default, run(sensor=plant.default_sensor(), driver=plant.default_driver()))
    setup = cylinder.CylinderSetup()
    assert eqx.tree_equal(plant.default_sensor(), cylinder.make_sensor(setup))
    assert eqx.tree_equal(plant.default_driver(), cylinder.make_driver())
    assert _leaves_equal(
        default, run(sensor=cylinder.make_sensor(setup), driver=cylinder.make_driver())
    )
    assert float(default.command_limit) == 10.0  # V, not the quarter car's 30 mA
    scenario = jarc.Scenario(
        plant=plant, controller=controller, exogenous=load, horizon=0.05, settle=0.0
    )
    assert eqx.tree_equal(scenario.sensor, plant.default_sensor())
    assert eqx.tree_equal(scenario.driver, plant.default_driver())

    car = jarc.QuarterCar()
    assert eqx.tree_equal(car.default_sensor(), jarc.SensorChain.quarter_car())
    assert eqx.tree_equal(car.default_driver(), jarc.CurrentDriver())
    one_state = jarc.OneStateARC.from_plant(car)
    quarter = lambda **kw: jarc.simulate(
        car,
        one_state,
        one_state.default_gains(),
        jarc.SineRoad(),
        horizon=0.05,
        key=jax.random.key(1),
        **kw,
    )
    assert _leaves_equal(
        quarter(), quarter(sensor=jarc.SensorChain.quarter_car(), driver=jarc.CurrentDriver())
    )
