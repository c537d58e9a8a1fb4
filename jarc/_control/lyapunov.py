"""The Lyapunov rate of the one-state ARC with servo-valve lag (seed 1, Section 4.1, Figs. 4-6)."""

import jax.numpy as jnp
import numpy as np

from .._core.custom_types import Array, Float
from .._plants.quarter_car import QuarterCar
from .lq import _lyapunov
from .one_state import EPS_FLOOR, ARCGains, ForceModel


def error_system_matrix(
    gains: ARCGains,
    model: ForceModel,
    valve_time_constant=0.0046,
    force_demand_rate=3e4,
) -> tuple[Float[Array, "2 2"], Float[Array, ""]]:
    """The linearised $(e_1, z_2)$ error system of the one-state ARC with the valve lag.

    Assumptions (each is ours, the paper's Eqs. 3.10-3.12 are lost;
    `docs/models/quarter_car.md#4-servo-valve-dynamics-in-the-error-system`):

    - no model error: $\\theta_1 = \\hat\\theta_1$ (`gains.theta1_hat0`), $k_1, k_2, k_3$ those of
      `model`, $d = 0$, and $f \\approx 0$ in Eq. (4.3);
    - the robust gain $\\kappa$ of Eq. (3.6) is frozen at its value for $e_1 = 0$ and the
      operating desired-force rate $\\dot F_d'$ = `force_demand_rate` (N/s):
      $\\kappa = [\\pi_{1M}^2(\\dot F_d'/\\hat\\theta_1)^2/(4\\varepsilon_{11}) +
      d_M^2/(4\\varepsilon_{12})]/(k_3\\theta_{1m})$, so
      $\\dot e_1 = -k_{eff}e_1 + b z_2$ with $b = \\hat\\theta_1k_3$, $k_{eff} = p_1 + b\\kappa$;
    - $\\dot u_d \\approx (\\partial u_d/\\partial e_1)\\dot e_1 = -(k_{eff}/b)\\dot e_1$, so
      $\\dot z_2 = -z_2/\\tau - \\dot u_d$.

    **Returns:** `(A, k_eff)` with $A = [[-k_{eff}, b], [-k_{eff}^2/b, k_{eff} - 1/\\tau]]$
    (trace $-1/\\tau$, determinant $k_{eff}/\\tau$: Hurwitz for any gain) and $k_{eff}$ in 1/s.
    """
    theta = gains.theta1_hat0
    b = theta * model.k3
    pi1 = model.theta1_max - model.theta1_min
    h1 = pi1 * force_demand_rate / theta
    kappa = (
        h1**2 / (4.0 * jnp.maximum(gains.eps11, EPS_FLOOR))
        + model.disturbance_bound**2 / (4.0 * jnp.maximum(gains.eps12, EPS_FLOOR))
    ) / (model.k3 * model.theta1_min)
    k_eff = gains.p1 + b * kappa
    a = jnp.array([[-k_eff, b], [-(k_eff**2) / b, k_eff - 1.0 / valve_time_constant]])
    return a, k_eff


def lyapunov_rate_grid(
    gains: ARCGains,
    model: ForceModel | None = None,
    *,
    valve_time_constant=0.0046,
    force_demand_rate=3e4,
    e1_range: tuple[float, float] = (-200.0, 200.0),
    z2_range: tuple[float, float] = (-0.1, 0.1),
    n: int = 201,
    state_weights: tuple[float, float] = (1.0, 1e6),
    robust_term: str = "bound",
):
    """$\\dot V(e_1, z_2)$ of Eqs. (4.4)-(4.5) of seed 1 on an `n` x `n` grid (Figs. 4-6).

    $V = p_{11}e_1^2 + p_{22}z_2^2 + 2p_{12}e_1z_2$ (Eq. 4.4) with $P$ solving $A^TP + PA = -Q$ for
    the linearisation $A$ of `error_system_matrix` (see there for every assumption),
    $Q = \\mathrm{diag}$(`state_weights`) (default (1, 1e6): 10 N of $e_1$ weighs as 0.01 N^0.5 of
    $z_2$, as for $\\delta$ in the two-state ARC). $\\dot V$ is the right side of Eq. (4.5) as
    `docs/models/quarter_car.md#4-servo-valve-dynamics-in-the-error-system` rebuilds it:

    $\\dot V = 2p_{11}[-p_1e_1^2 + \\varepsilon_{11} + \\varepsilon_{12} + b\\,e_1z_2]
    + 2p_{22}z_2\\dot z_2 + 2p_{12}(\\dot e_1z_2 + e_1\\dot z_2)$,

    i.e. the ARC bound $e_1\\Delta_1 \\le \\varepsilon_{11} + \\varepsilon_{12}$ in the $p_{11}$
    term (this is where $\\varepsilon$ sets the $\\dot V > 0$ region around $e_1 = 0$:
    $|e_1| \\lesssim \\sqrt{(\\varepsilon_{11}+\\varepsilon_{12})/p_1}$ at $z_2 = 0$) and the
    linearised $\\dot e_1$, $\\dot z_2$ elsewhere. $P$ is normalised to $p_{11} = 1$ (the sign
    of $\\dot V$ does not depend on the scale). `robust_term="kept"` instead keeps the frozen
    robust damping in the $p_{11}$ term ($-k_{eff}e_1^2$ in place of $-p_1e_1^2$), which makes
    $\\dot V = -x^TQx + 2(\\varepsilon_{11} + \\varepsilon_{12})$ exactly (an ellipse). `model` defaults to the paper's controller
    model of the default `QuarterCar`. Pure JAX: differentiable in `gains` and `model`.

    **Returns:** `(e1, z2, vdot)`: the grid axes (N, N^0.5; length `n`) and $\\dot V$, shape
    `(n, n)` indexed `[z2, e1]`, in units of $\\dot V$ with $p_{11} = 1$ (N^2/s).
    """
    if int(n) != n or n < 2:
        raise ValueError(f"lyapunov_rate_grid: n must be an integer >= 2, got {n} points")
    for name, (lo, hi), unit in [("e1_range", e1_range, "N"), ("z2_range", z2_range, "N^0.5")]:
        if not lo < hi:
            raise ValueError(
                f"lyapunov_rate_grid: {name} must have low < high, got {lo}, {hi} {unit}"
            )
    if robust_term not in ("bound", "kept"):
        raise ValueError(f"robust_term must be 'bound' or 'kept', got {robust_term!r}")
    model = ForceModel.from_plant(QuarterCar()) if model is None else model
    a, k_eff = error_system_matrix(gains, model, valve_time_constant, force_demand_rate)
    p = _lyapunov(a, jnp.diag(jnp.asarray(state_weights, dtype=float)))
    p = p / p[0, 0]
    e1 = jnp.linspace(e1_range[0], e1_range[1], int(n))
    z2 = jnp.linspace(z2_range[0], z2_range[1], int(n))
    ee, zz = jnp.meshgrid(e1, z2)
    e1_rate = a[0, 0] * ee + a[0, 1] * zz
    z2_rate = a[1, 0] * ee + a[1, 1] * zz
    b = a[0, 1]
    damping = gains.p1 if robust_term == "bound" else k_eff
    bound = -damping * ee**2 + gains.eps11 + gains.eps12 + b * ee * zz
    vdot = (
        2 * p[0, 0] * bound
        + 2 * p[1, 1] * zz * z2_rate
        + 2 * p[0, 1] * (e1_rate * zz + ee * z2_rate)
    )
    return e1, z2, vdot


def plot_lyapunov_rate(
    gains: ARCGains,
    model: ForceModel | None = None,
    *,
    ax=None,
    title: str | None = None,
    **grid_kwargs,
):
    """Seed 1 Figs. 4-6 style: contours of $\\dot V(e_1, z_2)$, shaded where $\\dot V < 0$
    (darker = more negative), the $\\dot V = 0$ curve in black, $\\dot V > 0$ left white.
    `grid_kwargs` go to `lyapunov_rate_grid`. **Returns:** `(fig, ax)`."""
    import matplotlib.pyplot as plt

    e1, z2, vdot = (np.asarray(v) for v in lyapunov_rate_grid(gains, model, **grid_kwargs))
    if ax is None:
        fig, ax = plt.subplots(figsize=(6, 4.5), constrained_layout=True)
    else:
        fig = ax.figure
    low = float(np.min(vdot))
    if low < 0:
        levels = np.linspace(low, 0.0, 9)
        ax.contourf(e1, z2, vdot, levels=levels, cmap="Greys_r", alpha=0.8)
    ax.contour(e1, z2, vdot, levels=[0.0], colors="k", linewidths=1.2)
    ax.set_xlabel("$e_1$ [N]")
    ax.set_ylabel("$z_2$ [N$^{1/2}$]")
    eps = float(np.asarray(gains.eps11))
    ax.set_title(
        title or f"$\\dot V$ contours ($\\varepsilon$ = {eps:.0f} N$^2$/s; shaded: $\\dot V<0$)"
    )
    ax.grid(alpha=0.3)
    return fig, ax
