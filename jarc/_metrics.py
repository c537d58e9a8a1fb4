"""Metrics: pure functions of a `jarc.Rollout` (vmappable, differentiable where the metric is)."""

import math

import jax
import jax.numpy as jnp

from ._control.filters import design_bandpass, rolling_std, sos_filter
from ._core.custom_types import Array, Bool, Float
from ._core.validation import check_nonnegative
from ._engine.engine import Rollout


def _window_mask(rollout: Rollout, final_window: float | None):
    if final_window is None:
        return jnp.ones(rollout.ts.shape, dtype=bool)
    check_nonnegative("final_window", final_window, "s")
    horizon = rollout.ts.shape[-1] / rollout.sample_rate
    return rollout.ts >= horizon - final_window - 0.5 / rollout.sample_rate


def unless_failed(metrics: dict, rollout: Rollout, keep=("ok", "failure_time")) -> dict:
    """`metrics` with every entry but `keep` NaN where the rollout failed (`rollout.ok`
    False): from the failing sample on the trajectory is frozen, so its statistics are not
    results, and a NaN can never be read as a good one (a frozen force error has std 0).
    Works under `vmap`; the gradient of a kept member's metric is unchanged and a failed
    member's is 0."""
    ok = rollout.ok
    return {
        name: value if name in keep else jnp.where(ok, value, jnp.nan)
        for name, value in metrics.items()
    }


def masked_mean(x, mask):
    """Mean of `x` over the last axis where `mask` is True (NaN where no entry is)."""
    return jnp.sum(jnp.where(mask, x, 0.0), axis=-1) / jnp.sum(mask, axis=-1)


def masked_std(x, mask):
    """Population standard deviation (ddof 0) of `x` over the last axis where `mask` is True."""
    count = jnp.sum(mask, axis=-1)
    mean = jnp.sum(jnp.where(mask, x, 0.0), axis=-1) / count
    var = jnp.sum(jnp.where(mask, (x - mean[..., None]) ** 2, 0.0), axis=-1) / count
    return jnp.sqrt(var)


def masked_rms(x, mask):
    """Root mean square of `x` over the last axis where `mask` is True."""
    return jnp.sqrt(jnp.sum(jnp.where(mask, x**2, 0.0), axis=-1) / jnp.sum(mask, axis=-1))


# --- the quarter car's force tracking (seed 1) ---------------------------------------------

#: The actuator force $F_a$ (N) in the quarter car's state `[x_w - x_r, dx_w/dt, x_c - x_w,
#: dx_c/dt, F_a, x_sp]` (`jarc.QuarterCar.state_names`).
_ACTUATOR_FORCE = 4


def force_demand(rollout: Rollout) -> Float[Array, "*batch time"]:
    """The LQ outer loop's desired actuator force $F_d = -KX$ (`docs/models/quarter_car.md#1-quarter-car-dynamics-and-the-lq-outer-loop`, seed 1
    Section 3) at every sample, N: the quarter-car ARC's signal `"force_demand"`, computed
    from the measured $X$. Any batch axes of `rollout` lead."""
    return rollout.signals["force_demand"]


def filtered_force_demand(rollout: Rollout) -> Float[Array, "*batch time"]:
    """$F_d'$, N: $F_d$ through the desired-force filter $\\omega_f^2/(s^2 + 2\\zeta\\omega_fs +
    \\omega_f^2)$ (30 Hz, $\\zeta = 1/\\sqrt2$; `docs/models/quarter_car.md#3-one-state-arc`), the force the ARC tracks
    ("the ARC will instead track a filtered $F_d$", seed 1 Section 3.1); the quarter-car
    ARC's signal `"filtered_force_demand"`."""
    return rollout.signals["filtered_force_demand"]


def force_error(rollout: Rollout) -> Float[Array, "*batch time"]:
    """The force-tracking error $e_1 = F_a - F_d'$ of seed 1, Section 3.1 (the error that
    Eqs. (3.3)-(3.8) drive to a ball of radius $\\sqrt{(\\varepsilon_{11} +
    \\varepsilon_{12})/p_1}$), N, with the *true* actuator force $F_a$ (the quarter car's
    state 4) where the controller's own signal `"force_error"` uses the measured one."""
    return rollout.states[..., _ACTUATOR_FORCE] - filtered_force_demand(rollout)


def force_error_std(rollout: Rollout, final_window: float | None = None):
    """Standard deviation (ddof 0) of the force-tracking error $F_a - F_d'$ (true force,
    `force_error`), N, over the whole run or its last `final_window` seconds (seed 1 reports
    the last 1 s: 26.2 N with $\\varepsilon$ adaptation, 35.7 N with constant
    $\\varepsilon = 60000$)."""
    return masked_std(force_error(rollout), _window_mask(rollout, final_window))


def instability_indicator(
    rollout: Rollout,
    *,
    low: float = 70.0,
    high: float = 150.0,
    order: int = 2,
    window: int = 20,
    measured: bool = True,
):
    """Instability indicator Ind(t) of seed 1, Section 4.4 / Fig. 11, N
    (`docs/models/quarter_car.md#8-instability-indicator`).

    Band-pass the tracking error (Butterworth, `scipy.signal.butter(order, [low, high])` at the
    controller rate: `order=2` is a 4-pole band-pass) and take the population std of the last
    `window` samples. `measured=True` uses $e_1$ as the controller sees it (what an online
    indicator can use); `False` uses the true force.
    """
    sos = design_bandpass(low, high, rollout.sample_rate, order)
    e1 = rollout.signals["force_error"] if measured else force_error(rollout)
    filtered = sos_filter(jnp.asarray(sos), e1)
    return rolling_std(filtered, window)


def rms(x, rollout: Rollout, final_window: float | None = None):
    """Root mean square of a recorded series over the run or its last `final_window` s."""
    return masked_rms(x, _window_mask(rollout, final_window))


def current_saturation_fraction(rollout: Rollout, *, temperature: float | None = 0.05):
    """Fraction of samples at which the requested command reached the driver limit $L$.

    The value is the hard count. Its gradient, which a count does not have, is by default
    that of the smooth surrogate $\\overline{\\tau\\,\\mathrm{softplus}((|i| - L)/(\\tau L))}$,
    the mean demanded command above the limit relative to it ($\\tau$ = `temperature`, 5 % of
    the limit: the softplus's knee; a straight-through estimate: value of the count, gradient
    of the surrogate), so a tuner sees how far over the limit a design asks the driver to go
    and which way lowers it. `temperature=None`: the count alone (zero gradient everywhere).
    """
    demand = jnp.abs(rollout.requested_commands)
    limit = rollout.command_limit
    hard = jnp.mean(jnp.any(demand >= limit, axis=-1), dtype=demand.dtype)  # float64 under x64
    if temperature is None or (isinstance(limit, float) and math.isinf(limit)):
        return hard
    finite = jnp.isfinite(limit)
    safe_limit = jnp.where(finite, limit, 1.0)  # the double where: no inf reaches a gradient
    excess = jnp.where(finite, jnp.max((demand - safe_limit) / safe_limit, axis=-1), -jnp.inf)
    soft = jnp.mean(temperature * jax.nn.softplus(excess / temperature))
    return hard + (soft - jax.lax.stop_gradient(soft))


def quarter_car_metrics(
    rollout: Rollout, *, final_window: float = 1.0, indicator_settle: float = 0.1
):
    """The standard metric set of a quarter-car rollout, as a dict of scalars.

    - `force_error_std`, `force_error_std_final` (N): std of $F_a - F_d'$, whole run and last
      `final_window` s;
    - `indicator_max`, `indicator_max_final` (N): max of Ind(t) after `indicator_settle` s and
      over the final window (seed 1 Fig. 16 requires Ind < 2.5 N);
    - `body_acceleration_rms` (m/s^2), `suspension_travel_max` and `_rms` (m),
      `tyre_load_rms` (N, dynamic), `current_saturation_fraction`, `max_current` (A);
    - `ok` (1.0 or 0.0) and `failure_time` (s, inf when ok).

    A failed rollout's metrics (all but `ok` and `failure_time`) are NaN (`unless_failed`).
    """
    ind = instability_indicator(rollout)
    settled = rollout.ts >= indicator_settle
    final = _window_mask(rollout, final_window)
    out = rollout.outputs
    everywhere = jnp.ones(rollout.ts.shape, dtype=bool)
    metrics = {
        "force_error_std": force_error_std(rollout),
        "force_error_std_final": force_error_std(rollout, final_window),
        "indicator_max": jnp.max(jnp.where(settled, ind, 0.0)),
        "indicator_max_final": jnp.max(jnp.where(final, ind, 0.0)),
        "body_acceleration_rms": masked_rms(out["body_acceleration"], everywhere),
        "suspension_travel_max": jnp.max(jnp.abs(out["suspension_deflection"])),
        "suspension_travel_rms": masked_rms(out["suspension_deflection"], everywhere),
        "tyre_load_rms": masked_rms(out["tyre_load"], everywhere),
        "current_saturation_fraction": current_saturation_fraction(rollout),
        "max_current": jnp.max(jnp.abs(rollout.commands)),
        "ok": rollout.ok.astype(float),
        "failure_time": rollout.failure_time,
    }
    return unless_failed(metrics, rollout)


def inter_event_times(
    transmit: Bool[Array, " time"], sample_period: float
) -> Float[Array, " time"]:
    """Inter-event times from a per-sample transmit flag, s: entry $k$ is
    $t_k - t_{j}$ for the previous event $t_j$ when sample $k$ transmits (and an earlier one
    did), NaN elsewhere. Fixed shape, so it works under `vmap`."""
    transmit = jnp.asarray(transmit, dtype=bool)
    index = jnp.arange(transmit.shape[-1])
    last = jax.lax.cummax(jnp.where(transmit, index, -1), axis=transmit.ndim - 1)
    previous = jnp.concatenate([jnp.full(transmit.shape[:-1] + (1,), -1), last[..., :-1]], axis=-1)
    valid = transmit & (previous >= 0)
    return jnp.where(valid, (index - previous) * sample_period, jnp.nan)


def network_summary(
    transmit: Bool[Array, " time"],
    delivered: Bool[Array, " time"] | None,
    sample_period: float,
    mask: Bool[Array, " time"] | None = None,
    weight: Float[Array, " time"] | None = None,
) -> dict[str, Array]:
    """Per-rollout network statistics over the samples where `mask` is True (all by default).

    `weight`: the trigger's transmit weight per sample (`signals["transmit_weight"]`), whose
    sum carries the rate's derivative: `transmissions_per_s` is still the count of `transmit`
    to the bit ($n + (s - \\mathrm{sg}(s))$ with $s$ the weights' sum), and its gradient that of
    $s$: exactly 0 for the hard trigger (its weight is the flag), the relaxed count's under a
    `SigmoidRelaxation`.

    **Returns** a dict: `transmissions`, `deliveries`, `drops` (counts), `duration_s`,
    `transmissions_per_s`, `deliveries_per_s`, `drop_fraction` (of the sent packets),
    `inter_event_mean_s`, `inter_event_min_s`, `inter_event_p1_s` (1st percentile) from
    the transmit flags (an interval counts when its closing event lies in `mask`; NaN when
    fewer than two events). Works under `vmap` (one time axis per member).
    """
    transmit = jnp.asarray(transmit, dtype=bool)
    delivered = transmit if delivered is None else jnp.asarray(delivered, dtype=bool)
    mask = jnp.ones(transmit.shape, dtype=bool) if mask is None else jnp.asarray(mask, bool)
    sent = jnp.sum(transmit & mask)
    got = jnp.sum(delivered & mask)
    duration = jnp.sum(mask) * sample_period
    gaps = inter_event_times(transmit, sample_period)
    gaps = jnp.where(mask, gaps, jnp.nan)
    count = jnp.sum(jnp.isfinite(gaps))
    sent_rate = sent / duration
    if weight is not None:
        soft = jnp.sum(jnp.where(mask & jnp.isfinite(weight), weight, 0.0))
        sent_rate = (sent + (soft - jax.lax.stop_gradient(soft))) / duration
    return {
        "transmissions": sent,
        "deliveries": got,
        "drops": sent - got,
        "duration_s": duration,
        "transmissions_per_s": sent_rate,
        "deliveries_per_s": got / duration,
        "drop_fraction": jnp.where(sent > 0, (sent - got) / jnp.maximum(sent, 1), 0.0),
        "inter_event_mean_s": jnp.where(count > 0, jnp.nansum(gaps) / count, jnp.nan),
        "inter_event_min_s": jnp.nanmin(jnp.where(count > 0, gaps, jnp.nan)),
        "inter_event_p1_s": jnp.nanpercentile(gaps, 1.0),
    }


def cylinder_metrics(
    rollout: Rollout,
    reference,
    t0: float = 0.0,
    t1: float = math.inf,
    *,
    differentiable_rate: bool = False,
):
    """Tracking and network metrics of one cylinder rollout (seed 2, Table I) over the samples $t_k \\in [t_0, t_1)$ (vmappable):

    - `l1_mm_s` $=\\int|z_1|dt$ (mm s), `l2sq_mm2_s` $=\\int z_1^2dt$ (mm^2 s), `l2_mm_s05`
      its square root (mm s^0.5), `max_mm` $=\\max|z_1|$ (mm), `mean_abs_mm` (mm), with the
      true position error $z_1 = x - x_d$;
    - `u_rms_V`, `u_abs_integral_V_s` ($\\int|u|dt$), `saturation_fraction` of the applied
      (held) command $|u| \\ge 10$ V; `max_abs_u_V`;
    - the network statistics of `network_summary` (transmissions per second, drops,
      inter-event times); with `differentiable_rate` (static) the rate carries the
      derivative of the trigger's transmit weights (`signals["transmit_weight"]`, the
      `network_summary` `weight`), its value unchanged; off by default, as only a relaxed
      trigger's weights have one and recording them costs a forward pass ~10 %;
    - `ok` of the rollout.

    A failed rollout's metrics (all but `ok`) are NaN (`unless_failed`).
    """
    ts = rollout.ts
    dt = 1.0 / rollout.sample_rate
    mask = (ts >= t0 - 0.5 * dt) & (ts < t1 - 0.5 * dt)
    xd = reference(ts)[0]
    z1 = rollout.states[..., 0] - xd
    u_req = rollout.requested_commands[..., 0]
    u = rollout.commands[..., 0]
    az = jnp.where(mask, jnp.abs(z1), 0.0)
    l2sq = 1e6 * jnp.sum(az**2) * dt
    n = jnp.sum(mask)
    out = {
        "l1_mm_s": 1e3 * jnp.sum(az) * dt,
        "l2sq_mm2_s": l2sq,
        "l2_mm_s05": jnp.sqrt(l2sq),
        "max_mm": 1e3 * jnp.max(az),
        "mean_abs_mm": 1e3 * jnp.sum(az) / n,
        "u_rms_V": jnp.sqrt(jnp.sum(jnp.where(mask, u**2, 0.0)) / n),
        "u_abs_integral_V_s": jnp.sum(jnp.where(mask, jnp.abs(u), 0.0)) * dt,
        "max_abs_u_V": jnp.max(jnp.where(mask, jnp.abs(u), 0.0)),
        "saturation_fraction": jnp.sum(mask & (jnp.abs(u_req) >= rollout.command_limit)) / n,
        "ok": rollout.ok,
    }
    sig = rollout.signals
    weight = sig.get("transmit_weight") if differentiable_rate else None
    out.update(network_summary(sig["transmit"], sig.get("delivered"), dt, mask, weight))
    return unless_failed(out, rollout, keep=("ok",))
