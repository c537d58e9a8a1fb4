"""Single-rod electro-hydraulic cylinder driven by a critical-centre servo valve (seed 2)."""

import math
from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._core.custom_types import Array, Input, ScalarLike, State
from .._core.numerics import leaf, safe_sqrt
from .._core.units import unit_text
from .._core.validation import check_finite, check_nonnegative, check_positive
from .._signals.hardware import CurrentDriver, SensorChain
from .base import AbstractPlant


_BASE_STATE_NAMES = (
    "position [m]",
    "velocity [m/s]",
    "chamber_1_pressure [Pa]",
    "chamber_2_pressure [Pa]",
)
_SPOOL_STATE_NAME = "valve_spool_command [V]"


def smooth_sign(velocity, sharpness: ScalarLike = 1000.0):
    """The smooth friction shape of Eq. (1), $S(v) = (2/\\pi)\\arctan(k v)$ (dimensionless).

    **Arguments:**

    - `velocity`: load velocity, m/s.
    - `sharpness`: $k$, in s/m; the paper uses 1000 (after its ref. [22]).
    """
    return (2.0 / jnp.pi) * jnp.arctan(sharpness * velocity)


def smooth_sign_derivative(velocity, sharpness: ScalarLike = 1000.0):
    """$S'(v) = (2k/\\pi) / (1 + (k v)^2)$, in s/m (the closed form of
    `docs/models/cylinder.md#23-partial-derivatives`)."""
    return (2.0 * sharpness / jnp.pi) / (1.0 + (sharpness * velocity) ** 2)


class SingleRodCylinder(AbstractPlant):
    """Single-rod hydraulic cylinder with a four-way critical-centre valve, Eqs. (1)-(5) and (7) of
    Chen et al. (IEEE TSMC 2025); the model and its parameters: `docs/models/cylinder.md#1-plant`.

    - load, Eq. (1): $M\\dot v = A_1P_1 - A_2P_2 - B_f v - A_f S(v) + F(t)$
    - chambers, Eqs. (2)-(3): $\\dot P_1 = \\beta_e/V_1(x)\\,(-A_1 v + Q_1 + D_1)$,
      $\\dot P_2 = \\beta_e/V_2(x)\\,(A_2 v - Q_2 - D_2)$, with $V_1 = V_{01} + A_1x$ and
      $V_2 = V_{02} - A_2x$
    - valve, Eqs. (4)-(5) with $x_v = k_v\\,\\mathrm{sat}(u)$:
      $Q_1 = k_{q1}k_v u\\,[s(u)\\sqrt{P_s-P_1} + s(-u)\\sqrt{P_1-P_r}]$,
      $Q_2 = k_{q2}k_v u\\,[s(u)\\sqrt{P_2-P_r} + s(-u)\\sqrt{P_s-P_2}]$.
      The pressures are clipped to $[P_r, P_s]$ inside the square roots, which are gradient
      safe (`safe_sqrt`), so the plant has finite derivatives at $u = 0$ and where a pressure
      reaches $P_r$ or $P_s$.

    State (SI): `[x, v, P1, P2]` (load position m, with $x = 0$ at mid-stroke; velocity m/s; chamber
    pressures Pa). With `valve_lag=True` a fifth entry, the lagged valve command (V), follows
    $\\tau_v\\dot u_s = \\mathrm{sat}(u) - u_s$ (an [A] robustness case, the paper omits valve
    dynamics: `docs/models/cylinder.md#14-numerics-and-the-valve-lag`). `state_names` reflects the
    choice.

    Input: `[valve_command, external_force]` (V, N). The command is hard-saturated to
    $\\pm$`command_limit` inside the plant, so any input is safe.

    Defaults are the nominal values (`docs/models/cylinder.md#12-parameters`): bore 40 mm, rod
    25 mm, stroke 0.5 m, $P_s = 4$ MPa, $P_r = 0$, $M = 70$ kg, $B_f = 50$ N s/m, $A_f = 98$ N,
    $\\beta_e = 10^9$ Pa, $V_{01} = 4.14\\times10^{-4}$ m^3, $V_{02} = 2.91\\times10^{-4}$ m^3,
    $k_qk_v = 2.7\\times10^{-8}$ m^3/(s V Pa^0.5) per edge, no leakage.
    `SingleRodCylinder.true_plant()` gives the mismatched "true" plant.

    Outside the stroke the chamber volumes are floored at 1 % of the dead volumes, only to
    keep a diverging run finite; `envelope_ok` flags such runs long before.
    """

    bore_diameter: ScalarLike = leaf(0.040, unit="m")  # D
    rod_diameter: ScalarLike = leaf(0.025, unit="m")  # d
    stroke: ScalarLike = leaf(0.5, unit="m")  # L (x in [-L/2, L/2])
    supply_pressure: ScalarLike = leaf(4.0e6, unit="Pa")  # Ps
    return_pressure: ScalarLike = leaf(0.0, unit="Pa")  # Pr (gauge)
    mass: ScalarLike = leaf(70.0, unit="kg")  # M
    viscous_friction_coefficient: ScalarLike = leaf(50.0, unit="N s/m")  # Bf
    coulomb_friction_coefficient: ScalarLike = leaf(98.0, unit="N")  # Af
    friction_sharpness: ScalarLike = leaf(1000.0, unit="s/m")  # k in S(v) = (2/pi) atan(k v)
    bulk_modulus: ScalarLike = leaf(1.0e9, unit="Pa")  # beta_e
    dead_volume_1: ScalarLike = leaf(4.14e-4, unit="m^3")  # V01
    dead_volume_2: ScalarLike = leaf(2.91e-4, unit="m^3")  # V02
    valve_flow_gain_1: ScalarLike = leaf(2.7e-8, unit="m^3/(s V Pa^0.5)")  # kq1 kv
    valve_flow_gain_2: ScalarLike = leaf(2.7e-8, unit="m^3/(s V Pa^0.5)")  # kq2 kv
    leakage_flow_1: ScalarLike = leaf(0.0, unit="m^3/s")  # D1 (into chamber 1)
    leakage_flow_2: ScalarLike = leaf(0.0, unit="m^3/s")  # D2 (out of chamber 2)
    # the ripple of D_i(t) = D_i (1 + r sin(2 pi f t)): r (fraction, -) and f (Hz)
    leakage_ripple_fraction: ScalarLike = leaf(0.0, unit="-")
    leakage_ripple_frequency: ScalarLike = leaf(1.0, unit="Hz")
    command_limit: ScalarLike = leaf(10.0, unit="V")  # hard valve saturation
    # tau_v of the valve lag (with valve_lag only)
    valve_time_constant: ScalarLike = leaf(1.0 / (2.0 * math.pi * 35.0), unit="s")
    valve_lag: bool = eqx.field(static=True, default=False)

    input_names: ClassVar[tuple[str, ...]] = ("valve_command [V]", "external_force [N]")
    num_commands: ClassVar[int] = 1

    @property
    def state_names(self) -> tuple[str, ...]:
        """`("position [m]", "velocity [m/s]", "chamber_1_pressure [Pa]",
        "chamber_2_pressure [Pa]")`, plus `"valve_spool_command [V]"` when `valve_lag`."""
        if self.valve_lag:
            return _BASE_STATE_NAMES + (_SPOOL_STATE_NAME,)
        return _BASE_STATE_NAMES

    @property
    def num_states(self) -> int:
        """4, or 5 with the valve lag."""
        return len(self.state_names)

    # --- derived constants ------------------------------------------------------------------
    @property
    def piston_area(self):
        """$A_1 = \\pi D^2/4$, m^2."""
        return jnp.pi * self.bore_diameter**2 / 4.0

    @property
    def annulus_area(self):
        """$A_2 = \\pi(D^2 - d^2)/4$, m^2."""
        return jnp.pi * (self.bore_diameter**2 - self.rod_diameter**2) / 4.0

    @property
    def area_ratio(self):
        """$\\alpha = A_2/A_1$ (dimensionless)."""
        return self.annulus_area / self.piston_area

    def chamber_volumes(self, x) -> tuple[Array, Array]:
        """$(V_1, V_2) = (V_{01} + A_1x,\\ V_{02} - A_2x)$ in m^3, floored at 1 % of the dead
        volumes (only reached far outside the stroke)."""
        v1 = self.dead_volume_1 + self.piston_area * x
        v2 = self.dead_volume_2 - self.annulus_area * x
        return (
            jnp.maximum(v1, 0.01 * self.dead_volume_1),
            jnp.maximum(v2, 0.01 * self.dead_volume_2),
        )

    def load_force(self, y: State) -> Array:
        """$x_3 = F_L = A_1P_1 - A_2P_2$, N (the third state of Eq. (7))."""
        return self.piston_area * y[2] - self.annulus_area * y[3]

    def saturated_command(self, command) -> Array:
        """The valve command clipped to $\\pm$`command_limit`, V."""
        return jnp.clip(command, -self.command_limit, self.command_limit)

    def valve_flows(self, command, p1, p2) -> tuple[Array, Array]:
        """Eqs. (4)-(5): the flows $(Q_1, Q_2)$ in m^3/s for a valve command (V) already
        inside the saturation. $Q_1 > 0$ fills chamber 1, $Q_2 > 0$ drains chamber 2."""
        ps, pr = self.supply_pressure, self.return_pressure
        p1c = jnp.clip(p1, pr, ps)
        p2c = jnp.clip(p2, pr, ps)
        opening = command >= 0
        root_1 = jnp.where(opening, safe_sqrt(ps - p1c), safe_sqrt(p1c - pr))
        root_2 = jnp.where(opening, safe_sqrt(p2c - pr), safe_sqrt(ps - p2c))
        return (
            self.valve_flow_gain_1 * command * root_1,
            self.valve_flow_gain_2 * command * root_2,
        )

    def leakage_flows(self, t) -> tuple[Array, Array]:
        """$(D_1(t), D_2(t))$ in m^3/s: the constant fields with an optional sinusoidal
        ripple of relative size `leakage_ripple_fraction`."""
        ripple = 1.0 + self.leakage_ripple_fraction * jnp.sin(
            2.0 * jnp.pi * self.leakage_ripple_frequency * t
        )
        return self.leakage_flow_1 * ripple, self.leakage_flow_2 * ripple

    def _valve_opening(self, y: State, u: Input) -> Array:
        """The command that sets the valve opening: the saturated input, or the lag state."""
        if self.valve_lag:
            return self.saturated_command(y[4])
        return self.saturated_command(u[0])

    # --- the contract -----------------------------------------------------------------------
    def vector_field(self, t, y: State, u: Input) -> State:
        """Eqs. (1)-(5) on the flat state (see the class docstring); SI units."""
        x, v, p1, p2 = y[0], y[1], y[2], y[3]
        external_force = u[1]
        opening = self._valve_opening(y, u)
        q1, q2 = self.valve_flows(opening, p1, p2)
        d1, d2 = self.leakage_flows(t)
        v1, v2 = self.chamber_volumes(x)
        friction = self.viscous_friction_coefficient * v + self.coulomb_friction_coefficient * (
            smooth_sign(v, self.friction_sharpness)
        )
        acceleration = (self.load_force(y) - friction + external_force) / self.mass
        dp1 = self.bulk_modulus / v1 * (-self.piston_area * v + q1 + d1)
        dp2 = self.bulk_modulus / v2 * (self.annulus_area * v - q2 - d2)
        rates = [v, acceleration, dp1, dp2]
        if self.valve_lag:
            rates.append((self.saturated_command(u[0]) - y[4]) / self.valve_time_constant)
        return jnp.stack(rates)

    def vector_field_vjp(self, t, y: State, u: Input, cotangent: State) -> tuple[State, Input]:
        """The VJP of `vector_field` in `(y, u)`, written out (see `AbstractPlant`).

        The chain through Eqs. (1)-(5) by hand; the scalar derivatives of the piecewise pieces
        (valve flows with their pressure clips and roots, command saturation, volume floors,
        friction shape) are
        element-wise forward-mode derivatives of the very functions `vector_field` uses, so
        kinks and ties differentiate exactly as autodiff does.
        """
        x, v, p1, p2 = y[0], y[1], y[2], y[3]
        g = [cotangent[i] for i in range(self.num_states)]
        a1, a2, beta, m = self.piston_area, self.annulus_area, self.bulk_modulus, self.mass

        def slope(f, z):
            return jax.jvp(f, (z,), (jnp.ones_like(z),))[1]

        command = y[4] if self.valve_lag else u[0]
        opening = self.saturated_command(command)
        q1, q2 = self.valve_flows(opening, p1, p2)
        d1, d2 = self.leakage_flows(t)
        v1, v2 = self.chamber_volumes(x)
        n1 = -a1 * v + q1 + d1
        n2 = a2 * v - q2 - d2
        # cotangents of the two flow balances and of the volumes
        c1, c2 = g[2] * beta / v1, g[3] * beta / v2
        x_bar = -c1 * n1 / v1 * slope(lambda z: self.chamber_volumes(z)[0], x) - c2 * n2 / v2 * (
            slope(lambda z: self.chamber_volumes(z)[1], x)
        )
        friction_slope = self.viscous_friction_coefficient + self.coulomb_friction_coefficient * (
            slope(lambda z: smooth_sign(z, self.friction_sharpness), v)
        )
        v_bar = g[0] - g[1] * friction_slope / m - a1 * c1 + a2 * c2
        # Eqs. (4)-(5): Q1 depends on (opening, P1) only, Q2 on (opening, P2)
        dq1_dp1 = slope(lambda z: self.valve_flows(opening, z, p2)[0], p1)
        dq2_dp2 = slope(lambda z: self.valve_flows(opening, p1, z)[1], p2)
        dq_dopening = slope(lambda c: jnp.stack(self.valve_flows(c, p1, p2)), opening)
        p1_bar = g[1] * a1 / m + c1 * dq1_dp1
        p2_bar = -g[1] * a2 / m - c2 * dq2_dp2
        opening_bar = c1 * dq_dopening[0] - c2 * dq_dopening[1]
        command_bar = opening_bar * slope(self.saturated_command, command)
        rows = [x_bar, v_bar, p1_bar, p2_bar]
        if self.valve_lag:
            tau = self.valve_time_constant
            rows.append(command_bar - g[4] / tau)
            u0_bar = g[4] / tau * slope(self.saturated_command, u[0])
        else:
            u0_bar = command_bar
        return jnp.stack(rows), jnp.stack([u0_bar, g[1] / m])

    def outputs(self, t, y: State, u: Input) -> dict[str, Array]:
        """Load force $x_3$ (N), acceleration (m/s^2), valve flows $Q_1, Q_2$ (m^3/s), the
        saturated valve command that sets the opening (V) and the chamber volumes (m^3)."""
        dy = self.vector_field(t, y, u)
        opening = self._valve_opening(y, u)
        q1, q2 = self.valve_flows(opening, y[2], y[3])
        v1, v2 = self.chamber_volumes(y[0])
        return {
            "load_force": self.load_force(y),
            "acceleration": dy[1],
            "flow_1": q1,
            "flow_2": q2,
            "valve_opening_command": opening,
            "chamber_1_volume": v1,
            "chamber_2_volume": v2,
        }

    def envelope_ok(self, y: State) -> Array:
        """Finite state; $|x| \\le L$ (twice the half stroke) with both chamber volumes
        positive; $|v| \\le 10$ m/s; both pressures within one supply span of $[P_r, P_s]$.
        Generous on purpose: it flags numerical divergence, not poor control."""
        x, v, p1, p2 = y[0], y[1], y[2], y[3]
        span = self.supply_pressure - self.return_pressure
        low = self.return_pressure - span
        high = self.supply_pressure + span
        volumes_positive = (self.dead_volume_1 + self.piston_area * x > 0) & (
            self.dead_volume_2 - self.annulus_area * x > 0
        )
        ok = (
            jnp.all(jnp.isfinite(y))
            & (jnp.abs(x) <= self.stroke)
            & volumes_positive
            & (jnp.abs(v) <= 10.0)
            & (p1 >= low)
            & (p1 <= high)
            & (p2 >= low)
            & (p2 <= high)
        )
        if self.valve_lag:
            ok = ok & (jnp.abs(y[4]) <= 2.0 * self.command_limit)
        return ok

    def validate(self) -> None:
        """Raise `ValueError` for a non-positive diameter, stroke, supply pressure, mass,
        bulk modulus, dead volume, valve flow gain, command limit or valve time constant; a
        rod diameter not below the bore; a return pressure negative or not below the supply;
        negative friction; non-finite leakage; a dead volume that empties inside the stroke."""
        name = "SingleRodCylinder"
        for field in (
            "bore_diameter",
            "rod_diameter",
            "stroke",
            "supply_pressure",
            "mass",
            "bulk_modulus",
            "dead_volume_1",
            "dead_volume_2",
            "valve_flow_gain_1",
            "valve_flow_gain_2",
            "command_limit",
            "valve_time_constant",
            "friction_sharpness",
        ):
            check_positive(f"{name}.{field}", getattr(self, field), unit_text(self, field))
        for field in (
            "viscous_friction_coefficient",
            "coulomb_friction_coefficient",
            "return_pressure",
            "leakage_ripple_fraction",
            "leakage_ripple_frequency",
        ):
            check_nonnegative(f"{name}.{field}", getattr(self, field), unit_text(self, field))
        for field in ("leakage_flow_1", "leakage_flow_2"):
            check_finite(f"{name}.{field}", getattr(self, field), unit_text(self, field))
        bore, rod = _concrete_float(self.bore_diameter), _concrete_float(self.rod_diameter)
        if bore is not None and rod is not None and rod >= bore:
            raise ValueError(
                f"{name}.rod_diameter must be < bore_diameter = {bore!r} m, got {rod!r} m"
            )
        ps, pr = _concrete_float(self.supply_pressure), _concrete_float(self.return_pressure)
        if ps is not None and pr is not None and pr >= ps:
            raise ValueError(
                f"{name}.return_pressure must be < supply_pressure = {ps!r} Pa, got {pr!r} Pa"
            )
        stroke = _concrete_float(self.stroke)
        v01, v02 = _concrete_float(self.dead_volume_1), _concrete_float(self.dead_volume_2)
        if None not in (bore, rod, stroke, v01, v02):
            half = stroke / 2.0
            a1 = math.pi * bore**2 / 4.0
            a2 = math.pi * (bore**2 - rod**2) / 4.0
            if v01 - a1 * half <= 0:
                raise ValueError(
                    f"{name}.dead_volume_1 must exceed A1*stroke/2 = {a1 * half!r} m^3 so that "
                    f"V1 > 0 over the stroke, got {v01!r} m^3"
                )
            if v02 - a2 * half <= 0:
                raise ValueError(
                    f"{name}.dead_volume_2 must exceed A2*stroke/2 = {a2 * half!r} m^3 so that "
                    f"V2 > 0 over the stroke, got {v02!r} m^3"
                )

    def check_state(self, y0) -> None:
        """Raise `ValueError` (naming the entry, value and unit) unless an initial state `y0`
        is physical: position inside the stroke $[-L/2, L/2]$ (m), finite velocity (m/s), both
        chamber pressures inside $[P_r, P_s]$ (Pa) and, with `valve_lag`, a finite spool
        command (V). Skipped for traced values. The seed 2 scenario builders call it on
        their `y0` (the engine accepts any `y0`)."""
        values = _concrete_vector(y0)
        if values is None:
            return
        if values.shape != (self.num_states,):
            raise ValueError(
                f"SingleRodCylinder initial state must have shape ({self.num_states},), "
                f"got shape {values.shape}"
            )
        values = [float(v) for v in values]
        for i, name in enumerate(self.state_names):
            if not math.isfinite(values[i]):
                raise ValueError(
                    f"SingleRodCylinder initial {name} must be finite, got {values[i]!r}"
                )
        half = _concrete_float(self.stroke)
        if half is not None:
            half = 0.5 * half
            if not (-half <= values[0] <= half):
                raise ValueError(
                    f"SingleRodCylinder initial position must lie inside the stroke "
                    f"[{-half!r}, {half!r}] m, got {values[0]!r} m"
                )
        ps, pr = _concrete_float(self.supply_pressure), _concrete_float(self.return_pressure)
        if ps is not None and pr is not None:
            for i, label in ((2, "chamber_1_pressure"), (3, "chamber_2_pressure")):
                if not (pr <= values[i] <= ps):
                    raise ValueError(
                        f"SingleRodCylinder initial {label} must lie in [Pr, Ps] = "
                        f"[{pr!r}, {ps!r}] Pa, got {values[i]!r} Pa"
                    )

    def default_sensor(self) -> SensorChain:
        """Ideal sensors of the four states the ARC measures, $[x, v, P_1, P_2]$ (m, m/s, Pa,
        Pa), named `position`, `velocity`, `p1`, `p2`: no lag, no noise, no ADC (`docs/models/cylinder.md#12-parameters`'s
        [A] choice; the paper describes none). The valve lag state, if any, is not measured."""
        return SensorChain.ideal((0, 1, 2, 3), ("position", "velocity", "p1", "p2"))

    def default_driver(self) -> CurrentDriver:
        """A hard saturation of the valve command at $\\pm$`command_limit` (10 V, `docs/models/cylinder.md#12-parameters`),
        no DAC. (`CurrentDriver` names the seed 1 driver; here its limit is in V.)"""
        return CurrentDriver(limit=self.command_limit, dac=False)

    # --- helpers ----------------------------------------------------------------------------
    def equilibrium_state(self, position: ScalarLike = 0.0, external_force: ScalarLike = 0.0):
        """The initial state of `docs/models/cylinder.md#12-parameters`: at rest at `position` (m),
        with $A_1P_1 - A_2P_2 = -F$ (load force balancing the external force `external_force`, N)
        and equal valve drops $P_s - P_1 = P_2 - P_r$. With $P_r = 0$ and $F = 0$ this is
        $P_1 = P_sA_2/(A_1+A_2)$, $P_2 = P_sA_1/(A_1+A_2)$. The lag state, if any, is 0 V.

        At $v = 0$ and $u = 0$ every pressure pair is an equilibrium; this one centres the
        operating point between the supply and return rails.
        """
        a1, a2 = self.piston_area, self.annulus_area
        total = self.supply_pressure + self.return_pressure
        p1 = (a2 * total - external_force) / (a1 + a2)
        p2 = total - p1
        entries = [jnp.asarray(position, dtype=float), jnp.zeros(()), p1, p2]
        if self.valve_lag:
            entries.append(jnp.zeros(()))
        return jnp.stack([jnp.asarray(e, dtype=float) for e in entries])

    def hydraulic_natural_frequency(self, position: ScalarLike = 0.0) -> Array:
        """$\\omega_h = \\sqrt{\\beta_e(A_1^2/V_1 + A_2^2/V_2)/M}$ at `position`, rad/s (288 rad/s,
        46 Hz, at mid-stroke with the defaults; `docs/models/cylinder.md#13-derived-quantities`)."""
        v1, v2 = self.chamber_volumes(position)
        stiffness = self.bulk_modulus * (self.piston_area**2 / v1 + self.annulus_area**2 / v2)
        return jnp.sqrt(stiffness / self.mass)

    @classmethod
    def true_plant(cls, **overrides) -> "SingleRodCylinder":
        """The mismatched "true" plant (`docs/models/cylinder.md#12-parameters`, [A]): $M = 75$ kg,
        $B_f = 150$ N s/m, $A_f = 60$ N, $\\beta_e = 8\\times10^8$ Pa,
        $D_1 = D_2 = 3\\times10^{-8}$ m^3/s with a 10 % ripple at 1 Hz (ripple frequency [A],
        ours). Feed `jarc.signals.LoadForce()` as the external force input.
        Keyword `overrides` replace any field.
        """
        values = dict(
            mass=75.0,
            viscous_friction_coefficient=150.0,
            coulomb_friction_coefficient=60.0,
            bulk_modulus=8.0e8,
            leakage_flow_1=3.0e-8,
            leakage_flow_2=3.0e-8,
            leakage_ripple_fraction=0.1,
            leakage_ripple_frequency=1.0,
        )
        values.update(overrides)
        return cls(**values)


def _concrete_vector(value):
    """`value` as a 1-D float numpy array, None for a tracer."""
    if isinstance(value, jax.core.Tracer):
        return None
    return np.asarray(value, dtype=float)


def _concrete_float(value) -> float | None:
    """`float(value)` for a concrete scalar, None for a tracer or a non-scalar."""
    if isinstance(value, jax.core.Tracer):
        return None
    try:
        return float(value)
    except (TypeError, ValueError):
        return None


__all__ = [
    "SingleRodCylinder",
    "smooth_sign",
    "smooth_sign_derivative",
]
