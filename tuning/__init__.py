"""Robust gradient tuning of jarc's controller gains.

Built on jarc's public API only (nothing in jarc imports this package but the command line).
A `Problem` says what is tuned (a `GainSpace`: which gains move within which physical
bounds), against what (an `Objective`: metric terms, a risk over the batch, `Constraint`
penalties, `Barrier`s, `Certification`s on scenarios of their own, a price for a failure), on
which closed loop and which Monte Carlo, from where; `make_loss` is its loss as a pure
function of the tuning vector.

Searches run through one driver, `run(search, problem, ...)` (`tuning.search`: Adam,
Levenberg-Marquardt, the trust region, random, grid, CMA-ES, a screen then another), with
gradient estimators as objects (`tuning.estimators`); `tune` and `refine` are the gradient
searches' short forms, `race` runs several on one clock policy. The experiments
(`tuning.experiments`) are functions returning result objects: `compare_designs` and
`pareto_sweep`. The papers' problems are `tuning.papers.quarter_car` and
`tuning.papers.cylinder`; the figures `tuning.plots`, the files `tuning.io` (with
`save_gains`, `load_gains`).

The layers, bottom first, each importing only those below: `tuning._core` (spaces,
objectives, problems, checks, files) -> `tuning.estimators` -> `tuning.search` ->
`tuning.experiments`, `tuning.plots`, `tuning.io` -> `tuning.papers` -> `tuning`.
"""

from . import (
    estimators as estimators,
    experiments as experiments,
    io as io,
    papers as papers,
    plots as plots,
    search as search,
)
from ._core import (
    Barrier as Barrier,
    Certification as Certification,
    ConfigError as ConfigError,
    Constraint as Constraint,
    GainSpace as GainSpace,
    Objective as Objective,
    Problem as Problem,
    load_gains as load_gains,
    make_loss as make_loss,
    save_gains as save_gains,
)
from .experiments import compare_designs as compare_designs, pareto_sweep as pareto_sweep
from .search import (
    Checkpoints as Checkpoints,
    RunResult as RunResult,
    race as race,
    refine as refine,
    run as run,
    tune as tune,
)


__all__ = [
    "Barrier",
    "Certification",
    "Checkpoints",
    "ConfigError",
    "Constraint",
    "GainSpace",
    "Objective",
    "Problem",
    "RunResult",
    "compare_designs",
    "estimators",
    "experiments",
    "io",
    "load_gains",
    "make_loss",
    "papers",
    "pareto_sweep",
    "plots",
    "race",
    "refine",
    "run",
    "save_gains",
    "search",
    "tune",
]
