"""The sampled-data closed loop linearised over one control period, and smooth stability
margins from it.

The step map of one controller sample takes the loop's whole state (plant, sensor lags,
controller) at $t_k$ to the state at $t_{k+1}$: sample the sensors, run the controller, hold
its command, integrate the plant over $T_s$ (`simulate`'s own sample function). Linearised at
an operating point $x_k$ (a `LoopState` a rollout recorded) with the sensor noise, the ADC and
DAC quantisation and the current saturation switched off, it is the matrix $A_k = \\partial
x_{k+1}/\\partial x_k$ (`jax.jacfwd`): the zero-order-hold discretisation of the plant, the
valve lag, the filters and the controller's state together. $|\\lambda(A_k)| < 1$ for every
eigenvalue is local stability at that point.

Margins of $A_k$ (`stein_log_trace`, `spectral_radius`):

- the spectral radius $\\rho(A_k)$, for reports (by repeated squaring, Gelfand's formula; its
  gradient is stopped);
- the smooth margin $\\log \\mathrm{tr} P_N$ with $P_N = \\sum_{j<N} (A^T)^j A^j$, the solution
  of the Stein equation $A^TPA - P = -I$ truncated at $N$ samples (`samples`), on the
  state scaled to comparable units: finite and differentiable for every $A$, it grows as any
  eigenvalue approaches the unit circle from inside ($\\sum_j \\rho^{2j} \\approx 1/(1-\\rho^2)$)
  and keeps growing beyond it ($\\approx N \\log \\rho^2$ in the log). Computed by doubling
  ($P_{2m} = P_m + (A^m)^TP_mA^m$, $A^{2m} = (A^m)^2$) in scaled form, so neither a large
  $\\rho$ nor a long $N$ overflows.

Constant coordinates of the loop state (carried unchanged from sample to sample: a filter's
matrices, an adaptation law that is switched off) have the unit eigenvalue of a constant and
no dynamics: their rows and columns are removed (set to zero) from $A_k$, and so are the
coordinates named in `frozen` (an adaptation law's slow integrators, held as parameters).
"""

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
import jax.tree_util as jtu
from jax.flatten_util import ravel_pytree

from .._core.custom_types import Array, Float
from .engine import LoopState, _sample_step
from .options import AutodiffAdjoint, FixedStep


def _linear_pieces(sensor, driver):
    """The sensor without noise and quantisation and the driver without saturation and DAC."""
    return (
        dataclasses.replace(sensor, noise=False, quantize=False),
        dataclasses.replace(driver, saturate=False, dac=False),
    )


def loop_jacobian(
    plant,
    controller,
    gains,
    loop_state,
    *,
    k,
    exogenous_held,
    reference=None,
    sensor=None,
    driver=None,
    integrator=FixedStep(),
    frozen: tuple[str, ...] = (),
):
    """The closed loop's one-sample Jacobian $A_k = \\partial x_{k+1} / \\partial x_k$ at the
    operating point `loop_state` (a `jarc.extend.LoopState` at sample `k`), with the held
    exogenous input `exogenous_held` and the reference sample `reference` of that sample (a
    `Rollout` of `simulate(..., record_loop_state=True)` holds all three), the sensor's noise
    and quantisation and the driver's saturation and DAC switched off.

    **Arguments:** the closed loop's `plant`, `controller`, `gains`, `sensor`, `driver` (the
    plant's defaults) and `integrator` (`jarc.FixedStep` or `jarc.Adaptive`; differentiated by
    `jarc.AutodiffAdjoint`); `frozen`: names of loop-state leaves held constant (matched
    against the leaf's path, e.g. `"theta_hat"`), besides the coordinates that do not change.

    **Returns:** `(A, names)`: `A` of shape `(n, n)` over the loop state's floating-point
    coordinates in `jax.flatten_util.ravel_pytree` order (constant and frozen ones zeroed), and
    the coordinates' names (their paths, a Python tuple).

    **Raises:** `ValueError` when the controller cannot be linearised (a hard event decision:
    `AbstractController.linearisation_obstacle` names it).
    """
    obstacle = controller.linearisation_obstacle()
    if obstacle is not None:
        raise ValueError(f"the closed loop cannot be linearised: {obstacle}")
    sensor = plant.default_sensor() if sensor is None else sensor
    driver = plant.default_driver() if driver is None else driver
    sensor, driver = _linear_pieces(sensor, driver)
    step = _sample_step(
        plant, controller, gains, sensor, driver, integrator, AutodiffAdjoint(False), False
    )
    dynamic, static = eqx.partition(loop_state, eqx.is_inexact_array)
    flat, unravel = ravel_pytree(dynamic)
    names = _coordinate_names(dynamic)
    noise = jnp.zeros(len(sensor.channels), dtype=flat.dtype)

    def advance(x):
        state = eqx.combine(unravel(x), static)
        carry = ((state.plant, state.lag), state.controller, jnp.array(True), jnp.array(jnp.inf))
        inputs = (k, noise, exogenous_held, jax.random.key(0), reference)
        ((y, ctrl, _, _), _) = step(carry, inputs)
        advanced = LoopState(y[0], y[1], ctrl)
        return ravel_pytree(eqx.partition(advanced, eqx.is_inexact_array)[0])[0]

    A = jax.jacfwd(advance)(flat)
    n = A.shape[0]
    eye = jnp.eye(n, dtype=A.dtype)
    constant = jnp.all(A == eye, axis=1)
    held = jnp.asarray([any(f in name for f in frozen) for name in names], dtype=bool)
    keep = ~(constant | held)
    A = jnp.where(keep[:, None] & keep[None, :], A, 0.0)
    return A, names


def _coordinate_names(tree) -> tuple[str, ...]:
    names = []
    for path, leaf in jtu.tree_flatten_with_path(tree)[0]:
        stem = jtu.keystr(path)
        size = int(jnp.size(leaf))
        names += [stem] if size == 1 else [f"{stem}[{i}]" for i in range(size)]
    return tuple(names)


def stein_log_trace(
    A: Float[Array, "n n"], *, samples: int = 256, scale: Float[Array, " n"] | None = None
):
    """$\\log \\mathrm{tr} P_N$, $P_N = \\sum_{j<N} (\\tilde A^T)^j \\tilde A^j$ of the scaled
    $\\tilde A = D^{-1} A D$, $D = \\mathrm{diag}$(`scale`) (the coordinates' typical sizes,
    so no unit dominates; default 1), $N$ = `samples` rounded up to a power of 2: the Stein
    equation $\\tilde A^T P \\tilde A - P = -I$ solved by doubling and truncated at $N$ samples.

    For a stable $A$ it tends to the full solution's $\\log \\mathrm{tr} P$, which grows without
    bound as the spectral radius approaches 1; truncated, it stays finite and smooth across the
    unit circle, growing as $N \\cdot 2\\log\\rho$ beyond it. Differentiable everywhere (no
    eigenvalues), overflow-free (every product kept normalised, its scale in a log).

    **Returns:** a scalar (dimensionless).
    """
    if scale is not None:
        scale = jnp.asarray(scale, dtype=A.dtype)
        A = A * (scale[None, :] / scale[:, None])
    n = A.shape[0]
    doublings = max(0, (int(samples) - 1).bit_length())
    tiny = jnp.finfo(A.dtype).tiny

    def norm(M):
        return jnp.sqrt(jnp.sum(M * M) + tiny)

    # P_m = exp(log_p) Pt, A^m = exp(log_a) At, Pt and At of unit Frobenius norm
    Pt = jnp.eye(n, dtype=A.dtype) / jnp.sqrt(float(n))
    log_p = 0.5 * jnp.log(float(n))
    a = norm(A)
    At, log_a = A / a, jnp.log(a)
    for _ in range(doublings):
        M = At.T @ Pt @ At
        m = norm(M)
        # P_2m = exp(log_p) (Pt + exp(2 log_a) M); factor out the larger of the two terms
        shift = jnp.maximum(0.0, 2.0 * log_a + jnp.log(m))
        total = jnp.exp(-shift) * Pt + jnp.exp(2.0 * log_a - shift) * M
        t = norm(total)
        Pt, log_p = total / t, log_p + shift + jnp.log(t)
        square = At @ At
        s = norm(square)
        At, log_a = square / s, 2.0 * log_a + jnp.log(s)
    return log_p + jnp.log(jnp.trace(Pt))


def spectral_radius(A: Float[Array, "n n"], *, squarings: int = 40):
    """$\\max_i |\\lambda_i(A)|$ (dimensionless), for reports, by Gelfand's formula
    $\\rho(A) = \\lim_k \\|A^k\\|^{1/k}$ at $k = 2^{40}$: `squarings` repeated squarings, each
    product normalised and its scale kept in a log (no overflow however far from 1 the radius
    is). A Jordan block of size $n$ biases the estimate by a factor
    $k^{(n-1)/k} \\approx 1 + 10^{-11}$; `tests/test_stability.py` checks it against
    `numpy.linalg.eigvals`. Its gradient is stopped (that of a nonsymmetric eigenvalue problem
    is not safe, jax issues 24308, 25687; `stein_log_trace` is the margin to differentiate).

    Matrix products and not XLA's `eig`: `eig` is a custom call the SPMD partitioner cannot
    split, and inside a batch split over several CPU devices (`jarc.batch_map` after
    `jarc.use_cpu_devices(2)`) it put the devices in a collective that never completed
    (measured with jax 0.10 on 2 cores: the program hung, or aborted after XLA's 40 s
    rendezvous timeout)."""
    A = jax.lax.stop_gradient(A)
    norm = lambda M: jnp.max(jnp.abs(M))  # entrywise: no underflow in squares
    a0 = norm(A)
    ok = a0 > 0.0
    At = A / jnp.where(ok, a0, 1.0)
    log_a = jnp.log(jnp.where(ok, a0, 1.0))
    for _ in range(squarings):
        square = At @ At
        s = norm(square)
        ok = ok & (s > 0.0)  # nilpotent: radius 0
        At = square / jnp.where(s > 0.0, s, 1.0)
        log_a = 2.0 * log_a + jnp.log(jnp.where(s > 0.0, s, 1.0))
    return jnp.where(ok, jnp.exp(log_a / 2.0**squarings), 0.0)


class Margins(eqx.Module):
    """Stability margins as metrics of a rollout: at every `every`-th sample of a rollout that
    recorded its loop states, the one-sample Jacobian $A_k$ (`loop_jacobian`, `frozen`
    coordinates held) and from it

    - `stability_margin`: $\\max_k \\log \\mathrm{tr} P_N(A_k)$ (`stein_log_trace`, $N$ =
      `samples`, the state scaled by each coordinate's RMS over the member's operating points):
      smooth, differentiable, growing as the loop nears instability at its worst operating
      point (dimensionless);
    - `spectral_radius_max`: $\\max_k \\rho(A_k)$ (gradient stopped; > 1: locally unstable);
    - `unstable_fraction`: the fraction of the operating points with $\\rho(A_k) > 1$.

    The operating points carry no gradient (`jax.lax.stop_gradient`): the margin's gradient is
    how the gains move the loop's local stability at the member's own states.

    **Fields** (static): `every` (samples between operating points, >= 1), `samples` ($N$, >=
    2), `frozen` (loop-state leaf names held constant, e.g. an adaptation law's integrators).
    """

    every: int = eqx.field(static=True, default=50)
    samples: int = eqx.field(static=True, default=256)
    frozen: tuple[str, ...] = eqx.field(static=True, default=())

    def __check_init__(self):
        if isinstance(self.every, bool) or not isinstance(self.every, int) or self.every < 1:
            raise ValueError(
                f"Margins.every must be an integer >= 1 (samples between operating points), "
                f"got {self.every!r}"
            )
        if isinstance(self.samples, bool) or not isinstance(self.samples, int) or self.samples < 2:
            raise ValueError(
                f"Margins.samples must be an integer >= 2 (samples of the truncated Stein "
                f"sum), got {self.samples!r}"
            )

    def __call__(self, plant, controller, gains, rollout, *, sensor, driver, integrator) -> dict:
        """The three margins of `rollout` (recorded with `record_loop_state=True`)."""
        if rollout.loop_states is None:
            raise ValueError(
                "Margins need the rollout's loop states: simulate(..., record_loop_state=True)"
            )
        pick = jtu.tree_map(lambda a: jax.lax.stop_gradient(a[:: self.every]), rollout.loop_states)
        ks = jnp.arange(0, rollout.ts.shape[0], self.every)
        held = jax.lax.stop_gradient(rollout.exogenous_held[:: self.every])
        refs = None
        if rollout.references is not None:
            refs = jtu.tree_map(lambda a: a[:: self.every], rollout.references)
        dynamic, _ = eqx.partition(pick, eqx.is_inexact_array)
        flat = jax.vmap(lambda x: ravel_pytree(x)[0])(dynamic)
        rms = jnp.sqrt(jnp.mean(flat**2, axis=0))
        scale = jnp.where(rms > 0.0, rms, 1.0)

        def one(state, k, exo, ref):
            A, _ = loop_jacobian(
                plant,
                controller,
                gains,
                state,
                k=k,
                exogenous_held=exo,
                reference=ref,
                sensor=sensor,
                driver=driver,
                integrator=integrator,
                frozen=self.frozen,
            )
            return stein_log_trace(A, samples=self.samples, scale=scale), spectral_radius(A)

        logs, radii = jax.vmap(one)(pick, ks, held, refs)
        return {
            "stability_margin": jnp.max(logs),
            "spectral_radius_max": jnp.max(radii),
            "unstable_fraction": jnp.mean(radii > 1.0, dtype=radii.dtype),
        }
