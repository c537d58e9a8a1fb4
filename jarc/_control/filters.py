"""Discrete filters used by controllers and metrics (pure JAX, state passed explicitly)."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import scipy.signal

from .._core.custom_types import Array, Float
from .._core.numerics import safe_sqrt
from .._core.validation import check_in_range, check_positive


def zoh_discretize(a, b, sample_period):
    """Exact zero-order-hold discretisation $(A_d, B_d)$ of $\\dot x = Ax + Bu$.

    Uses the matrix exponential of the augmented matrix $[[A, B], [0, 0]]$; differentiable in
    `a`, `b` and `sample_period`.
    """
    n, m = b.shape
    top = jnp.concatenate([a, b], axis=1)
    aug = jnp.concatenate([top, jnp.zeros((m, n + m))], axis=0)
    phi = jax.scipy.linalg.expm(aug * sample_period)
    return phi[:n, :n], phi[:n, n:]


class DesiredForceFilter(eqx.Module):
    """Second-order low-pass $F_d' = \\omega_f^2/(s^2 + 2\\zeta\\omega_f s + \\omega_f^2)\\,F_d$,
    discretised by exact ZOH at the controller rate.

    The paper (seed 1, Section 3.1) tracks "a filtered $F_d$" without giving the filter; jarc takes
    (`docs/models/quarter_car.md#3-one-state-arc`) 30 Hz and $\\zeta = 1/\\sqrt 2$, which pass the
    5 Hz road content and remove the 70-150 Hz band from $\\dot F_d'$. Its state is
    $[F_d', \\dot F_d']$; `outputs` also gives $\\ddot F_d'$ (needed by the two-state ARC).

    The corner and damping are traced arguments, so a gain pytree can tune them.
    """

    sample_period: float = eqx.field(static=True)

    def matrices(self, corner_frequency, damping):
        """ZOH matrices $(A_d, B_d)$ of the filter for a corner (Hz) and damping ratio."""
        w = 2.0 * jnp.pi * corner_frequency
        a = jnp.array([[0.0, 1.0], [-(w**2), -2.0 * damping * w]])
        b = jnp.array([[0.0], [w**2]])
        return zoh_discretize(a, b, self.sample_period)

    def outputs(self, state, force_demand, corner_frequency, damping):
        """$(F_d', \\dot F_d', \\ddot F_d')$ for the current state and the held input $F_d$."""
        w = 2.0 * jnp.pi * corner_frequency
        second = w**2 * (force_demand - state[0]) - 2.0 * damping * w * state[1]
        return state[0], state[1], second

    def update(self, state, force_demand, corner_frequency, damping):
        """The state at the next sample with $F_d$ (N) held over the period."""
        return self.advance(self.matrices(corner_frequency, damping), state, force_demand)

    @staticmethod
    def advance(matrices, state, force_demand):
        """`update` with the ZOH `matrices` computed beforehand. Controllers compute them once in
        `init` and carry them in their state: the gains are fixed over a rollout, and a matrix
        exponential inside the per-sample step is transposed again at every sample of the
        reverse pass (measured: ~60 of ~500 kernel launches per sample of the gradient)."""
        ad, bd = matrices
        return ad @ state + bd[:, 0] * force_demand


def design_bandpass(low: float, high: float, sample_rate: float, order: int = 2) -> np.ndarray:
    """Butterworth band-pass coefficients as second-order sections (`scipy.signal.butter`).

    `order` follows scipy/MATLAB: `order=2` gives a 4-pole band-pass, jarc's reading of the
    paper's "2nd order band-pass Butterworth" (seed 1, Section 4.4, Fig. 11;
    `docs/models/quarter_car.md#8-instability-indicator`).
    """
    check_positive("bandpass low", low, "Hz")
    check_positive("bandpass high", high, "Hz")
    nyquist = 0.5 * sample_rate
    if low >= high:
        raise ValueError(f"bandpass low must be < high, got low={low} Hz, high={high} Hz")
    check_in_range("bandpass high", high, 0.0, nyquist * (1 - 1e-9), "Hz (must be below Nyquist)")
    if int(order) != order or order < 1:
        raise ValueError(f"bandpass order must be a positive integer, got {order}")
    return scipy.signal.butter(
        int(order), [low, high], btype="bandpass", fs=sample_rate, output="sos"
    )


def sos_init(sos) -> Float[Array, "sections 2"]:
    """Zero state for `sos_step` (transposed direct form II, one pair per section)."""
    return jnp.zeros((np.shape(sos)[0], 2))


def sos_step(sos, state, x):
    """One sample of a second-order-section cascade; returns `(y, new_state)`."""
    sos = jnp.asarray(sos)
    new_states = []
    for i in range(sos.shape[0]):
        b0, b1, b2, _, a1, a2 = (sos[i, j] for j in range(6))
        s1, s2 = state[i, 0], state[i, 1]
        y = b0 * x + s1
        new_states.append(jnp.stack([b1 * x - a1 * y + s2, b2 * x - a2 * y]))
        x = y
    return x, jnp.stack(new_states)


def sos_filter(sos, x: Float[Array, " time"]) -> Float[Array, " time"]:
    """Filter a whole sequence with zero initial state (equals `scipy.signal.sosfilt`)."""

    def body(state, xk):
        y, state = sos_step(sos, state, xk)
        return state, y

    _, y = jax.lax.scan(body, sos_init(sos), x)
    return y


def rolling_std(x: Float[Array, " time"], window: int) -> Float[Array, " time"]:
    """Population standard deviation (ddof 0) of the last `window` samples at each instant; the
    first `window - 1` instants use the samples available so far."""
    if int(window) != window or window < 2:
        raise ValueError(f"std window n must be an integer >= 2, got {window} samples")
    window = int(window)
    n = x.shape[0]
    idx = jnp.arange(n)[:, None] - jnp.arange(window)[None, :]
    valid = idx >= 0
    # column j is x delayed by j samples (zeros before the start): static slices, not a gather
    # of x[idx] (a gather under vmap cost as much as the quarter car's rollout itself)
    # (a series shorter than the window: the delayed copies are all zeros past its length)
    shifted = [x] + [
        jnp.concatenate([jnp.zeros(min(j, n), x.dtype), x[: max(n - j, 0)]])
        for j in range(1, window)
    ]
    vals = jnp.where(valid, jnp.stack(shifted, axis=1), 0.0)
    count = jnp.sum(valid, axis=1)
    mean = jnp.sum(vals, axis=1) / count
    dev = jnp.where(valid, vals - mean[:, None], 0.0)
    var = jnp.sum(dev**2, axis=1) / count
    return safe_sqrt(var)
