"""The cylinder study's calibration (`CylinderSetup`) and the building blocks of every run: the
mismatched true plant, the S-curve references of Exp. 1 and Exp. 2, the sensors, the driver, the
initial state and the five controllers (RC, ARC, C1, C2, ET-ARC) wrapped with a network
(Chen et al., IEEE TSMC 2025).

Everything is a function of a `CylinderSetup` (the [A] choices of `docs/models/cylinder.md`) and a
key.
"""

import dataclasses
import math

import jax.numpy as jnp

from jarc import (
    AbsoluteThresholdTrigger,
    AdjustableTrigger,
    CurrentDriver,
    CylinderARC,
    CylinderARCGains,
    NetworkedController,
    SCurveReference,
    SensorChain,
    SingleRodCylinder,
    TimeTrigger,
)
from jarc.control import PAPER_GAMMA, TAMED_GAMMA
from jarc.extend import check_in_range, check_nonnegative, check_positive
from jarc.signals import LoadForce, OccupationSchedule


@dataclasses.dataclass(frozen=True)
class CylinderSetup:
    """Calibration of the seed 2 study; every field is an [A] default of `docs/models/cylinder.md`
    unless marked.

    - `gamma`: `"paper"` (the printed $\\Gamma$ [P], default) or `"tamed"`
      ($\\gamma_2 = \\gamma_3 = 10^{-5}$, [A], `docs/models/cylinder.md#02-the-adaptation-rates`).
      The claims use this one; the report shows the other beside it. The paper's value is the
      default for the same reason as every other printed number in jarc's reproductions: where the
      paper gives a value, it is used. (Under the tamed $\\Gamma$, ARC's max |z1| exceeds RC's and
      three Table I claims fail; the report prints both verdicts.)
    - `horizon` (s): 30 [P] for both experiments.
    - `sample_period` (s): controller, trigger and network rate, 1 ms [A].
    - `plant_step` (s): RK4 step upper bound, 0.1 ms [A] (a whole number per sample).
    - `sensor_noise`: add white noise of `noise_std` (m, m/s, Pa, Pa) at the samples; off by
      default (ideal 4-channel sensors [A]).
    - `rate_cap` (updates/s): Exp. 2 $f_{cap}$, 250 [A]; `rate_cap_mode`: `"stochastic"` (the
      paper's "lose ... stochastically") or `"window"`; `rate_cap_sensitivity`: other caps.
    - `exp2_occupation` (%): the background occupation the ET-ARC trigger sees in Exp. 2
      (the paper: "the bulk of the bandwidth hogged by two virtual nodes"; no number) [A] 80 %,
      so $\\epsilon_j = 0.8$ by Eq. (37).
    - `exp1_switch_time` (s), `exp1_levels` (%): idle 20 % before 15 s [P: idle 0-15 s],
      congested 80 % after [A].
    - `static_epsilon`: $\\bar\\epsilon$ of C2 ([A], 0.5, `docs/models/cylinder.md#27-baselines`).
    - `ack`: acknowledgement from the actuator (off, `docs/models/cylinder.md#26-event-trigger`).
    - `zeno_horizon` (s), `zeno_sample_period` (s): the fine-check ET-ARC run, 0.1 ms.
    - `seeds`: network seeds for the seed spread (vmapped).
    """

    gamma: str = "paper"
    horizon: float = 30.0
    sample_period: float = 1e-3
    plant_step: float = 1e-4
    sensor_noise: bool = False
    noise_std: tuple = (1e-6, 1e-4, 1e3, 1e3)
    rate_cap: float = 250.0
    rate_cap_mode: str = "stochastic"
    rate_cap_sensitivity: tuple = (150.0, 400.0)
    exp2_occupation: float = 80.0
    exp1_switch_time: float = 15.0
    exp1_levels: tuple = (20.0, 80.0)
    static_epsilon: float = 0.5
    ack: bool = False
    zeno_horizon: float = 30.0
    zeno_sample_period: float = 1e-4
    seeds: tuple = (0, 1, 2)

    def __post_init__(self):
        if self.gamma not in ("paper", "tamed"):
            raise ValueError(f"CylinderSetup.gamma must be 'paper' or 'tamed', got {self.gamma!r}")
        check_positive("CylinderSetup.horizon", self.horizon, "s")
        check_positive("CylinderSetup.sample_period", self.sample_period, "s")
        check_positive("CylinderSetup.plant_step", self.plant_step, "s")
        check_positive("CylinderSetup.rate_cap", self.rate_cap, "updates/s")
        check_positive(
            "CylinderSetup.rate_cap_sensitivity", list(self.rate_cap_sensitivity), "updates/s"
        )
        check_in_range("CylinderSetup.exp2_occupation", self.exp2_occupation, 0.0, 100.0, "%")
        check_in_range("CylinderSetup.exp1_levels", list(self.exp1_levels), 0.0, 100.0, "%")
        check_nonnegative("CylinderSetup.noise_std", list(self.noise_std), "(m, m/s, Pa, Pa)")

    def shortened(self, horizon: float) -> "CylinderSetup":
        """The same setup over `horizon` s, the Exp. 1 congestion starting at half of it."""
        return dataclasses.replace(
            self,
            horizon=horizon,
            exp1_switch_time=horizon / 2.0,
            zeno_horizon=min(self.zeno_horizon, horizon),
        )


def make_plant(setup: CylinderSetup | None = None) -> SingleRodCylinder:
    """The mismatched true plant (`SingleRodCylinder.true_plant()`,
    `docs/models/cylinder.md#12-parameters`)."""
    del setup
    return SingleRodCylinder.true_plant()


def make_reference(experiment: int) -> SCurveReference:
    """The 30 s back-and-forth S-curve of Exp. 1 or Exp. 2
    (`docs/models/cylinder.md#28-reference-trajectories`)."""
    if experiment == 1:
        return SCurveReference.exp1()
    if experiment == 2:
        return SCurveReference.exp2()
    raise ValueError(f"experiment must be 1 or 2, got {experiment!r}")


def make_sensor(setup: CylinderSetup) -> SensorChain:
    """The plant's sensors (`SingleRodCylinder.default_sensor`: ideal, 4 channels), or with
    white noise of `setup.noise_std` (m, m/s, Pa, Pa) on the same channels (no lag, no ADC)."""
    sensor = make_plant(setup).default_sensor()
    if not setup.sensor_noise:
        return sensor
    return SensorChain(
        channels=sensor.channels,
        names=sensor.names,
        noise_std=jnp.asarray(setup.noise_std),
        full_scale=jnp.full(4, jnp.inf),
        lag=False,
        noise=True,
        quantize=False,
    )


def make_driver() -> CurrentDriver:
    """The plant's driver (`SingleRodCylinder.default_driver`): $\\pm 10$ V hard saturation,
    no DAC (`docs/models/cylinder.md#12-parameters`)."""
    return SingleRodCylinder().default_driver()


def initial_state(plant: SingleRodCylinder, reference: SCurveReference, load: LoadForce):
    """At rest at $x_d(0)$, pressures balancing $F(0)$ with equal valve drops
    (`docs/models/cylinder.md#12-parameters`); checked by `SingleRodCylinder.check_state`."""
    y0 = plant.equilibrium_state(reference(0.0)[0], load.inputs(0.0)[0])
    plant.check_state(y0)
    return y0


def substeps_for(sample_period: float, plant_step: float) -> int:
    """RK4 steps per sample so that the step is at most `plant_step`."""
    return max(1, math.ceil(sample_period / plant_step - 1e-9))


def substeps_record(kind: str, sample_rate: float, setup: CylinderSetup = CylinderSetup()) -> dict:
    """How the study chose the substeps of `kind` at `sample_rate` (for `summary.json`): the
    step bound `setup.plant_step`, not checked against a Monte Carlo's accuracy budget
    (`jarc.check_substeps` checks one run)."""
    count = substeps_for(1.0 / sample_rate, setup.plant_step)
    return {
        "checked": False,
        "rule": f"step at most {setup.plant_step:g} s (CylinderSetup.plant_step): {count} per sample",
    }


def gains_for(experiment: int, gamma: str) -> CylinderARCGains:
    """Exp. 1 or Exp. 2 gains of the paper with the chosen $\\Gamma$."""
    return CylinderARCGains.exp1(gamma) if experiment == 1 else CylinderARCGains.exp2(gamma)


def gamma_vector(gamma: str):
    return jnp.asarray(PAPER_GAMMA if gamma == "paper" else TAMED_GAMMA)


# The trigger of each controller kind: RC and ARC send every sample (Yao 2000), C1 and C2 are
# Exp. 1's comparison triggers, ET-ARC the paper's adjustable trigger (Eqs. 33-37).
_TRIGGERS = {
    "rc": TimeTrigger(),
    "arc": TimeTrigger(),
    "c1": AbsoluteThresholdTrigger.c1(),
    "c2": AbsoluteThresholdTrigger.c2(),
    "etarc": AdjustableTrigger(),
}


def make_controller(
    kind: str, setup: CylinderSetup, network, *, sample_period=None, occupation=None
) -> NetworkedController:
    """`kind` in `"rc"`, `"arc"` (time-triggered, Yao 2000), `"etarc"`, `"c1"`, `"c2"`,
    wrapped with `network` (whose `sample_period` must match)."""
    if kind not in _TRIGGERS:
        raise ValueError(f"kind must be one of {tuple(_TRIGGERS)}, got {kind!r}")
    sample_period = setup.sample_period if sample_period is None else sample_period
    inner = CylinderARC(
        sample_period=sample_period, adaptation=(kind != "rc"), trigger=_TRIGGERS[kind]
    )
    schedule = None if occupation is None else OccupationSchedule((0.0,), (float(occupation),))
    return NetworkedController(inner, network, occupation_schedule=schedule, ack=setup.ack)
