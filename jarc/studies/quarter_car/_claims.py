"""The paper's qualitative claims about Figs. 7-15 as measurable checks.

Each claim function returns `{"holds": bool, "measured": {...}, "paper": {...}}`; it raises
(it does not return `holds=False`) when a run it needs cannot be made. The Fig. 16 claim is
`claim_sampling_order` (in the sampling study).
"""

import math

import jax

from ._measures import scenario_metrics
from ._scenarios import run_scenario, scenarios
from ._setup import QuarterCarSetup


def _claim(holds, measured, paper):
    return {"holds": bool(holds), "measured": measured, "paper": paper}


def _get(metrics, name, setup, key):
    if name not in metrics:
        metrics[name] = scenario_metrics(run_scenario(scenarios(setup)[name], setup, key), setup)
    return metrics[name]


def _defaults(key, metrics):
    return (jax.random.key(0) if key is None else key), ({} if metrics is None else metrics)


def claim_two_state_smoother(setup=QuarterCarSetup(), key=None, metrics=None):
    """Figs. 7 vs 8: the two-state ARC's $F_a$ has less high-frequency content than the
    one-state ARC's (RMS of $F_a$ above `setup.high_frequency_cutoff` Hz)."""
    paper = {"statement": "two-state ARC has a smoother force signal, less high frequency"}
    key, metrics = _defaults(key, metrics)
    one, two = (_get(metrics, n, setup, key) for n in ("fig7", "fig8"))
    measured = {
        "hf_rms_one_state_N": one["high_frequency_rms"],
        "hf_rms_two_state_N": two["high_frequency_rms"],
        "band_70_150_one_state_N": one["band_70_150_rms"],
        "band_70_150_two_state_N": two["band_70_150_rms"],
        "std_one_state_N": one["force_error_std"],
        "std_two_state_N": two["force_error_std"],
        "cutoff_Hz": setup.high_frequency_cutoff,
    }
    return _claim(two["high_frequency_rms"] < one["high_frequency_rms"], measured, paper)


def claim_cancellation_smoother(setup=QuarterCarSetup(), key=None, metrics=None, reduction=0.5):
    """Fig. 9 vs 7: cancellation cuts the high-frequency RMS of $F_a$ to below `reduction` of
    the one-state ARC's ("greatly") and lowers the force-error std ("slightly improved")."""
    paper = {
        "statement": "performance slightly improved; high frequency content reduced greatly",
        "greatly_means_ratio_below": reduction,
    }
    key, metrics = _defaults(key, metrics)
    one, canc = (_get(metrics, n, setup, key) for n in ("fig7", "fig9"))
    ratio = canc["high_frequency_rms"] / max(one["high_frequency_rms"], 1e-12)
    measured = {
        "hf_rms_one_state_N": one["high_frequency_rms"],
        "hf_rms_cancellation_N": canc["high_frequency_rms"],
        "hf_ratio": ratio,
        "std_one_state_N": one["force_error_std"],
        "std_cancellation_N": canc["force_error_std"],
    }
    holds = ratio < reduction and canc["force_error_std"] < one["force_error_std"]
    return _claim(holds, measured, paper)


def claim_large_input_instability(
    setup=QuarterCarSetup(), key=None, metrics=None, window=(0.1, 0.5)
):
    """Fig. 10: under the large road, the one-state ARC becomes unstable (Ind > threshold) at a
    time inside `window` s (paper: about 0.25 s) while the cancellation design never does."""
    paper = {"onset_one_state_s": 0.25, "cancellation": "stable"}
    key, metrics = _defaults(key, metrics)
    one = _get(metrics, "fig10_no_cancellation", setup, key)
    canc = _get(metrics, "fig10", setup, key)
    onset = one["instability_onset"]
    measured = {
        "onset_one_state_s": onset,
        "onset_cancellation_s": canc["instability_onset"],
        "indicator_max_one_state_N": one["indicator_max"],
        "indicator_max_cancellation_N": canc["indicator_max"],
        "threshold_N": setup.unstable_threshold,
        "road_amplitude_m": setup.large_road_amplitude,
        "onset_window_s": list(window),
    }
    holds = window[0] <= onset <= window[1] and math.isinf(canc["instability_onset"])
    return _claim(holds, measured, paper)


def claim_epsilon_adaptation(setup=QuarterCarSetup(), key=None, metrics=None):
    """Figs. 12-15: with eps adaptation the large-input run stays stable (Ind below the
    threshold over the final window and no divergence), eps rises within 0.2 s of the
    constant-eps onset (paper ~0.25 s), falls back by at least half of its rise by the end
    (toward 15000), and the final-window force-error std beats constant eps = 60000."""
    paper = {"std_final_adaptive_N": 26.2, "std_final_constant_60000_N": 35.7, "eps_rise_s": 0.25}
    key, metrics = _defaults(key, metrics)
    ada = _get(metrics, "fig12", setup, key)
    fixed = _get(metrics, "fig15", setup, key)
    none = _get(metrics, "fig12_no_adaptation", setup, key)
    eps0, peak, last = ada["epsilon_initial"], ada["epsilon_max"], ada["epsilon_final"]
    rise = ada["epsilon_rise_time"]
    reference_onset = (
        none["instability_onset"] if math.isfinite(none["instability_onset"]) else 0.25
    )
    stable = ada["ok"] and ada["indicator_max_final"] < setup.unstable_threshold
    rises = abs(rise - reference_onset) <= 0.2
    returns = peak > eps0 and (last - eps0) <= 0.5 * (peak - eps0)
    better = ada["force_error_std_final"] < fixed["force_error_std_final"]
    measured = {
        "stable": stable,
        "indicator_max_final_N": ada["indicator_max_final"],
        "epsilon_rise_time_s": rise,
        "onset_without_adaptation_s": none["instability_onset"],
        "epsilon_initial": eps0,
        "epsilon_max": peak,
        "epsilon_final": last,
        "std_final_adaptive_N": ada["force_error_std_final"],
        "std_final_constant_60000_N": fixed["force_error_std_final"],
        "std_final_constant_15000_N": none["force_error_std_final"],
        "constant_60000_stable": math.isinf(fixed["instability_onset"]),
        "rises_near_onset": rises,
        "returns_toward_eps0": returns,
        "lower_std_than_60000": better,
    }
    return _claim(stable and rises and returns and better, measured, paper)
