"""Motion references for the cylinder: jerk-limited S-curves and sines (seed 2,
`docs/models/cylinder.md#28-reference-trajectories`), and the family of both experiments' S-curves
and a sinusoid that a Monte Carlo draws from."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._core.custom_types import Array, ScalarLike
from .._core.numerics import leaf
from .._core.validation import _concrete, check_finite, check_nonnegative, check_positive
from .base import AbstractReference


# Jerk sign of the 7 segments of one move: +j, 0, -j, 0, -j, 0, +j.
_JERK_SIGNS = (1.0, 0.0, -1.0, 0.0, -1.0, 0.0, 1.0)


def _move_timing(travel, max_velocity, max_acceleration, max_jerk):
    """Peak velocity, peak acceleration and segment times of a rest-to-rest 7-segment move.

    The move uses the limits where it can; when the travel is too short to reach
    `max_velocity` (or `max_acceleration`) the peak is lowered so that the cruise (or the
    constant-acceleration) segments have zero length. All in jnp, so traced limits work.

    **Returns:** `(v_peak, a_peak, (t_jerk, t_accel, t_cruise))` in m/s, m/s^2, s.
    """
    L, V, A, J = travel, max_velocity, max_acceleration, max_jerk
    # Peak velocity if the acceleration phase is trapezoidal (needs v >= A^2/J):
    # L = v^2/A + v A/J.
    v_trapezoid = 0.5 * (-(A**2) / J + jnp.sqrt((A**2 / J) ** 2 + 4.0 * A * L))
    # Peak velocity if the acceleration phase is triangular (v < A^2/J): L = 2 v^1.5 / sqrt(J).
    v_triangle = (0.5 * L * jnp.sqrt(J)) ** (2.0 / 3.0)
    v_short = jnp.where(v_trapezoid >= A**2 / J, v_trapezoid, v_triangle)
    # Distance needed to reach V and stop again.
    a_at_V = jnp.minimum(A, jnp.sqrt(V * J))
    distance_at_V = V * (V / a_at_V + a_at_V / J)
    v_peak = jnp.where(L >= distance_at_V, V, jnp.minimum(v_short, V))
    a_peak = jnp.minimum(A, jnp.sqrt(v_peak * J))
    t_jerk = a_peak / J
    t_accel = jnp.maximum(v_peak / a_peak - t_jerk, 0.0)
    t_cruise = jnp.maximum(L / v_peak - (t_accel + 2.0 * t_jerk), 0.0)
    return v_peak, a_peak, (t_jerk, t_accel, t_cruise)


class SCurveReference(AbstractReference):
    """Back-and-forth jerk-limited (7-segment) S-curve,
    `docs/models/cylinder.md#28-reference-trajectories`.

    Each half period is one rest-to-rest move of length `travel` (m) followed by a dwell:
    from `start` to `start + travel` in the first half period, back in the second, and so
    on. The jerk is piecewise constant with segments $(t_j, t_a, t_j, t_v, t_j, t_a, t_j)$,
    $t_j = a/j$, $t_a = v/a - t_j$, $t_v = L/v - (t_a + 2t_j)$; if the travel is too short
    for the limits, the peak velocity (and acceleration) is lowered. Hence $x_d^{(3)}$ is
    bounded and piecewise constant (Assumption 1 of the paper). For $t < 0$ the reference
    rests at `start`.

    `start` defaults to $-L/2$ (mid-stroke origin, travel from $-L/2$ to $+L/2$).

    Call it on a time array (s) of any shape: `xd, xd1, xd2, xd3 = ref(t)` (m, m/s,
    m/s^2, m/s^3), or `ref.derivatives(t)` for the stacked `(4, *t.shape)` array. Pure
    vectorised JAX: no loop over time.
    """

    travel: ScalarLike = leaf()  # m
    max_velocity: ScalarLike = leaf()  # m/s
    max_acceleration: ScalarLike = leaf()  # m/s^2
    max_jerk: ScalarLike = leaf()  # m/s^3
    half_period: ScalarLike = leaf()  # s, one move + dwell
    start: ScalarLike | None = None  # m; None means -travel/2

    @classmethod
    def exp1(cls) -> "SCurveReference":
        """Experiment 1 of the paper: 0.30 m, 0.15 m/s [P], 0.15 m/s^2 [P],
        1.5 m/s^3 [A], half period 5 s (move 3.1 s + dwell 1.9 s)."""
        return cls(0.30, 0.15, 0.15, 1.5, 5.0)

    @classmethod
    def exp2(cls) -> "SCurveReference":
        """Experiment 2 of the paper: 0.30 m, 0.25 m/s [P], 1.0 m/s^2 [P],
        10 m/s^3 [A], half period 2.5 s (move 1.55 s + dwell 0.95 s)."""
        return cls(0.30, 0.25, 1.0, 10.0, 2.5)

    @property
    def start_position(self):
        """Where the reference starts (and returns to), m."""
        if self.start is None:
            return -0.5 * self.travel
        return self.start

    def timing(self):
        """`(v_peak, a_peak, (t_jerk, t_accel, t_cruise))`: the reached peaks (m/s, m/s^2)
        and the segment durations (s)."""
        return _move_timing(self.travel, self.max_velocity, self.max_acceleration, self.max_jerk)

    @property
    def move_duration(self):
        """Duration of one move, $4t_j + 2t_a + t_v$, s."""
        _, _, (t_jerk, t_accel, t_cruise) = self.timing()
        return 4.0 * t_jerk + 2.0 * t_accel + t_cruise

    def _segments(self):
        """Segment start times (7,), jerks (7,) and the (x, v, a) at each segment start."""
        _, _, (t_jerk, t_accel, t_cruise) = self.timing()
        durations = [t_jerk, t_accel, t_jerk, t_cruise, t_jerk, t_accel, t_jerk]
        jerks = [sign * self.max_jerk for sign in _JERK_SIGNS]
        starts, xs, vs, accs = [], [], [], []
        t0 = x = v = a = jnp.zeros(())
        # A loop over the 7 segments of the profile (not over time): exact polynomial
        # integration of piecewise-constant jerk.
        for duration, jerk in zip(durations, jerks):
            starts.append(t0)
            xs.append(x)
            vs.append(v)
            accs.append(a)
            h = duration
            x = x + v * h + a * h**2 / 2.0 + jerk * h**3 / 6.0
            v = v + a * h + jerk * h**2 / 2.0
            a = a + jerk * h
            t0 = t0 + h
        return tuple(jnp.stack(jnp.broadcast_arrays(*z)) for z in (starts, jerks, xs, vs, accs))

    def _single_move(self, tau):
        """Position offset (0 to `travel`) and derivatives of one move at local time `tau`."""
        starts, jerks, xs, vs, accs = self._segments()
        duration = self.move_duration
        inside = (tau >= 0) & (tau < duration)
        tau_c = jnp.clip(tau, 0.0, duration)
        index = jnp.clip(jnp.searchsorted(starts, tau_c, side="right") - 1, 0, 6)
        h = tau_c - starts[index]
        jerk, x0, v0, a0 = jerks[index], xs[index], vs[index], accs[index]
        pos = x0 + v0 * h + a0 * h**2 / 2.0 + jerk * h**3 / 6.0
        vel = v0 + a0 * h + jerk * h**2 / 2.0
        acc = a0 + jerk * h
        # After the move: exactly at `travel` and at rest (no round-off residue).
        pos = jnp.where(tau >= duration, self.travel, pos)
        vel = jnp.where(inside, vel, 0.0)
        acc = jnp.where(inside, acc, 0.0)
        jerk = jnp.where(inside, jerk, 0.0)
        return pos, vel, acc, jerk

    def __call__(self, t) -> tuple[Array, Array, Array, Array]:
        """$(x_d, \\dot x_d, \\ddot x_d, x_d^{(3)})$ at times `t` (s): m, m/s, m/s^2, m/s^3."""
        t = jnp.asarray(t, dtype=float)
        period = 2.0 * self.half_period
        phase = jnp.mod(jnp.maximum(t, 0.0), period)
        backward = phase >= self.half_period
        tau = jnp.where(backward, phase - self.half_period, phase)
        tau = jnp.where(t < 0, -1.0, tau)  # at rest before t = 0
        pos, vel, acc, jerk = self._single_move(tau)
        pos = jnp.where(t < 0, 0.0, pos)
        direction = jnp.where(backward, -1.0, 1.0)
        offset = jnp.where(backward, self.travel - pos, pos)
        return self.start_position + offset, direction * vel, direction * acc, direction * jerk

    def derivatives(self, t) -> Array:
        """`jnp.stack(self(t))`: shape `(4, *t.shape)`."""
        return jnp.stack(self(t))

    def validate(self) -> None:
        """Raise `ValueError` for a non-positive travel, limit or half period, or a move
        (at these limits) longer than the half period."""
        name = "SCurveReference"
        for field, unit in [
            ("travel", "m"),
            ("max_velocity", "m/s"),
            ("max_acceleration", "m/s^2"),
            ("max_jerk", "m/s^3"),
            ("half_period", "s"),
        ]:
            check_positive(f"{name}.{field}", getattr(self, field), unit)
        if self.start is not None:
            check_finite(f"{name}.start", self.start, "m")
        leaves = (self.travel, self.max_velocity, self.max_acceleration, self.max_jerk)
        if any(isinstance(v, jax.core.Tracer) for v in leaves + (self.half_period,)):
            return
        duration = float(np.asarray(self.move_duration))
        half = float(np.asarray(self.half_period))
        if duration > half * (1.0 + 1e-12):
            raise ValueError(
                f"{name}.half_period must be >= the move duration {duration:.12g} s "
                f"(travel {float(np.asarray(self.travel)):.12g} m at the given limits), "
                f"got {half!r} s"
            )


class SineReference(AbstractReference):
    """$x_d(t) = x_0 + a\\sin(2\\pi f t + \\varphi)$ and its first three derivatives.

    **Arguments:** `amplitude` (m), `frequency` (Hz), `offset` $x_0$ (m), `phase`
    $\\varphi$ (rad). Call on a time array (s): `xd, xd1, xd2, xd3 = ref(t)`.
    """

    amplitude: ScalarLike = leaf()  # m
    frequency: ScalarLike = leaf()  # Hz
    offset: ScalarLike = leaf(0.0)  # m
    phase: ScalarLike = leaf(0.0)  # rad

    def __call__(self, t) -> tuple[Array, Array, Array, Array]:
        """$(x_d, \\dot x_d, \\ddot x_d, x_d^{(3)})$ at times `t` (s)."""
        t = jnp.asarray(t, dtype=float)
        w = 2.0 * jnp.pi * self.frequency
        angle = w * t + self.phase
        s, c = jnp.sin(angle), jnp.cos(angle)
        a = self.amplitude
        return self.offset + a * s, a * w * c, -a * w**2 * s, -a * w**3 * c

    def derivatives(self, t) -> Array:
        """`jnp.stack(self(t))`: shape `(4, *t.shape)`."""
        return jnp.stack(self(t))

    def validate(self) -> None:
        """Raise `ValueError` for a non-positive frequency or a negative/non-finite amplitude."""
        check_positive("SineReference.frequency", self.frequency, "Hz")
        check_finite("SineReference.amplitude", self.amplitude, "m")
        check_finite("SineReference.offset", self.offset, "m")
        check_finite("SineReference.phase", self.phase, "rad")


# The paper's two S-curves (`docs/models/cylinder.md#28-reference-trajectories`) as (travel m, v
# m/s, a m/s^2, j m/s^3, dwell s): the dwell is the half period minus the move, 5 - 3.1 s and 2.5 -
# 1.55 s.
_EXPERIMENT_CURVES = ((0.30, 0.15, 0.15, 1.5, 1.9), (0.30, 0.25, 1.0, 10.0, 0.95))


class ReferenceFamily(AbstractReference):
    """One reference of a family, chosen by a leaf: the back-and-forth S-curve of Exp. 1 or of Exp.
    2 (`docs/models/cylinder.md#28-reference-trajectories`), or a sinusoid over the same stroke,
    each with a drawn amplitude, speed and dwell. Every field is a JAX leaf, so a `jarc.Uncertainty`
    draws the shape with the rest of a member (`reference.shape`, `reference.amplitude`, ...) and a
    whole Monte Carlo batch of different references is one `jax.vmap`: the call evaluates the
    S-curve and the sinusoid and selects with `jnp.where` (both are a few polynomial and
    trigonometric terms per sample).

    - `shape` (-): 0 the Exp. 1 S-curve (0.30 m, 0.15 m/s, 0.15 m/s^2, 1.5 m/s^3, dwell 1.9 s),
      1 the Exp. 2 S-curve (0.30 m, 0.25 m/s, 1.0 m/s^2, 10 m/s^3, dwell 0.95 s), 2 the sinusoid
      $x_d = -\\tfrac{1}{2}L\\cos(2\\pi f t)$, which starts at rest at $-L/2$ like the
      S-curves (draw it with `jarc.distributions.Choice((0, 1, 2))`).
    - `amplitude` (-): the travel $L$ is 0.30 m times it; the S-curve's velocity, acceleration
      and jerk limits scale with it too, so the move keeps its timing and shape.
    - `speed` (-): a time scale $s$: the S-curve's limits become $s v$, $s^2 a$, $s^3 j$ (the
      move takes $1/s$ of its time), the sinusoid's frequency $s f$.
    - `dwell` (-): the rest after each S-curve move relative to the experiment's (1.9 s or
      0.95 s); not scaled by `speed`. The sinusoid has none.
    - `sine_frequency` (Hz): $f$ at speed 1; default 0.25 Hz (peak 0.24 m/s and 0.37 m/s^2 at
      amplitude 1, inside the valve's 0.3 m/s).

    At amplitude, speed and dwell 1, shapes 0 and 1 are `SCurveReference.exp1()` and `.exp2()`
    (to round-off in the half period). Call it on a time array (s): `xd, xd1, xd2, xd3 =
    ref(t)` (m, m/s, m/s^2, m/s^3).
    """

    shape: ScalarLike = leaf(1.0)  # -
    amplitude: ScalarLike = leaf(1.0)  # -
    speed: ScalarLike = leaf(1.0)  # -
    dwell: ScalarLike = leaf(1.0)  # -
    sine_frequency: ScalarLike = leaf(0.25)  # Hz

    @classmethod
    def exp1(cls, **overrides) -> "ReferenceFamily":
        """The Exp. 1 S-curve (`shape` 0) at the paper's amplitude, speed and dwell."""
        return cls(**{"shape": 0.0, **overrides})

    @classmethod
    def exp2(cls, **overrides) -> "ReferenceFamily":
        """The Exp. 2 S-curve (`shape` 1) at the paper's amplitude, speed and dwell."""
        return cls(**{"shape": 1.0, **overrides})

    @classmethod
    def sine(cls, **overrides) -> "ReferenceFamily":
        """The sinusoid (`shape` 2)."""
        return cls(**{"shape": 2.0, **overrides})

    def _index(self):
        return jnp.clip(jnp.round(jnp.asarray(self.shape, dtype=float)), 0.0, 2.0)

    def s_curve(self) -> SCurveReference:
        """The S-curve this member would follow (Exp. 1's limits for `shape` 0, else Exp. 2's),
        scaled by `amplitude`, `speed` and `dwell`."""
        first = self._index() == 0.0
        travel, v, a, j, dwell = (
            jnp.where(first, one, two) for one, two in zip(*_EXPERIMENT_CURVES)
        )
        k, s = self.amplitude, self.speed
        curve = SCurveReference(k * travel, k * s * v, k * s**2 * a, k * s**3 * j, 1.0)
        return eqx.tree_at(lambda c: c.half_period, curve, curve.move_duration + self.dwell * dwell)

    def sinusoid(self) -> SineReference:
        """The sinusoid this member would follow: amplitude $L/2$, frequency `speed` x
        `sine_frequency`, from $-L/2$ at rest."""
        travel = _EXPERIMENT_CURVES[1][0] * self.amplitude
        return SineReference(0.5 * travel, self.speed * self.sine_frequency, 0.0, -0.5 * jnp.pi)

    def __call__(self, t) -> tuple[Array, Array, Array, Array]:
        """$(x_d, \\dot x_d, \\ddot x_d, x_d^{(3)})$ at times `t` (s): m, m/s, m/s^2, m/s^3."""
        is_sine = self._index() == 2.0
        curve, sine = self.s_curve()(t), self.sinusoid()(t)
        return tuple(jnp.where(is_sine, b, a) for a, b in zip(curve, sine))

    def derivatives(self, t) -> Array:
        """`jnp.stack(self(t))`: shape `(4, *t.shape)`."""
        return jnp.stack(self(t))

    def validate(self) -> None:
        """Raise `ValueError` for a `shape` other than 0, 1 or 2, a non-positive amplitude,
        speed or sine frequency, or a negative dwell (skipped for traced leaves)."""
        name = "ReferenceFamily"
        shape = _concrete(self.shape)
        if shape is not None and float(shape) not in (0.0, 1.0, 2.0):
            raise ValueError(
                f"{name}.shape must be 0 (Exp. 1 S-curve), 1 (Exp. 2 S-curve) or 2 (sinusoid) "
                f"(dimensionless), got {float(shape)!r}"
            )
        check_positive(f"{name}.amplitude", self.amplitude, "(dimensionless, x 0.30 m)")
        check_positive(f"{name}.speed", self.speed, "(dimensionless time scale)")
        check_nonnegative(f"{name}.dwell", self.dwell, "(dimensionless, x the experiment's)")
        check_positive(f"{name}.sine_frequency", self.sine_frequency, "Hz")


__all__ = ["ReferenceFamily", "SCurveReference", "SineReference"]
