"""Stability of the sampled-data closed loop: its one-sample Jacobian at a recorded operating
point and the margins from it (a smooth, differentiable Stein-equation margin and the
spectral radius), as metrics a `jarc.Scenario` adds when given `Margins`."""

from ._engine.linearize import (
    Margins as Margins,
    loop_jacobian as loop_jacobian,
    spectral_radius as spectral_radius,
    stein_log_trace as stein_log_trace,
)


__all__ = ["Margins", "loop_jacobian", "spectral_radius", "stein_log_trace"]
