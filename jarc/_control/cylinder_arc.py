"""Adaptive robust motion control of the single-rod cylinder, continuous and event-triggered.

Chen et al., "Adaptive Robust Motion Control for Hydraulic Actuators With an Adjustable Event
Trigger", IEEE TSMC 2025 (seed 2), Eqs. (9)-(25) and (33)-(37), with the typo fixes and the
implementation choices of `docs/models/cylinder.md#2-control-law`. SI units throughout.

The pure functions (`alpha2`, `alpha2_derivatives`, `valve_gain_branches`, `projected_update`,
...) are the math; `CylinderARC` arranges them into a sampled-data controller with explicit
state (`init` / `step`), composed with a trigger of `triggers.py` (Eqs. 33-37) that decides
which command is sent and when.
"""

import dataclasses
from typing import Literal

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._core.custom_types import Array, Key, Scalar, ScalarLike
from .._core.numerics import leaf, safe_sqrt, unit_field
from .._core.units import unit_text
from .._core.validation import _concrete, check_in_range, check_nonnegative, check_positive
from .._plants.cylinder import SingleRodCylinder, smooth_sign
from .base import AbstractController
from .triggers import (
    AbsoluteThresholdTrigger,
    AbstractTrigger,
    TimeTrigger,
    TriggerGains,
    TriggerState,
    ValveDemand,
)


NUM_PARAMETERS = 7

#: $\Gamma$ as printed in the paper (Sec. IV-A), per entry of $\theta$.
PAPER_GAMMA = (1e-11, 1e-2, 1e-2, 1e-8, 1e-7, 1e-3, 1e-3)
#: The tamed $\Gamma$ (`docs/models/cylinder.md#02-the-adaptation-rates`):
#: $\gamma_2 = \gamma_3 = 10^{-5}$, rest as printed.
TAMED_GAMMA = (1e-11, 1e-5, 1e-5, 1e-8, 1e-7, 1e-3, 1e-3)
#: $\theta_{\min}$, $\theta_{\max}$ and $\hat\theta(0)$ of the paper (Sec. IV-A), with
#: $\theta = [1/M, B_f/M, A_f/M, \bar F/M, \beta_e, \beta_e\bar D_1, \beta_e\bar D_2]$
#: in 1/kg, 1/s, m/s^2, m/s^2, Pa, Pa m^3/s, Pa m^3/s.
PAPER_THETA_MIN = (0.01, 0.3, 0.1, -4.0, 7e8, -120.0, -120.0)
PAPER_THETA_MAX = (0.02, 4.0, 2.0, 4.0, 2e9, 120.0, 120.0)
PAPER_THETA_HAT0 = (0.0146, 0.72, 1.4, 0.0, 1e9, 0.0, 0.0)

_THETA_UNIT_LIST = ("1/kg", "1/s", "m/s^2", "m/s^2", "Pa", "Pa m^3/s", "Pa m^3/s")
_ROBUST = ("pragmatic", "full")


def _as_float_array(value):
    return jnp.asarray(value, dtype=float)


class CylinderARCGains(eqx.Module):
    """The tunable pytree of the cylinder ARC: every field is a JAX leaf.

    Defaults are the paper's Experiment 2 values (Sec. IV-B): $k_1 = K_2 = K_3 = 60$ 1/s,
    $w_2 = 10^8$, $w_3 = 1$, the printed $\\Gamma$, $\\theta_{\\min}$, $\\theta_{\\max}$,
    $\\hat\\theta(0)$, and the trigger's $\\sigma = 0.02$, $m = 0.02$ V, $\\xi(0) = 1.86$.

    **Fields** (each field's unit is also its metadata, `jarc.extend.unit_of(gains, name)`):

    - `k1` (1/s): $z_2 = \\dot z_1 + k_1 z_1$, Eq. (11).
    - `K2` (1/s): pragmatic $\\alpha_{2s} = -K_2 z_2/\\theta_{1\\min}$ (Sec. IV-A); in the full
      robust form it is $k_2$ of Eq. (13).
    - `K3` (1/s): pragmatic $\\alpha_{3s} = -K_3 z_3/(g\\theta_{5\\min})$; $k_3$ of Eq. (22)
      in the full form.
    - `w2` (N^2 s^2/m^2 relative to `w3`), `w3` (-): Lyapunov weights of Eqs. (19), (29).
    - `Gamma` (7,): adaptation rates $\\gamma_i$ of Eq. (25), in units of $\\theta_i$ per s
      per unit of $\\tau_i$ (`"theta_i/(s tau_i)"`).
    - `theta_min`, `theta_max`, `theta_hat0` (7,): the bounds $\\Omega_\\theta$ and
      $\\hat\\theta(0)$, units `[1/kg, 1/s, m/s^2, m/s^2, Pa, Pa m^3/s, Pa m^3/s]`.
    - `trigger`: the event trigger's `TriggerGains`: $\\sigma$ (-) and $m$ (V) of Eqs.
      (33)-(34), $\\xi(0)$ (-) of Eq. (35) and C2's $\\bar\\epsilon$ (-, [A], `docs/models/cylinder.md#27-baselines`); tuned
      as `trigger.sigma`, `trigger.m`.
    - `eps1` (m^2/s^3), `eps2` (N^2/s), `delta1` (m/s^2), `delta2` (N/s), `young_d` (-),
      `young_d1` (-): $\\varepsilon_1, \\varepsilon_2, \\delta_1, \\delta_2, d, d_1$ of the full
      nonlinear robust terms, Eqs. (13), (17), (22), (27), (30); used only by
      `robust="full"`. Their defaults are not tuned (the paper does not run that form).
    """

    k1: ScalarLike = leaf(60.0, unit="1/s")
    K2: ScalarLike = leaf(60.0, unit="1/s")
    K3: ScalarLike = leaf(60.0, unit="1/s")
    w2: ScalarLike = leaf(1e8, unit="N^2 s^2/m^2")
    w3: ScalarLike = leaf(1.0, unit="-")
    Gamma: Array = unit_field("theta_i/(s tau_i)", converter=_as_float_array, default=PAPER_GAMMA)
    theta_min: Array = unit_field(
        _THETA_UNIT_LIST, converter=_as_float_array, default=PAPER_THETA_MIN
    )
    theta_max: Array = unit_field(
        _THETA_UNIT_LIST, converter=_as_float_array, default=PAPER_THETA_MAX
    )
    theta_hat0: Array = unit_field(
        _THETA_UNIT_LIST, converter=_as_float_array, default=PAPER_THETA_HAT0
    )
    # Here, where sigma, m, xi0 and static_epsilon were, so the flattened leaves keep their order.
    trigger: TriggerGains = eqx.field(default_factory=TriggerGains)
    eps1: ScalarLike = leaf(1e-2, unit="m^2/s^3")
    eps2: ScalarLike = leaf(1e8, unit="N^2/s")
    delta1: ScalarLike = leaf(1.0, unit="m/s^2")
    delta2: ScalarLike = leaf(1e4, unit="N/s")
    young_d: ScalarLike = leaf(1.0, unit="-")
    young_d1: ScalarLike = leaf(0.6, unit="-")

    @classmethod
    def exp1(cls, gamma: Literal["paper", "tamed"] = "paper", **overrides) -> "CylinderARCGains":
        """Experiment 1 (Sec. IV-A): $k_1 = K_2 = K_3 = 50$, $\\sigma = 0$, $m = 0.02$ V
        ([A] values for C1, whose $\\sigma$ and $m$ the paper omits;
        `docs/models/cylinder.md#27-baselines`).

        `overrides` replace fields by name: a field of these gains (`k1`, `Gamma`, ...,
        `trigger=TriggerGains(...)`: the trigger's gains whole) or one of `TriggerGains`
        (`sigma`, `m`, `xi0`, `static_epsilon`: routed into `trigger`, the others kept at
        the experiment's values), e.g. `CylinderARCGains.exp1(m=0.05)`.
        """
        values = dict(k1=50.0, K2=50.0, K3=50.0, Gamma=_gamma(gamma))
        return cls._experiment(values, dict(sigma=0.0, m=0.02), overrides)

    @classmethod
    def exp2(cls, gamma: Literal["paper", "tamed"] = "paper", **overrides) -> "CylinderARCGains":
        """Experiment 2 (Sec. IV-B): $k_1 = K_2 = K_3 = 60$, $\\sigma = m = 0.02$,
        $\\xi(0) = 1.86$.

        `overrides` as in `exp1`: fields of these gains, or of `TriggerGains` routed into
        `trigger` (`CylinderARCGains.exp2(sigma=0.05)`), or `trigger=TriggerGains(...)`.
        """
        values = dict(k1=60.0, K2=60.0, K3=60.0)
        values["Gamma"] = _gamma(gamma)
        return cls._experiment(values, dict(sigma=0.02, m=0.02, xi0=1.86), overrides)

    @classmethod
    def _experiment(cls, values: dict, trigger_values: dict, overrides: dict):
        """The gains of `values` and `TriggerGains(**trigger_values)`, with `overrides` routed:
        a `TriggerGains` field name into the trigger's gains, any other name to these."""
        trigger_names = {f.name for f in dataclasses.fields(TriggerGains)}
        routed = {k: overrides.pop(k) for k in list(overrides) if k in trigger_names}
        if "trigger" in overrides:
            if routed:
                raise ValueError(
                    f"CylinderARCGains: pass either trigger=TriggerGains(...) or the trigger "
                    f"gains {sorted(routed)} by name, not both"
                )
            trigger = overrides.pop("trigger")
        else:
            trigger = TriggerGains(**{**trigger_values, **routed})
        return cls(**{**values, **overrides}, trigger=trigger)

    def validate(self) -> None:
        """Raise `ValueError` (naming field, value and unit) for: a non-positive `k1`, `K2`,
        `K3`, `w2`, `w3`, `eps1`, `eps2`; a negative `Gamma` entry, `delta1`, `delta2`,
        `young_d`, `young_d1`; `theta_min > theta_max` in any entry; `theta_hat0` outside the
        bounds; `theta_min[0]` or `theta_min[4]` not > 0 (they divide, and
        $\\hat\\theta_1, \\hat\\theta_5$ must stay positive); a wrong vector shape; and the
        trigger's gains (`TriggerGains.validate`: a non-positive `m`, `sigma` outside [0, 1),
        `static_epsilon` outside [0.1, 1]). Skipped for traced leaves."""
        name = "CylinderARCGains"
        for field in ("k1", "K2", "K3", "w2", "w3", "eps1", "eps2"):
            check_positive(f"{name}.{field}", getattr(self, field), unit_text(self, field))
        for field in ("Gamma", "delta1", "delta2", "young_d", "young_d1"):
            check_nonnegative(f"{name}.{field}", getattr(self, field), unit_text(self, field))
        for field in ("Gamma", "theta_min", "theta_max", "theta_hat0"):
            shape = np.shape(getattr(self, field))
            if shape != (NUM_PARAMETERS,):
                raise ValueError(f"{name}.{field} must have shape (7,), got shape {shape}")
        low, high, hat0 = (_concrete(v) for v in (self.theta_min, self.theta_max, self.theta_hat0))
        if low is not None and high is not None:
            bad = np.nonzero(low > high)[0]
            if bad.size:
                i = int(bad[0])
                unit = unit_text(self, f"theta_min[{i}]")
                raise ValueError(
                    f"{name}.theta_min must be <= theta_max entrywise; entry {i}: "
                    f"theta_min[{i}] = {float(low[i])!r} {unit} > "
                    f"theta_max[{i}] = {float(high[i])!r} {unit}"
                )
            if hat0 is not None:
                bad = np.nonzero((hat0 < low) | (hat0 > high))[0]
                if bad.size:
                    i = int(bad[0])
                    unit = unit_text(self, f"theta_hat0[{i}]")
                    raise ValueError(
                        f"{name}.theta_hat0 must lie in [theta_min, theta_max]; entry {i}: "
                        f"theta_hat0[{i}] = {float(hat0[i])!r} {unit} not in "
                        f"[{float(low[i])!r}, {float(high[i])!r}] {unit}"
                    )
        if low is not None:
            for i in (0, 4):
                unit = unit_text(self, f"theta_min[{i}]")
                check_positive(f"{name}.theta_min[{i}]", low[i], unit)
        if not isinstance(self.trigger, TriggerGains):
            raise TypeError(
                f"{name}.trigger must be a jarc.TriggerGains, got {type(self.trigger).__name__}"
            )
        self.trigger.validate(f"{name}.trigger")


def _gamma(which: str):
    if which == "paper":
        return PAPER_GAMMA
    if which == "tamed":
        return TAMED_GAMMA
    raise ValueError(f"gamma must be 'paper' or 'tamed', got {which!r}")


# --- Step 1: errors and alpha2 (Eqs. 11-17) -----------------------------------------------


def tracking_errors(gains: CylinderARCGains, x1, x2, reference):
    """Eq. (11) and the fix of "r̈" (`docs/models/cylinder.md#21-errors`).

    **Arguments:** `x1` position (m), `x2` velocity (m/s), `reference = (xd, xd1, xd2, ...)`.

    **Returns:** `(z1, z2, xeq_dot, xeq_ddot)`: $z_1 = x_1 - x_d$ (m),
    $z_2 = x_2 - \\dot x_{eq}$ (m/s) with $\\dot x_{eq} = \\dot x_d - k_1 z_1$, and
    $\\ddot x_{eq} = \\ddot x_d - k_1(x_2 - \\dot x_d)$ (m/s^2).
    """
    xd, xd1, xd2 = reference[0], reference[1], reference[2]
    z1 = x1 - xd
    xeq_dot = xd1 - gains.k1 * z1
    z2 = x2 - xeq_dot
    xeq_ddot = xd2 - gains.k1 * (x2 - xd1)
    return z1, z2, xeq_dot, xeq_ddot


def regressor_phi2(alpha2a, x2, friction_shape):
    """Eq. (15): $\\phi_2 = [\\alpha_{2a}, -x_2, -S(x_2), 1, 0, 0, 0]$."""
    zero = jnp.zeros_like(alpha2a)
    return jnp.stack([alpha2a, -x2, -friction_shape, jnp.ones_like(alpha2a), zero, zero, zero])


def alpha2_parts(
    gains: CylinderARCGains,
    x1,
    x2,
    theta_hat,
    reference,
    *,
    robust: str = "pragmatic",
    friction_sharpness: ScalarLike = 1000.0,
) -> tuple[Array, Array]:
    """Eq. (13): the virtual load force $\\alpha_2 = \\alpha_{2a} + \\alpha_{2s}$, in N.

    $\\alpha_{2a} = (\\hat\\theta_2x_2 + \\hat\\theta_3S(x_2) - \\hat\\theta_4 + \\ddot x_{eq})
    /\\hat\\theta_1$.

    - `robust="pragmatic"` (Sec. IV-A, the form the paper runs):
      $\\alpha_{2s} = -K_2z_2/\\theta_{1\\min}$.
    - `robust="full"`: $\\alpha_{2s} = -k_{2s}z_2/\\theta_{1\\min}
      - h_1^2z_2/(4\\varepsilon_1\\theta_{1\\min})$ with
      $k_{2s} = K_2 + d_1(w_3/w_2)\\|\\Gamma\\phi_2w_2\\|^2$ and
      $h_1 = \\sum_i|\\phi_{2,i}|(\\theta_{\\max}-\\theta_{\\min})_i + \\delta_1$. Two choices:
      the $1/\\theta_{1\\min}$ in the $h_1$ term, which Eq. (17) omits but condition (P1) of
      (16) needs (as $\\theta_1 \\ll 1$); and $h_1$ as the entrywise bound, which (unlike
      $|\\phi_2^T(\\theta_{\\max}-\\theta_{\\min})|$) bounds $|\\tilde\\theta^T\\phi_2|$.

    `reference = (xd, xd1, xd2)` (m, m/s, m/s^2); extra entries are ignored.

    **Returns:** `(alpha2a, alpha2s)` in N.
    """
    _, z2, _, xeq_ddot = tracking_errors(gains, x1, x2, reference)
    shape = smooth_sign(x2, friction_sharpness)
    th = theta_hat
    alpha2a = (th[1] * x2 + th[2] * shape - th[3] + xeq_ddot) / th[0]
    theta1_min = gains.theta_min[0]
    if robust == "pragmatic":
        alpha2s = -gains.K2 * z2 / theta1_min
    elif robust == "full":
        phi2 = regressor_phi2(alpha2a, x2, shape)
        k2s = gains.K2 + gains.young_d1 * (gains.w3 / gains.w2) * jnp.sum(
            (gains.Gamma * phi2 * gains.w2) ** 2
        )
        h1 = jnp.sum(jnp.abs(phi2) * (gains.theta_max - gains.theta_min)) + gains.delta1
        alpha2s = -k2s * z2 / theta1_min - h1**2 * z2 / (4.0 * gains.eps1 * theta1_min)
    else:
        raise ValueError(f"robust must be one of {_ROBUST}, got {robust!r}")
    return alpha2a, alpha2s


def alpha2(gains, x1, x2, theta_hat, reference, *, robust="pragmatic", friction_sharpness=1000.0):
    """Eq. (13): $\\alpha_2 = \\alpha_{2a} + \\alpha_{2s}$, N. See `alpha2_parts`."""
    a, s = alpha2_parts(
        gains, x1, x2, theta_hat, reference, robust=robust, friction_sharpness=friction_sharpness
    )
    return a + s


def alpha2_derivatives(
    gains: CylinderARCGains,
    x1,
    x2,
    x3,
    theta_hat,
    reference,
    *,
    robust: str = "pragmatic",
    friction_sharpness: ScalarLike = 1000.0,
) -> dict[str, Array]:
    """The partial derivatives of $\\alpha_2$ and the calculable part of its rate, Eq. (21),
    by forward- and reverse-mode autodiff of `alpha2`
    (`docs/models/cylinder.md#23-partial-derivatives`).

    Time enters $\\alpha_2$ only through the reference, so $\\partial\\alpha_2/\\partial t$ is the
    directional derivative along $(\\dot x_d, \\ddot x_d, x_d^{(3)})$, and
    $\\dot\\alpha_{2c} = \\partial_{x_1}\\alpha_2\\,x_2
    + \\partial_{x_2}\\alpha_2\\,\\hat{\\dot x}_2 + \\partial_t\\alpha_2$ is one `jax.jvp` with
    $\\hat\\theta$ held constant, where $\\hat{\\dot x}_2 = \\hat\\theta_1x_3 - \\hat\\theta_2x_2
    - \\hat\\theta_3S(x_2) + \\hat\\theta_4$ (the estimate, a typo fix:
    `docs/models/cylinder.md#05-typos-in-the-paper`).

    **Arguments:** `x1` (m), `x2` (m/s), `x3` load force (N), `theta_hat` (7,),
    `reference = (xd, xd1, xd2, xd3)`.

    **Returns:** a dict with `alpha2` (N), `dalpha2_dx1` (N/m), `dalpha2_dx2` (N s/m),
    `dalpha2_dt` (N/s), `dalpha2_dtheta` (7,), `x2hat_dot` (m/s^2), `alpha2c_dot` (N/s).
    """
    xd, xd1, xd2, xd3 = (_as_float_array(r) for r in reference[:4])
    x1, x2, x3 = (_as_float_array(v) for v in (x1, x2, x3))
    th = theta_hat
    shape = smooth_sign(x2, friction_sharpness)
    x2hat_dot = th[0] * x3 - th[1] * x2 - th[2] * shape + th[3]

    def fn(a, b, ref):
        return alpha2(gains, a, b, th, ref, robust=robust, friction_sharpness=friction_sharpness)

    ref3 = (xd, xd1, xd2)
    ref_rate = (xd1, xd2, xd3)
    zero = jnp.zeros_like(x1)
    value, alpha2c_dot = jax.jvp(fn, (x1, x2, ref3), (x2, x2hat_dot, ref_rate))
    _, d_dt = jax.jvp(fn, (x1, x2, ref3), (zero, zero, ref_rate))
    d_dx1, d_dx2 = jax.grad(fn, argnums=(0, 1))(x1, x2, ref3)
    d_dtheta = jax.grad(
        lambda t: alpha2(
            gains, x1, x2, t, ref3, robust=robust, friction_sharpness=friction_sharpness
        )
    )(th)
    return {
        "alpha2": value,
        "dalpha2_dx1": d_dx1,
        "dalpha2_dx2": d_dx2,
        "dalpha2_dt": d_dt,
        "dalpha2_dtheta": d_dtheta,
        "x2hat_dot": x2hat_dot,
        "alpha2c_dot": alpha2c_dot,
    }


# --- Step 2: valve gain, alpha3, regressors (Eqs. 6, 20-27) -------------------------------


def valve_gain_branches(model: SingleRodCylinder, x1, p1, p2, floor_fraction: ScalarLike = 1e-3):
    """Eq. (6): $s_1 = A_1/V_1$, $s_2 = A_2/V_2$ (1/m) and both branches of
    $g = s_1k_vk_{q1}g_1 + s_2k_vk_{q2}g_2$ (m^2/(s V)), for $u \\ge 0$ and $u < 0$.

    The pressures are clipped to $[P_r, P_s]$ (gradient-safe roots). Each branch is
    floored at `floor_fraction` times $(s_1k_vk_{q1} + s_2k_vk_{q2})\\sqrt{P_s-P_r}$ so that
    $1/g$ stays finite when a chamber sits at a rail; there the command saturates anyway.

    **Returns:** `(g_plus, g_minus, s1, s2)`.
    """
    ps, pr = model.supply_pressure, model.return_pressure
    p1c = jnp.clip(p1, pr, ps)
    p2c = jnp.clip(p2, pr, ps)
    v1, v2 = model.chamber_volumes(x1)
    s1 = model.piston_area / v1
    s2 = model.annulus_area / v2
    c1 = s1 * model.valve_flow_gain_1
    c2 = s2 * model.valve_flow_gain_2
    g_plus = c1 * safe_sqrt(ps - p1c) + c2 * safe_sqrt(p2c - pr)
    g_minus = c1 * safe_sqrt(p1c - pr) + c2 * safe_sqrt(ps - p2c)
    floor = floor_fraction * (c1 + c2) * safe_sqrt(ps - pr)
    return jnp.maximum(g_plus, floor), jnp.maximum(g_minus, floor), s1, s2


def project_rate(theta_hat, rate, theta_min, theta_max):
    """The discontinuous projection of Eq. (9) (cases fixed as in
    `docs/models/cylinder.md#05-typos-in-the-paper`): entry $i$ of `rate` is
    zeroed where $\\hat\\theta_i \\ge \\theta_{i,\\max}$ and the rate is $> 0$, or
    $\\hat\\theta_i \\le \\theta_{i,\\min}$ and the rate is $< 0$."""
    blocked = ((theta_hat >= theta_max) & (rate > 0)) | ((theta_hat <= theta_min) & (rate < 0))
    return jnp.where(blocked, 0.0, rate)


def projected_update(theta_hat, rate, theta_min, theta_max, dt):
    """Discrete Eq. (25): $\\hat\\theta \\leftarrow \\mathrm{clip}(\\hat\\theta +
    T_s\\mathrm{Proj}(\\Gamma\\tau), \\theta_{\\min}, \\theta_{\\max})$, with
    `rate` $=\\Gamma\\tau$."""
    step = dt * project_rate(theta_hat, rate, theta_min, theta_max)
    return jnp.clip(theta_hat + step, theta_min, theta_max)


class CylinderARCState(eqx.Module):
    """Explicit state of `CylinderARC`.

    - `theta_hat` (7,): $\\hat\\theta$, units `[1/kg, 1/s, m/s^2, m/s^2, Pa, Pa m^3/s, Pa m^3/s]`.
    - `trigger`: the trigger's `TriggerState` (last sent and held commands, the latched
      $\\epsilon_j$, the Nussbaum argument $\\xi$, the transmission count).
    - `sample_index`, `last_transmit_index`: counters (int32 scalars).
    """

    theta_hat: Array
    trigger: TriggerState
    sample_index: Array  # int32 scalar
    last_transmit_index: Array  # int32 scalar


class _ARCTerms(eqx.Module):
    """The ARC quantities of one sample (Eqs. 11-27), before the trigger and the adaptation."""

    z1: Scalar
    z2: Scalar
    load_force: Scalar  # x3, N
    alpha2a: Scalar
    alpha2s: Scalar
    derivatives: dict
    phi2: Array
    phi3: Array
    demand: ValveDemand


class CylinderARC(AbstractController):
    """Sampled-data ARC motion controller of the single-rod cylinder, time- or
    event-triggered (Chen et al. 2025, Eqs. (9)-(25), (33)-(37);
    `docs/models/cylinder.md#2-control-law`).

    At each sample $t_k = kT_s$:

    1. the ARC terms (`_arc_terms`): $z_1, z_2$, $\\alpha_2$ (Eq. 13), $z_3 = x_3 - \\alpha_2$,
       $\\dot\\alpha_{2c}$ (Eq. 21, by `jax.jvp`), $g\\alpha_{3a}$, $g\\alpha_{3s}$ (Eq. 22) and
       the regressors $\\phi_2, \\phi_3$;
    2. the trigger (`trigger.decide`): the command law and whether to send it, with the
       bandwidth occupation $p$ (%, Eq. 37) as its own input. `TimeTrigger()` (default) is
       the continuous ARC, `AbsoluteThresholdTrigger.c1()` / `.c2()` Exp. 1's C1 / C2,
       `AdjustableTrigger()` ET-ARC;
    3. the adaptation (`_adapt`): Eqs. (23)-(25), one forward-Euler step of $T_s$ with the
       discrete projection, every sample. `adaptation=False` gives RC
       ($\\hat\\theta \\equiv \\hat\\theta(0)$).

    The first sample always transmits ($t_0 = 0$). The controller knows nothing of the
    network: `step` returns `signals["transmit"]`; a network model decides whether the
    packet reaches the valve, and the actuator holds the last delivered command (Eq. 36).
    Pass `actuator_command` (an acknowledgement) to make the trigger compare against what
    the actuator really holds.

    **Fields:**

    - `model`: the nominal `SingleRodCylinder` whose known parts (areas, volumes, valve
      gains, $P_s$, $P_r$, friction shape) the controller uses; its mass, friction, bulk
      modulus and leakage are *not* used (they are $\\theta$, adapted).
    - `sample_period` (s, static): $T_s$, default 1 ms.
    - `adaptation` (static): ARC (True) or RC (False).
    - `trigger`: an `AbstractTrigger`, default `TimeTrigger()`.
    - `robust` (static): `"pragmatic"` (the paper's experiments) or `"full"`.
    """

    model: SingleRodCylinder = eqx.field(default_factory=SingleRodCylinder)
    sample_period: float = eqx.field(static=True, default=1e-3)
    adaptation: bool = eqx.field(static=True, default=True)
    trigger: AbstractTrigger = TimeTrigger()
    robust: str = eqx.field(static=True, default="pragmatic")

    def __check_init__(self):
        if not isinstance(self.trigger, AbstractTrigger):
            raise TypeError(
                "CylinderARC.trigger must be a jarc.extend.AbstractTrigger (TimeTrigger(), "
                "AbsoluteThresholdTrigger.c1(), AbsoluteThresholdTrigger.c2() or "
                f"AdjustableTrigger()), got {self.trigger!r}"
            )
        if self.robust not in _ROBUST:
            raise ValueError(f"CylinderARC.robust must be one of {_ROBUST}, got {self.robust!r}")
        if not self.sample_period > 0:
            raise ValueError(f"CylinderARC.sample_period must be > 0, got {self.sample_period!r} s")

    @property
    def differentiable_events(self) -> bool:
        """Whether the trigger's decision carries a derivative (a relaxed trigger,
        `AbstractTrigger.differentiable_events`)."""
        return self.trigger.differentiable_events

    def linearisation_obstacle(self) -> str | None:
        """None for the time-triggered ARC and for a relaxed event trigger; for a hard event
        trigger, the sentence naming it (its send-or-hold decision of Eq. 33 has no
        derivative)."""
        if isinstance(self.trigger, TimeTrigger) or self.trigger.differentiable_events:
            return None
        return (
            f"the cylinder ARC's {type(self.trigger).__name__} sends or holds the command by "
            "the hard comparison of Eq. (33), which has no derivative; linearise the "
            "time-triggered loop (trigger=jarc.TimeTrigger()) or give the trigger a "
            "jarc.control.SigmoidRelaxation"
        )

    def default_gains(self) -> CylinderARCGains:
        """The paper's gains: Experiment 1 (`CylinderARCGains.exp1()`) for the C1/C2
        triggers (`AbsoluteThresholdTrigger`), Experiment 2 (`CylinderARCGains.exp2()`)
        otherwise; printed $\\Gamma$."""
        if isinstance(self.trigger, AbsoluteThresholdTrigger):
            return CylinderARCGains.exp1()
        return CylinderARCGains.exp2()

    def validate(self, gains: CylinderARCGains) -> None:
        """Validate the gains (`CylinderARCGains.validate`), the nominal model, and the
        trigger's needs (`AdjustableTrigger`: $0 < \\sigma < 1$, Eq. 34). Concrete values
        only."""
        gains.validate()
        self.model.validate()
        self.trigger.validate(gains.trigger)

    def init(self, gains: CylinderARCGains, measurement, reference) -> CylinderARCState:
        """The state before the first sample: $\\hat\\theta = \\hat\\theta(0)$ and the
        trigger's initial state (`trigger.init`: no command sent yet, $\\xi = \\xi(0)$).
        `measurement` and `reference` are accepted for the common controller contract and not
        used. Validates `gains` (concrete values only)."""
        del measurement, reference
        self.validate(gains)
        return CylinderARCState(
            theta_hat=jnp.asarray(gains.theta_hat0, dtype=float),
            trigger=self.trigger.init(gains.trigger),
            sample_index=jnp.zeros((), dtype=jnp.int32),
            last_transmit_index=jnp.zeros((), dtype=jnp.int32),
        )

    def _arc_terms(self, gains: CylinderARCGains, theta_hat, measurement, reference) -> _ARCTerms:
        """Eqs. (11)-(27) at one sample: tracking errors, $\\alpha_2$ and its derivatives,
        $z_3$, the valve demand ($g\\alpha_{3a}$, $g\\alpha_{3s}$ and both branches of $g$)
        and the regressors $\\phi_2$, $\\phi_3$. `measurement = [x, v, P1, P2]`,
        `reference = (xd, xd1, xd2, xd3)`."""
        model = self.model
        x1, x2, p1, p2 = measurement[0], measurement[1], measurement[2], measurement[3]
        x3 = model.piston_area * p1 - model.annulus_area * p2
        th = theta_hat
        kw = dict(robust=self.robust, friction_sharpness=model.friction_sharpness)

        z1, z2, _, _ = tracking_errors(gains, x1, x2, reference)
        alpha2a, alpha2s = alpha2_parts(gains, x1, x2, th, reference, **kw)
        derivs = alpha2_derivatives(gains, x1, x2, x3, th, reference, **kw)
        z3 = x3 - (alpha2a + alpha2s)
        dalpha2_dx2 = derivs["dalpha2_dx2"]

        g_plus, g_minus, s1, s2 = valve_gain_branches(model, x1, p1, p2)
        f = (s1 * model.piston_area + s2 * model.annulus_area) * x2
        # Numerator of alpha3a (Eq. 22); g*alpha3a = numerator/theta5 whatever sign of g.
        numerator = (
            -s1 * th[5]
            - s2 * th[6]
            + derivs["alpha2c_dot"]
            + th[4] * f
            - (gains.w2 / gains.w3) * th[0] * z2
        )
        adaptive_flow = numerator / th[4]  # g * alpha3a, m^2/s
        shape = smooth_sign(x2, model.friction_sharpness)
        phi2 = regressor_phi2(alpha2a, x2, shape)
        phi3 = jnp.stack(
            [
                (gains.w2 / gains.w3) * z2 - dalpha2_dx2 * x3,  # z2, not z3 (Eq. 24's typo)
                dalpha2_dx2 * x2,
                dalpha2_dx2 * shape,
                -dalpha2_dx2,
                adaptive_flow - f,
                s1,
                s2,
            ]
        )
        robust_flow = -self._robust_gain(gains, phi3, derivs) * z3 / gains.theta_min[4]
        demand = ValveDemand(
            adaptive_flow=adaptive_flow,
            robust_flow=robust_flow,  # g * alpha3s, m^2/s
            z3=z3,
            g_plus=g_plus,
            g_minus=g_minus,
        )
        return _ARCTerms(
            z1=z1,
            z2=z2,
            load_force=x3,
            alpha2a=alpha2a,
            alpha2s=alpha2s,
            derivatives=derivs,
            phi2=phi2,
            phi3=phi3,
            demand=demand,
        )

    def _robust_gain(self, gains: CylinderARCGains, phi3, derivs):
        """The gain of $\\alpha_{3s} = -k z_3/(g\\theta_{5\\min})$: $K_3$ (pragmatic, Sec. IV-A)
        or $k_{3s} + h_2^2/(4\\varepsilon_2)$ (full, Eqs. 22, 27, 30), 1/s."""
        if self.robust == "pragmatic":
            return gains.K3
        dalpha2_dx2 = derivs["dalpha2_dx2"]
        k3s = (
            gains.K3
            + gains.young_d1 * jnp.sum((gains.Gamma * phi3 * gains.w3) ** 2)
            + gains.young_d * jnp.sum(derivs["dalpha2_dtheta"] ** 2)
        )
        h2 = (
            jnp.sum(jnp.abs(phi3) * (gains.theta_max - gains.theta_min))
            + jnp.abs(dalpha2_dx2) * gains.delta1
            + gains.delta2
        )
        return k3s + h2**2 / (4.0 * gains.eps2)

    def _adapt(self, gains: CylinderARCGains, theta_hat, terms: _ARCTerms) -> Array:
        """Eqs. (23)-(25): $\\tau = w_2\\phi_2z_2 + w_3\\phi_3z_3$ and one projected Euler step
        $\\hat\\theta \\leftarrow \\mathrm{clip}(\\hat\\theta + T_s\\mathrm{Proj}(\\Gamma\\tau))$;
        $\\hat\\theta$ unchanged for RC (`adaptation=False`)."""
        if not self.adaptation:
            return theta_hat
        tau = gains.w2 * terms.phi2 * terms.z2 + gains.w3 * terms.phi3 * terms.demand.z3
        return projected_update(
            theta_hat, gains.Gamma * tau, gains.theta_min, gains.theta_max, self.sample_period
        )

    def step(
        self,
        gains: CylinderARCGains,
        state: CylinderARCState,
        measurement: Array,
        reference,
        key: Key | None = None,
        occupation: ScalarLike = 0.0,
        actuator_command: ScalarLike | None = None,
    ) -> tuple[Array, CylinderARCState, dict[str, Array]]:
        """One controller sample.

        **Arguments:**

        - `gains`: `CylinderARCGains` (leaves: differentiable, vmappable).
        - `state`: `CylinderARCState` from `init` or the previous step.
        - `measurement`: `[x, v, P1, P2]` (m, m/s, Pa, Pa); extra entries are ignored.
        - `reference`: `(xd, xd1, xd2, xd3)` at this sample (m, m/s, m/s^2, m/s^3).
        - `key`: unused (the law is deterministic); kept for the controller contract.
        - `occupation`: network bandwidth occupation $p$, percent, in [0, 100] (Eq. 37);
          default 0 %.
        - `actuator_command`: optional acknowledgement (V) of what the actuator holds.

        **Returns:** `(command, new_state, signals)`. `command`, shape `(1,)` (V,
        unsaturated; the plant clips it), is the last transmitted value, i.e. what the
        actuator holds over an ideal network. `signals` are scalars; `signals["transmit"]`
        (bool) says whether a packet is sent at this sample, `signals["transmit_weight"]` is
        its relaxed weight (the flag as a float unless the trigger has a `relaxation`).
        """
        del key
        check_in_range("CylinderARC.step occupation", occupation, 0.0, 100.0, "%")
        if len(reference) != 4:
            raise ValueError(
                "CylinderARC.step: reference must be (xd, xd1, xd2, xd3) (m, m/s, m/s^2, "
                f"m/s^3), got {len(reference)} entries; the bandwidth occupation is the "
                "`occupation` argument"
            )
        measurement = jnp.asarray(measurement, dtype=float)
        reference = tuple(jnp.asarray(r, dtype=float) for r in reference)
        th = state.theta_hat
        terms = self._arc_terms(gains, th, measurement, reference)
        decision, trigger_state = self.trigger.decide(
            gains.trigger,
            state.trigger,
            terms.demand,
            occupation,
            self.sample_period,
            acknowledged=actuator_command,
        )
        transmit = decision.transmit
        index = state.sample_index
        new_state = CylinderARCState(
            theta_hat=self._adapt(gains, th, terms),
            trigger=trigger_state,
            sample_index=index + 1,
            last_transmit_index=jnp.where(transmit, index, state.last_transmit_index),
        )
        sent = trigger_state.sent_command
        signals = self._signals(terms, decision, state, sent, occupation)
        return jnp.reshape(sent, (1,)), new_state, signals

    def _signals(self, terms, decision, state, sent, occupation) -> dict[str, Array]:
        g = decision.valve_gain
        demand = terms.demand
        signals = {
            "z1": terms.z1,
            "z2": terms.z2,
            "z3": demand.z3,
            "load_force": terms.load_force,
            "alpha2": terms.alpha2a + terms.alpha2s,
            "alpha2a": terms.alpha2a,
            "alpha2s": terms.alpha2s,
            "alpha2c_dot": terms.derivatives["alpha2c_dot"],
            "dalpha2_dx2": terms.derivatives["dalpha2_dx2"],
            "alpha3a": demand.adaptive_flow / g,
            "alpha3s": demand.robust_flow / g,
            "g": g,
            "mu": decision.mu,
            "command": sent,
            "transmit": decision.transmit,
            "transmit_weight": decision.transmit_weight,
            "trigger_error": decision.trigger_error,
            "threshold": decision.threshold,
            "epsilon": decision.epsilon,
            "sigma_j": decision.sigma_j,
            "m_j": decision.m_j,
            "xi": state.trigger.xi,
            "nussbaum": decision.nussbaum_gain,
            "xi_dot": demand.nussbaum_rate,
            "occupation": jnp.asarray(occupation, dtype=float),
            "time_since_transmit": (state.sample_index - state.last_transmit_index)
            * self.sample_period,
        }
        for i in range(NUM_PARAMETERS):
            signals[f"theta_hat_{i + 1}"] = state.theta_hat[i]
        return signals


__all__ = [
    "CylinderARC",
    "CylinderARCGains",
    "CylinderARCState",
    "PAPER_GAMMA",
    "TAMED_GAMMA",
    "alpha2",
    "alpha2_derivatives",
    "alpha2_parts",
    "project_rate",
    "projected_update",
    "regressor_phi2",
    "tracking_errors",
    "valve_gain_branches",
]
