"""Accuracy of the fast fixed-step integration against two independent integrators.

Setup: a 1 s closed-loop rollout of the default quarter car under the one-state ARC (2 kHz,
`SineRoad()` 0.01 m at 5 Hz), sensor noise and quantisation off, the 500 Hz sensor lag on. Its
held valve currents are then replayed open loop, sample interval by sample interval, with the
road input held at each interval's midpoint (as the engine holds it), through

- the engine itself (`jarc.FixedStep(substeps=10)`, i.e. h = 50 us): must reproduce the closed
  loop bit for bit (same inputs, same arithmetic);
- the engine's slow path (`jarc.Adaptive()`: Dopri8 + PID controller, rtol 1e-10, atol 1e-12);
- `scipy.integrate.solve_ivp(method="Radau", rtol=1e-10, atol=1e-12 * max|state_i|)` on the
  plant + sensor-lag vector field, restarted at every sample instant.

"Relative error" of a component is max over the 2000 samples of |error| divided by the max over
time of |state| of that component. Target: <= 1e-6 for all 6 plant states and 5 lag states.
Measured (float64, 2 cores): fixed vs Radau 1.0e-7 (actuator force; others <= 3e-8, spool 2e-11),
fixed vs adaptive the same, adaptive vs Radau 7e-10. The default 10 substeps meet the target,
so they are the substeps used here.
"""

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.integrate

import jarc


# the module fixture is expensive: its tests share one worker under `-n 2`
pytestmark = pytest.mark.xdist_group("integration_accuracy")


HORIZON = 1.0  # s
SUBSTEPS = 10  # RK4 steps per 0.5 ms sample (h = 50 us), the engine's default
TARGET = 1e-6


class ReplayController(jarc.extend.AbstractController):
    """Open-loop 'controller' that outputs the command sequence passed as `reference`."""

    sample_period: float = eqx.field(static=True)

    def default_gains(self):
        return ()

    def init(self, gains, measurement, reference):
        return jnp.zeros(())

    def step(self, gains, state, measurement, reference, key):
        return reference, state, {}

    def validate(self, gains):
        pass  # no gains


def _relative(a, b, scale):
    return np.max(np.abs(np.asarray(a) - np.asarray(b)), axis=0) / scale


@pytest.fixture(scope="module")
def setup():
    plant = jarc.QuarterCar()
    ctrl = jarc.OneStateARC.from_plant(plant)
    road = jarc.SineRoad()
    sensor = jarc.SensorChain.quarter_car(noise=False, quantize=False)
    key = jax.random.key(0)
    closed = jarc.simulate(
        plant,
        ctrl,
        ctrl.default_gains(),
        road,
        horizon=HORIZON,
        key=key,
        sensor=sensor,
        integrator=jarc.FixedStep(substeps=SUBSTEPS),
    )
    assert bool(closed.ok)
    commands = closed.commands
    replay_kwargs = dict(
        horizon=HORIZON,
        key=key,
        sensor=sensor,
        # the commands are already saturated and DAC-rounded; replay them untouched
        driver=jarc.CurrentDriver(saturate=False, dac=False),
        reference=lambda ts: commands,
    )
    replay = ReplayController(ctrl.sample_period)
    fixed = jarc.simulate(
        plant, replay, (), road, integrator=jarc.FixedStep(substeps=SUBSTEPS), **replay_kwargs
    )
    adaptive = jarc.simulate(plant, replay, (), road, integrator=jarc.Adaptive(), **replay_kwargs)
    return dict(
        plant=plant,
        ctrl=ctrl,
        road=road,
        sensor=sensor,
        closed=closed,
        fixed=fixed,
        adaptive=adaptive,
    )


def _full_vector_field(plant, sensor):
    """Plant + sensor lag, flat 11-state: $\\dot z = \\omega_d(y_{channels} - z)$ (noise off)."""
    w = 2 * np.pi * float(sensor.lag_frequency)
    ch = np.array(sensor.channels)

    def full(y, u):
        yp, z = y[:6], y[6:]
        return jnp.concatenate([plant.vector_field(0.0, yp, u), w * (yp[ch] - z)])

    return full


def _scales(rollout):
    plant_scale = np.max(np.abs(np.asarray(rollout.states)), axis=0)
    lag_scale = np.max(np.abs(np.asarray(rollout.measurements)), axis=0)
    return plant_scale, lag_scale


def test_replay_reproduces_closed_loop(setup):
    """Same held inputs, same fixed integration: the open-loop replay is the closed loop."""
    closed, fixed = setup["closed"], setup["fixed"]
    assert np.array_equal(np.asarray(closed.states), np.asarray(fixed.states))
    assert np.array_equal(np.asarray(closed.measurements), np.asarray(fixed.measurements))


def test_fixed_vs_adaptive(setup):
    fixed, adaptive = setup["fixed"], setup["adaptive"]
    assert bool(adaptive.ok)
    plant_scale, lag_scale = _scales(adaptive)
    err_plant = _relative(fixed.states, adaptive.states, plant_scale)
    err_lag = _relative(fixed.measurements, adaptive.measurements, lag_scale)
    err_final = np.abs(np.asarray(fixed.final_state - adaptive.final_state)) / plant_scale
    print(f"\nfixed (substeps={SUBSTEPS}) vs adaptive, relative: plant {err_plant}, lag {err_lag}")
    assert np.all(err_plant <= TARGET), err_plant
    assert np.all(err_lag <= TARGET), err_lag
    assert np.all(err_final <= TARGET), err_final


def test_closed_loop_fixed_vs_adaptive(setup):
    """The closed loop with the slow path (commands recomputed from its own states) stays close
    to the fixed-path closed loop: the feedback does not amplify the integration error much."""
    s = setup
    closed_adaptive = jarc.simulate(
        s["plant"],
        s["ctrl"],
        s["ctrl"].default_gains(),
        s["road"],
        horizon=HORIZON,
        key=jax.random.key(0),
        sensor=s["sensor"],
        integrator=jarc.Adaptive(),
    )
    plant_scale, _ = _scales(closed_adaptive)
    err = _relative(s["closed"].states, closed_adaptive.states, plant_scale)
    print(f"\nclosed loop fixed vs adaptive, relative: {err}")
    assert np.all(err <= TARGET), err


def test_fixed_vs_scipy_radau(setup):
    plant, sensor, fixed, road = setup["plant"], setup["sensor"], setup["fixed"], setup["road"]
    sample_period = setup["ctrl"].sample_period
    ts = np.asarray(fixed.ts)
    currents = np.asarray(fixed.commands)[:, 0]
    mid = fixed.ts + 0.5 * sample_period
    road_disp, road_vel = np.asarray(road.displacement(mid)), np.asarray(road.velocity(mid))

    # One compiled numpy wrapper with u as an argument (plant.numpy_vector_field(u) re-jits per
    # call, which costs ~0.1 s x 2000 intervals); it is checked against that wrapper below.
    full = _full_vector_field(plant, sensor)
    f_jit, jac_jit = jax.jit(full), jax.jit(jax.jacfwd(full))
    u_check = jnp.array([currents[100], road_disp[100], road_vel[100]])
    y_check = np.concatenate([np.asarray(fixed.states[100]), np.asarray(fixed.measurements[100])])
    np.testing.assert_allclose(
        np.asarray(f_jit(y_check, u_check))[:6],
        plant.numpy_vector_field(u_check)(ts[100], y_check[:6]),
        rtol=1e-14,
        atol=0,
    )

    plant_scale, lag_scale = _scales(fixed)
    atol = 1e-12 * np.concatenate([plant_scale, lag_scale])
    y = np.zeros(11)
    radau = []
    for k in range(len(ts)):
        radau.append(y)
        u = jnp.array([currents[k], road_disp[k], road_vel[k]])
        sol = scipy.integrate.solve_ivp(
            lambda t, y: np.asarray(f_jit(y, u)),
            (ts[k], ts[k] + sample_period),
            y,
            method="Radau",
            rtol=1e-10,
            atol=atol,
            jac=lambda t, y: np.asarray(jac_jit(y, u)),
        )
        assert sol.success, sol.message
        y = sol.y[:, -1]
    radau = np.array(radau)
    err_plant = _relative(fixed.states, radau[:, :6], plant_scale)
    err_lag = _relative(fixed.measurements, radau[:, 6:], lag_scale)
    err_final = np.abs(np.asarray(fixed.final_state) - y[:6]) / plant_scale
    err_slow = _relative(setup["adaptive"].states, radau[:, :6], plant_scale)
    print(f"\nfixed (substeps={SUBSTEPS}) vs Radau, relative: plant {err_plant}, lag {err_lag}")
    print(f"adaptive vs Radau, relative: plant {err_slow}")
    assert np.all(err_plant <= TARGET), err_plant
    assert np.all(err_lag <= TARGET), err_lag
    assert np.all(err_final <= TARGET), err_final
    assert np.all(err_slow <= TARGET), err_slow


def test_fused_rk4_through_diffeqsolve_equals_engine(setup):
    """`FusedRK4` in `diffrax.diffeqsolve` with `ConstantStepSize` is the engine's integration:
    started from the engine's state at every sample, it lands on the engine's next state."""
    plant, sensor, fixed, road = setup["plant"], setup["sensor"], setup["fixed"], setup["road"]
    sample_period = setup["ctrl"].sample_period
    full = _full_vector_field(plant, sensor)
    term = diffrax.ODETerm(lambda t, y, u: full(y, u))
    mid = fixed.ts + 0.5 * sample_period
    us = jnp.stack([fixed.commands[:, 0], road.displacement(mid), road.velocity(mid)], axis=-1)
    ys = jnp.concatenate([fixed.states, fixed.measurements], axis=-1)

    # Each interval is solved on [0, T_s]: the field is autonomous, and diffrax's
    # ConstantStepSize, run on [t_k, t_k + T_s] for large t_k, adds an 11th sliver step when
    # t_k + 10 dt rounds below t_k + T_s (the engine's loop counts steps instead).
    def one_interval(y0, u):
        sol = diffrax.diffeqsolve(
            term,
            jarc.extend.FusedRK4(),
            0.0,
            sample_period,
            dt0=sample_period / SUBSTEPS,
            y0=y0,
            args=u,
            stepsize_controller=diffrax.ConstantStepSize(),
            saveat=diffrax.SaveAt(t1=True),
        )
        return sol.ys[-1], sol.stats["num_steps"]

    y_next, steps = jax.jit(jax.vmap(one_interval))(ys[:-1], us[:-1])
    assert np.all(np.asarray(steps) == SUBSTEPS)
    # Rounding-level agreement: the engine carries (plant, lag) as a tuple and steps by a counter,
    # diffrax carries a flat vector; relative to each component's scale they agree to ~1e-15.
    scale = np.max(np.abs(np.asarray(ys)), axis=0)
    err = _relative(y_next, ys[1:], scale)
    print(f"\nFusedRK4 via diffeqsolve vs engine, relative per component: {err}")
    assert np.all(err <= 1e-12), err


def test_fused_rk4_is_fourth_order():
    """Error ratio ~16 when halving h on a smooth problem: the quarter car with a constant 5 mA
    current from the spool's steady position (the spool never crosses zero, so the valve law is
    smooth); reference: Dopri8 at rtol 1e-14."""
    plant = jarc.QuarterCar()
    current = 0.005
    y0 = jnp.zeros(6).at[5].set(plant.servo_valve_gain * current)
    u = jnp.array([current, 0.0, 0.0])
    term = diffrax.ODETerm(lambda t, y, u: plant.vector_field(t, y, u))
    t1 = 0.05

    def solve(solver, **kwargs):
        sol = diffrax.diffeqsolve(term, solver, 0.0, t1, y0=y0, args=u, max_steps=100_000, **kwargs)
        return np.asarray(sol.ys[-1])

    ref = solve(
        diffrax.Dopri8(),
        dt0=1e-5,
        stepsize_controller=diffrax.PIDController(rtol=1e-14, atol=1e-16),
    )
    scale = np.maximum(np.abs(ref), 1e-300)
    errors = []
    for n in (50, 100, 200, 400):
        y = solve(
            jarc.extend.FusedRK4(), dt0=t1 / n, stepsize_controller=diffrax.ConstantStepSize()
        )
        errors.append(np.max(np.abs(y - ref) / scale))
    ratios = np.array(errors[:-1]) / np.array(errors[1:])
    print(f"\nRK4 errors (n = 50, 100, 200, 400 steps over 50 ms): {errors}, ratios {ratios}")
    assert np.all((ratios > 13.0) & (ratios < 19.0)), ratios
