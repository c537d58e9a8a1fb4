"""The sampled-data engine: controller at f_s, zero-order hold, plant integrated between samples."""

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import jax.tree_util as jtu

from .._control.base import AbstractController
from .._core.custom_types import Array, Bool, Float, Key
from .._core.validation import check_finite, num_samples
from .._plants.base import AbstractPlant
from .._signals.base import AbstractExogenous, AbstractReference
from .._signals.hardware import CurrentDriver, SensorChain
from .options import AbstractAdjoint, AbstractIntegrator, FixedStep, resolve_adjoint


class Rollout(eqx.Module):
    """One closed-loop run, sampled at the controller instants $t_k = kT_s$.

    `states[k]` is the plant state at $t_k$ (before the sample's command acts), `commands[k]`
    the command held over $[t_k, t_{k+1})$ after the driver (saturation, DAC), and
    `requested_commands[k]` the controller's output before it. `signals` holds the controller's
    diagnostics (for the quarter-car ARC: `force_demand` $F_d$, `filtered_force_demand` $F_d'$,
    `filtered_force_demand_rate` $\\dot F_d'$, `force_error` $e_1$ as the controller sees it,
    ...) and `outputs` the plant's named outputs; what they mean for one plant is read by that
    plant's metrics (`jarc.force_error(rollout)`: the quarter car's $F_a - F_d'$). With
    `simulate(..., record_loop_state=True)`, `loop_states` holds the whole loop's state at every
    sample (a `LoopState` with a time axis) and `exogenous_held`, `references` the inputs each
    sample held (else all three are None). `ok` is False when the run diverged: a state left the plant's envelope or a value became non-finite. From
    the failing sample on, the stored trajectory is frozen at the last good sample (so metrics
    and gradients of a failed member stay finite) and `failure_time` says when; it is `inf` for
    a good run.
    """

    ts: Float[Array, " time"]
    states: Float[Array, "time state"]
    final_state: Float[Array, " state"]
    measurements: Float[Array, "time channel"]
    commands: Float[Array, "time command"]
    requested_commands: Float[Array, "time command"]
    exogenous: Float[Array, "time exo"]
    signals: dict[str, Float[Array, " time"]]
    outputs: dict[str, Float[Array, " time"]]
    ok: Bool[Array, ""]
    failure_time: Float[Array, ""]
    sample_rate: float = eqx.field(static=True)
    command_limit: Float[Array, ""] | float = float("inf")
    loop_states: "LoopState | None" = None
    exogenous_held: Float[Array, "time exo"] | None = None
    references: object = None


class LoopState(eqx.Module):
    """The closed loop's whole state at one sample, before the sample's command acts: the
    plant state (`plant`, the plant's `state_names`), the sensor lags' states (`lag`, one per
    sensor channel; empty without lags) and the controller's explicit state (`controller`). A
    `Rollout` of `simulate(..., record_loop_state=True)` holds them with a leading time axis
    (`Rollout.loop_states`)."""

    plant: Float[Array, " state"]
    lag: Float[Array, " channel"]
    controller: object


def _closed_loop_vector_field(plant: AbstractPlant, sensor: SensorChain, t, y, args):
    """Plant plus sensor lags: `y = (plant state, lag state)`, `args = (held input, held noise
    sample)`."""
    u, noise = args
    yp, z = y
    dyp = plant.vector_field(t, yp, u)
    if sensor.lag:
        return dyp, sensor.lag_vector_field(yp, z, noise)
    return dyp, z


def _closed_loop_term(plant: AbstractPlant, sensor: SensorChain):
    """`_closed_loop_vector_field` as one diffrax term."""
    return diffrax.ODETerm(lambda t, y, args: _closed_loop_vector_field(plant, sensor, t, y, args))


def _closed_loop_adjoint_parts(plant: AbstractPlant, sensor: SensorChain):
    """`(params, vf, vf_vjp)` of plant plus sensor lags for `rk4_adjoint_integrate`: the array
    leaves of `(plant, sensor)` as the traced parameters, the rest closed over."""
    params, static = eqx.partition((plant, sensor), eqx.is_inexact_array)

    def vf(params, t, y, args):
        return _closed_loop_vector_field(*eqx.combine(params, static), t, y, args)

    def vf_vjp(params, t, y, args, cotangent):
        plant, sensor = eqx.combine(params, static)
        u, noise = args
        yp, z = y
        g_plant, g_lag = cotangent
        yp_bar, u_bar = plant.vector_field_vjp(t, yp, u, g_plant)
        if not sensor.lag:
            return (yp_bar, g_lag), (u_bar, jnp.zeros_like(noise))
        # dz/dt = w (y[channels] + n - z): the channel columns of y get w g, z gets -w g.
        wg = 2.0 * jnp.pi * sensor.lag_frequency * g_lag
        columns = [yp_bar[i] for i in range(yp_bar.shape[0])]
        for j, c in enumerate(sensor.channels):
            columns[c] = columns[c] + wg[j]
        return (jnp.stack(columns), -wg), (u_bar, wg)

    return params, vf, vf_vjp


def _tree_all_finite(tree) -> Array:
    leaves = [jnp.all(jnp.isfinite(x)) for x in jtu.tree_leaves(tree)]
    return jnp.all(jnp.stack(leaves)) if leaves else jnp.array(True)


def simulate(
    plant: AbstractPlant,
    controller: AbstractController,
    gains,
    exogenous,
    *,
    horizon: float,
    key: Key,
    sensor: SensorChain | None = None,
    driver: CurrentDriver | None = None,
    reference=None,
    y0: Float[Array, " state"] | None = None,
    integrator: AbstractIntegrator = FixedStep(),
    adjoint: AbstractAdjoint | None = None,
    validate: bool = True,
    record_loop_state: bool = False,
) -> Rollout:
    """Run the sampled-data closed loop for `horizon` seconds.

    Every controller sample $k$ (a `lax.scan` step): sample the sensors (lag state, noise from
    `key`, quantisation) -> `controller.step` -> `driver` (saturation, DAC) -> hold the command
    over $[t_k, t_k + T_s]$ -> integrate plant and sensor lags with `integrator`. The exogenous
    input (road) is evaluated at the interval midpoint $t_k + T_s/2$ and held, which makes its
    integral second-order accurate while the integrator never looks an input up by time.

    **Arguments:**

    - `plant`, `controller`, `gains`: the plant, the controller structure and its gains pytree.
    - `exogenous`: a `jarc.extend.AbstractExogenous` (a road, a load force): `inputs(t) -> (...,
      n_exo)` fills the plant inputs after the commands.
    - `horizon`: s; must be a whole number of sample periods.
    - `key`: the only source of randomness (sensor noise and the controller's keys).
    - `sensor`, `driver`: default the plant's own, `plant.default_sensor()` and
      `plant.default_driver()` (the quarter car: `SensorChain.quarter_car()` and
      `CurrentDriver()`; the cylinder: ideal sensors and a +-10 V saturation).
    - `reference`: optional callable `reference(ts)` returning a pytree whose leaves have a leading
      time axis; element $k$ is passed to the controller at sample $k$.
    - `y0`: initial plant state (default `plant.equilibrium()`).
    - `integrator`: how each sample interval is integrated: `jarc.FixedStep(solver, substeps,
      unroll)` (the fast path; default `FixedStep()`: 10 steps of `jarc.extend.FusedRK4`) or
      `jarc.Adaptive(rtol, atol, solver, max_steps)` (the tight-tolerance validation path).
    - `adjoint`: how reverse mode goes back through the integration, and what it
      rematerialises (its `checkpoint`): `jarc.DiscreteAdjoint()` (the hand-written adjoint of
      `FixedStep` with `FusedRK4`, reverse mode only) or `jarc.AutodiffAdjoint()` (any
      integrator, and forward mode). Default `None`: `DiscreteAdjoint()` where `integrator` is
      `FixedStep` with `FusedRK4`, else `AutodiffAdjoint()`. A `DiscreteAdjoint` with any other
      integrator is a `ValueError`.

    - `record_loop_state`: also keep the whole loop's state at every sample
      (`Rollout.loop_states`: plant, sensor lags and controller state before the sample acts)
      with the held exogenous input and the reference samples, the operating points of
      `jarc.extend.loop_jacobian` and the stability margins; off by default (no cost).

    Works under `jit`, `vmap` (over gains, plant parameters, roads, keys) and `grad`; under
    `jvp` with `jarc.FixedStep` and `adjoint=jarc.AutodiffAdjoint()`.
    Shapes (horizon, sample rate, substeps) and the options are static; all numbers are traced.

    With `validate=True` everything is checked by `jarc.validate` (a `ValueError` naming the
    field, the value and the unit) where the values are concrete; inside `jit` or `vmap` they
    are tracers and the checks are skipped, so call `jarc.validate` on the concrete inputs
    before jitting a batch (a bad member is then flagged by `ok`). The options check
    themselves when they are built.

    **Returns:** a `jarc.Rollout`.
    """
    sensor = plant.default_sensor() if sensor is None else sensor
    driver = plant.default_driver() if driver is None else driver
    adjoint = resolve_adjoint(integrator, adjoint)
    sample_period = controller.sample_period
    sample_rate = 1.0 / sample_period
    n = num_samples(horizon, sample_rate)
    if validate:
        _validate(plant, controller, gains, exogenous, sensor, driver, reference, y0)

    ts = jnp.arange(n) * sample_period
    exo_mid, exo_k = exogenous.inputs(ts + 0.5 * sample_period), exogenous.inputs(ts)
    refs = reference(ts) if reference is not None else None

    noise_key, control_key = jax.random.split(key)
    n_ch = len(sensor.channels)
    if sensor.noise:
        noise = jax.random.normal(noise_key, (n, n_ch)) * jnp.reshape(sensor.noise_std, (1, n_ch))
    else:
        noise = jnp.zeros((n, n_ch))
    control_keys = jax.random.split(control_key, n)

    y_plant0 = plant.equilibrium() if y0 is None else jnp.asarray(y0, dtype=float)
    lag0 = y_plant0[jnp.array(sensor.channels)] if sensor.lag else jnp.zeros(0)
    ref0 = jtu.tree_map(lambda r: r[0], refs) if refs is not None else None
    ctrl0 = controller.init(gains, sensor.sample(y_plant0, lag0, noise[0]), ref0)
    one_sample = _sample_step(
        plant, controller, gains, sensor, driver, integrator, adjoint, record_loop_state
    )
    step_fn = jax.checkpoint(one_sample) if adjoint.checkpoint is True else one_sample
    if adjoint.window is not None:
        step_fn = _truncated(step_fn, adjoint.window)
    carry0 = ((y_plant0, lag0), ctrl0, jnp.array(True), jnp.array(jnp.inf))
    xs = (jnp.arange(n), noise, exo_mid, control_keys, refs)
    (y_final, _, alive, failure_time), record = jax.lax.scan(step_fn, carry0, xs)
    states, meas, commands, requests, signals, outputs, loop_states = record
    return Rollout(
        ts=ts,
        states=states,
        final_state=y_final[0],
        measurements=meas,
        commands=commands,
        requested_commands=requests,
        exogenous=exo_k,
        signals=signals,
        outputs=outputs,
        ok=alive,
        failure_time=failure_time,
        sample_rate=sample_rate,
        command_limit=driver.limit if driver.saturate else float("inf"),
        loop_states=loop_states,
        exogenous_held=exo_mid if record_loop_state else None,
        references=refs if record_loop_state else None,
    )


def _truncated(step_fn, window: int):
    """`step_fn` with the tangent of its carried loop state cut at samples `window`,
    2 `window`, ... (the adjoint's `window`; the initial state keeps its own derivative, a
    controller state initialised from the gains included): the values pass unchanged."""

    def step(carry, inputs):
        y, ctrl, alive, failure_time = carry
        k = inputs[0]
        cut = (k > 0) & (k % window == 0)
        held = lambda a: jnp.where(cut, jax.lax.stop_gradient(a), a)
        y, ctrl = jtu.tree_map(held, (y, ctrl))
        return step_fn((y, ctrl, alive, failure_time), inputs)

    return step


def _sample_step(plant, controller, gains, sensor, driver, integrator, adjoint, record_loop_state):
    """One controller sample of the closed loop as a `lax.scan` body: `(carry, inputs) ->
    (carry, record)` with `carry = ((plant state, lag state), controller state, alive,
    failure_time)` and `inputs = (k, noise sample, held exogenous input, controller key,
    reference sample)`. `simulate` scans it; `jarc.extend.loop_jacobian` differentiates it at a
    recorded loop state."""
    sample_period = controller.sample_period
    term = _closed_loop_term(plant, sensor)
    vjp_parts = _closed_loop_adjoint_parts(plant, sensor)

    def control(y, ctrl, noise_k, ref_k, ctrl_key):
        yp, z = y
        meas = sensor.sample(yp, z, noise_k)
        request, ctrl_new, signals = controller.step(gains, ctrl, meas, ref_k, ctrl_key)
        return meas, request, ctrl_new, signals, driver(request)

    # checkpoint="controller" (the discrete adjoint's default: its integration keeps O(state)
    # residuals per sample itself): only the controller's many small intermediates are
    # rematerialised.
    control_fn = jax.checkpoint(control) if adjoint.checkpoint == "controller" else control

    def one_sample(carry, inputs):
        y, ctrl, alive, failure_time = carry
        k, noise_k, exo_m, ctrl_key, ref_k = inputs
        t0 = k * sample_period
        meas, request, ctrl_new, signals, command = control_fn(y, ctrl, noise_k, ref_k, ctrl_key)
        u = jnp.concatenate([command, exo_m])
        y_new = adjoint.integrate(integrator, term, vjp_parts, t0, sample_period, y, (u, noise_k))
        good = (
            alive
            & plant.envelope_ok(y_new[0])
            & _tree_all_finite((y_new, ctrl_new, signals, command))
        )
        # A failed member keeps its last good state, so every later sample (and the backward
        # pass) runs on finite numbers: no NaN reaches the batch's other members.
        y_next = jtu.tree_map(lambda a, b: jnp.where(good, a, b), y_new, y)
        ctrl_next = jtu.tree_map(lambda a, b: jnp.where(good, a, b), ctrl_new, ctrl)
        failure_time = jnp.where(alive & ~good, t0, failure_time)
        outputs = plant.outputs(t0, y[0], u)
        loop_state = LoopState(y[0], y[1], ctrl) if record_loop_state else None
        record = (y[0], meas, command, request, signals, outputs, loop_state)
        return (y_next, ctrl_next, good, failure_time), record

    return one_sample


def validate(
    plant: AbstractPlant,
    controller: AbstractController,
    gains,
    exogenous: AbstractExogenous | None = None,
    *,
    sensor: SensorChain | None = None,
    driver: CurrentDriver | None = None,
    reference=None,
    y0=None,
) -> None:
    """The one entry point for the checks of a closed-loop run, on concrete values.

    Raises `ValueError` naming the field, the value and the unit for a non-physical plant
    parameter, sensor or driver setting, gain, exogenous-input or reference setting, or initial
    state (`plant.check_state`); `TypeError` when `exogenous` is not a `jarc.extend.AbstractExogenous`.
    `jarc.simulate(validate=True)` calls it; inside `jit`/`vmap` the leaves are tracers and
    every check is skipped, so call it once on the concrete inputs before jitting a batch (the
    CLI and the seed studies do). `sensor`/`driver` default as in `simulate`; a `reference`
    that is a `jarc.extend.AbstractReference` is validated, a plain callable is not.
    """
    sensor = plant.default_sensor() if sensor is None else sensor
    driver = plant.default_driver() if driver is None else driver
    _validate(plant, controller, gains, exogenous, sensor, driver, reference, y0)


def _validate(plant, controller, gains, exogenous, sensor, driver, reference, y0) -> None:
    plant.validate()
    sensor.validate()
    driver.validate()
    controller.validate(gains)
    if exogenous is not None:
        if not isinstance(exogenous, AbstractExogenous):
            raise TypeError(
                "exogenous must be a jarc.extend.AbstractExogenous (a road, a load force: "
                f"inputs(t) and validate()), got {type(exogenous).__name__}"
            )
        exogenous.validate()
    if isinstance(reference, AbstractReference):
        reference.validate()
    if y0 is not None:
        check_finite("y0", y0, "(plant state units, see state_names)")
        plant.check_state(y0)
