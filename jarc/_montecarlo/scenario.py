"""A closed-loop run without its gains: what a Monte Carlo perturbs and a tuner evaluates."""

from collections.abc import Callable

import equinox as eqx
import jax.numpy as jnp

from .._control.base import AbstractController
from .._core.custom_types import Array, Key
from .._core.validation import check_positive, num_samples
from .._engine.engine import Rollout, simulate, validate
from .._engine.linearize import Margins
from .._engine.options import AbstractAdjoint, AbstractIntegrator, FixedStep
from .._metrics import (
    current_saturation_fraction,
    cylinder_metrics,
    force_error_std,
    instability_indicator,
    masked_mean,
    rms,
    unless_failed,
)
from .._plants.base import AbstractPlant
from .._plants.cylinder import SingleRodCylinder
from .._plants.quarter_car import QuarterCar
from .._signals.base import AbstractExogenous
from .._signals.hardware import CurrentDriver, SensorChain


#: The quarter car's Monte Carlo metrics (`quarter_car_scenario_metrics`), larger is worse.
QUARTER_CAR_METRICS = (
    "force_error_std",
    "indicator_mean",
    "indicator_max",
    "body_acceleration_rms",
    "suspension_travel_max",
    "tyre_load_rms",
    "current_saturation_fraction",
)
#: The stability margins a scenario with `margins` adds (`jarc.stability.Margins`).
MARGIN_METRICS = ("stability_margin", "spectral_radius_max", "unstable_fraction")
#: The cylinder's Monte Carlo metrics (`cylinder_scenario_metrics`), larger is worse.
CYLINDER_METRICS = (
    "l1_mm_s",
    "l2sq_mm2_s",
    "max_mm",
    "transmissions_per_s",
    "drop_fraction",
    "command_saturation_fraction",
)


def quarter_car_scenario_metrics(scenario: "Scenario", rollout: Rollout) -> dict[str, Array]:
    """The quarter car's robustness metrics (all larger-is-worse):

    - `force_error_std` (N): std of $F_a - F_d'$ over the run;
    - `indicator_mean`, `indicator_max` (N): time-mean and max of the instability indicator
      Ind(t) after `scenario.settle` s (the seed-1 study's constraint is the mean < 2.5 N: the
      max is noise-dominated at about 2.5 N on a quiet run);
    - `body_acceleration_rms` (m/s^2), `suspension_travel_max` (m), `tyre_load_rms` (N,
      dynamic), `current_saturation_fraction` (-).

    NaN where the rollout failed (`jarc.metrics.unless_failed`).
    """
    ind = instability_indicator(rollout)  # computed once for both statistics
    settled = rollout.ts >= scenario.settle - 0.5 / rollout.sample_rate
    out = rollout.outputs
    metrics = {
        "force_error_std": force_error_std(rollout),
        "indicator_mean": masked_mean(ind, settled),
        "indicator_max": jnp.max(jnp.where(settled, ind, 0.0)),
        "body_acceleration_rms": rms(out["body_acceleration"], rollout),
        "suspension_travel_max": jnp.max(jnp.abs(out["suspension_deflection"])),
        "tyre_load_rms": rms(out["tyre_load"], rollout),
        "current_saturation_fraction": current_saturation_fraction(rollout),
    }
    return unless_failed(metrics, rollout)


def cylinder_scenario_metrics(scenario: "Scenario", rollout: Rollout) -> dict[str, Array]:
    """The cylinder's robustness metrics over the whole run (`jarc.cylinder_metrics`):
    `l1_mm_s` ($\\int|z_1|dt$), `l2sq_mm2_s` ($\\int z_1^2dt$), `max_mm` ($\\max|z_1|$),
    `transmissions_per_s`, `drop_fraction` (of the sent packets) and
    `command_saturation_fraction` (of the samples at which the requested valve command reached
    the driver's limit, `jarc.metrics.current_saturation_fraction`: the valve's edge, where a
    stale held command over a rate-limited network can run away). Under a relaxed event
    trigger (a `SigmoidRelaxation` on the controller's trigger: the controller's
    `differentiable_events`) the rate is differentiable
    (`cylinder_metrics(differentiable_rate=True)`). NaN where the rollout failed."""
    full = cylinder_metrics(
        rollout, scenario.reference, differentiable_rate=scenario.controller.differentiable_events
    )
    out = {name: full[name] for name in CYLINDER_METRICS if name in full}
    out["command_saturation_fraction"] = current_saturation_fraction(rollout)
    return out


def _default_metrics(plant) -> Callable:
    if isinstance(plant, QuarterCar):
        return quarter_car_scenario_metrics
    if isinstance(plant, SingleRodCylinder):
        return cylinder_scenario_metrics
    raise ValueError(
        f"Scenario.metrics: no default metrics for a {type(plant).__name__}; pass "
        "metrics=fn(scenario, rollout) -> dict of scalars"
    )


class Scenario(eqx.Module):
    """Everything of a closed-loop run except the gains: plant, controller, sensor, driver,
    exogenous input, reference, initial state, horizon and integrator.

    `scenario.rollout(gains, key)` is `jarc.simulate` with these pieces; `scenario.evaluate(gains,
    key)` adds its metrics. The numeric fields of every piece are leaves, so
    `jarc.Uncertainty.apply` can replace them with traced draws inside a `jax.vmap` (one
    compiled program for a whole Monte Carlo batch).

    **Fields:**

    - `plant`: the *true* plant (what a Monte Carlo perturbs).
    - `controller`: the controller with its *nominal* model.
    - `exogenous`: road or load force (`jarc.extend.AbstractExogenous`).
    - `horizon` (s, static): a whole number of controller samples.
    - `sensor`, `driver`: default (`None`) the plant's own, `plant.default_sensor()` and
      `plant.default_driver()`, set at construction.
    - `reference`: optional reference (the cylinder's S-curve).
    - `y0`: initial plant state (default `plant.equilibrium()`).
    - `integrator`: how `jarc.simulate` integrates each sample interval; default
      `jarc.FixedStep()` (10 RK4 substeps per sample, the fast path that Monte Carlo and tuning
      run; its gradient is `jarc.DiscreteAdjoint`'s).
    - `settle` (s, static): metrics that need a settled run start here.
    - `metrics` (static): `fn(scenario, rollout) -> dict` of larger-is-worse scalars; default
      by plant: `quarter_car_scenario_metrics` or `cylinder_scenario_metrics`.
    - `controller_for` (static): optional `fn(plant) -> controller` that builds the controller
      from a plant's model (`jarc.Uncertainty(perturb_model=True)` uses it).
    - `initial_state` (static): optional `fn(scenario) -> y0` used instead of `y0`, so a
      perturbed plant or load starts from its own equilibrium (the cylinder's pressures balance
      the load at $t = 0$).
    - `margins`: optional `jarc.stability.Margins`: the rollout records its loop states and
      `evaluate` adds the stability margins (`stability_margin`, `spectral_radius_max`,
      `unstable_fraction`) to the metrics. None (default): no margins, no cost.
    - `adjoint`: the `jarc.simulate` adjoint (None: its default rule; `jarc.AutodiffAdjoint()`
      for forward-mode derivatives through the rollouts, as a Gauss-Newton tuner's Jacobian
      needs).
    - `name` (static): a label for reports.
    """

    plant: AbstractPlant
    controller: AbstractController
    exogenous: AbstractExogenous
    horizon: float = eqx.field(static=True)
    sensor: SensorChain | None = None
    driver: CurrentDriver | None = None
    reference: object = None
    y0: Array | None = None
    integrator: AbstractIntegrator = FixedStep()
    settle: float = eqx.field(static=True, default=0.5)
    metrics: Callable | None = eqx.field(static=True, default=None)
    controller_for: Callable | None = eqx.field(static=True, default=None)
    initial_state: Callable | None = eqx.field(static=True, default=None)
    name: str = eqx.field(static=True, default="scenario")
    margins: Margins | None = None
    adjoint: AbstractAdjoint | None = None

    def __post_init__(self):
        # The plant names its own sensor and driver (`AbstractPlant.default_sensor`, ...).
        if self.sensor is None:
            self.sensor = self.plant.default_sensor()
        if self.driver is None:
            self.driver = self.plant.default_driver()

    def __check_init__(self):
        check_positive("Scenario.horizon", self.horizon, "s")
        num_samples(self.horizon, 1.0 / self.controller.sample_period)
        if not 0.0 <= self.settle < self.horizon:
            raise ValueError(
                f"Scenario.settle must lie in [0, horizon = {self.horizon}) s, got {self.settle} s"
            )
        if not isinstance(self.integrator, AbstractIntegrator):
            raise TypeError(
                "Scenario.integrator must be a jarc.extend.AbstractIntegrator (jarc.FixedStep(substeps=...) "
                f"or jarc.Adaptive(...)), got {self.integrator!r}"
            )

    @property
    def metric_fn(self) -> Callable:
        """The metric function in use (`metrics`, or the plant's default)."""
        return _default_metrics(self.plant) if self.metrics is None else self.metrics

    @property
    def metric_order(self) -> tuple[str, ...] | None:
        """The metric names in report order for the default metrics (None for a custom `metrics`
        function: its names are then reported sorted)."""
        fn = self.metric_fn
        margins = () if self.margins is None else MARGIN_METRICS
        if fn is quarter_car_scenario_metrics:
            return QUARTER_CAR_METRICS + margins
        if fn is cylinder_scenario_metrics:
            return CYLINDER_METRICS + margins
        return None

    def initial_y0(self):
        """The initial plant state: `initial_state(self)` when given, else `y0` (None: the
        plant's `equilibrium()`)."""
        return self.y0 if self.initial_state is None else self.initial_state(self)

    def validate(self, gains) -> None:
        """`jarc.validate` on every piece and the gains (concrete values only)."""
        validate(
            self.plant,
            self.controller,
            gains,
            self.exogenous,
            sensor=self.sensor,
            driver=self.driver,
            reference=self.reference,
            y0=self.initial_y0(),
        )

    def rollout(self, gains, key: Key) -> Rollout:
        """`jarc.simulate` of this scenario with `gains` and `key` (no checks: call `validate`
        once on concrete values first; inside `jit`/`vmap` they would be skipped anyway)."""
        return simulate(
            self.plant,
            self.controller,
            gains,
            self.exogenous,
            horizon=self.horizon,
            key=key,
            sensor=self.sensor,
            driver=self.driver,
            reference=self.reference,
            y0=self.initial_y0(),
            integrator=self.integrator,
            adjoint=self.adjoint,
            validate=False,
            record_loop_state=self.margins is not None,
        )

    def evaluate(self, gains, key: Key) -> dict[str, Array]:
        """The metrics of one rollout plus `ok` and `failure_time` (s, inf when ok); a failed
        rollout's metrics are NaN (`jarc.metrics.unless_failed`, whatever `metrics` returns),
        so none can pass for a result (a consumer such as a tuning loss selects by `ok`). The
        stability margins (with `margins`) are the exception: measured at the operating points
        the member passed before it failed, they are kept, since a tuning barrier on them is
        what gives a failed member a gradient away from the edge (a NaN would give it none);
        a member that failed at the instability edge reads as far from stable, not as good."""
        r = self.rollout(gains, key)
        out = dict(self.metric_fn(self, r))
        if self.margins is not None:
            out.update(
                self.margins(
                    self.plant,
                    self.controller,
                    gains,
                    r,
                    sensor=self.sensor,
                    driver=self.driver,
                    integrator=self.integrator,
                )
            )
        out = unless_failed(out, r, keep=MARGIN_METRICS if self.margins is not None else ())
        out["ok"] = r.ok
        out["failure_time"] = r.failure_time
        return out
