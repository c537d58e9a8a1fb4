"""Metrics as pure functions of a `jarc.Rollout`, and the scenarios' Monte Carlo metrics (all
larger-is-worse)."""

from ._metrics import (
    current_saturation_fraction as current_saturation_fraction,
    cylinder_metrics as cylinder_metrics,
    filtered_force_demand as filtered_force_demand,
    force_demand as force_demand,
    force_error as force_error,
    force_error_std as force_error_std,
    instability_indicator as instability_indicator,
    inter_event_times as inter_event_times,
    masked_mean as masked_mean,
    masked_rms as masked_rms,
    masked_std as masked_std,
    network_summary as network_summary,
    quarter_car_metrics as quarter_car_metrics,
    rms as rms,
    unless_failed as unless_failed,
)
from ._montecarlo import (
    CYLINDER_METRICS as CYLINDER_METRICS,
    QUARTER_CAR_METRICS as QUARTER_CAR_METRICS,
    cylinder_scenario_metrics as cylinder_scenario_metrics,
    quarter_car_scenario_metrics as quarter_car_scenario_metrics,
)


__all__ = [
    "CYLINDER_METRICS",
    "QUARTER_CAR_METRICS",
    "current_saturation_fraction",
    "cylinder_metrics",
    "cylinder_scenario_metrics",
    "filtered_force_demand",
    "force_demand",
    "force_error",
    "force_error_std",
    "instability_indicator",
    "inter_event_times",
    "masked_mean",
    "masked_rms",
    "masked_std",
    "network_summary",
    "quarter_car_metrics",
    "quarter_car_scenario_metrics",
    "rms",
    "unless_failed",
]
