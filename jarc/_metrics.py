"""Metrics: pure functions of a `jarc.Rollout` (vmappable, differentiable where the metric is)."""

import jax.numpy as jnp

from ._engine import Rollout
from ._filters import design_bandpass, rolling_std, sos_filter
from ._validation import check_nonnegative


def _window_mask(rollout: Rollout, final_window: float | None):
    if final_window is None:
        return jnp.ones(rollout.ts.shape, dtype=bool)
    check_nonnegative("final_window", final_window, "s")
    horizon = rollout.ts.shape[-1] / rollout.sample_rate
    return rollout.ts >= horizon - final_window - 0.5 / rollout.sample_rate


def _masked_std(x, mask):
    count = jnp.sum(mask, axis=-1)
    mean = jnp.sum(jnp.where(mask, x, 0.0), axis=-1) / count
    var = jnp.sum(jnp.where(mask, (x - mean[..., None]) ** 2, 0.0), axis=-1) / count
    return jnp.sqrt(var)


def _masked_rms(x, mask):
    return jnp.sqrt(jnp.sum(jnp.where(mask, x**2, 0.0), axis=-1) / jnp.sum(mask, axis=-1))


def force_error_std(rollout: Rollout, final_window: float | None = None):
    """Standard deviation (ddof 0) of the force-tracking error $F_a - F_d'$ (true force), N,
    over the whole run or its last `final_window` seconds (seed 1 reports the last 1 s:
    26.2 N with $\\varepsilon$ adaptation, 35.7 N with constant $\\varepsilon = 60000$)."""
    return _masked_std(rollout.force_error, _window_mask(rollout, final_window))


def instability_indicator(
    rollout: Rollout,
    *,
    low: float = 70.0,
    high: float = 150.0,
    order: int = 2,
    window: int = 20,
    measured: bool = True,
):
    """Instability indicator Ind(t) of seed 1, Section 4.4 / Fig. 11 (sheet section 8), N.

    Band-pass the tracking error (Butterworth, `scipy.signal.butter(order, [low, high])` at the
    controller rate: `order=2` is a 4-pole band-pass) and take the population std of the last
    `window` samples. `measured=True` uses $e_1$ as the controller sees it (what an online
    indicator can use); `False` uses the true force.
    """
    sos = design_bandpass(low, high, rollout.sample_rate, order)
    e1 = rollout.signals["force_error"] if measured else rollout.force_error
    filtered = sos_filter(jnp.asarray(sos), e1)
    return rolling_std(filtered, window)


def rms(x, rollout: Rollout, final_window: float | None = None):
    """Root mean square of a recorded series over the run or its last `final_window` s."""
    return _masked_rms(x, _window_mask(rollout, final_window))


def current_saturation_fraction(rollout: Rollout):
    """Fraction of samples at which the requested command reached the driver limit."""
    return jnp.mean(jnp.any(jnp.abs(rollout.requested_commands) >= rollout.command_limit, axis=-1))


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
    """
    ind = instability_indicator(rollout)
    settled = rollout.ts >= indicator_settle
    final = _window_mask(rollout, final_window)
    out = rollout.outputs
    everywhere = jnp.ones(rollout.ts.shape, dtype=bool)
    return {
        "force_error_std": force_error_std(rollout),
        "force_error_std_final": force_error_std(rollout, final_window),
        "indicator_max": jnp.max(jnp.where(settled, ind, 0.0)),
        "indicator_max_final": jnp.max(jnp.where(final, ind, 0.0)),
        "body_acceleration_rms": _masked_rms(out["body_acceleration"], everywhere),
        "suspension_travel_max": jnp.max(jnp.abs(out["suspension_deflection"])),
        "suspension_travel_rms": _masked_rms(out["suspension_deflection"], everywhere),
        "tyre_load_rms": _masked_rms(out["tyre_load"], everywhere),
        "current_saturation_fraction": current_saturation_fraction(rollout),
        "max_current": jnp.max(jnp.abs(rollout.commands)),
        "ok": rollout.ok.astype(float),
        "failure_time": rollout.failure_time,
    }
