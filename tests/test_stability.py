"""The closed loop linearised over one control period and its margins: the truncated Stein sum
against explicit matrix powers and scipy's discrete Lyapunov solver, its gradient against
finite differences, the Jacobian against finite differences of the engine's own sample, and
the linearisation's growth rate against a noise-free simulation that starts off equilibrium."""

import dataclasses
import json
import os
import pathlib
import subprocess
import sys

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg

import jarc
from jarc._engine.engine import _sample_step
from jarc.studies import cylinder, quarter_car


ROOT = pathlib.Path(__file__).resolve().parents[1]


def _explicit_log_trace(A, n_terms):
    total, power = np.zeros_like(A), np.eye(A.shape[0])
    for _ in range(n_terms):
        total += power.T @ power
        power = A @ power
    return np.log(np.trace(total))


@pytest.mark.parametrize("radius", [0.5, 0.95, 0.999, 1.0, 1.05, 3.0])
def test_the_truncated_stein_sum_is_the_sum_of_powers(radius):
    rng = np.random.default_rng(int(radius * 1000))
    A = rng.normal(size=(6, 6))
    A *= radius / max(abs(np.linalg.eigvals(A)))
    for samples in (2, 16, 256):
        value = float(jarc.stability.stein_log_trace(jnp.asarray(A), samples=samples))
        assert value == pytest.approx(_explicit_log_trace(A, samples), rel=1e-9, abs=1e-9)


def test_the_stein_margin_tends_to_the_lyapunov_solution_and_is_differentiable():
    rng = np.random.default_rng(0)
    A = rng.normal(size=(5, 5))
    A *= 0.9 / max(abs(np.linalg.eigvals(A)))
    P = scipy.linalg.solve_discrete_lyapunov(A.T, np.eye(5))  # A^T P A - P = -I
    value = float(jarc.stability.stein_log_trace(jnp.asarray(A), samples=4096))
    assert value == pytest.approx(np.log(np.trace(P)), rel=1e-10)
    # its gradient against central differences of the explicit sum, entry by entry
    f = lambda a: jarc.stability.stein_log_trace(a, samples=64)
    grad = np.asarray(jax.grad(f)(jnp.asarray(A)))
    h = 1e-6
    for i, j in [(0, 0), (1, 3), (4, 2)]:
        E = np.zeros_like(A)
        E[i, j] = h
        fd = (_explicit_log_trace(A + E, 64) - _explicit_log_trace(A - E, 64)) / (2 * h)
        assert grad[i, j] == pytest.approx(fd, rel=1e-5)
    # the scale is a similarity transform: D^-1 A D with D = diag(scale)
    scale = jnp.asarray([1.0, 10.0, 0.1, 3.0, 1e3])
    scaled = A * (np.asarray(scale)[None, :] / np.asarray(scale)[:, None])
    assert float(jarc.stability.stein_log_trace(jnp.asarray(A), samples=64, scale=scale)) == (
        pytest.approx(_explicit_log_trace(scaled, 64), rel=1e-10)
    )


@pytest.fixture(scope="module")
def quarter_car_loop():
    scenario, gains = quarter_car.make_scenario("one_state", horizon=0.05)
    rollout = jax.jit(
        lambda g: jarc.simulate(
            scenario.plant,
            scenario.controller,
            g,
            scenario.exogenous,
            horizon=0.05,
            key=jax.random.key(0),
            sensor=scenario.sensor,
            integrator=scenario.integrator,
            record_loop_state=True,
        )
    )(gains)
    return scenario, gains, rollout


def test_the_loop_jacobian_is_the_derivative_of_one_sample(quarter_car_loop):
    scenario, gains, rollout = quarter_car_loop
    k = 60
    state = jax.tree_util.tree_map(lambda a: a[k], rollout.loop_states)
    held = rollout.exogenous_held[k]
    A, names = jarc.stability.loop_jacobian(
        scenario.plant,
        scenario.controller,
        gains,
        state,
        k=k,
        exogenous_held=held,
        sensor=scenario.sensor,
        integrator=scenario.integrator,
    )
    assert A.shape == (len(names), len(names))
    assert any("filter_matrices" in n for n in names)
    # the filter's matrices are carried unchanged: constant coordinates, zeroed
    constant = [i for i, n in enumerate(names) if "filter_matrices" in n]
    assert np.all(np.asarray(A)[constant, :] == 0.0) and np.all(np.asarray(A)[:, constant] == 0.0)
    # central differences of the engine's own sample with the linear sensor and driver
    sensor = dataclasses.replace(scenario.sensor, noise=False, quantize=False)
    driver = dataclasses.replace(scenario.driver, saturate=False, dac=False)
    step = _sample_step(
        scenario.plant,
        scenario.controller,
        gains,
        sensor,
        driver,
        scenario.integrator,
        jarc.AutodiffAdjoint(False),
        False,
    )
    noise = jnp.zeros(len(sensor.channels))

    def advance(plant_state):
        carry = (
            (plant_state, state.lag),
            state.controller,
            jnp.array(True),
            jnp.array(jnp.inf),
        )
        ((y, _, _, _), _) = step(carry, (k, noise, held, jax.random.key(0), None))
        return np.asarray(y[0])

    plant_rows = [i for i, n in enumerate(names) if n.startswith(".plant")]
    for j, scale in enumerate([1e-6, 1e-5, 1e-6, 1e-5, 1e-1, 1e-9]):
        e = np.zeros(6)
        e[j] = scale
        fd = (advance(state.plant + e) - advance(state.plant - e)) / (2 * scale)
        column = np.asarray(A)[plant_rows, plant_rows[j]]
        np.testing.assert_allclose(column, fd, rtol=1e-5, atol=1e-7 * np.max(np.abs(fd)))


def test_the_linearised_growth_rate_is_the_simulated_one():
    """At p1 = 2000 1/s (p1 Ts = 1) the nominal loop is unstable at rest: a small offset from
    equilibrium grows at the rate the Jacobian's spectral radius predicts, in a simulation
    without noise, quantisation or saturation."""
    scenario, gains = quarter_car.make_scenario("one_state", horizon=0.4)
    gains = dataclasses.replace(gains, p1=jnp.asarray(2000.0), eps11=1e6, eps12=1e6)
    sensor = dataclasses.replace(scenario.sensor, noise=False, quantize=False)
    driver = jarc.CurrentDriver(saturate=False, dac=False)
    plant = scenario.plant
    still = jarc.signals.SineRoad(amplitude=0.0, frequency=5.0)
    y0 = plant.equilibrium() + jnp.asarray([0.0, 0.0, 0.0, 1e-6, 0.0, 0.0])
    run = jax.jit(
        lambda y0: jarc.simulate(
            plant,
            scenario.controller,
            gains,
            still,
            horizon=0.4,
            key=jax.random.key(0),
            sensor=sensor,
            driver=driver,
            y0=y0,
            integrator=scenario.integrator,
            record_loop_state=True,
        )
    )
    rollout = run(y0)
    state = jax.tree_util.tree_map(lambda a: a[0], run(plant.equilibrium()).loop_states)
    A, _ = jarc.stability.loop_jacobian(
        plant,
        scenario.controller,
        gains,
        state,
        k=0,
        exogenous_held=jnp.zeros(2),
        sensor=sensor,
        driver=driver,
        integrator=scenario.integrator,
    )
    rho = float(jarc.stability.spectral_radius(A))
    predicted = np.log(rho) * 2000.0  # 1/s
    assert predicted > 5.0  # unstable at rest
    force = np.abs(np.asarray(rollout.states[:, 4] - plant.equilibrium()[4]))
    t = np.asarray(rollout.ts)
    late = t > 0.15  # the unstable mode dominates after the transients
    envelope = np.maximum.accumulate(force[late])
    slope = np.polyfit(t[late], np.log(envelope), 1)[0]
    assert slope == pytest.approx(predicted, rel=0.15)


def test_a_hard_event_trigger_cannot_be_linearised():
    scenario, gains = cylinder.make_scenario("etarc", horizon=0.01)
    with pytest.raises(ValueError, match=r"cannot be linearised: .*AdjustableTrigger"):
        jarc.stability.loop_jacobian(
            scenario.plant,
            scenario.controller,
            gains,
            None,
            k=0,
            exogenous_held=jnp.zeros(1),
        )


@pytest.mark.parametrize(
    "name",
    ["random", "complex pair", "jordan block", "tiny", "huge", "nilpotent", "zero", "batch"],
)
def test_the_spectral_radius_is_numpys_eigenvalues(name):
    """Gelfand's formula by repeated squaring against LAPACK's `geev` (NumPy)."""
    rng = np.random.default_rng(7)
    A = {
        "random": rng.normal(size=(20, 20)) / 4.0,
        "complex pair": np.array([[0.0, -1.02, 0.0], [1.02, 0.0, 0.0], [0.0, 0.0, 0.5]]),
        "jordan block": np.eye(6) * 0.97 + np.eye(6, k=1),
        "tiny": rng.normal(size=(8, 8)) * 1e-200,
        "huge": rng.normal(size=(8, 8)) * 1e150,
        "nilpotent": np.eye(5, k=1),
        "zero": np.zeros((4, 4)),
        "batch": rng.normal(size=(3, 7, 7)),
    }[name]
    want = np.max(np.abs(np.linalg.eigvals(A)), axis=-1)
    got = np.asarray(
        jax.jit(jax.numpy.vectorize(jarc.stability.spectral_radius, signature="(n,n)->()"))(
            jnp.asarray(A)
        )
    )
    if name == "nilpotent":
        assert got == 0.0
    else:
        np.testing.assert_allclose(got, want, rtol=1e-9, atol=0.0)


def test_margins_run_in_a_batch_split_over_two_cpu_devices(tmp_path):
    """The margins inside `jarc.batch_map` over two CPU devices (the CLI's default layout on
    two cores) complete, and equal this one-device process's numbers."""
    script = tmp_path / "two.py"
    script.write_text(
        "import sys, json, dataclasses, jax\n"
        "import jarc\n"
        "jarc.use_cpu_devices(2)\n"
        "jax.config.update('jax_enable_x64', True)\n"
        "from jarc.studies import quarter_car\n"
        "sc, gains = quarter_car.make_scenario('one_state', horizon=0.05)\n"
        "sc = dataclasses.replace(sc, margins=jarc.stability.Margins(every=25))\n"
        "r = jarc.montecarlo(sc, quarter_car.default_uncertainty(), gains, n=4,\n"
        "                    key=jax.random.key(0), progress=False, block=2)\n"
        "assert r.devices == 2, r.devices\n"
        "print(json.dumps({k: [float(x) for x in r.metrics[k]]\n"
        "                  for k in ('stability_margin', 'spectral_radius_max')}))\n"
    )
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    done = subprocess.run(
        [sys.executable, str(script)], capture_output=True, text=True, env=env, timeout=300
    )
    assert done.returncode == 0, done.stderr[-2000:]
    two = json.loads(done.stdout.strip().splitlines()[-1])
    scenario, gains = quarter_car.make_scenario("one_state", horizon=0.05)
    scenario = dataclasses.replace(scenario, margins=jarc.stability.Margins(every=25))
    one = jarc.montecarlo(
        scenario,
        quarter_car.default_uncertainty(),
        gains,
        n=4,
        key=jax.random.key(0),
        progress=False,
        block=2,
        devices=jax.devices()[:1],
    )
    for metric, values in two.items():
        np.testing.assert_allclose(values, np.asarray(one.metrics[metric]), rtol=1e-9)


def test_a_failed_member_keeps_its_margins_and_loses_its_other_metrics():
    """`Scenario.evaluate` NaNs a failed rollout's metrics but keeps the margins measured
    before the failure: a tuning barrier on them gives the failed member its gradient."""
    scenario, gains = quarter_car.make_scenario("one_state", horizon=0.3)
    scenario = dataclasses.replace(
        scenario,
        plant=dataclasses.replace(scenario.plant, force_rate_disturbance=1e12),
        margins=jarc.stability.Margins(every=20),
    )
    values = eqx.filter_jit(lambda s, g, k: s.evaluate(g, k))(scenario, gains, jax.random.key(0))
    assert not bool(values["ok"])
    assert np.isnan(float(values["force_error_std"]))
    for metric in ("stability_margin", "spectral_radius_max", "unstable_fraction"):
        assert np.isfinite(float(values[metric])), metric
