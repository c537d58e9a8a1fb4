"""Seed 1's tuning problem (Chantranuwathana & Peng's quarter car under LQ + ARC force
tracking): its controllers, gain spaces and their bounds, objectives (force tracking with the
paper's sine-road instability test; ride for the LQ weights), uncertainties (training, the
sine-road test, shifted, stress), held-out sets, and `Config`, the validated study
`jarc tune quarter-car` runs."""

from ._config import FLAGS as FLAGS, ROWS as ROWS, Config as Config, parse_knots as parse_knots
from ._problem import (
    CONTROLLERS as CONTROLLERS,
    FORCE_TRACKING as FORCE_TRACKING,
    INDICATOR_LIMIT as INDICATOR_LIMIT,
    SATURATION as SATURATION,
    SATURATION_LIMIT as SATURATION_LIMIT,
    STABILITY_MARGIN_LIMIT as STABILITY_MARGIN_LIMIT,
    SUSPENSION_TRAVEL_LIMIT as SUSPENSION_TRAVEL_LIMIT,
    TRACKING_LIMIT as TRACKING_LIMIT,
    TYRE_LOAD_LIMIT as TYRE_LOAD_LIMIT,
    check_objective as check_objective,
    make_heldout_sets as make_heldout_sets,
    make_objective as make_objective,
    make_problem as make_problem,
    make_ride_objective as make_ride_objective,
    make_scenario as make_scenario,
    make_space as make_space,
    shifted_uncertainty as shifted_uncertainty,
    stress_uncertainty as stress_uncertainty,
    test_uncertainty as test_uncertainty,
)
from ._spaces import (
    eps_adaptive_space as eps_adaptive_space,
    eps_schedule_space as eps_schedule_space,
    lq_arc_space as lq_arc_space,
    one_state_space as one_state_space,
    two_state_space as two_state_space,
)


__all__ = [
    "FLAGS",
    "CONTROLLERS",
    "Config",
    "FORCE_TRACKING",
    "INDICATOR_LIMIT",
    "ROWS",
    "SATURATION",
    "SATURATION_LIMIT",
    "STABILITY_MARGIN_LIMIT",
    "SUSPENSION_TRAVEL_LIMIT",
    "TRACKING_LIMIT",
    "TYRE_LOAD_LIMIT",
    "check_objective",
    "eps_adaptive_space",
    "eps_schedule_space",
    "lq_arc_space",
    "make_heldout_sets",
    "make_objective",
    "make_problem",
    "make_ride_objective",
    "make_scenario",
    "make_space",
    "one_state_space",
    "parse_knots",
    "shifted_uncertainty",
    "stress_uncertainty",
    "test_uncertainty",
    "two_state_space",
]
