"""Scenarios, uncertainty and batched Monte Carlo robustness runs: the chunked, resumable,
multi-device and multi-process runner, and the statistics over the ok members (failure rate
with its Wilson interval, quantiles, CVaR, worst members, parameter screening) with figures."""

from .figures import (
    plot_ecdf as plot_ecdf,
    plot_failure_map as plot_failure_map,
    plot_metric_vs_parameters as plot_metric_vs_parameters,
)
from .runner import (
    MonteCarloResult as MonteCarloResult,
    montecarlo as montecarlo,
    montecarlo_member as montecarlo_member,
)
from .scenario import (
    CYLINDER_METRICS as CYLINDER_METRICS,
    QUARTER_CAR_METRICS as QUARTER_CAR_METRICS,
    Scenario as Scenario,
    cylinder_scenario_metrics as cylinder_scenario_metrics,
    quarter_car_scenario_metrics as quarter_car_scenario_metrics,
)
from .statistics import (
    cvar as cvar,
    cvar_tail as cvar_tail,
    parameter_importance as parameter_importance,
    summarize as summarize,
    wilson_interval as wilson_interval,
    worst_members as worst_members,
)
from .substeps import SubstepCheck as SubstepCheck, check_substeps as check_substeps
from .uncertainty import (
    AbstractDistribution as AbstractDistribution,
    Choice as Choice,
    Fixed as Fixed,
    LogNormal as LogNormal,
    Normal as Normal,
    RelativeUniform as RelativeUniform,
    Uncertainty as Uncertainty,
    Uniform as Uniform,
    iso8608_class_mix as iso8608_class_mix,
)
