"""The sampled-data engine: rollout, its options (integrators, adjoints), fixed-step solver,
discrete adjoint, batch split, runtime settings, gradient-safe numerics and the input checks."""

from .._core.validation import (
    check_finite as check_finite,
    check_in_range as check_in_range,
    check_nonnegative as check_nonnegative,
    check_positive as check_positive,
    num_samples as num_samples,
)
from .adjoint import rk4_adjoint_integrate as rk4_adjoint_integrate
from .batch import batch_map as batch_map
from .engine import Rollout as Rollout, simulate as simulate, validate as validate
from .options import (
    AbstractAdjoint as AbstractAdjoint,
    AbstractIntegrator as AbstractIntegrator,
    Adaptive as Adaptive,
    AutodiffAdjoint as AutodiffAdjoint,
    DiscreteAdjoint as DiscreteAdjoint,
    FixedStep as FixedStep,
)
from .runtime import (
    usable_cores as usable_cores,
    use_cpu_cores as use_cpu_cores,
    use_cpu_devices as use_cpu_devices,
)
from .solver import FusedRK4 as FusedRK4, integrate_fixed as integrate_fixed
