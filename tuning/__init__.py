"""Robust gradient tuning of jarc's controller gains.

Built on jarc's public API only (nothing in jarc imports this package but the command line).
A `Problem` says what is tuned (a `GainSpace`: which gains move within which physical
bounds), against what (an `Objective`: metric terms, a risk over the batch, constraint
penalties, a price for a failure), on which closed loop and which Monte Carlo, from where.
`make_loss` is its loss as a pure function, `loss_and_grad` / `smoothed_loss_and_grad` its
gradient estimates and `check_estimators` their check; `tune` runs the optax loop with a
validation set (`Pathwise`, `Smoothed`, `PerCoordinate`, `Auto` estimators; `Checkpoints`).
The experiments are functions returning result objects: `compare_designs` (screen, gradient
run, baselines at equal wall time, held-out sets, paired differences) and `pareto_sweep`.
`quarter_car_problem` / `quarter_car_heldout_sets` and `cylinder_problem` /
`cylinder_heldout_sets` are the two papers' problems as `jarc tune` runs them.
"""

from ._baselines import (
    SearchResult as SearchResult,
    cma_search as cma_search,
    grid_search as grid_search,
    random_search as random_search,
)
from ._compare import (
    BASELINES as BASELINES,
    Comparison as Comparison,
    Design as Design,
    HeldoutSet as HeldoutSet,
    compare_designs as compare_designs,
    design_summary as design_summary,
    experiment_keys as experiment_keys,
    heldout_chunk as heldout_chunk,
    paired_differences as paired_differences,
    probe_means as probe_means,
    score_design as score_design,
)
from ._cylinder import (
    CYLINDER_BOUNDS as CYLINDER_BOUNDS,
    CYLINDER_HELDOUT_METRICS as CYLINDER_HELDOUT_METRICS,
    CYLINDER_TRIGGERS as CYLINDER_TRIGGERS,
    DROP_NETWORK as DROP_NETWORK,
    L2_SCALE_PER_S as L2_SCALE_PER_S,
    RATE_SCALE as RATE_SCALE,
    STRESS_HORIZON as STRESS_HORIZON,
    UNSEEN_REFERENCE as UNSEEN_REFERENCE,
    cylinder_heldout_sets as cylinder_heldout_sets,
    cylinder_objective as cylinder_objective,
    cylinder_problem as cylinder_problem,
    cylinder_scenario as cylinder_scenario,
    cylinder_space as cylinder_space,
    cylinder_stress_uncertainty as cylinder_stress_uncertainty,
    cylinder_training_uncertainty as cylinder_training_uncertainty,
)
from ._estimators import (
    check_gradient as check_gradient,
    loss_and_grad as loss_and_grad,
    make_loss as make_loss,
)
from ._gains import GainSpace as GainSpace, get_gain as get_gain, set_gain as set_gain
from ._io import load_gains as load_gains, save_gains as save_gains
from ._loop import (
    Checkpoints as Checkpoints,
    TuneResult as TuneResult,
    default_optimizer as default_optimizer,
    tune as tune,
    validation_loss as validation_loss,
)
from ._objective import (
    CERTIFICATION_STREAM as CERTIFICATION_STREAM,
    DEFAULT_CONSTRAINTS as DEFAULT_CONSTRAINTS,
    Barrier as Barrier,
    Certification as Certification,
    Constraint as Constraint,
    Objective as Objective,
    parse_risk as parse_risk,
    risk_statistic as risk_statistic,
)
from ._pareto import (
    ParetoResult as ParetoResult,
    dominates as dominates,
    hypervolume_2d as hypervolume_2d,
    pareto_front as pareto_front,
    pareto_sweep as pareto_sweep,
    plot_front as plot_front,
)
from ._problem import Problem as Problem
from ._quarter_car import (
    INDICATOR_LIMIT as INDICATOR_LIMIT,
    QUARTER_CAR_CONTROLLERS as QUARTER_CAR_CONTROLLERS,
    SATURATION_LIMIT as SATURATION_LIMIT,
    STABILITY_MARGIN_LIMIT as STABILITY_MARGIN_LIMIT,
    SUSPENSION_TRAVEL_LIMIT as SUSPENSION_TRAVEL_LIMIT,
    TRACKING_LIMIT as TRACKING_LIMIT,
    TYRE_LOAD_LIMIT as TYRE_LOAD_LIMIT,
    quarter_car_heldout_sets as quarter_car_heldout_sets,
    quarter_car_objective as quarter_car_objective,
    quarter_car_problem as quarter_car_problem,
    quarter_car_ride_objective as quarter_car_ride_objective,
    quarter_car_scenario as quarter_car_scenario,
    quarter_car_shifted_uncertainty as quarter_car_shifted_uncertainty,
    quarter_car_space as quarter_car_space,
    quarter_car_stress_uncertainty as quarter_car_stress_uncertainty,
    quarter_car_test_uncertainty as quarter_car_test_uncertainty,
)
from ._refine import (
    LevenbergMarquardt as LevenbergMarquardt,
    TrustRegion as TrustRegion,
    refine as refine,
)
from ._report import (
    paired_difference as paired_difference,
    plot_anytime as plot_anytime,
    plot_before_after as plot_before_after,
    plot_loss as plot_loss,
    save_comparison as save_comparison,
)
from ._smoothing import (
    Auto as Auto,
    Pathwise as Pathwise,
    PerCoordinate as PerCoordinate,
    Smoothed as Smoothed,
    check_estimators as check_estimators,
    choose as choose,
    hybrid as hybrid,
    smoothed_loss_and_grad as smoothed_loss_and_grad,
)


__all__ = [
    "Auto",
    "BASELINES",
    "Barrier",
    "CERTIFICATION_STREAM",
    "CYLINDER_BOUNDS",
    "CYLINDER_HELDOUT_METRICS",
    "CYLINDER_TRIGGERS",
    "Certification",
    "Checkpoints",
    "Comparison",
    "Constraint",
    "DEFAULT_CONSTRAINTS",
    "DROP_NETWORK",
    "Design",
    "GainSpace",
    "HeldoutSet",
    "INDICATOR_LIMIT",
    "L2_SCALE_PER_S",
    "LevenbergMarquardt",
    "Objective",
    "ParetoResult",
    "Pathwise",
    "PerCoordinate",
    "Problem",
    "QUARTER_CAR_CONTROLLERS",
    "RATE_SCALE",
    "SATURATION_LIMIT",
    "STRESS_HORIZON",
    "STABILITY_MARGIN_LIMIT",
    "SUSPENSION_TRAVEL_LIMIT",
    "TRACKING_LIMIT",
    "TYRE_LOAD_LIMIT",
    "SearchResult",
    "Smoothed",
    "TrustRegion",
    "TuneResult",
    "UNSEEN_REFERENCE",
    "check_estimators",
    "check_gradient",
    "choose",
    "cma_search",
    "compare_designs",
    "cylinder_heldout_sets",
    "cylinder_objective",
    "cylinder_problem",
    "cylinder_scenario",
    "cylinder_space",
    "cylinder_stress_uncertainty",
    "cylinder_training_uncertainty",
    "default_optimizer",
    "design_summary",
    "dominates",
    "experiment_keys",
    "get_gain",
    "grid_search",
    "heldout_chunk",
    "hybrid",
    "hypervolume_2d",
    "load_gains",
    "loss_and_grad",
    "make_loss",
    "paired_difference",
    "paired_differences",
    "pareto_front",
    "pareto_sweep",
    "parse_risk",
    "plot_anytime",
    "plot_before_after",
    "plot_front",
    "plot_loss",
    "probe_means",
    "quarter_car_heldout_sets",
    "quarter_car_objective",
    "quarter_car_problem",
    "quarter_car_ride_objective",
    "quarter_car_scenario",
    "quarter_car_shifted_uncertainty",
    "quarter_car_space",
    "quarter_car_stress_uncertainty",
    "quarter_car_test_uncertainty",
    "random_search",
    "refine",
    "risk_statistic",
    "save_comparison",
    "save_gains",
    "score_design",
    "set_gain",
    "smoothed_loss_and_grad",
    "tune",
    "validation_loss",
]
