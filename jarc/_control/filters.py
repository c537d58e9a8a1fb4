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


def sos_state_space(sos, xp=jnp):
    """The second-order-section cascade as one state-space system $(A, B, C, D)$ on its
    transposed-direct-form-II states (two per section, in `sos_step`'s order): with state
    $s_k$ and input $x_k$, $y_k = Cs_k + Dx_k$ and $s_{k+1} = As_k + Bx_k$ is `sos_step`
    exactly (the same linear map, written as one matrix). `xp`: `jax.numpy` (traceable
    coefficients) or `numpy` (concrete ones, computed once on the host)."""
    sos = xp.asarray(sos)
    sections = sos.shape[0]
    order = 2 * sections
    eye = xp.eye(order)
    # the input of section i as (coefficient of x, coefficients of the whole state)
    gain, row = xp.ones(()), xp.zeros(order)
    a_rows, b_rows = [], []
    for i in range(sections):
        b0, b1, b2, _, a1, a2 = (sos[i, j] for j in range(6))
        out_gain, out_row = b0 * gain, b0 * row + eye[2 * i]  # y_i = b0 x_i + s1
        # s1' = b1 x_i - a1 y_i + s2, s2' = b2 x_i - a2 y_i
        b_rows += [b1 * gain - a1 * out_gain, b2 * gain - a2 * out_gain]
        a_rows += [b1 * row - a1 * out_row + eye[2 * i + 1], b2 * row - a2 * out_row]
        gain, row = out_gain, out_row
    return xp.stack(a_rows), xp.stack(b_rows), row, gain


def _block_matrices(sos, block: int, xp):
    """The matrices of `sos_filter`'s blocks: the impulse response's lower-triangular Toeplitz
    matrix (block x block), the observability matrix (block x order), the map of a block's
    input to the state at its end (order x block) and $A^{block}$."""
    a, b, c, d = sos_state_space(sos, xp)
    powers = [xp.eye(a.shape[0])]
    for _ in range(block):
        powers.append(a @ powers[-1])
    # markov[j] = h_j: D, CB, CAB, ...; toeplitz[l, m] = h_{l-m} on and below the diagonal
    markov = xp.stack([d] + [c @ powers[j] @ b for j in range(block - 1)])
    lag = np.arange(block)[:, None] - np.arange(block)[None, :]
    toeplitz = xp.where(lag >= 0, markov[np.clip(lag, 0, block - 1)], 0.0)
    observe = xp.stack([c @ powers[k] for k in range(block)])
    control = xp.stack([powers[block - 1 - m] @ b for m in range(block)], axis=-1)
    return toeplitz, observe, control, powers[block]


#: Samples per block of `sos_filter`: the filter runs as one (time / block, block) x (block,
#: block) product for the response inside each block plus a scan over the blocks for the state
#: between them, instead of a scan over every sample (a 6000-step scan of a few scalars per
#: step cost more than the quarter car's rollout per member under `vmap`; measured in
#: `benchmarks/bench_montecarlo.py`).
SOS_BLOCK = 64


def sos_filter(sos, x: Float[Array, " time"], *, block: int = SOS_BLOCK) -> Float[Array, " time"]:
    """Filter a whole sequence with zero initial state (equals `scipy.signal.sosfilt` to
    round-off).

    The cascade is its state-space form (`sos_state_space`) evaluated `block` samples at a
    time: inside a block the output is the block's input times the lower-triangular Toeplitz
    matrix of the impulse response plus the observability matrix times the block's initial
    state, and the state passes from block to block by a `lax.scan` over `time / block` steps.
    Exact in exact arithmetic (no truncated impulse response); `block=1` is the sample-by-sample
    recursion.

    **Arguments:** `sos` (sections x 6, `scipy.signal` order), `x` (the input, time last),
    `block` (samples per block, an integer >= 1).

    **Returns:** the filtered sequence, the shape of `x`.
    """
    if isinstance(block, bool) or int(block) != block or block < 1:
        raise ValueError(f"sos_filter block must be an integer >= 1, got {block!r} samples")
    n = x.shape[-1]
    block = int(min(block, max(n, 1)))
    blocks = -(-n // block)
    try:  # concrete coefficients (a designed filter): the matrices once, on the host
        matrices = _block_matrices(np.asarray(sos, dtype=float), block, np)
    except jax.errors.TracerArrayConversionError:
        matrices = _block_matrices(sos, block, jnp)
    toeplitz, observe, control, a_block = (jnp.asarray(m, dtype=x.dtype) for m in matrices)
    xb = jnp.pad(x, [(0, 0)] * (x.ndim - 1) + [(0, blocks * block - n)])
    xb = jnp.reshape(xb, x.shape[:-1] + (blocks, block))
    forced = jnp.einsum("...bm,lm->...bl", xb, toeplitz)
    pushed = jnp.einsum("...bm,sm->...bs", xb, control)  # each block's input carried to its end

    def carry(state, push):  # state, push: (..., order); the state at the block's start out
        return state @ a_block.T + push, state

    moved = jnp.moveaxis(pushed, -2, 0)
    _, starts = jax.lax.scan(carry, jnp.zeros(moved.shape[1:], dtype=moved.dtype), moved)
    starts = jnp.moveaxis(starts, 0, -2)  # (..., blocks, order): the state at each block start
    y = forced + jnp.einsum("...bs,ls->...bl", starts, observe)
    return jnp.reshape(y, x.shape[:-1] + (blocks * block,))[..., :n]


def rolling_std(x: Float[Array, "*batch time"], window: int) -> Float[Array, "*batch time"]:
    """Population standard deviation (ddof 0) of the last `window` samples at each instant; the
    first `window - 1` instants use the samples available so far. Time is the last axis.

    The windowed sums of $x$ and $x^2$ are two `lax.reduce_window` sums, and the variance is
    $\\overline{x^2} - \\bar x^2$ per window: on the band-passed signals of the instability
    indicator (mean near zero over a window) it equals the two-pass form to 1e-13 relative,
    and it took 1/18 of the time of the stacked shifted copies it replaces (measured at 128 x
    6000 samples, `benchmarks/bench_montecarlo.py`)."""
    if int(window) != window or window < 2:
        raise ValueError(f"std window n must be an integer >= 2, got {window} samples")
    window = int(window)
    n = x.shape[-1]
    dims = (1,) * (x.ndim - 1) + (window,)
    strides = (1,) * x.ndim
    padding = [(0, 0)] * (x.ndim - 1) + [(window - 1, 0)]  # zeros before the start
    total = jax.lax.reduce_window(x, 0.0, jax.lax.add, dims, strides, padding)
    squares = jax.lax.reduce_window(x * x, 0.0, jax.lax.add, dims, strides, padding)
    count = jnp.minimum(jnp.arange(1, n + 1), window).astype(x.dtype)
    mean = total / count
    return safe_sqrt(squares / count - mean * mean)
