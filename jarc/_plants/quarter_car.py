"""Quarter-car active suspension with an electro-hydraulic actuator (seed 1)."""

from typing import ClassVar

import jax
import jax.numpy as jnp
import numpy as np

from .._core.custom_types import Array, Input, ScalarLike, State
from .._core.numerics import leaf, safe_sqrt
from .._core.units import unit_text
from .._core.validation import check_nonnegative, check_positive
from .._signals.hardware import CurrentDriver, SensorChain
from .base import AbstractPlant


PSI = 6894.757293168361  # Pa per psi


class QuarterCar(AbstractPlant):
    """Quarter car with a single-stage servo valve and a double-acting cylinder.

    Equations (Chantranuwathana & Peng, seed 1; `docs/models/quarter_car.md#2-actuator`):

    - body, Eq. (2.1): $m_s \\ddot x_c = k_s(x_w - x_c) + c_s(\\dot x_w - \\dot x_c) + F_a$
    - wheel, Eq. (2.2): $m_{us}\\ddot x_w = -k_s(x_w - x_c) - c_s(\\dot x_w - \\dot x_c)
      - k_{us}(x_w - x_r) - c_{us}(\\dot x_w - \\dot x_r) - F_a$
    - servo valve, Eq. (2.4)/(4.2): $\\tau \\dot x_{sp} = -x_{sp} + K_{sv} i_{sv}$
    - force, Eq. (3.1): $\\dot F_a = \\theta_1[-k_1(\\dot x_c - \\dot x_w) - k_2F_a + k_3 u] + d$
      with $\\theta_1 = \\beta/V$, $k_1 = 2A_p^2$, $k_3 = 2A_pK_{xd}$, $k_2$ the leakage coefficient
      (`docs/models/quarter_car.md#23-leakage`), and the valve flow variable of Eq. (3.2)
      $u = x_{sp}\\sqrt{\\max(P_s - \\mathrm{sgn}(x_{sp})F_a/A_p, 0)}$.

    State (SI): `[x_w - x_r, dx_w/dt, x_c - x_w, dx_c/dt, F_a, x_sp]`
    (tyre deflection m, wheel velocity m/s, suspension deflection m, body velocity m/s,
    actuator force N, spool position m). $F_a > 0$ pushes the body up.

    Input: `[i_sv, x_r, dx_r/dt]` (held valve current A, road displacement m, road velocity
    m/s). Road displacement does not enter the dynamics (the state is relative to the road)
    but is part of the contract so that a user's road model plugs in unchanged.

    Defaults are Table 1 of the paper (`docs/models/quarter_car.md#0-symbols-units-and-parameters`),
    with two corrections (`docs/models/quarter_car.md#11-table-1-and-the-road-amplitude`): the
    chamber volume is in m^3 (the Table prints m^2), and the leakage $k_2 = V/\\beta$ (so
    $\\theta_1 k_2 = 1$ 1/s, after Alleyne & Hedrick 1995) since the paper gives no value; pass 0 to
    remove it.
    """

    sprung_mass: ScalarLike = leaf(243.0, unit="kg")
    unsprung_mass: ScalarLike = leaf(40.0, unit="kg")
    suspension_damping: ScalarLike = leaf(370.0, unit="N s/m")
    tyre_damping: ScalarLike = leaf(414.0, unit="N s/m")
    suspension_stiffness: ScalarLike = leaf(14671.0, unit="N/m")
    tyre_stiffness: ScalarLike = leaf(124660.0, unit="N/m")
    servo_valve_time_constant: ScalarLike = leaf(0.0046, unit="s")
    piston_area: ScalarLike = leaf(0.0011, unit="m^2")
    orifice_coefficient: ScalarLike = leaf(0.0011, unit="m^3/(s N^0.5)")  # K_xd
    chamber_volume: ScalarLike = leaf(1.16e-4, unit="m^3")
    bulk_modulus: ScalarLike = leaf(4.4e7, unit="Pa")
    servo_valve_gain: ScalarLike = leaf(0.0157, unit="m/A")  # K_sv
    supply_pressure: ScalarLike = leaf(1000.0 * PSI, unit="Pa")
    leakage_coefficient: ScalarLike = leaf(1.16e-4 / 4.4e7, unit="m^5/(N s)")  # k2
    force_rate_disturbance: ScalarLike = leaf(0.0, unit="N/s")  # d in Eq. (3.1)

    state_names: ClassVar[tuple[str, ...]] = (
        "tyre_deflection [m]",
        "wheel_velocity [m/s]",
        "suspension_deflection [m]",
        "body_velocity [m/s]",
        "actuator_force [N]",
        "spool_position [m]",
    )
    input_names: ClassVar[tuple[str, ...]] = (
        "valve_current [A]",
        "road_displacement [m]",
        "road_velocity [m/s]",
    )
    num_commands: ClassVar[int] = 1

    # --- derived constants of Eq. (3.1) -------------------------------------------------------
    @property
    def theta1(self):
        """$\\theta_1 = \\beta/V$, N/m^5."""
        return self.bulk_modulus / self.chamber_volume

    @property
    def k1(self):
        """$k_1 = 2A_p^2$, m^4."""
        return 2.0 * self.piston_area**2

    @property
    def k3(self):
        """$k_3 = 2A_pK_{xd}$, m^5/(s N^0.5)."""
        return 2.0 * self.piston_area * self.orifice_coefficient

    @property
    def max_force(self):
        """$A_pP_s$, N: the largest force the cylinder can hold."""
        return self.piston_area * self.supply_pressure

    def valve_flow_variable(self, spool_position, force):
        """Eq. (3.2): $u = x_{sp}\\sqrt{P_s - \\mathrm{sgn}(x_{sp})F_a/A_p}$, in N^0.5."""
        drop = self.supply_pressure - jnp.sign(spool_position) * force / self.piston_area
        return spool_position * safe_sqrt(drop)

    def vector_field(self, t, y: State, u: Input) -> State:
        """Eqs. (2.1), (2.2), (3.1), (3.2), (4.2) on the flat state; see the class docstring."""
        del t
        x1, x2, x3, x4, force, spool = y[0], y[1], y[2], y[3], y[4], y[5]
        current, road_velocity = u[0], u[2]
        spring = self.suspension_stiffness * x3
        damper = self.suspension_damping * (x4 - x2)
        tyre = self.tyre_stiffness * x1 + self.tyre_damping * (x2 - road_velocity)
        wheel_acc = (spring + damper - tyre - force) / self.unsprung_mass
        body_acc = (-spring - damper + force) / self.sprung_mass
        flow = self.valve_flow_variable(spool, force)
        force_rate = (
            self.theta1 * (-self.k1 * (x4 - x2) - self.leakage_coefficient * force + self.k3 * flow)
            + self.force_rate_disturbance
        )
        spool_rate = (self.servo_valve_gain * current - spool) / self.servo_valve_time_constant
        return jnp.stack([x2 - road_velocity, wheel_acc, x4 - x2, body_acc, force_rate, spool_rate])

    def vector_field_vjp(self, t, y: State, u: Input, cotangent: State) -> tuple[State, Input]:
        """The VJP of `vector_field` (Eqs. 2.1, 2.2, 3.1, 3.2, 4.2) in `(y, u)`, written out (see
        `AbstractPlant`): `cotangent` pairs with dy/dt (SI, per state), the results with `y`
        and `u`.

        With $D = P_s - \\mathrm{sgn}(x_{sp})F_a/A_p$ and $u_v = x_{sp}\\sqrt{D}$ for $D > 0$
        (else 0): $\\partial u_v/\\partial x_{sp} = \\sqrt D$ (the sign's derivative is zero) and
        $\\partial u_v/\\partial F_a = -|x_{sp}|/(2A_p\\sqrt D)$, both 0 where $D \\le 0$, as
        the double-where square root of `valve_flow_variable` differentiates.
        """
        del t
        force, spool = y[4], y[5]
        v0, v1, v2, v3, v4, v5 = (cotangent[i] for i in range(6))
        mus, ms = self.unsprung_mass, self.sprung_mass
        ks, cs = self.suspension_stiffness, self.suspension_damping
        kus, cus = self.tyre_stiffness, self.tyre_damping
        theta1, tau = self.theta1, self.servo_valve_time_constant
        drop = self.supply_pressure - jnp.sign(spool) * force / self.piston_area
        positive = drop > 0
        root = jnp.sqrt(jnp.where(positive, drop, 1.0))
        dflow_dspool = jnp.where(positive, root, 0.0)
        dflow_dforce = jnp.where(positive, -0.5 * jnp.abs(spool) / (self.piston_area * root), 0.0)
        wheel = v1 / mus  # cotangent of the wheel acceleration's numerator
        body = v3 / ms
        rate = theta1 * v4
        suspension = cs * (wheel - body)  # through the damper term c_s (x4 - x2)
        y_bar = jnp.stack(
            [
                -kus * wheel,
                v0 - suspension - cus * wheel - v2 + self.k1 * rate,
                ks * (wheel - body),
                suspension + v2 - self.k1 * rate,
                -wheel + body + rate * (self.k3 * dflow_dforce - self.leakage_coefficient),
                rate * self.k3 * dflow_dspool - v5 / tau,
            ]
        )
        u_bar = jnp.stack([self.servo_valve_gain * v5 / tau, jnp.zeros_like(v0), cus * wheel - v0])
        return y_bar, u_bar

    def outputs(self, t, y: State, u: Input) -> dict[str, Array]:
        """Body acceleration (m/s^2), suspension deflection (m), dynamic tyre load (N,
        positive in compression), actuator force (N) and the valve flow variable (N^0.5)."""
        dy = self.vector_field(t, y, u)
        tyre_load = -(self.tyre_stiffness * y[0] + self.tyre_damping * (y[1] - u[2]))
        return {
            "body_acceleration": dy[3],
            "suspension_deflection": y[2],
            "tyre_load": tyre_load,
            "actuator_force": y[4],
            "valve_flow_variable": self.valve_flow_variable(y[5], y[4]),
        }

    def envelope_ok(self, y: State) -> Array:
        """Finite state, |F_a| <= 2 A_p P_s, |x_sp| <= 100 K_sv (100 A of current: far outside any
        servo valve) and |suspension deflection| <= 10 m. Generous on purpose: it flags numerical
        divergence, not poor control."""
        finite = jnp.all(jnp.isfinite(y))
        return (
            finite
            & (jnp.abs(y[4]) <= 2.0 * self.max_force)
            & (jnp.abs(y[5]) <= 100.0 * self.servo_valve_gain)
            & (jnp.abs(y[2]) <= 10.0)
            & (jnp.abs(y[0]) <= 10.0)
        )

    def check_state(self, y: State) -> None:
        """Raise `ValueError` unless an initial state `y` has shape `(6,)`, is finite and lies
        inside `envelope_ok`. Skipped for traced values."""
        if isinstance(y, jax.core.Tracer):
            return
        values = np.asarray(y, dtype=float)
        if values.shape != (len(self.state_names),):
            raise ValueError(
                f"QuarterCar initial state must have shape ({len(self.state_names)},), "
                f"got shape {values.shape}"
            )
        for name, value in zip(self.state_names, values):
            if not np.isfinite(value):
                raise ValueError(f"QuarterCar initial {name} must be finite, got {value!r}")
        if not bool(self.envelope_ok(jnp.asarray(values))):
            raise ValueError(
                "QuarterCar initial state lies outside the physical envelope (|F_a| <= "
                "2 A_p P_s, |x_sp| <= 100 K_sv, deflections <= 10 m): "
                + ", ".join(f"{n} = {v!r}" for n, v in zip(self.state_names, values))
            )

    def validate(self) -> None:
        """Raise `ValueError` for a non-positive mass, stiffness, area, volume, bulk modulus, time
        constant, supply pressure, valve gain or orifice coefficient, or negative damping/leakage."""
        for name in (
            "sprung_mass",
            "unsprung_mass",
            "suspension_stiffness",
            "tyre_stiffness",
            "servo_valve_time_constant",
            "piston_area",
            "orifice_coefficient",
            "chamber_volume",
            "bulk_modulus",
            "servo_valve_gain",
            "supply_pressure",
        ):
            check_positive(f"QuarterCar.{name}", getattr(self, name), unit_text(self, name))
        for name in ("suspension_damping", "tyre_damping", "leakage_coefficient"):
            check_nonnegative(f"QuarterCar.{name}", getattr(self, name), unit_text(self, name))

    def default_sensor(self) -> SensorChain:
        """`SensorChain.quarter_car()`: the five measured channels $X$ (4 states) and $F_a$
        through the 500 Hz first-order lag of seed 1, Section 3, with the noise and
        12-bit ADC of `docs/models/quarter_car.md#7-sensors-and-driver`."""
        return SensorChain.quarter_car()

    def default_driver(self) -> CurrentDriver:
        """`CurrentDriver()`: the valve current saturated at $\\pm 30$ mA (seed 1, Section 3)
        through a 12-bit DAC (`docs/models/quarter_car.md#7-sensors-and-driver`)."""
        return CurrentDriver()

    def equilibrium(self) -> State:
        """The static equilibrium on a flat road: all zero (the state is measured from it)."""
        return jnp.zeros(6)

    def passive_matrices(self):
        """$(A_1, B_1)$ of Eq. (2.3) for $X = [x_w-x_r, \\dot x_w, x_c-x_w, \\dot x_c]$ and
        $\\bar u = [F_a, \\dot x_r]$, built from the parameters (not by differentiation);
        `docs/models/quarter_car.md#1-quarter-car-dynamics-and-the-lq-outer-loop`."""
        ms, mus = self.sprung_mass, self.unsprung_mass
        ks, kus, cs, cus = (
            self.suspension_stiffness,
            self.tyre_stiffness,
            self.suspension_damping,
            self.tyre_damping,
        )
        a = jnp.array(
            [
                [0.0, 1.0, 0.0, 0.0],
                [-kus / mus, -(cs + cus) / mus, ks / mus, cs / mus],
                [0.0, -1.0, 0.0, 1.0],
                [0.0, cs / ms, -ks / ms, -cs / ms],
            ]
        )
        b = jnp.array([[0.0, -1.0], [-1.0 / mus, cus / mus], [0.0, 0.0], [1.0 / ms, 0.0]])
        return a, b
