"""Road profiles for the quarter car: sine, bump and ISO 8608 random roads."""

import abc

import jax
import jax.numpy as jnp

from .._custom_types import Array, Float, Key, ScalarLike
from .._engine.numerics import leaf
from .._engine.validation import check_finite, check_nonnegative, check_positive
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
    three times the valve's no-load limit (sheet section 11). Pass `amplitude=0.1` for the literal
    case.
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
