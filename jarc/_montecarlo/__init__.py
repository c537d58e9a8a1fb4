"""Batched Monte Carlo robustness runs: statistics over the ok members (failure rate with its
Wilson interval, quantiles, CVaR, worst members, parameter screening) and their figures."""

from .figures import (
    plot_ecdf as plot_ecdf,
    plot_failure_map as plot_failure_map,
    plot_metric_vs_parameters as plot_metric_vs_parameters,
)
from .statistics import (
    cvar as cvar,
    parameter_importance as parameter_importance,
    summarize as summarize,
    wilson_interval as wilson_interval,
    worst_members as worst_members,
)
