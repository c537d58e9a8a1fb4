"""Robust gradient tuning of jarc's controller gains.

Built on jarc's public API only (jarc never imports this package): a `GainSpace` says which
gains move within which physical bounds, an `Objective` scores a batch of Monte Carlo members
(metric terms, a risk over the batch, constraint penalties, a fixed price for a failure),
`loss_and_grad` gives its pathwise gradient through the rollouts' discrete adjoint and
`check_gradient` compares it with finite differences, `tune` runs the optax loop with a
validation set, and `save_gains` / `load_gains` keep the result on disk.
`quarter_car_objective` / `quarter_car_space` are seed 1's problem as `jarc tune` runs it;
`cylinder_scenario` / `cylinder_training_uncertainty` / `cylinder_space` / `cylinder_objective`
are seed 2's (the cylinder ARC's gains and the event trigger's thresholds).
"""

from ._baselines import (
    SearchResult as SearchResult,
    cma_search as cma_search,
    grid_search as grid_search,
    random_search as random_search,
)
from ._cylinder import (
    CYLINDER_BOUNDS as CYLINDER_BOUNDS,
    CYLINDER_TRIGGERS as CYLINDER_TRIGGERS,
    L2_SCALE_PER_S as L2_SCALE_PER_S,
    RATE_SCALE as RATE_SCALE,
    cylinder_objective as cylinder_objective,
    cylinder_scenario as cylinder_scenario,
    cylinder_space as cylinder_space,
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
    TuneResult as TuneResult,
    default_optimizer as default_optimizer,
    tune as tune,
    validation_loss as validation_loss,
)
from ._objective import (
    CERTIFICATION_STREAM as CERTIFICATION_STREAM,
    DEFAULT_CONSTRAINTS as DEFAULT_CONSTRAINTS,
    Certification as Certification,
    Constraint as Constraint,
    Objective as Objective,
    cvar as cvar,
    parse_risk as parse_risk,
    risk_statistic as risk_statistic,
)
from ._pareto import (
    dominates as dominates,
    hypervolume_2d as hypervolume_2d,
    pareto_front as pareto_front,
)
from ._problems import (
    INDICATOR_LIMIT as INDICATOR_LIMIT,
    SATURATION_LIMIT as SATURATION_LIMIT,
    quarter_car_objective as quarter_car_objective,
    quarter_car_shifted_uncertainty as quarter_car_shifted_uncertainty,
    quarter_car_space as quarter_car_space,
    quarter_car_test_uncertainty as quarter_car_test_uncertainty,
)
from ._report import (
    paired_difference as paired_difference,
    plot_before_after as plot_before_after,
    plot_loss as plot_loss,
)
from ._smoothing import (
    check_estimators as check_estimators,
    choose as choose,
    hybrid as hybrid,
    smoothed_loss_and_grad as smoothed_loss_and_grad,
)


__all__ = [
    "CERTIFICATION_STREAM",
    "CYLINDER_BOUNDS",
    "CYLINDER_TRIGGERS",
    "DEFAULT_CONSTRAINTS",
    "INDICATOR_LIMIT",
    "L2_SCALE_PER_S",
    "RATE_SCALE",
    "SATURATION_LIMIT",
    "Certification",
    "Constraint",
    "GainSpace",
    "Objective",
    "SearchResult",
    "TuneResult",
    "check_estimators",
    "check_gradient",
    "choose",
    "cma_search",
    "cvar",
    "cylinder_objective",
    "cylinder_scenario",
    "cylinder_space",
    "cylinder_training_uncertainty",
    "default_optimizer",
    "dominates",
    "get_gain",
    "grid_search",
    "hybrid",
    "hypervolume_2d",
    "load_gains",
    "loss_and_grad",
    "make_loss",
    "paired_difference",
    "pareto_front",
    "parse_risk",
    "plot_before_after",
    "plot_loss",
    "quarter_car_objective",
    "quarter_car_shifted_uncertainty",
    "quarter_car_space",
    "quarter_car_test_uncertainty",
    "random_search",
    "risk_statistic",
    "save_gains",
    "set_gain",
    "smoothed_loss_and_grad",
    "tune",
    "validation_loss",
]
