"""Seed 1 study: the scenarios of Figs. 7-15, the sampling-frequency study of Fig. 16 and the
paper's qualitative claims as measurable checks (Chantranuwathana & Peng; sheet sections 10-12).

Everything a figure needs is a function of a `QuarterCarSetup` (the calibration: road amplitudes,
controller model mismatch, noise, filter corner, valve time constant, horizons) and a `key`.
`QuarterCarSetup()` holds the documented defaults; `QuarterCarSetup.paper_literal()` the printed values.
Each claim function returns `{"holds": bool, "measured": {...}, "paper": {...}}`; it raises
(it does not return `holds=False`) when a run it needs cannot be made.
"""

import dataclasses
import math
import time

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import scipy.signal

from jarc import (
    ARCGains,
    EpsilonAdaptation,
    EpsilonAdaptationGains,
    OneStateARC,
    PiecewiseRoad,
    QuarterCar,
    RelativeUniform,
    Rollout,
    Scenario,
    SensorChain,
    SineRoad,
    TwoStateARC,
    TwoStateARCGains,
    Uncertainty,
    Uniform,
    ValveCancellation,
    batch_map,
    check_positive,
    force_demand,
    force_error,
    force_error_std,
    instability_indicator,
    iso8608_class_mix,
    masked_mean,
    masked_rms,
    masked_std,
    num_samples,
    simulate,
    sos_filter,
    validate,
)


#: Fig. 16 sweep (Hz). Every rate gives a whole number of samples over a 1 s (or 0.5 s, 0.25 s)
#: horizon; the lowest is 400 Hz because the 70-150 Hz indicator band must sit below Nyquist.
DEFAULT_SAMPLE_RATES = (400.0, 560.0, 800.0, 1120.0, 1600.0, 2240.0, 3200.0, 4000.0)

#: Controllers of the study, by the names used in reports.
CONTROLLER_KINDS = ("one_state", "two_state", "cancellation", "epsilon_adaptation")


@dataclasses.dataclass(frozen=True)
class QuarterCarSetup:
    """Calibration of the seed 1 study. Each field says the paper's value beside the default.

    - `road_amplitude` (m): Figs. 7-9, 16 and the second phase of Fig. 12. Paper: "0.1sin(10πt)";
      default 0.01 m, since the literal road needs ~10 kN of LQ force (> $A_pP_s$ = 7.6 kN) and a
      4.2 m/s suspension velocity (> 3x the valve's no-load limit), sheet section 11.
    - `large_road_amplitude` (m): Fig. 10 and the first second of Fig. 12 ("more intense"; the
      paper gives no value). Default 0.03 m, 3x Fig. 7's, the top of the sheet's 2-3x proposal.
    - `road_frequency` (Hz): 5 (paper, "10πt").
    - `k1_factor`, `k3_factor`: the controller's model mismatch, paper 1.05 and 0.95.
    - `noise_scale`: multiplies the sheet's sensor noise (section 7); the paper gives no level.
    - `filter_frequency` (Hz): the $F_d'$ low-pass corner; the paper gives none, sheet 30 Hz.
    - `valve_time_constant` (s): plant servo valve, Table 1: 0.0046 s.
    - `cancellation_time_constant` (s): the $\\tau$ of Eq. (4.7), paper = the valve's 0.0046 s.
    - `bulk_modulus` (Pa): Table 1: 4.4e7 (sheet flags 4.4e8 as a sensitivity case).
    - `horizon` (s): Figs. 7-10 runs; `adaptation_horizon`, `switch_time` (s): Figs. 12-15, paper 3
      and 1; `final_window` (s): the paper's "last 1 second".
    - `settle` (s): statistics (std, high-frequency content) use $t \\ge$ `settle`.
    - `unstable_threshold` (N): a run is "unstable" from the first instant after
      `indicator_settle` at which Ind (measured $e_1$, 70-150 Hz, n = 20) exceeds it. Default
      20 N: twice the 10 N design error of $\\varepsilon$ = 15000, eight times the 2.5 N Fig. 16
      criterion, above the noise floor (Ind max ~2.5 N on a quiet run).
    - `high_frequency_cutoff` (Hz): high-frequency content of $F_a$ is the RMS of $F_a$ through a
      4-pole Butterworth high-pass at this corner (default 30 Hz: 6x the road frequency, below the
      80-120 Hz onset band), after `settle`.
    - `substep` (s): the plant integrator step is at most this (a whole number per sample).
    """

    road_amplitude: float = 0.01
    large_road_amplitude: float = 0.03
    road_frequency: float = 5.0
    k1_factor: float = 1.05
    k3_factor: float = 0.95
    noise_scale: float = 1.0
    filter_frequency: float = 30.0
    valve_time_constant: float = 0.0046
    cancellation_time_constant: float = 0.0046
    cancellation_speedup: float = 3.0
    bulk_modulus: float = 4.4e7
    sample_rate: float = 2000.0
    adaptation_sample_rate: float = 1000.0
    horizon: float = 1.5
    adaptation_horizon: float = 3.0
    switch_time: float = 1.0
    final_window: float = 1.0
    settle: float = 0.5
    indicator_settle: float = 0.1
    unstable_threshold: float = 20.0
    high_frequency_cutoff: float = 30.0
    eps_design: float = 15000.0
    eps_conservative: float = 60000.0
    substep: float = 5e-5

    @classmethod
    def paper_literal(cls) -> "QuarterCarSetup":
        """The printed values where the paper gives one: the 0.1 m road (and 3x it for the large
        input, the paper gives none), everything else as the defaults (which are the paper's)."""
        return cls(road_amplitude=0.1, large_road_amplitude=0.3)

    def shortened(self, factor: float = 0.5) -> "QuarterCarSetup":
        """Every horizon, window and switch time scaled by `factor` (for tests)."""
        return dataclasses.replace(
            self,
            horizon=self.horizon * factor,
            adaptation_horizon=self.adaptation_horizon * factor,
            switch_time=self.switch_time * factor,
            final_window=self.final_window * factor,
            settle=self.settle * factor,
        )


# --- building blocks -------------------------------------------------------------------------


def make_plant(setup: QuarterCarSetup) -> QuarterCar:
    """Table 1 quarter car with the setup's valve time constant and bulk modulus."""
    return QuarterCar(
        servo_valve_time_constant=setup.valve_time_constant, bulk_modulus=setup.bulk_modulus
    )


def make_sensor(setup: QuarterCarSetup) -> SensorChain:
    """The sheet's sensor chain (500 Hz lag, noise, 12-bit ADC) with noise times `noise_scale`."""
    sensor = SensorChain.quarter_car(noise=setup.noise_scale > 0)
    return eqx.tree_at(lambda s: s.noise_std, sensor, sensor.noise_std * setup.noise_scale)


def _one_state(setup: QuarterCarSetup, plant: QuarterCar, sample_rate: float) -> OneStateARC:
    return OneStateARC.from_plant(
        plant, sample_rate=sample_rate, k1_factor=setup.k1_factor, k3_factor=setup.k3_factor
    )


def make_controller(kind: str, setup: QuarterCarSetup, sample_rate: float, plant=None):
    """The controller `kind` (one of `CONTROLLER_KINDS`) at `sample_rate` Hz, with the setup's
    model mismatch."""
    plant = make_plant(setup) if plant is None else plant
    if kind == "one_state":
        return _one_state(setup, plant, sample_rate)
    if kind == "two_state":
        return TwoStateARC.from_plant(
            plant, sample_rate=sample_rate, k1_factor=setup.k1_factor, k3_factor=setup.k3_factor
        )
    if kind == "cancellation":
        return ValveCancellation(
            _one_state(setup, plant, sample_rate),
            time_constant=setup.cancellation_time_constant,
            speedup=setup.cancellation_speedup,
        )
    if kind == "epsilon_adaptation":
        return EpsilonAdaptation(_one_state(setup, plant, sample_rate))
    raise ValueError(f"controller kind must be one of {CONTROLLER_KINDS}, got {kind!r}")


def _arc_path(gains):
    """Path to the `ARCGains` inside the gains of a study controller: the gains themselves
    (one-state ARC, cancellation), `.one_state` (two-state ARC), or that of `.inner` (eps
    adaptation)."""
    if isinstance(gains, ARCGains):
        return lambda g: g
    if isinstance(gains, TwoStateARCGains):
        return lambda g: g.one_state
    if isinstance(gains, EpsilonAdaptationGains):
        inner = _arc_path(gains.inner)
        return lambda g: inner(g.inner)
    raise TypeError(
        f"expected ARCGains, TwoStateARCGains or EpsilonAdaptationGains, got {type(gains).__name__}"
    )


def with_design(gains, *, p1=None, eps=None, p2=None, delta=None, filter_frequency=None):
    """`gains` with the ARC's $p_1$ (1/s), $\\varepsilon_{11} = \\varepsilon_{12}$ (N^2/s; for the
    eps adaptation, which drives those two, its initial $\\varepsilon_0$ instead), $F_d'$ corner
    (Hz) and, for the two-state ARC (`TwoStateARCGains`), $p_2$ (1/s), $\\delta$ (N) replaced;
    `None` keeps a value. Traceable (vmap over it). Raises `ValueError` for `p2`/`delta` on
    other gains."""
    arc = _arc_path(gains)
    if p1 is not None:
        gains = eqx.tree_at(lambda g: arc(g).p1, gains, p1)
    if eps is not None and isinstance(gains, EpsilonAdaptationGains):
        gains = eqx.tree_at(lambda g: g.eps0, gains, eps)
    elif eps is not None:
        gains = eqx.tree_at(lambda g: (arc(g).eps11, arc(g).eps12), gains, (eps, eps))
    if filter_frequency is not None:
        gains = eqx.tree_at(lambda g: arc(g).filter_frequency, gains, filter_frequency)
    if (p2 is not None or delta is not None) and not isinstance(gains, TwoStateARCGains):
        raise ValueError(
            f"p2 and delta are gains of the two-state ARC (TwoStateARCGains), got "
            f"{type(gains).__name__}"
        )
    if p2 is not None:
        gains = eqx.tree_at(lambda g: g.p2, gains, p2)
    if delta is not None:
        gains = eqx.tree_at(lambda g: g.delta, gains, delta)
    return gains


def substeps_for(sample_rate: float, setup: QuarterCarSetup) -> int:
    """Integrator steps per sample so that the step is at most `setup.substep`."""
    return max(1, math.ceil((1.0 / sample_rate) / setup.substep - 1e-9))


# --- scenarios ---------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class FigureRun:
    """One figure's run: controller kind, rate (Hz), road, horizon (s) and constant eps (N^2/s,
    `None` keeps the controller's default)."""

    name: str
    kind: str
    sample_rate: float
    road: object
    horizon: float
    eps: float | None
    description: str


def scenarios(setup: QuarterCarSetup = QuarterCarSetup()) -> dict[str, FigureRun]:
    """The runs behind Figs. 7-15 (sheet section 10).

    - `fig7` one-state ARC, `fig8` two-state ARC, `fig9` one-state + cancellation: base road,
      2 kHz, $\\varepsilon$ = 15000.
    - `fig10` cancellation and `fig10_no_cancellation` one-state: large road, 2 kHz.
    - `fig12` $\\varepsilon$ adaptation, 1 kHz, `PiecewiseRoad`: large road before
      `switch_time`, base road after; `fig12_no_adaptation` the same with constant
      $\\varepsilon$ = 15000; `fig15` constant $\\varepsilon$ = 60000.
    """
    base = SineRoad(amplitude=setup.road_amplitude, frequency=setup.road_frequency)
    large = SineRoad(amplitude=setup.large_road_amplitude, frequency=setup.road_frequency)
    switched = PiecewiseRoad(first=large, second=base, switch_time=setup.switch_time)
    fs, fa = setup.sample_rate, setup.adaptation_sample_rate
    h, ha, e = setup.horizon, setup.adaptation_horizon, setup.eps_design
    items = [
        FigureRun("fig7", "one_state", fs, base, h, e, "one-state ARC, base road"),
        FigureRun("fig8", "two_state", fs, base, h, None, "two-state ARC, base road"),
        FigureRun("fig9", "cancellation", fs, base, h, e, "one-state + cancellation"),
        FigureRun("fig10", "cancellation", fs, large, h, e, "cancellation, large road"),
        FigureRun("fig10_no_cancellation", "one_state", fs, large, h, e, "one-state, large road"),
        FigureRun("fig12", "epsilon_adaptation", fa, switched, ha, None, "eps adaptation"),
        FigureRun("fig12_no_adaptation", "one_state", fa, switched, ha, e, "constant eps = 15000"),
        FigureRun(
            "fig15", "one_state", fa, switched, ha, setup.eps_conservative, "constant eps = 60000"
        ),
    ]
    return {s.name: s for s in items}


def run_scenario(scenario: FigureRun, setup: QuarterCarSetup, key) -> Rollout:
    """Simulate one figure's run through its `jarc.Scenario` (`make_scenario`), jit-compiled
    once per call, with the figure's constant $\varepsilon$."""
    num_samples(scenario.horizon, scenario.sample_rate)
    base, _ = make_scenario(
        scenario.kind,
        setup,
        horizon=scenario.horizon,
        sample_rate=scenario.sample_rate,
        road=scenario.road,
    )
    gains = with_design(
        base.controller.default_gains(), eps=scenario.eps, filter_frequency=setup.filter_frequency
    )
    base.validate(gains)

    @jax.jit
    def run(gains, road, key):
        return eqx.tree_at(lambda s: s.exogenous, base, road).rollout(gains, key)

    return jax.block_until_ready(run(gains, scenario.road, key))


# --- measurements ------------------------------------------------------------------------------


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


# --- claims ----------------------------------------------------------------------------------


def _claim(holds, measured, paper):
    return {"holds": bool(holds), "measured": measured, "paper": paper}


def _get(metrics, name, setup, key):
    if name not in metrics:
        metrics[name] = scenario_metrics(run_scenario(scenarios(setup)[name], setup, key), setup)
    return metrics[name]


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


def _defaults(key, metrics):
    return (jax.random.key(0) if key is None else key), ({} if metrics is None else metrics)


# --- Fig. 16: sampling-frequency study -------------------------------------------------------


#: Log-uniform ranges of the Fig. 16 search (the paper gives none): p1 1/s, eps N^2/s, and for
#: the two-state ARC p2 1/s and delta N.
SEARCH_RANGES = {"p1": (30.0, 1000.0), "eps": (2e3, 1e6), "p2": (50.0, 3000.0), "delta": (1e4, 1e8)}


def candidate_designs(num_candidates: int, key, ranges=None) -> dict[str, jax.Array]:
    """`num_candidates` designs, log-uniform over `ranges` (default `SEARCH_RANGES`), drawn from
    `key`; candidate 0 is the paper's design (p1 = 140, eps = 15000) with the sheet's p2 = 400,
    delta = 1e6."""
    ranges = SEARCH_RANGES if ranges is None else ranges
    if int(num_candidates) != num_candidates or num_candidates < 1:
        raise ValueError(f"num_candidates must be an integer >= 1, got {num_candidates}")
    paper = {"p1": 140.0, "eps": 15000.0, "p2": 400.0, "delta": 1e6}
    keys = jax.random.split(key, len(ranges))
    out = {}
    for k, (name, (lo, hi)) in zip(keys, ranges.items()):
        u = jax.random.uniform(k, (int(num_candidates),))
        values = jnp.exp(jnp.log(lo) + u * (jnp.log(hi) - jnp.log(lo)))
        out[name] = values.at[0].set(paper[name])
    return out


def select_best(std, indicator, ok, limit: float = 2.5) -> int:
    """Index of the lowest `std` among candidates with `ok` and `indicator < limit`; -1 if none."""
    std, indicator, ok = (np.asarray(a) for a in (std, indicator, ok))
    feasible = ok.astype(bool) & np.isfinite(std) & np.isfinite(indicator) & (indicator < limit)
    if not feasible.any():
        return -1
    return int(np.argmin(np.where(feasible, std, np.inf)))


def evaluate_designs(
    kind: str,
    sample_rate: float,
    designs: dict,
    setup: QuarterCarSetup,
    *,
    horizon: float,
    settle: float,
    key,
    chunk: int | None = None,
    indicator_statistic: str = "mean",
    indicator_measured: bool = True,
):
    """Simulate every design with `jarc.batch_map` (in chunks of `chunk` if given) at
    `sample_rate` on the base road; common random numbers (one `key` for all). Every design is
    checked by `jarc.validate` first (a `ValueError` names a non-physical one).

    **Returns:** numpy arrays `(std, indicator, ok)`: the force-error std (N) after `settle`, the
    `indicator_statistic` ("mean" or "max") over $t \\ge$ `settle` of Ind (from the measured
    $e_1$ when `indicator_measured`, else the true one), N, and the ok flags.

    The default is the time-mean of the online (measured) Ind: with the sheet's sensor noise the
    *max* of Ind over a quiet run is already ~2.5 N (noise peaks; 0.6 N without noise), so a
    max-based 2.5 N criterion would reject almost every design for noise, not vibration; the
    mean is ~0.9 N on a quiet run and grows with any sustained 70-150 Hz vibration.
    """
    if indicator_statistic not in ("mean", "max"):
        raise ValueError(
            f"indicator_statistic must be 'mean' or 'max', got {indicator_statistic!r}"
        )
    num_samples(horizon, sample_rate)
    if sample_rate <= 300.0:
        raise ValueError(
            f"sample_rate must exceed 300 Hz so the 70-150 Hz indicator band lies below "
            f"Nyquist, got {sample_rate} Hz"
        )
    plant = make_plant(setup)
    controller = make_controller(kind, setup, sample_rate, plant)
    base = with_design(controller.default_gains(), filter_frequency=setup.filter_frequency)
    sensor = make_sensor(setup)
    road = SineRoad(amplitude=setup.road_amplitude, frequency=setup.road_frequency)
    substeps = substeps_for(sample_rate, setup)
    names = ["p1", "eps"] + (["p2", "delta"] if kind == "two_state" else [])
    designs = {n: jnp.asarray(designs[n]) for n in names}
    # every candidate at once: the checks see the concrete batch before it is traced
    validate(plant, controller, with_design(base, **designs), road, sensor=sensor)

    def one(base, design):
        gains = with_design(base, **design)
        r = simulate(
            plant,
            controller,
            gains,
            road,
            horizon=horizon,
            key=key,
            sensor=sensor,
            substeps=substeps,
            validate=False,
        )
        mask = _after(r, settle)
        ind = instability_indicator(r, measured=indicator_measured)
        if indicator_statistic == "max":
            stat = jnp.max(jnp.where(mask, ind, 0.0))
        else:
            stat = masked_mean(ind, mask)
        return masked_std(force_error(r), mask), stat, r.ok

    n = designs["p1"].shape[0]
    chunk = n if chunk is None else int(chunk)
    batched = jax.jit(lambda part: batch_map(one, base, part))
    parts = [batched({k: v[i : i + chunk] for k, v in designs.items()}) for i in range(0, n, chunk)]
    return tuple(np.concatenate([np.asarray(p[j]) for p in parts]) for j in range(3))


@dataclasses.dataclass
class SamplingStudy:
    """Fig. 16 result. `best_std[kind][i]` is the best force-error std (N) at
    `sample_rates[i]` (NaN: no feasible design), `best_design[kind][i]` its gains (dict),
    `feasible[kind][i]` the number of feasible candidates, `seconds[kind]` the wall time (s)
    of its sweep."""

    sample_rates: tuple
    kinds: tuple
    num_candidates: int
    horizon: float
    settle: float
    indicator_limit: float
    best_std: dict
    best_design: dict
    feasible: dict
    seconds: dict


def sampling_study(
    setup: QuarterCarSetup = QuarterCarSetup(),
    *,
    sample_rates=DEFAULT_SAMPLE_RATES,
    kinds=("one_state", "two_state", "cancellation"),
    num_candidates: int = 64,
    horizon: float = 1.0,
    settle: float = 0.5,
    indicator_limit: float = 2.5,
    key=None,
    chunk: int | None = None,
    indicator_statistic: str = "mean",
) -> SamplingStudy:
    """Fig. 16: for each sample rate and controller, the best of `num_candidates` designs
    (`candidate_designs`, the same draw for every rate) by force-error std after `settle`,
    subject to Ind (`indicator_statistic` over $t \\ge$ `settle`, see `evaluate_designs`) <
    `indicator_limit` N and no divergence. Raises `ValueError` before any simulation if a rate
    does not give a whole number of samples over `horizon`."""
    for fs in sample_rates:
        num_samples(horizon, fs)
    key = jax.random.key(0) if key is None else key
    design_key, sim_key = jax.random.split(key)
    designs = candidate_designs(num_candidates, design_key)
    best_std, best_design, feasible, seconds = {}, {}, {}, {}
    for kind in kinds:
        best_std[kind], best_design[kind], feasible[kind] = [], [], []
        start = time.perf_counter()
        for fs in sample_rates:
            std, ind, ok = evaluate_designs(
                kind,
                fs,
                designs,
                setup,
                horizon=horizon,
                settle=settle,
                key=sim_key,
                chunk=chunk,
                indicator_statistic=indicator_statistic,
            )
            i = select_best(std, ind, ok, indicator_limit)
            feas = ok.astype(bool) & (ind < indicator_limit)
            feasible[kind].append(int(feas.sum()))
            best_std[kind].append(float(std[i]) if i >= 0 else math.nan)
            best_design[kind].append(
                {k: float(v[i]) for k, v in designs.items()} if i >= 0 else None
            )
        seconds[kind] = time.perf_counter() - start
    return SamplingStudy(
        tuple(sample_rates),
        tuple(kinds),
        int(num_candidates),
        horizon,
        settle,
        indicator_limit,
        best_std,
        best_design,
        feasible,
        seconds,
    )


def required_sample_rate(sample_rates, best_std, target: float) -> float:
    """Lowest sample rate (Hz) whose best std is <= `target` N; `inf` if none."""
    for fs, s in zip(sample_rates, best_std):
        if math.isfinite(s) and s <= target:
            return float(fs)
    return math.inf


def claim_sampling_order(study: SamplingStudy):
    """Fig. 16: for accuracy targets every controller reaches somewhere in the sweep (1, 1.1 and
    1.25 times the worst controller's best std), the required rate orders cancellation <=
    two-state <= one-state, with cancellation strictly below one-state for at least one.
    Raises `ValueError` if the study did not evaluate all three."""
    paper = {"order_lowest_to_highest_rate": ["cancellation", "two_state", "one_state"]}
    kinds = ("cancellation", "two_state", "one_state")
    missing = [k for k in kinds if k not in study.best_std]
    if missing:
        raise ValueError(
            f"claim_sampling_order needs a study of {list(kinds)}, got kinds={list(study.kinds)}"
        )
    curves = {k: study.best_std[k] for k in kinds}
    bests = [min((s for s in c if math.isfinite(s)), default=math.inf) for c in curves.values()]
    measured = {
        "sample_rates_Hz": list(study.sample_rates),
        "best_std_N": {k: c for k, c in curves.items()},
    }
    if not all(math.isfinite(b) for b in bests):
        measured["error"] = "a controller has no feasible design at any rate"
        return _claim(False, measured, paper)
    reference = max(bests)
    rows, ordered, strict = [], True, False
    for factor in (1.0, 1.1, 1.25):
        target = factor * reference
        req = {k: required_sample_rate(study.sample_rates, curves[k], target) for k in kinds}
        rows.append({"target_N": target, **{f"required_{k}_Hz": v for k, v in req.items()}})
        ordered &= req["cancellation"] <= req["two_state"] <= req["one_state"]
        strict |= req["cancellation"] < req["one_state"]
    measured["required_rates"] = rows
    return _claim(ordered and strict, measured, paper)


# --- Monte Carlo scenarios and the default uncertainty ----------------------------------------

#: The Monte Carlo names of the study's controllers (`jarc montecarlo quarter-car --controller`).
MONTECARLO_CONTROLLERS = {
    "one-state": "one_state",
    "two-state": "two_state",
    "cancellation": "cancellation",
    "eps-adaptive": "epsilon_adaptation",
}


def make_scenario(
    kind: str = "one_state",
    setup: QuarterCarSetup = QuarterCarSetup(),
    *,
    horizon: float = 3.0,
    sample_rate: float | None = None,
    road=None,
) -> tuple[Scenario, object]:
    """A `jarc.Scenario` of the study's quarter car with controller `kind` (a
    `CONTROLLER_KINDS` name or a `MONTECARLO_CONTROLLERS` key), and the controller's design
    gains: the setup's plant, sensor, mismatched controller model and $F_d'$ corner, the base sine
    road (or `road`), `horizon` s at `sample_rate` Hz (default `setup.sample_rate`, or
    `setup.adaptation_sample_rate` for the eps adaptation, as in Figs. 12-15). Settled metrics
    start at `setup.settle` (0.5 s), or at half the horizon when that is shorter.

    **Returns:** `(scenario, gains)`.
    """
    kind = MONTECARLO_CONTROLLERS.get(kind, kind)
    if kind not in CONTROLLER_KINDS:
        raise ValueError(
            f"controller must be one of {sorted(MONTECARLO_CONTROLLERS)} (or {CONTROLLER_KINDS}), "
            f"got {kind!r}"
        )
    if sample_rate is None:
        sample_rate = (
            setup.adaptation_sample_rate if kind == "epsilon_adaptation" else setup.sample_rate
        )
    plant = make_plant(setup)
    controller = make_controller(kind, setup, sample_rate, plant)
    gains = with_design(
        controller.default_gains(), eps=setup.eps_design, filter_frequency=setup.filter_frequency
    )
    road = (
        SineRoad(amplitude=setup.road_amplitude, frequency=setup.road_frequency)
        if road is None
        else road
    )
    scenario = Scenario(
        plant=plant,
        controller=controller,
        exogenous=road,
        horizon=horizon,
        sensor=make_sensor(setup),
        substeps=substeps_for(sample_rate, setup),
        settle=min(setup.settle, 0.5 * horizon),
        controller_for=lambda p: make_controller(kind, setup, sample_rate, p),
        name=f"seed1 {kind}",
    )
    return scenario, gains


def default_uncertainty() -> Uncertainty:
    """The quarter car's default robustness set (the paper gives none; each spread is ours):

    - `plant.sprung_mass` +-20 %: one occupant to a loaded car on a 243 kg corner;
    - `plant.unsprung_mass` +-10 %, `plant.suspension_stiffness` +-10 %,
      `plant.suspension_damping` +-20 %: part tolerances and wear;
    - `plant.tyre_stiffness` +-15 %: inflation pressure;
    - `plant.bulk_modulus` +-30 %: entrained air, the least known hydraulic number;
    - `plant.servo_valve_time_constant` +-20 %: the lag that destabilises the one-state ARC;
    - `road.roughness`: ISO 8608 classes A, B, C (motorway to an average minor road), equally
      likely; `road.speed` uniform 10-30 m/s (36-108 km/h): a random road per member;
    - `sensor.noise_scale` uniform 0.5-2 times the sheet's noise.

    The controller keeps its nominal model (the uncertainty perturbs the true plant only).
    """
    return Uncertainty(
        {
            "plant.sprung_mass": RelativeUniform(0.2),
            "plant.unsprung_mass": RelativeUniform(0.1),
            "plant.suspension_stiffness": RelativeUniform(0.1),
            "plant.suspension_damping": RelativeUniform(0.2),
            "plant.tyre_stiffness": RelativeUniform(0.15),
            "plant.bulk_modulus": RelativeUniform(0.3),
            "plant.servo_valve_time_constant": RelativeUniform(0.2),
            "road.roughness": iso8608_class_mix(("A", "B", "C")),
            "road.speed": Uniform(10.0, 30.0),
            "sensor.noise_scale": Uniform(0.5, 2.0),
        },
        label="seed1 default",
    )
