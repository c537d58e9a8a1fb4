"""The runs of the quarter car study: a `jarc.Scenario` of the study's quarter car
(`make_scenario`, also the Monte Carlo scenario), the runs behind Figs. 7-15 (`scenarios`,
`run_scenario`) and the default robustness set for Monte Carlo (`default_uncertainty`); see
`docs/models/quarter_car.md#10-scenarios-and-results-to-reproduce`.
"""

import dataclasses

import equinox as eqx
import jax

from jarc import FixedStep, Rollout, Scenario, SineRoad, Uncertainty
from jarc.distributions import RelativeUniform, Uniform, iso8608_class_mix
from jarc.extend import num_samples
from jarc.signals import PiecewiseRoad

from ._setup import (
    CONTROLLER_KINDS,
    QuarterCarSetup,
    make_controller,
    make_plant,
    make_sensor,
    substeps_for,
    with_design,
)


#: The Monte Carlo names of the study's controllers (`jarc montecarlo quarter-car --controller`).
MONTECARLO_CONTROLLERS = {
    "one-state": "one_state",
    "two-state": "two_state",
    "cancellation": "cancellation",
    "eps-adaptive": "epsilon_adaptation",
}


def _integrator(substeps: int) -> FixedStep:
    """Fixed RK4 substeps; up to 4 of them unrolled into the sample's step (measured at 2
    substeps, batch 256 over 2 CPU devices: the Monte Carlo member 13 % faster; the discrete
    adjoint's own loops do not use it)."""
    return FixedStep(substeps=substeps, unroll=True if substeps <= 4 else 1)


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
    `setup.adaptation_sample_rate` for the eps adaptation, as in Figs. 12-15), with the
    substeps of `substeps_for(sample_rate, setup, kind)` (the accuracy budget's choice where
    `CHECKED_SUBSTEPS` has one). Settled metrics start at `setup.settle` (0.5 s), or at half the
    horizon when that is shorter.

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
        integrator=_integrator(substeps_for(sample_rate, setup, kind)),
        settle=min(setup.settle, 0.5 * horizon),
        controller_for=lambda p: make_controller(kind, setup, sample_rate, p),
        name=f"seed1 {kind}",
    )
    return scenario, gains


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
    """The runs behind Figs. 7-15
    (`docs/models/quarter_car.md#10-scenarios-and-results-to-reproduce`).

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
    once per call, with the figure's constant $\\varepsilon$."""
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
    - `sensor.noise_scale` uniform 0.5-2 times the default noise.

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
