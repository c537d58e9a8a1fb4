"""What the quarter car study measures on a rollout: the high-frequency content of $F_a$, the
instability onset (Ind above a threshold) and the numbers the claims and the report use. The
paper defines none of them; the definitions and their reasons:
`docs/models/quarter_car.md#10-scenarios-and-results-to-reproduce`."""

import math

import jax.numpy as jnp
import numpy as np
import scipy.signal

from jarc import Rollout
from jarc.control import sos_filter
from jarc.extend import check_positive
from jarc.metrics import (
    force_demand,
    force_error,
    force_error_std,
    instability_indicator,
    masked_rms,
)

from ._setup import QuarterCarSetup


def _after(rollout: Rollout, t0: float):
    return rollout.ts >= t0 - 0.5 / rollout.sample_rate


def high_frequency_content(
    rollout: Rollout, *, cutoff: float = 30.0, settle: float = 0.5, band: tuple | None = None
):
    """RMS (N) of the actuator force $F_a$ (true) above `cutoff` Hz, after `settle` s.

    The filter is a 4-pole Butterworth high-pass (`band=None`) or band-pass (`band=(lo, hi)`,
    order-2 scipy design: 4 poles) at the rollout's sample rate, run from rest over the whole
    run (its start-up transient is inside the discarded settling time)."""
    nyquist = 0.5 * rollout.sample_rate
    if band is None:
        check_positive("cutoff", cutoff, "Hz")
        if cutoff >= nyquist:
            raise ValueError(f"cutoff must be below Nyquist {nyquist} Hz, got {cutoff} Hz")
        sos = scipy.signal.butter(4, cutoff, "highpass", fs=rollout.sample_rate, output="sos")
    else:
        lo, hi = band
        if not 0 < lo < hi < nyquist:
            raise ValueError(f"band must satisfy 0 < lo < hi < {nyquist} Hz, got {band} Hz")
        sos = scipy.signal.butter(2, [lo, hi], "bandpass", fs=rollout.sample_rate, output="sos")
    filtered = sos_filter(jnp.asarray(sos), rollout.states[:, 4])
    return masked_rms(filtered, _after(rollout, settle))


def instability_onset(rollout: Rollout, *, threshold: float = 20.0, settle: float = 0.1):
    """First time (s) after `settle` at which Ind (measured $e_1$, 70-150 Hz, n = 20) exceeds
    `threshold` N, or the failure time of a diverged run; `inf` for a stable run."""
    ind = instability_indicator(rollout)
    above = _after(rollout, settle) & (ind > threshold)
    onset = jnp.where(jnp.any(above), rollout.ts[jnp.argmax(above)], jnp.inf)
    return jnp.minimum(onset, rollout.failure_time)


def scenario_metrics(rollout: Rollout, setup: QuarterCarSetup) -> dict[str, float]:
    """Numbers the claims and the report use, as Python floats."""
    settled = _after(rollout, setup.settle)
    ind = instability_indicator(rollout)
    ind_true = instability_indicator(rollout, measured=False)
    after_ind = _after(rollout, setup.indicator_settle)
    horizon = rollout.ts.shape[0] / rollout.sample_rate
    final = _after(rollout, horizon - setup.final_window)
    e = force_error(rollout)
    out = {
        "force_error_std": float(jnp.std(e[np.asarray(settled)])),
        "force_error_std_final": float(force_error_std(rollout, setup.final_window)),
        "high_frequency_rms": float(
            high_frequency_content(rollout, cutoff=setup.high_frequency_cutoff, settle=setup.settle)
        ),
        "band_70_150_rms": float(
            high_frequency_content(rollout, settle=setup.settle, band=(70.0, 150.0))
        ),
        "indicator_max": float(jnp.max(jnp.where(after_ind, ind, 0.0))),
        "indicator_max_true": float(jnp.max(jnp.where(after_ind, ind_true, 0.0))),
        "indicator_max_final": float(jnp.max(jnp.where(final, ind, 0.0))),
        "instability_onset": float(
            instability_onset(
                rollout, threshold=setup.unstable_threshold, settle=setup.indicator_settle
            )
        ),
        "ok": bool(rollout.ok),
        "max_current_mA": float(1e3 * jnp.max(jnp.abs(rollout.commands))),
        "force_demand_amplitude": float(jnp.max(jnp.abs(force_demand(rollout)[settled]))),
    }
    if "epsilon" in rollout.signals:
        eps = np.asarray(rollout.signals["epsilon"])
        out["epsilon_max"] = float(eps.max())
        out["epsilon_final"] = float(eps[-1])
        out["epsilon_initial"] = float(eps[0])
        out["epsilon_argmax_time"] = float(rollout.ts[int(eps.argmax())])
        rise = np.nonzero(eps > 1.1 * eps[0])[0]
        out["epsilon_rise_time"] = float(rollout.ts[rise[0]]) if rise.size else math.inf
    return out
