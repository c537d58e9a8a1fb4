"""Two-state ARC: backstepping through the servo valve (seed 1, Section 4.2;
`docs/models/quarter_car.md#5-two-state-arc`)."""

import equinox as eqx
import jax
import jax.numpy as jnp

from .._core.custom_types import Array, Float, Scalar, ScalarLike
from .._core.numerics import leaf, safe_sqrt
from .._core.units import unit_text
from .._core.validation import check_nonnegative, check_positive, check_tree_finite
from .._plants.quarter_car import QuarterCar
from .base import AbstractController
from .filters import DesiredForceFilter
from .lq import lq_force_demand
from .one_state import ARCGains, ForceModel, one_state_arc_law, project_theta1, valve_current


class TwoStateARCGains(eqx.Module):
    """Tunable numbers of the two-state ARC (all traced leaves).

    **Fields** (each field's unit is also its metadata, `jarc.extend.unit_of(gains, name)`):

    - `one_state`: the gains of the first backstepping step ($\\alpha_1$ is the one-state law,
      `jarc.ARCGains`: $p_1$, $\\varepsilon_{11}$, $\\varepsilon_{12}$, LQ gain, $F_d'$ filter,
      $\\hat\\theta_1(0)$, adaptation rate).
    - `p2` (1/s): feedback on $z_2 = u - \\alpha_1$; default 400 ($\\approx 2/\\tau$).
    - `delta` (N): weight $\\delta$ in $V_2 = V_1 + \\frac{\\delta}{2}z_2^2$; default 1e6 (so
      $\\delta z_2^2 \\sim e_1^2$ for $e_1 \\sim 10$ N, $z_2 \\sim 0.01$ N^0.5).
    - `eps2` (N^2/s): robust tolerance of the second step; default 15000.
    - `valve_time_constant` (s): the controller's $\\tau$; default the plant's 0.0046 s.

    The paper gives none of the second-step numbers ("the full form of the solution will be
    omitted"); the defaults are jarc's (`docs/models/quarter_car.md#5-two-state-arc`), to be tuned
    (Fig. 16 picked the best design per sampling rate).
    """

    one_state: ARCGains = eqx.field(default_factory=ARCGains)
    p2: ScalarLike = leaf(400.0, unit="1/s")
    delta: ScalarLike = leaf(1e6, unit="N")
    eps2: ScalarLike = leaf(15000.0, unit="N^2/s")
    valve_time_constant: ScalarLike = leaf(0.0046, unit="s")

    def validate(self) -> None:
        self.one_state.validate()
        check_tree_finite("TwoStateARCGains", self)
        for field in ("p2", "delta", "eps2", "valve_time_constant"):
            check_positive(
                f"TwoStateARCGains.{field}", getattr(self, field), unit_text(self, field)
            )


class TwoStateModel(eqx.Module):
    """What the two-state ARC knows: the force model of Eq. (3.1) (`jarc.control.ForceModel`), the
    quarter car `mechanics` (its Eqs. 2.1-2.2 give $\\hat{\\dot v}$, its servo-valve time constant
    the default of the gains' $\\tau$), the driver limit and the bound $\\Delta v_M$ on the
    unknown part of $\\dot v$. All leaves."""

    force: ForceModel
    mechanics: QuarterCar
    # used in the valve-state estimate (saturation)
    current_limit: ScalarLike = leaf(0.030, unit="A")
    # Delta v_M = c_us |dx_r/dt|_max / m_us
    rel_acceleration_bound: ScalarLike = leaf(3.25, unit="m/s^2")

    @classmethod
    def from_plant(
        cls,
        plant: QuarterCar,
        *,
        current_limit: float = 0.030,
        road_velocity_bound: float = 0.01 * 10.0 * jnp.pi,
        **force_kwargs,
    ) -> "TwoStateModel":
        """Exact mechanics of `plant`, the paper's force model (`ForceModel.from_plant`,
        keyword arguments passed on), and $\\Delta v_M = c_{us}|\\dot x_r|_{max}/m_{us}$ for
        `road_velocity_bound` (m/s; default that of the 0.01 m, 5 Hz road: 3.25 m/s^2)."""
        return cls(
            force=ForceModel.from_plant(plant, **force_kwargs),
            mechanics=plant,
            current_limit=current_limit,
            rel_acceleration_bound=plant.tyre_damping * road_velocity_bound / plant.unsprung_mass,
        )

    @property
    def servo_valve_time_constant(self):
        """The model's $\\tau$, s (the default of `TwoStateARCGains.valve_time_constant`)."""
        return self.mechanics.servo_valve_time_constant

    def relative_acceleration(self, x, force):
        """$\\hat{\\dot v} = \\ddot x_c - \\ddot x_w$ from the model's Eqs. (2.1)-(2.2) with
        $\\dot x_r = 0$ (`docs/models/quarter_car.md#5-two-state-arc`), m/s^2."""
        y = jnp.concatenate([x, jnp.stack([force, 0.0 * force])])
        dy = self.mechanics.vector_field(0.0, y, jnp.zeros(3))
        return dy[3] - dy[1]

    def validate(self) -> None:
        self.force.validate()
        self.mechanics.validate()
        check_positive(
            "TwoStateModel.current_limit", self.current_limit, unit_text(self, "current_limit")
        )
        check_nonnegative(
            "TwoStateModel.rel_acceleration_bound",
            self.rel_acceleration_bound,
            unit_text(self, "rel_acceleration_bound"),
        )


def _pressure_root(model: ForceModel, spool, force):
    """$g = \\sqrt{P_s - \\mathrm{sgn}(x_{sp})F_a/A_p}$ floored at $\\sqrt{0.01P_s}$ (as in
    Eq. 3.9), so $1/g^2$ in $\\hat f$ stays finite near the supply pressure."""
    drop = model.supply_pressure - jnp.sign(spool) * force / model.piston_area
    return safe_sqrt(jnp.maximum(drop, 0.01 * model.supply_pressure))


class TwoStateARCState(eqx.Module):
    """Explicit state of `TwoStateARC`.

    - `filter` (2,): the desired-force filter's state $[F_d', \\dot F_d']$ (N, N/s) at this
      sample (`jarc.control.DesiredForceFilter`).
    - `filter_matrices`: that filter's ZOH matrices $(A_d, B_d)$, shapes (2, 2) and (2, 1),
      computed once in `init` from the one-state gains' corner (Hz) and damping.
    - `theta1_hat` (N/m^5): $\\hat\\theta_1$ used at this sample (Eq. 3.5).
    - `spool` (m): the controller's estimate $\\hat x_{sp}$ of the servo-valve spool position
      of Eq. (4.2); 0 at the first sample (valve at rest).
    """

    filter: Float[Array, " 2"]
    filter_matrices: tuple[Float[Array, "2 2"], Float[Array, "2 1"]]
    theta1_hat: Scalar
    spool: Scalar


class TwoStateARC(AbstractController):
    """LQ outer loop + two-state ARC (seed 1, Section 4.2), designed by backstepping through
    the servo valve $\\tau\\dot x_{sp} = -x_{sp} + K_{sv}i_{sv}$ (Eq. 4.2). The paper omits the
    law; this derivation is jarc's (`docs/models/quarter_car.md#5-two-state-arc`).

    - Step 1: $\\alpha_1(F_a, v, F_d', \\dot F_d', \\hat\\theta_1)$ = the one-state law
      (Eqs. 3.3-3.6), $z_2 = u - \\alpha_1$.
    - Step 2: $w = w_a + w_s$,
      $w_a = u + \\tau[\\dot\\alpha_{1c} - \\hat f - (\\hat\\theta_1k_3/\\delta)e_1 - p_2z_2]$,
      $w_s = -\\tau\\,\\delta h_2^2/(4\\varepsilon_2)\\,z_2$, with
      $h_2 = \\pi_{1M}k_3|e_1|/\\delta + (|u|/(2A_pg^2) + |\\partial\\alpha_1/\\partial F_a|)
      (\\pi_{1M}|\\psi| + d_M) + |\\partial\\alpha_1/\\partial v|\\Delta v_M$,
      giving $\\dot V_2 \\le -p_1e_1^2 - \\delta p_2z_2^2 + \\varepsilon_{11} + \\varepsilon_{12}
      + \\varepsilon_2$.
    - $\\dot\\alpha_{1c}$ uses the partial derivatives of $\\alpha_1$ from JAX autodiff
      (`jax.jacfwd` of the one-state law) with $\\hat{\\dot F}_a = \\hat\\theta_1(-k_1v - k_2F_a
      + k_3u)$, $\\hat{\\dot v}$ from the quarter-car model with $\\dot x_r = 0$, $\\ddot F_d'$
      from the filter, and the projected $\\dot{\\hat\\theta}_1$.
    - The valve state is estimated inside the controller: exact ZOH of Eq. (4.2) driven by the
      commanded current clipped at `model.current_limit`; $u = \\hat x_{sp}g(F_a,\\hat x_{sp})$.
    - Output: $i_{sv}$ from $w$ by Eq. (3.9) (`valve_current`); the driver saturates it.

    Measurement: `[x_w - x_r, dx_w/dt, x_c - x_w, dx_c/dt, F_a]`; state:
    `jarc.extend.TwoStateARCState`. Build with `TwoStateARC.from_plant(plant, sample_rate=2000.0)`.
    """

    model: TwoStateModel
    sample_period: float = eqx.field(static=True)

    @classmethod
    def from_plant(cls, plant: QuarterCar, *, sample_rate: float = 2000.0, **model_kwargs):
        """`model_kwargs` go to `TwoStateModel.from_plant` (and on to `ForceModel.from_plant`)."""
        check_positive("sample_rate", sample_rate, "Hz")
        return cls(TwoStateModel.from_plant(plant, **model_kwargs), 1.0 / float(sample_rate))

    @property
    def force_filter(self) -> DesiredForceFilter:
        return DesiredForceFilter(self.sample_period)

    def default_gains(self) -> TwoStateARCGains:
        return TwoStateARCGains(
            one_state=ARCGains(theta1_hat0=self.model.force.theta1_initial),
            valve_time_constant=self.model.servo_valve_time_constant,
        )

    def init(self, gains: TwoStateARCGains, measurement, reference) -> TwoStateARCState:
        del reference
        fd = lq_force_demand(gains.one_state.lq_gain, measurement[:4])
        return TwoStateARCState(
            filter=jnp.stack([fd, 0.0 * fd]),
            filter_matrices=self.force_filter.matrices(
                gains.one_state.filter_frequency, gains.one_state.filter_damping
            ),
            theta1_hat=jnp.asarray(gains.one_state.theta1_hat0, dtype=float),
            spool=0.0 * fd,
        )

    def virtual_control(self, gains: TwoStateARCGains, force, rel_velocity, fd, fd_rate, theta1):
        """$\\alpha_1$ (N^0.5): the one-state law as a function of its five signals."""
        g1 = gains.one_state
        return one_state_arc_law(
            self.model.force, g1, theta1, force, rel_velocity, fd, fd_rate, g1.eps11, g1.eps12
        )[0]

    def step(self, gains: TwoStateARCGains, state: TwoStateARCState, measurement, reference, key):
        del reference, key
        fm, g1 = self.model.force, gains.one_state
        tau = gains.valve_time_constant
        x, force = measurement[:4], measurement[4]
        rel_velocity = x[3] - x[1]
        theta1 = state.theta1_hat
        spool = state.spool

        fd = lq_force_demand(g1.lq_gain, x)
        filt = self.force_filter
        fd_f, fd_rate, fd_acc = filt.outputs(
            state.filter, fd, g1.filter_frequency, g1.filter_damping
        )
        u_1s, phi1, e1, robust_gain = one_state_arc_law(
            fm, g1, theta1, force, rel_velocity, fd_f, fd_rate, g1.eps11, g1.eps12
        )
        # Every partial derivative of alpha1 by forward-mode autodiff of the law itself.
        args = (force, rel_velocity, fd_f, fd_rate, theta1)
        grads = jax.jacfwd(lambda *a: self.virtual_control(gains, *a), argnums=(0, 1, 2, 3, 4))(
            *args
        )
        d_force, d_vel, d_fd, d_fd_rate, d_theta = grads
        alpha1 = u_1s

        root = _pressure_root(fm, spool, force)
        u = spool * root
        z2 = u - alpha1
        psi = -fm.k1 * rel_velocity - fm.k2 * force + fm.k3 * u
        force_rate_hat = theta1 * psi
        rel_acc_hat = self.model.relative_acceleration(x, force)
        theta1_next = project_theta1(fm, theta1, g1.adaptation_rate * phi1 * e1, self.sample_period)
        theta1_rate = (theta1_next - theta1) / self.sample_period
        alpha1_rate = (
            d_force * force_rate_hat
            + d_vel * rel_acc_hat
            + d_fd * fd_rate
            + d_fd_rate * fd_acc
            + d_theta * theta1_rate
        )
        # f of Eq. (4.3) with the model's force rate.
        f_coeff = jnp.abs(u) / (2.0 * fm.piston_area * root**2)
        f_hat = -f_coeff * force_rate_hat
        w_a = u + tau * (alpha1_rate - f_hat - theta1 * fm.k3 * e1 / gains.delta - gains.p2 * z2)
        pi1 = fm.theta1_max - fm.theta1_min
        h2 = (
            pi1 * fm.k3 * jnp.abs(e1) / gains.delta
            + (f_coeff + jnp.abs(d_force)) * (pi1 * jnp.abs(psi) + fm.disturbance_bound)
            + jnp.abs(d_vel) * self.model.rel_acceleration_bound
        )
        eps2 = jnp.maximum(gains.eps2, 1e-9)
        second_gain = gains.delta * h2**2 / (4.0 * eps2)  # 1/s
        w_s = -tau * second_gain * z2
        w = w_a + w_s
        current = valve_current(w, force, fm.servo_valve_gain, fm.supply_pressure, fm.piston_area)

        # Exact ZOH of Eq. (4.2) with the current the driver will pass (clipped).
        applied = jnp.clip(current, -self.model.current_limit, self.model.current_limit)
        decay = jnp.exp(-self.sample_period / tau)
        spool_next = decay * spool + (1.0 - decay) * fm.servo_valve_gain * applied
        new_state = TwoStateARCState(
            filter=filt.advance(state.filter_matrices, state.filter, fd),
            filter_matrices=state.filter_matrices,
            theta1_hat=theta1_next,
            spool=spool_next,
        )
        signals = {
            "force_demand": fd,
            "filtered_force_demand": fd_f,
            "filtered_force_demand_rate": fd_rate,
            "force_error": e1,
            "flow_command": w,
            "virtual_control": alpha1,
            "valve_flow_estimate": u,
            "z2": z2,
            "robust_gain": robust_gain,
            "second_robust_gain": second_gain,
            "theta1_hat": theta1,
        }
        return current[None], new_state, signals

    def validate(self, gains: TwoStateARCGains) -> None:
        self.model.validate()
        gains.validate()
