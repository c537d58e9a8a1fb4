"""Searches over a problem's tuning vector, gradient or black-box, all behind one interface
(`AbstractSearch`: init, programs, start, step, stopped, best) and one driver (`run`: the
clock, the budget, the compilation policy, the checkpoints, the callback and the anytime
curve); `race` runs several on one problem and one validation set with their compilation
treated alike and budgets matched to one another.

- Gradient searches: `Adam` (optax), `TrustRegion` and `LevenbergMarquardt` (step control by
  results, from several starts at once).
- Black-box searches: `RandomSearch`, `GridSearch`, `CMAES` (pycma, with `IPOP` restarts).
- `Screened(then, screen)`: a screen followed by another search from its best points.
"""

from ._adam import Adam as Adam, default_optimizer as default_optimizer
from ._base import (
    AbstractSearch as AbstractSearch,
    Budget as Budget,
    Checkpoints as Checkpoints,
    Context as Context,
    RunResult as RunResult,
)
from ._blackbox import (
    CMAES as CMAES,
    IPOP as IPOP,
    GridSearch as GridSearch,
    RandomSearch as RandomSearch,
)
from ._driver import run as run
from ._race import race as race
from ._refine import LevenbergMarquardt as LevenbergMarquardt, TrustRegion as TrustRegion
from ._screen import Screened as Screened
from ._tune import refine as refine, tune as tune


__all__ = [
    "AbstractSearch",
    "Adam",
    "Budget",
    "CMAES",
    "Checkpoints",
    "Context",
    "GridSearch",
    "IPOP",
    "LevenbergMarquardt",
    "RandomSearch",
    "RunResult",
    "Screened",
    "TrustRegion",
    "default_optimizer",
    "race",
    "refine",
    "run",
    "tune",
]
