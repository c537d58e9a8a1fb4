"""The quarter car study's calibration (`QuarterCarSetup`) and the building blocks every run is
made of: the Table 1 plant, the sensor chain, the four controllers (one-state ARC, two-state ARC,
servo-valve cancellation, epsilon adaptation) and the design knobs of their gains
(Chantranuwathana & Peng, Sections 2-4).

Everything a figure needs is a function of a `QuarterCarSetup` (the calibration: road amplitudes,
controller model mismatch, noise, filter corner, valve time constant, horizons) and a `key`.
`QuarterCarSetup()` holds the documented defaults; `QuarterCarSetup.paper_literal()` the printed
values. Every choice and its reason: `docs/models/quarter_car.md#11-table-1-and-the-road-amplitude`.
"""

import dataclasses
import math

import equinox as eqx

from jarc import (
    ARCGains,
    EpsilonAdaptation,
    EpsilonAdaptationGains,
    OneStateARC,
    QuarterCar,
    SensorChain,
    TwoStateARC,
    TwoStateARCGains,
    ValveCancellation,
)


#: Controllers of the study, by the names used in reports.
CONTROLLER_KINDS = ("one_state", "two_state", "cancellation", "epsilon_adaptation")


@dataclasses.dataclass(frozen=True)
class QuarterCarSetup:
    """Calibration of the seed 1 study. Each field says the paper's value beside the default.

    - `road_amplitude` (m): Figs. 7-9, 16 and the second phase of Fig. 12. Paper: "0.1sin(10πt)";
      default 0.01 m, since the literal road needs ~10 kN of LQ force (> $A_pP_s$ = 7.6 kN) and a
      4.2 m/s suspension velocity (> 3x the valve's no-load limit),
      `docs/models/quarter_car.md#11-table-1-and-the-road-amplitude`.
    - `large_road_amplitude` (m): Fig. 10 and the first second of Fig. 12 ("more intense"; the
      paper gives no value). Default 0.03 m, 3x Fig. 7's, the top of a 2-3x range.
    - `road_frequency` (Hz): 5 (paper, "10πt").
    - `k1_factor`, `k3_factor`: the controller's model mismatch, paper 1.05 and 0.95.
    - `noise_scale`: multiplies the sensor noise of
      `docs/models/quarter_car.md#7-sensors-and-driver`; the paper gives no level.
    - `filter_frequency` (Hz): the $F_d'$ low-pass corner; the paper gives none, 30 Hz
      (`docs/models/quarter_car.md#3-one-state-arc`).
    - `valve_time_constant` (s): plant servo valve, Table 1: 0.0046 s.
    - `cancellation_time_constant` (s): the $\\tau$ of Eq. (4.7), paper = the valve's 0.0046 s.
    - `bulk_modulus` (Pa): Table 1: 4.4e7 (4.4e8 is a sensitivity case,
      `docs/models/quarter_car.md#11-table-1-and-the-road-amplitude`).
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
    - `substep` (s): where no check chose the substeps (`CHECKED_SUBSTEPS`), the plant
      integrator step is at most this (a whole number per sample).
    - `checked_substeps`: use `CHECKED_SUBSTEPS` for the controller kinds and rates it holds
      (default); False: the `substep` bound everywhere (10 substeps at 2 kHz, as before the
      check).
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
    checked_substeps: bool = True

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


def make_plant(setup: QuarterCarSetup) -> QuarterCar:
    """Table 1 quarter car with the setup's valve time constant and bulk modulus."""
    return QuarterCar(
        servo_valve_time_constant=setup.valve_time_constant, bulk_modulus=setup.bulk_modulus
    )


def make_sensor(setup: QuarterCarSetup) -> SensorChain:
    """The sensor chain of `docs/models/quarter_car.md#7-sensors-and-driver` (500 Hz lag, noise,
    12-bit ADC) with noise times `noise_scale`."""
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


#: The RK4 substeps per sample of the study's scenarios where `jarc.check_substeps` chose
#: them with its default budget (half the sampling error of a metric's mean) for a
#: `SUBSTEP_CHECK["n"]`-member Monte Carlo of `default_uncertainty()` over 3 s, on its first 64
#: members (key 0) against 40 substeps: kind -> {sample rate (Hz): substeps}. Measured by
#: `benchmarks/bench_substeps.py` (numbers in `benchmarks/README.md`): the one-state ARC holds
#: the budget from 2 substeps up (its largest share of the sampling error 0.32, on
#: `indicator_max`; 1 substep: 0.91), the cancellation from 8 (4 and 6 change one member's rare
#: current saturation), the eps adaptation at 1 kHz from 8 (3 to 6: `indicator_max` at
#: 0.50-0.61; 1 substep diverges). The two-state ARC holds it at no count up to 20 (its
#: members scatter by up to 3 % even at 20 against 40, so 64 members cannot bound the bias
#: within half the sampling error of 10,000), so it keeps the `substep` bound (10 at 2 kHz).
CHECKED_SUBSTEPS = {
    "one_state": {2000.0: 2},
    "cancellation": {2000.0: 8},
    "epsilon_adaptation": {1000.0: 8},
}

#: What `CHECKED_SUBSTEPS` was checked for: the Monte Carlo size of the budget, the budget's
#: fraction of the sampling error, the check's members, its reference substeps and the horizon.
SUBSTEP_CHECK = {"n": 10000, "fraction": 0.5, "members": 64, "reference": 40, "horizon_s": 3.0}


def substeps_for(sample_rate: float, setup: QuarterCarSetup, kind: str | None = None) -> int:
    """Integrator steps per sample: the checked count of `CHECKED_SUBSTEPS` for `kind` at
    `sample_rate` (with `setup.checked_substeps`), else the fewest that keep the step at most
    `setup.substep`."""
    if setup.checked_substeps and kind is not None:
        for rate, count in CHECKED_SUBSTEPS.get(kind, {}).items():
            if math.isclose(rate, sample_rate, rel_tol=1e-12):
                return count
    return max(1, math.ceil((1.0 / sample_rate) / setup.substep - 1e-9))


def substeps_record(
    kind: str, sample_rate: float, setup: QuarterCarSetup = QuarterCarSetup()
) -> dict:
    """How the study chose the substeps of `kind` at `sample_rate` (for `summary.json`):
    `checked` (True where `CHECKED_SUBSTEPS` holds them), the check's settings
    (`SUBSTEP_CHECK`, `checked_for_n`) or the step bound it fell back to."""
    count = substeps_for(sample_rate, setup, kind)
    checked = setup.checked_substeps and any(
        math.isclose(rate, sample_rate, rel_tol=1e-12) for rate in CHECKED_SUBSTEPS.get(kind, {})
    )
    if checked:
        return {
            "checked": True,
            "checked_for_n": SUBSTEP_CHECK["n"],
            "check": dict(SUBSTEP_CHECK),
            "by": "jarc.check_substeps (benchmarks/bench_substeps.py)",
        }
    return {
        "checked": False,
        "rule": f"step at most {setup.substep:g} s (QuarterCarSetup.substep): {count} per sample",
    }
