"""The LQ outer loop designed from its weights: $K$ from the diagonal of $Q$ and $R$ through the
differentiable Riccati solve (`jarc.control.lqr_gain`), around the one-state ARC (seed 1,
Section 3)."""

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from .._core.custom_types import Array, Float, ScalarLike
from .._core.numerics import leaf, unit_field
from .._core.units import unit_text
from .._core.validation import _concrete, check_positive, check_tree_finite
from .._plants.quarter_car import QuarterCar
from .base import AbstractController
from .lq import lqr_gain
from .one_state import ARCGains


#: Units of the diagonal of $Q$ for $X = [x_w - x_r, \dot x_w, x_c - x_w, \dot x_c]$: every
#: term of the cost $\int X^TQX + rF_a^2\,dt$ is dimensionless (a weight is the inverse square
#: of a state's acceptable excursion, Bryson's rule).
STATE_WEIGHT_UNITS = ("1/m^2", "s^2/m^2", "1/m^2", "s^2/m^2")

#: Bryson's rule for the quarter car: $q_i = 1/x_{i,max}^2$ with 1 cm of tyre deflection, 1 m/s
#: of wheel velocity, 5 cm of suspension travel, 0.1 m/s of body velocity, and $r =
#: 1/F_{max}^2$ with 316 N of actuator force: $K$ = [-7.3e3, -147, 1.3e3, 2.98e3], whose
#: body-velocity (skyhook) gain is the paper's 3e3 N s/m. (With 2 kN, $K$ = [-1.3e5, -1.4e3,
#: 2.8e4, 2.0e4]: measured on 16 members of the default spread, 2 s, it saturates the valve
#: current 11 % of the time at the 90th percentile.) No diagonal $Q$ gives the paper's $K$: its
#: positive tyre-deflection gain 4.6e4 N/m has the other sign (a least-squares fit over the
#: log weights, 60 starts, stays at a relative residual of 1.6).
BRYSON_STATE_WEIGHTS = (1e4, 1.0, 400.0, 100.0)
BRYSON_FORCE_WEIGHT = 1e-5


class LQRDesignGains(eqx.Module):
    """Gains of `LQRDesign`: the LQ weights and the inner ARC's gains.

    **Fields** (each field's unit is also its metadata, `jarc.extend.unit_of(gains, name)`):

    - `inner`: the one-state ARC's `jarc.ARCGains`; its `lq_gain` is replaced by the LQR gain
      of the weights, so that leaf has no effect.
    - `state_weights` (4,): the diagonal of $Q$ for $X = [x_w - x_r, \\dot x_w, x_c - x_w,
      \\dot x_c]$, in 1/m^2, s^2/m^2, 1/m^2, s^2/m^2; each $\\ge 0$, not all 0.
    - `force_weight` (1/N^2): $R$, the weight of $F_a^2$; $> 0$.

    The LQR gain depends on $Q/R$ only: scaling all five weights by one factor leaves $K$ (and
    the closed loop) unchanged. Defaults: Bryson's rule (`BRYSON_STATE_WEIGHTS`,
    `BRYSON_FORCE_WEIGHT`).
    """

    inner: ARCGains
    state_weights: Float[Array, " 4"] = unit_field(
        STATE_WEIGHT_UNITS,
        default_factory=lambda: jnp.asarray(BRYSON_STATE_WEIGHTS),
        converter=jnp.asarray,
    )
    force_weight: ScalarLike = leaf(BRYSON_FORCE_WEIGHT, unit="1/N^2")

    def validate(self) -> None:
        """`ValueError` naming the weight, its value and unit for a weight that makes the LQR
        ill-posed: a negative or non-finite entry of $Q$ (not positive semi-definite), all of
        $Q$ zero (nothing to regulate: $K = 0$), $R \\le 0$ (not positive definite)."""
        name = "LQRDesignGains"
        check_tree_finite(name, self)
        check_positive(f"{name}.force_weight", self.force_weight, unit_text(self, "force_weight"))
        q = _concrete(self.state_weights)
        if q is None:
            return  # traced: no checks inside jit/vmap/grad
        q = np.asarray(q, dtype=float)
        if q.shape != (4,):
            raise ValueError(
                f"{name}.state_weights must have shape (4,) (the diagonal of Q for X = "
                f"[x_w - x_r, dx_w/dt, x_c - x_w, dx_c/dt]), got shape {q.shape}"
            )
        for i in range(4):
            if not q[i] >= 0:
                raise ValueError(
                    f"{name}.state_weights[{i}] must be >= 0 (Q positive semi-definite, else the "
                    f"LQR is ill-posed), got {float(q[i]):g} {STATE_WEIGHT_UNITS[i]}"
                )
        if not np.any(q > 0):
            raise ValueError(
                f"{name}.state_weights are all 0 (1/m^2, s^2/m^2, 1/m^2, s^2/m^2): Q = 0 "
                "regulates nothing (K = 0); give at least one positive weight"
            )


class LQRDesignState(eqx.Module):
    """Explicit state of `LQRDesign`: the inner controller's state and the LQ gain $K$ (4,) (N/m,
    N s/m, N/m, N s/m), solved once at `init` from the weights."""

    inner: eqx.Module
    lq_gain: Float[Array, " 4"]


class LQRDesign(AbstractController):
    """The LQ outer loop designed from its weights around a one-state ARC: at `init`,
    $K = R^{-1}B^TP$ of the continuous Riccati equation for the controller's model
    $\\dot X = AX + BF_a$ (the passive quarter car of Eq. (2.3), `model_a`, `model_b`) and
    $Q = \\mathrm{diag}$(`state_weights`), $R$ = `force_weight` (`jarc.control.lqr_gain`,
    Newton-Kleinman from $K_0 = 0$, differentiable in the weights); every sample the inner
    ARC runs with `lq_gain` = $K$ ($F_d = -KX$).

    Build with `LQRDesign.from_plant(plant, inner)`: the model is the nominal plant's (what a
    designer knows), as the ARC's `ForceModel` is.
    """

    inner: AbstractController
    model_a: Float[Array, "4 4"]
    model_b: Float[Array, "4 1"]

    @classmethod
    def from_plant(cls, plant: QuarterCar, inner: AbstractController) -> "LQRDesign":
        a, b = plant.passive_matrices()
        return cls(inner, jnp.asarray(a), jnp.asarray(b)[:, :1])

    @property
    def sample_period(self) -> float:
        return self.inner.sample_period

    def default_gains(self) -> LQRDesignGains:
        return LQRDesignGains(inner=self.inner.default_gains())

    def lq_gain(self, gains: LQRDesignGains) -> Float[Array, " 4"]:
        """$K$ (4,), N/m, N s/m, N/m, N s/m, of the weights."""
        q = jnp.diag(jnp.asarray(gains.state_weights))
        r = jnp.reshape(jnp.asarray(gains.force_weight, dtype=q.dtype), (1, 1))
        k, _ = lqr_gain(self.model_a, self.model_b, q, r)
        return k[0]

    def _inner_gains(self, gains: LQRDesignGains, k):
        return eqx.tree_at(lambda g: g.lq_gain, gains.inner, k)

    def init(self, gains: LQRDesignGains, measurement, reference) -> LQRDesignState:
        k = self.lq_gain(gains)
        inner = self.inner.init(self._inner_gains(gains, k), measurement, reference)
        return LQRDesignState(inner=inner, lq_gain=k)

    def step(self, gains: LQRDesignGains, state: LQRDesignState, measurement, reference, key):
        command, inner_state, signals = self.inner.step(
            self._inner_gains(gains, state.lq_gain), state.inner, measurement, reference, key
        )
        return command, LQRDesignState(inner=inner_state, lq_gain=state.lq_gain), signals

    def validate(self, gains: LQRDesignGains) -> None:
        gains.validate()
        a = _concrete(self.model_a)
        if a is not None and not np.all(np.linalg.eigvals(np.asarray(a)).real < 0):
            raise ValueError(
                "LQRDesign.model_a must be Hurwitz (the Newton-Kleinman solve starts from K = 0), "
                f"got eigenvalues {np.linalg.eigvals(np.asarray(a)).tolist()} (1/s)"
            )
        self.inner.validate(gains.inner)
