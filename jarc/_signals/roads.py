"""Road profiles for the quarter car: sine, bump, ISO 8608 random roads (a sum of sinusoids, or
synthesised by inverse FFT on the engine's grid) and tabulated roads."""

import abc
import math

import jax
import jax.numpy as jnp
import numpy as np

from .._core.custom_types import Array, Float, Key, ScalarLike
from .._core.numerics import leaf, safe_sqrt
from .._core.validation import check_finite, check_nonnegative, check_positive
from .base import AbstractExogenous


class AbstractRoad(AbstractExogenous):
    """A road displacement $x_r(t)$ (m) with its velocity $\\dot x_r(t)$ (m/s), vectorised over
    a time array; as the quarter car's exogenous input, `inputs(t)` $= [x_r, \\dot x_r]$. Roads are pytrees: their amplitudes and phases are traced leaves, so a batch of
    roads is a `vmap` and changing an amplitude never recompiles."""

    @abc.abstractmethod
    def displacement(self, t: Float[Array, "..."]) -> Float[Array, "..."]:
        """$x_r(t)$, m."""

    @abc.abstractmethod
    def velocity(self, t: Float[Array, "..."]) -> Float[Array, "..."]:
        """$\\dot x_r(t)$, m/s."""

    def inputs(self, t) -> Array:
        """$[x_r(t), \\dot x_r(t)]$ stacked on a last axis (m, m/s): the engine's exogenous
        input."""
        return jnp.stack([self.displacement(t), self.velocity(t)], axis=-1)

    def validate(self) -> None:
        for name, value in vars(self).items():
            check_finite(f"{type(self).__name__}.{name}", value, "(SI)")


class SineRoad(AbstractRoad):
    """$x_r = A\\sin(2\\pi f t + \\phi)$; seed 1 uses $f = 5$ Hz ("$0.1\\sin(10\\pi t)$").

    The default amplitude is 0.01 m, not the printed 0.1 m: the literal road needs a 10 kN LQ force
    demand, more than the actuator's $A_pP_s = 7.6$ kN, and a 4.2 m/s suspension velocity, more than
    three times the valve's no-load limit
    (`docs/models/quarter_car.md#11-table-1-and-the-road-amplitude`). Pass `amplitude=0.1` for the
    literal case.
    """

    amplitude: ScalarLike = leaf(0.01)  # m
    frequency: ScalarLike = leaf(5.0)  # Hz
    phase: ScalarLike = leaf(0.0)  # rad

    def displacement(self, t):
        return self.amplitude * jnp.sin(2 * jnp.pi * self.frequency * t + self.phase)

    def velocity(self, t):
        w = 2 * jnp.pi * self.frequency
        return self.amplitude * w * jnp.cos(w * t + self.phase)

    def validate(self):
        # field checks first, so a NaN/inf is reported with its unit (not the generic "(SI)")
        check_nonnegative("SineRoad.amplitude", self.amplitude, "m")
        check_positive("SineRoad.frequency", self.frequency, "Hz")
        check_finite("SineRoad.phase", self.phase, "rad")
        super().validate()


class BumpRoad(AbstractRoad):
    """A single raised-cosine bump: $x_r = \\tfrac{h}{2}(1 - \\cos(2\\pi (t - t_0)/T))$ for
    $t_0 \\le t \\le t_0 + T$, zero elsewhere (height `height` m, duration `duration` s, which is
    bump length over vehicle speed)."""

    height: ScalarLike = leaf(0.05)  # m
    start: ScalarLike = leaf(0.5)  # s
    duration: ScalarLike = leaf(0.1)  # s

    def _phase(self, t):
        inside = (t >= self.start) & (t <= self.start + self.duration)
        return inside, 2 * jnp.pi * (t - self.start) / self.duration

    def displacement(self, t):
        inside, phase = self._phase(t)
        return jnp.where(inside, 0.5 * self.height * (1 - jnp.cos(phase)), 0.0)

    def velocity(self, t):
        inside, phase = self._phase(t)
        return jnp.where(
            inside, 0.5 * self.height * jnp.sin(phase) * 2 * jnp.pi / self.duration, 0.0
        )

    def validate(self):
        check_finite("BumpRoad.height", self.height, "m")
        check_finite("BumpRoad.start", self.start, "s")
        check_positive("BumpRoad.duration", self.duration, "s")
        super().validate()


# ISO 8608:2016 Table 1, geometric mean of each class: G_d(n0) in m^3 at n0 = 0.1 cycles/m.
ISO8608_CLASSES = {c: 16e-6 * 4.0**i for i, c in enumerate("ABCDEFGH")}


class ISO8608Road(AbstractRoad):
    """Random road of an ISO 8608 class, as a sum of sinusoids with random phases.

    Displacement PSD $G_d(n) = G_d(n_0)(n/n_0)^{-w}$, $n_0 = 0.1$ cycles/m, $w = 2$, sampled at
    `num_waves` spatial frequencies spaced uniformly in $[n_{min}, n_{max}]$; each wave has
    amplitude $\\sqrt{2G_d(n_i)\\Delta n}$ and a phase uniform in $[0, 2\\pi)$ drawn from `key`.
    Driven at `speed` m/s, the temporal frequency of wave $i$ is $n_i v$.

    Build with `ISO8608Road.from_class("C", speed=20.0, key=key)`.
    """

    amplitudes: Float[Array, " waves"]  # m
    spatial_frequencies: Float[Array, " waves"]  # cycles/m
    phases: Float[Array, " waves"]  # rad
    speed: ScalarLike = leaf()  # m/s

    @classmethod
    def from_class(
        cls,
        road_class: str = "C",
        *,
        speed: float = 20.0,
        key: Key,
        num_waves: int = 400,
        min_spatial_frequency: float = 0.01,
        max_spatial_frequency: float = 10.0,
        waviness: float = 2.0,
    ) -> "ISO8608Road":
        if road_class not in ISO8608_CLASSES:
            raise ValueError(f"road_class must be one of A-H, got {road_class!r}")
        check_positive("ISO8608Road.speed", speed, "m/s")
        check_positive("ISO8608Road.min_spatial_frequency", min_spatial_frequency, "cycles/m")
        if max_spatial_frequency <= min_spatial_frequency:
            raise ValueError(
                "max_spatial_frequency must exceed min_spatial_frequency, got "
                f"{max_spatial_frequency} <= {min_spatial_frequency} cycles/m"
            )
        dn = (max_spatial_frequency - min_spatial_frequency) / num_waves
        n = min_spatial_frequency + dn * (jnp.arange(num_waves) + 0.5)
        psd = ISO8608_CLASSES[road_class] * (n / 0.1) ** (-waviness)
        amplitudes = jnp.sqrt(2.0 * psd * dn)
        phases = jax.random.uniform(key, (num_waves,), minval=0.0, maxval=2 * jnp.pi)
        return cls(amplitudes, n, phases, jnp.asarray(speed, dtype=float))

    def _arg(self, t):
        """`(amplitudes, w, w t + phases)`, the wave arrays with `t`'s axes in front (explicit
        ranks: no implicit rank promotion)."""
        t = jnp.asarray(t)
        lead = (1,) * t.ndim
        w = 2 * jnp.pi * self.spatial_frequencies * self.speed
        w = jnp.reshape(w, lead + w.shape)
        phases = jnp.reshape(self.phases, lead + self.phases.shape)
        amplitudes = jnp.reshape(self.amplitudes, lead + self.amplitudes.shape)
        return amplitudes, w, w * t[..., None] + phases

    def displacement(self, t):
        amplitudes, _, arg = self._arg(t)
        return jnp.sum(amplitudes * jnp.sin(arg), axis=-1)

    def velocity(self, t):
        amplitudes, w, arg = self._arg(t)
        return jnp.sum(amplitudes * w * jnp.cos(arg), axis=-1)


class PiecewiseRoad(AbstractRoad):
    """`first` before `switch_time`, `second` after (seed 1, Fig. 12: a large input for 1 s, then
    a less aggressive one). The switch is in the road, not the time grid, so `switch_time` is a
    traced leaf."""

    first: AbstractRoad
    second: AbstractRoad
    switch_time: ScalarLike = leaf(1.0)  # s

    def displacement(self, t):
        return jnp.where(
            t < self.switch_time, self.first.displacement(t), self.second.displacement(t)
        )

    def velocity(self, t):
        return jnp.where(t < self.switch_time, self.first.velocity(t), self.second.velocity(t))

    def validate(self):
        self.first.validate()
        self.second.validate()
        check_finite("PiecewiseRoad.switch_time", self.switch_time, "s")


class TabulatedRoad(AbstractRoad):
    """A road tabulated on a uniform time grid $t_k = $ `start` $+ k\\,$`step`, $k = 0, \\dots,
    N - 1$: `displacements[k]` $= x_r(t_k)$ (m) and `velocities[k]` $= \\dot x_r(t_k)$ (m/s).

    Between grid points both are interpolated linearly (each from its own table), so a grid
    point reads its entry exactly; before `start` and after the last point they hold their first
    and last entries. `jarc.signals.iso8608_road` returns one whose grid holds every time the engine
    asks for ($t_k$ and $t_k + T_s/2$), so a rollout only ever reads table entries.

    All four fields are array leaves: a batch of tables (one per Monte Carlo member) is a
    `jax.vmap`, and new numbers never recompile.
    """

    start: ScalarLike = leaf()  # s
    step: ScalarLike = leaf()  # s
    displacements: Float[Array, " grid"] = leaf()  # m
    velocities: Float[Array, " grid"] = leaf()  # m/s

    def _interpolate(self, table, t):
        """`table` (grid, ...) at times `t`, linearly: shape `t.shape + table.shape[1:]`."""
        t = jnp.asarray(t)
        position = (t - self.start) / self.step
        index = jnp.clip(jnp.floor(position), 0, table.shape[0] - 2).astype(int)
        weight = jnp.clip(position - index, 0.0, 1.0)
        weight = jnp.reshape(weight, weight.shape + (1,) * (table.ndim - 1))
        # the convex form reads an entry exactly at weight 0 and at weight 1
        return (1.0 - weight) * table[index] + weight * table[index + 1]

    def displacement(self, t):
        return self._interpolate(self.displacements, t)

    def velocity(self, t):
        return self._interpolate(self.velocities, t)

    def inputs(self, t):
        # one gather of [x_r, v_r] rows per neighbour instead of one per table: the engine's
        # lookups on its two time grids, 4.5 ms -> 1.7 ms at batch 64 x 1 s (2-core CPU)
        return self._interpolate(jnp.stack([self.displacements, self.velocities], axis=-1), t)

    def validate(self):
        check_finite("TabulatedRoad.start", self.start, "s")
        check_positive("TabulatedRoad.step", self.step, "s")
        check_finite("TabulatedRoad.displacements", self.displacements, "m")
        check_finite("TabulatedRoad.velocities", self.velocities, "m/s")
        # a batch of tables (leading axes) validates as a whole
        shapes = (jnp.shape(self.displacements), jnp.shape(self.velocities))
        if shapes[0] != shapes[1] or len(shapes[0]) < 1 or shapes[0][-1] < 2:
            raise ValueError(
                "TabulatedRoad.displacements (m) and TabulatedRoad.velocities (m/s) must be "
                f"tables of the same shape with >= 2 grid points, got shapes {shapes[0]} and "
                f"{shapes[1]}"
            )


# The spectral road's two scales (see `iso8608_road`): the fine FFT's bins from `_SPLIT_BIN` up;
# below their lower cell edge, the long-period bins summed on a coarse grid of `_COARSE_STEPS`
# steps per fine FFT period (17 per period at the split: cubic Hermite amplitude error < 5e-5);
# at least `_MIN_FFT_POINTS` fine points, which bounds the coarse sum's matrices.
_SPLIT_BIN = 8
_COARSE_STEPS = 128
_MIN_FFT_POINTS = 1024


def _unit_phasors(u):
    """$(\\cos\\phi, \\sin\\phi)$ for the phase $\\phi = 2\\pi u - \\pi/4$ of each $u \\in [0,
    1)$, uniform on the circle when $u$ is.

    A quadrant from $4u$ and Taylor polynomials on $[-\\pi/4, \\pi/4)$ (truncation below 1e-17):
    6x faster than `jnp.cos` and `jnp.sin` of $2\\pi u$ on a 2-core CPU in float64 (0.5 ms
    against 3.9 ms for 64 x 2049 phases), and the phases are a large part of the spectral
    road's cost.
    """
    x = 4.0 * u
    quadrant = jnp.floor(x)
    theta = (x - quadrant - 0.5) * (0.5 * math.pi)
    theta2 = theta * theta
    cos, sin = jnp.zeros_like(theta), jnp.zeros_like(theta)
    for k in reversed(range(9)):
        cos = cos * theta2 + (-1) ** k / math.factorial(2 * k)
        sin = sin * theta2 + (-1) ** k / math.factorial(2 * k + 1)
    sin = sin * theta
    quadrant = quadrant.astype(int) % 4  # 4u may round up to 4.0
    return (
        jnp.where(
            quadrant == 0, cos, jnp.where(quadrant == 1, -sin, jnp.where(quadrant == 2, -cos, sin))
        ),
        jnp.where(
            quadrant == 0, sin, jnp.where(quadrant == 1, cos, jnp.where(quadrant == 2, -sin, -cos))
        ),
    )


def _next_power_of_two(n: int) -> int:
    return 1 << max(0, (n - 1).bit_length())


def _bin_amplitudes(frequencies, period, cutoff, *, speed, roughness, n_min, n_max, waviness):
    """Amplitude $a_j = \\sqrt{2\\sigma_j^2}$ (m) of each bin $f_j$ (Hz) of an FFT `period`
    (s): $\\sigma_j^2 = \\int G_t(f)\\,df$ over the bin's cell $[f_j - \\tfrac{1}{2P}, f_j +
    \\tfrac{1}{2P}] \\cap$ `cutoff`, which is $\\int G_d(n)\\,dn$ over the cell divided by $v$,
    intersected with $[n_{min}, n_{max}]$, in closed form."""
    lower = np.clip(frequencies - 0.5 / period, *cutoff) / speed  # cycles/m
    upper = np.clip(frequencies + 0.5 / period, *cutoff) / speed
    a = jnp.clip(lower, n_min, n_max)
    b = jnp.clip(upper, n_min, n_max)
    n0 = 0.1
    if waviness == 1.0:
        variance = roughness * n0 * jnp.log(b / a)
    else:
        exponent = 1.0 - waviness
        if exponent.is_integer():  # integer_pow: two reciprocals per bin for w = 2
            exponent = int(exponent)
        variance = roughness * n0**waviness * (b**exponent - a**exponent) / exponent
    return safe_sqrt(2.0 * variance)  # zero outside the band, with a finite gradient


def iso8608_road(
    key: Key,
    *,
    roughness: ScalarLike,
    speed: ScalarLike,
    horizon: float,
    sample_period: float,
    min_spatial_frequency: float = 0.01,
    max_spatial_frequency: float = 10.0,
    waviness: float = 2.0,
    min_period: float = 60.0,
) -> TabulatedRoad:
    """A random ISO 8608 road synthesised by inverse FFT on the engine's time grid: the fast
    road for Monte Carlo (`jarc.ISO8608Road` sums its waves at every time the engine asks for).

    Same PSD as `jarc.ISO8608Road`: $G_d(n) = G_d(n_0)(n/n_0)^{-w}$, $n_0 = 0.1$ cycles/m, on
    $[n_{min}, n_{max}]$; driven at speed $v$ its temporal PSD is $G_t(f) = G_d(f/v)/v$ (one-
    sided, m^2/Hz). The road is $x_r(t) = \\sum_j a_j\\cos(2\\pi f_j t + \\phi_j)$ over the bins
    $f_j = j/P$ of a period $P$. **A bin's amplitude:** its variance $a_j^2/2$ is $\\int
    G_t\\,df$ over its cell $[f_j - \\tfrac{1}{2P}, f_j + \\tfrac{1}{2P}]$, in closed form, so the
    road's variance is the band's however coarse the bins; its phase $\\phi_j$ is uniform, from
    `key`. The velocity is the spectral derivative of the same sum, $-\\sum_j 2\\pi f_j a_j
    \\sin(2\\pi f_j t + \\phi_j)$: the displacement's time derivative.

    **Frequency resolution: two scales.** The table's step is $h = T_s/2$, so the engine's calls
    at $t_k$ and $t_k + T_s/2$ land on grid points; it covers $[0,$ `horizon`$]$.

    - Above $f_c = 7.5/P_f$: bins $j \\ge 8$ of an inverse FFT on that grid, of period $P_f =
      M_f h$, $M_f$ the grid's point count rounded up to a power of two (at least 1024), so
      $P_f \\ge$ `horizon`. At `horizon=1.0`, `sample_period=5e-4`: $P_f$ = 1.024 s, bins
      0.98 Hz apart from $f_c$ = 7.3 Hz up. Power from half a bin below the grid's Nyquist
      frequency $1/T_s$ up is dropped (none below $v$ = 200 m/s at 2 kHz with the default
      $n_{max}$).
    - Below $f_c$: the bins of the period $P_c = \\max($`min_period`$, P_f)$: 60 s in the
      example (`min_period=60.0`), bins 0.017 Hz apart, so a road band that starts at $0.01v$
      = 0.2 Hz at 20 m/s has 12 bins in its first 0.2 Hz. They are summed (a matrix product,
      cheaper than a long FFT for the few points needed) on a coarse grid of step $P_f/128$,
      17 points per period at $f_c$, and interpolated to the table's grid by cubic Hermite
      interpolation from the coarse displacement and velocity (amplitude error below 5e-5 at
      $f_c$, less below; the velocity is the interpolant's derivative). Power below
      $1/(2P_c)$, half a bin, is dropped.

    The two parts have their own keys and split the band at $f_c$ with no gap or overlap.

    **Arguments:**

    - `key`: the only source of randomness; same key, same bits.
    - `roughness`: $G_d(n_0)$, m^3 (e.g. `jarc.signals.ISO8608_CLASSES["C"]`). May be traced.
    - `speed`: $v$, m/s. May be traced (a Monte Carlo draws it per member under `vmap`).
    - `horizon`, `sample_period`: s, static: the table covers `[0, horizon]` with step
      `sample_period / 2` (the rollout's `horizon` and the controller's `sample_period`).
    - `min_spatial_frequency`, `max_spatial_frequency`: $[n_{min}, n_{max}]$, cycles/m.
    - `waviness`: $w$, static.
    - `min_period`: s, static: the low band's period $P_c$ is at least this.

    **Returns:** a `jarc.signals.TabulatedRoad`. Works under `jit`, `vmap` (over `key`, `roughness`,
    `speed`) and `grad` (w.r.t. `roughness`, `speed`).
    """
    for name, value, unit in (
        ("roughness", roughness, "m^3"),
        ("speed", speed, "m/s"),
        ("horizon", horizon, "s"),
        ("sample_period", sample_period, "s"),
        ("min_spatial_frequency", min_spatial_frequency, "cycles/m"),
        ("waviness", waviness, "(PSD exponent)"),
        ("min_period", min_period, "s"),
    ):
        check_positive(f"iso8608_road.{name}", value, unit)
    if not max_spatial_frequency > min_spatial_frequency:
        raise ValueError(
            "iso8608_road.max_spatial_frequency must exceed min_spatial_frequency, got "
            f"{max_spatial_frequency} <= {min_spatial_frequency} cycles/m"
        )
    step = 0.5 * sample_period
    num_points = math.ceil(horizon / step - 1e-9) + 1
    n_fine = max(_next_power_of_two(num_points), _MIN_FFT_POINTS)
    fine_period = n_fine * step
    split = (_SPLIT_BIN - 0.5) / fine_period  # Hz
    band = dict(
        speed=jnp.asarray(speed, dtype=float),
        roughness=jnp.asarray(roughness, dtype=float),
        n_min=min_spatial_frequency,
        n_max=max_spatial_frequency,
        waviness=float(waviness),
    )
    fine_key, coarse_key = jax.random.split(key)

    # Fine part. irfft(X)[m] = sum_j a_j cos(2 pi j m / M_f + phi_j) for
    # X_j = (M_f / 2) a_j e^{i phi_j}; the velocity's bins are X_j times i 2 pi f_j. All
    # M_f / 2 + 1 bins are drawn (no padding copies); the cutoff leaves the ones below the
    # split and the Nyquist bin empty.
    frequencies = np.arange(n_fine // 2 + 1) / fine_period  # Hz
    top = (n_fine // 2 - 0.5) / fine_period
    amplitudes = _bin_amplitudes(frequencies, fine_period, (split, top), **band)
    cos, sin = _unit_phasors(jax.random.uniform(fine_key, frequencies.shape))
    real, imag = 0.5 * n_fine * amplitudes * cos, 0.5 * n_fine * amplitudes * sin
    omega = 2.0 * np.pi * frequencies  # rad/s
    fine_x = jnp.fft.irfft(jax.lax.complex(real, imag), n=n_fine)
    fine_v = jnp.fft.irfft(jax.lax.complex(-omega * imag, omega * real), n=n_fine)

    # Coarse part: the low band at the coarse nodes t_i = i h_c, i = 0..intervals, as one
    # matrix product [a cos(phi), a sin(phi)] @ [[C, -w S], [-S, -w C]] of the node tables
    # C = cos(w t_i), S = sin(w t_i): cheaper than a long FFT for the few nodes needed.
    decimation = n_fine // _COARSE_STEPS  # fine points per coarse step
    coarse_step = decimation * step
    intervals = -(-num_points // decimation)
    coarse_period = max(min_period, fine_period)
    frequencies = np.arange(1, math.ceil(split * coarse_period + 0.5)) / coarse_period
    amplitudes = _bin_amplitudes(frequencies, coarse_period, (0.0, split), **band)
    cos, sin = _unit_phasors(jax.random.uniform(coarse_key, frequencies.shape))
    omega = 2.0 * np.pi * frequencies[:, None]
    arg = omega * (coarse_step * np.arange(intervals + 1))[None, :]  # (bins, nodes), rad
    tables = np.block([[np.cos(arg), -omega * np.sin(arg)], [-np.sin(arg), -omega * np.cos(arg)]])
    nodes = jnp.concatenate([amplitudes * cos, amplitudes * sin]) @ tables
    node_x, node_hv = nodes[: intervals + 1], coarse_step * nodes[intervals + 1 :]  # m, m

    # Cubic Hermite on each coarse interval [i, i + 1] at its `decimation` fine points, as one
    # product (intervals, 4) @ (4, 2 decimation) of [x_i, h_c v_i, x_{i+1}, h_c v_{i+1}] and
    # the basis functions with their derivatives: no gathers (a gather per fine point cost as
    # much as both FFTs).
    u = np.arange(decimation) / decimation
    basis = [2 * u**3 - 3 * u**2 + 1, u**3 - 2 * u**2 + u, 3 * u**2 - 2 * u**3, u**3 - u**2]
    slopes = [6 * u**2 - 6 * u, 3 * u**2 - 4 * u + 1, 6 * u - 6 * u**2, 3 * u**2 - 2 * u]
    weights = np.concatenate([np.stack(basis), np.stack(slopes) / coarse_step], axis=1)
    ends = jnp.stack([node_x[:-1], node_hv[:-1], node_x[1:], node_hv[1:]], axis=1)
    low = ends @ weights  # (intervals, 2 decimation)
    low_x = low[:, :decimation].reshape(-1)
    low_v = low[:, decimation:].reshape(-1)
    return TabulatedRoad(
        start=jnp.zeros(()),
        step=jnp.asarray(step, dtype=float),
        displacements=fine_x[:num_points] + low_x[:num_points],
        velocities=fine_v[:num_points] + low_v[:num_points],
    )
