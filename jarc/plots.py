"""Figures, each a function returning `(fig, axes)` (matplotlib is imported when one is drawn,
never by `import jarc`)."""

from ._control import (
    plot_lyapunov_rate as plot_lyapunov_rate,
)
from ._montecarlo import (
    plot_ecdf as plot_ecdf,
    plot_failure_map as plot_failure_map,
    plot_metric_vs_parameters as plot_metric_vs_parameters,
)
from ._plots import (
    plot_force_tracking as plot_force_tracking,
)


__all__ = [
    "plot_ecdf",
    "plot_failure_map",
    "plot_force_tracking",
    "plot_lyapunov_rate",
    "plot_metric_vs_parameters",
]
