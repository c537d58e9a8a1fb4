"""Adaptive robust force tracking for the quarter-car actuator (seed 1, Section 3.1)."""

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from .._core.custom_types import Array, Float, Scalar, ScalarLike
from .._core.numerics import leaf, safe_sqrt, unit_field
from .._core.units import unit_text
from .._core.validation import (
    _concrete,
    check_finite,
    check_nonnegative,
    check_positive,
    check_tree_finite,
)
from .._plants.quarter_car import QuarterCar
from .base import AbstractController
from .filters import DesiredForceFilter
from .lq import PAPER_LQ_GAIN, lq_force_demand


#: Floor on the robust-term tolerances (N^2/s). Below it the robust gain is already of order
#: 1e14 N^0.5/N (bang-bang at any force error); the floor keeps `h^2/(4 eps)` finite so a
#: tiny eps in one batch member cannot produce inf, and inf cannot become NaN in a gradient.
EPS_FLOOR = 1e-9


class ARCGains(eqx.Module):
    """Tunable numbers of the LQ + one-state ARC design (all traced leaves).

    Defaults are the paper's (seed 1, Section 3.1): $\\varepsilon_{11} = \\varepsilon_{12} =
    15000$ N^2/s, $p_1 = 140$ 1/s, $K$ = [4.6e4, -1.1e3, -2.5e3, 3e3]; the desired-force filter
    (30 Hz, $\\zeta = 1/\\sqrt2$) is jarc's choice (the paper gives none;
    `docs/models/quarter_car.md#3-one-state-arc`). $\\hat\\theta_1(0)$
    defaults to $0.95\\,\\theta_1$ of the default plant and the adaptation rate to 0 ("we will not
    activate the adaptation of $\\theta$").

    **Fields** (each field's unit is also its metadata, `jarc.extend.unit_of(gains, name)`):

    - `lq_gain` (4,): $K$ of the LQ outer loop $F_d = -KX$ (`docs/models/quarter_car.md#1-quarter-car-dynamics-and-the-lq-outer-loop`), in N/m, N s/m,
      N/m, N s/m for $X = [x_w - x_r, \\dot x_w, x_c - x_w, \\dot x_c]$.
    - `p1` (1/s): the pole of the force-error dynamics $\\dot e_1 = -p_1e_1 + \\dots$, Eq. (3.4).
    - `eps11`, `eps12` (N^2/s): the robust term's $\\varepsilon_{11}$, $\\varepsilon_{12}$ of
      Eq. (3.6).
    - `filter_frequency` (Hz), `filter_damping` (-): the $F_d'$ low-pass corner and damping.
    - `theta1_hat0` (N/m^5): $\\hat\\theta_1(0)$.
    - `adaptation_rate` (1/m^10): $\\gamma_\\theta$ of Eq. (3.5), (N/m^5)/s per
      $\\phi_1e_1$ (N m^5/s).
    """

    lq_gain: Float[Array, " 4"] = unit_field(
        ("N/m", "N s/m", "N/m", "N s/m"),
        default_factory=lambda: jnp.asarray(PAPER_LQ_GAIN),
        converter=jnp.asarray,
    )
    p1: ScalarLike = leaf(140.0, unit="1/s")
    eps11: ScalarLike = leaf(15000.0, unit="N^2/s")
    eps12: ScalarLike = leaf(15000.0, unit="N^2/s")
    filter_frequency: ScalarLike = leaf(30.0, unit="Hz")
    filter_damping: ScalarLike = leaf(2**-0.5, unit="-")
    theta1_hat0: ScalarLike = leaf(0.95 * 4.4e7 / 1.16e-4, unit="N/m^5")
    adaptation_rate: ScalarLike = leaf(0.0, unit="1/m^10")

    def validate(self) -> None:
        # per-field checks first, so a NaN/inf is reported with its unit
        check_finite("ARCGains.lq_gain", self.lq_gain, unit_text(self, "lq_gain"))
        for field in ("p1", "eps11", "eps12", "filter_frequency", "filter_damping", "theta1_hat0"):
            check_positive(f"ARCGains.{field}", getattr(self, field), unit_text(self, field))
        check_nonnegative(
            "ARCGains.adaptation_rate", self.adaptation_rate, unit_text(self, "adaptation_rate")
        )
        check_tree_finite("ARCGains", self)


def valve_current(flow_command, measured_force, servo_valve_gain, supply_pressure, piston_area):
    """Eq. (3.9): $i_{sv} = (u_d/K_{sv})/\\sqrt{P_s - \\mathrm{sgn}(u_d)F_a/A_p}$, A.

    $\\mathrm{sgn}(x_{sp})$ is replaced by $\\mathrm{sgn}(u_d)$ (they agree since
    $\\mathrm{sgn}\\,u = \\mathrm{sgn}\\,x_{sp}$) and the root is floored at $0.01P_s$
    (`docs/models/quarter_car.md#24-valve-current`) so the current stays finite as the load pressure
    nears the supply.
    """
    drop = supply_pressure - jnp.sign(flow_command) * measured_force / piston_area
    return flow_command / (servo_valve_gain * safe_sqrt(jnp.maximum(drop, 0.01 * supply_pressure)))


class ForceModel(eqx.Module):
    """The controller's knowledge of Eq. (3.1): $k_1, k_2, k_3$, the $\\theta_1$ bounds and the
    $|d|$ bound, plus what Eq. (3.9) needs. All leaves (a user can study model error)."""

    k1: ScalarLike = leaf(unit="m^4")
    k2: ScalarLike = leaf(unit="m^5/(N s)")
    k3: ScalarLike = leaf(unit="m^5/(s N^0.5)")
    theta1_min: ScalarLike = leaf(unit="N/m^5")
    theta1_max: ScalarLike = leaf(unit="N/m^5")
    disturbance_bound: ScalarLike = leaf(unit="N/s")  # d_M
    piston_area: ScalarLike = leaf(unit="m^2")
    supply_pressure: ScalarLike = leaf(unit="Pa")
    servo_valve_gain: ScalarLike = leaf(unit="m/A")
    # the paper's starting estimate (the default gains use it)
    theta1_initial: ScalarLike = leaf(unit="N/m^5")

    @classmethod
    def from_plant(
        cls,
        plant: QuarterCar,
        *,
        k1_factor: float = 1.05,
        k3_factor: float = 0.95,
        theta1_min_factor: float = 0.9,
        theta1_max_factor: float = 1.05,
        theta1_initial_factor: float = 0.95,
        disturbance_bound: float = 100.0,
    ) -> "ForceModel":
        """The paper's controller model: "k1 used in the controller = 1.05k1, k3 used in the
        controller = 0.95k3", $\\theta_{1M} = 1.05\\theta_1$, $\\theta_{1m} = 0.9\\theta_1$,
        $\\hat\\theta_1(0) = 0.95\\theta_1$, $d_M = 100$ N/s (seed 1, Section 3.1)."""
        return cls(
            k1=k1_factor * plant.k1,
            k2=plant.leakage_coefficient,
            k3=k3_factor * plant.k3,
            theta1_min=theta1_min_factor * plant.theta1,
            theta1_max=theta1_max_factor * plant.theta1,
            disturbance_bound=disturbance_bound,
            piston_area=plant.piston_area,
            supply_pressure=plant.supply_pressure,
            servo_valve_gain=plant.servo_valve_gain,
            theta1_initial=theta1_initial_factor * plant.theta1,
        )

    def validate(self) -> None:
        for name in (
            "k1",
            "k3",
            "theta1_min",
            "theta1_max",
            "piston_area",
            "supply_pressure",
            "servo_valve_gain",
        ):
            check_positive(f"ForceModel.{name}", getattr(self, name), unit_text(self, name))
        for name in ("k2", "disturbance_bound"):
            check_nonnegative(f"ForceModel.{name}", getattr(self, name), unit_text(self, name))
        check_finite("ForceModel.theta1_max", self.theta1_max, unit_text(self, "theta1_max"))
        low, high = _concrete(self.theta1_min), _concrete(self.theta1_max)
        if low is not None and high is not None and np.any(low > high):
            unit = unit_text(self, "theta1_min")
            raise ValueError(
                f"ForceModel.theta1_min must be <= theta1_max (the bounds of the projection, "
                f"Eq. (3.5)), got theta1_min = {float(np.max(low))!r} {unit} > theta1_max = "
                f"{float(np.min(high))!r} {unit}"
            )


def one_state_arc_law(
    model: ForceModel, gains, theta1_hat, force, rel_velocity, fd, fd_rate, eps11, eps12
):
    """Eqs. (3.3)-(3.6) as rebuilt in `docs/models/quarter_car.md#3-one-state-arc`:
    $u_d = u_{1a} + u_{1s}$, N^0.5.

    - $e_1 = F_a - F_d'$,  $\\phi_1 = (\\dot F_d' - p_1e_1)/\\hat\\theta_1$
    - $u_{1a} = [k_1v + k_2F_a]/k_3 + \\phi_1/k_3$  (Eq. 3.4)
    - $u_{1s} = -[h_1^2/(4\\varepsilon_{11}) + d_M^2/(4\\varepsilon_{12})]e_1/(k_3\\theta_{1m})$,
      $h_1 = (\\theta_{1M} - \\theta_{1m})|\\phi_1|$  (Eq. 3.6)

    $v = \\dot x_c - \\dot x_w$. With $z_2 \\equiv 0$ this gives $\\dot e_1 \\le -p_1e_1 + \\dots$
    and $|e_1(\\infty)| \\le \\sqrt{(\\varepsilon_{11}+\\varepsilon_{12})/p_1}$ (Eq. 3.8).

    **Returns:** `(u_d, phi1, e1, robust_gain)`; `robust_gain` is the factor multiplying
    $-e_1$ in $u_{1s}$, N^0.5/N.
    """
    e1 = force - fd
    phi1 = (fd_rate - gains.p1 * e1) / theta1_hat
    u1a = (model.k1 * rel_velocity + model.k2 * force) / model.k3 + phi1 / model.k3
    h1_sq = ((model.theta1_max - model.theta1_min) * phi1) ** 2
    eps11 = jnp.maximum(eps11, EPS_FLOOR)
    eps12 = jnp.maximum(eps12, EPS_FLOOR)
    robust_gain = (h1_sq / (4 * eps11) + model.disturbance_bound**2 / (4 * eps12)) / (
        model.k3 * model.theta1_min
    )
    return u1a - robust_gain * e1, phi1, e1, robust_gain


def project_theta1(model: ForceModel, theta1_hat, rate, sample_period):
    """Eq. (3.5), discrete: $\\hat\\theta_1 \\leftarrow \\mathrm{clip}(\\hat\\theta_1 + T_s
    \\gamma\\phi_1e_1, \\theta_{1m}, \\theta_{1M})$ (discontinuous projection, Yao & Tomizuka)."""
    return jnp.clip(theta1_hat + sample_period * rate, model.theta1_min, model.theta1_max)


class OneStateARCState(eqx.Module):
    """Explicit state of `OneStateARC`.

    - `filter` (2,): the desired-force filter's state $[F_d', \\dot F_d']$ (N, N/s) at this
      sample (`jarc.control.DesiredForceFilter`).
    - `filter_matrices`: that filter's ZOH matrices $(A_d, B_d)$, shapes (2, 2) and (2, 1),
      computed once in `init` from the gains' corner (Hz) and damping.
    - `theta1_hat` (N/m^5): $\\hat\\theta_1$ used at this sample (Eq. 3.5).
    """

    filter: Float[Array, " 2"]
    filter_matrices: tuple[Float[Array, "2 2"], Float[Array, "2 1"]]
    theta1_hat: Scalar


class OneStateARC(AbstractController):
    """LQ outer loop + one-state ARC force tracking (seed 1, Section 3.1).

    Per sample, in the order of `docs/models/quarter_car.md#7-sensors-and-driver`: measured $X$ and
    $F_a$ -> $F_d = -KX$ -> $F_d'$, $\\dot F_d'$ from the filter state -> $u_d$ (Eqs. 3.3-3.6) ->
    $i_{sv}$ (Eq. 3.9) -> filter and $\\hat\\theta_1$ updates. The driver (`jarc.CurrentDriver`)
    then saturates at 30 mA. Measurement: `[x_w - x_r, dx_w/dt, x_c - x_w, dx_c/dt, F_a]`; state:
    `jarc.extend.OneStateARCState`.

    Build with `OneStateARC.from_plant(plant, sample_rate=2000.0)`.
    """

    model: ForceModel
    sample_period: float = eqx.field(static=True)

    @classmethod
    def from_plant(cls, plant: QuarterCar, *, sample_rate: float = 2000.0, **model_kwargs):
        check_positive("sample_rate", sample_rate, "Hz")
        return cls(ForceModel.from_plant(plant, **model_kwargs), 1.0 / float(sample_rate))

    @property
    def force_filter(self) -> DesiredForceFilter:
        return DesiredForceFilter(self.sample_period)

    def default_gains(self) -> ARCGains:
        return ARCGains(theta1_hat0=self.model.theta1_initial)

    def init(self, gains: ARCGains, measurement, reference) -> OneStateARCState:
        del reference
        fd = lq_force_demand(gains.lq_gain, measurement[:4])
        return OneStateARCState(
            filter=jnp.stack([fd, 0.0 * fd]),
            filter_matrices=self.force_filter.matrices(
                gains.filter_frequency, gains.filter_damping
            ),
            theta1_hat=jnp.asarray(gains.theta1_hat0, dtype=float),
        )

    def step(self, gains: ARCGains, state: OneStateARCState, measurement, reference, key):
        del reference, key
        x, force = measurement[:4], measurement[4]
        rel_velocity = x[3] - x[1]
        fd = lq_force_demand(gains.lq_gain, x)
        filt = self.force_filter
        fd_f, fd_rate, _ = filt.outputs(
            state.filter, fd, gains.filter_frequency, gains.filter_damping
        )
        u_d, phi1, e1, robust_gain = one_state_arc_law(
            self.model,
            gains,
            state.theta1_hat,
            force,
            rel_velocity,
            fd_f,
            fd_rate,
            gains.eps11,
            gains.eps12,
        )
        current = valve_current(
            u_d,
            force,
            self.model.servo_valve_gain,
            self.model.supply_pressure,
            self.model.piston_area,
        )
        new_state = OneStateARCState(
            filter=filt.advance(state.filter_matrices, state.filter, fd),
            filter_matrices=state.filter_matrices,
            theta1_hat=project_theta1(
                self.model,
                state.theta1_hat,
                gains.adaptation_rate * phi1 * e1,
                self.sample_period,
            ),
        )
        signals = {
            "force_demand": fd,
            "filtered_force_demand": fd_f,
            "filtered_force_demand_rate": fd_rate,
            "force_error": e1,
            "flow_command": u_d,
            "robust_gain": robust_gain,
            "theta1_hat": state.theta1_hat,
        }
        return current[None], new_state, signals

    def validate(self, gains: ARCGains) -> None:
        self.model.validate()
        gains.validate()
