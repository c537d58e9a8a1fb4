"""Statistics of a batch of members: the CVaR (one definition for the reports and the tuner), the
failure rate's Wilson interval, the summary of a Monte Carlo, its worst members and the
parameters that matter most."""

from ._montecarlo import (
    cvar as cvar,
    cvar_tail as cvar_tail,
    parameter_importance as parameter_importance,
    summarize as summarize,
    wilson_interval as wilson_interval,
    worst_members as worst_members,
)


__all__ = [
    "cvar",
    "cvar_tail",
    "parameter_importance",
    "summarize",
    "wilson_interval",
    "worst_members",
]
