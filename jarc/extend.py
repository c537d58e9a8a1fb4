"""For writing your own components: the abstract bases of plants, controllers, triggers,
networks, roads, references and distributions; the controllers' explicit state types; the
input checks (a `ValueError` naming the field, the value and the unit); the solver pieces of
the sampled-data engine; and the Monte Carlo's member function."""

from ._control import (
    AbstractController as AbstractController,
    AbstractTrigger as AbstractTrigger,
    CylinderARCState as CylinderARCState,
    EpsilonAdaptationState as EpsilonAdaptationState,
    LQRDesignState as LQRDesignState,
    NetworkedState as NetworkedState,
    OneStateARCState as OneStateARCState,
    TriggerDecision as TriggerDecision,
    TriggerState as TriggerState,
    TwoStateARCState as TwoStateARCState,
    ValveCancellationState as ValveCancellationState,
    ValveDemand as ValveDemand,
)
from ._core.units import unit_of as unit_of
from ._core.validation import (
    check_finite as check_finite,
    check_in_range as check_in_range,
    check_nonnegative as check_nonnegative,
    check_positive as check_positive,
    num_samples as num_samples,
)
from ._engine import (
    AbstractAdjoint as AbstractAdjoint,
    AbstractIntegrator as AbstractIntegrator,
    FusedRK4 as FusedRK4,
    integrate_fixed as integrate_fixed,
    rk4_adjoint_integrate as rk4_adjoint_integrate,
)
from ._engine.engine import LoopState as LoopState
from ._montecarlo import (
    AbstractDistribution as AbstractDistribution,
    montecarlo_member as montecarlo_member,
)
from ._plants import (
    AbstractPlant as AbstractPlant,
)
from ._signals import (
    AbstractNetwork as AbstractNetwork,
    AbstractRoad as AbstractRoad,
    NetworkState as NetworkState,
)
from ._signals.base import (
    AbstractExogenous as AbstractExogenous,
    AbstractReference as AbstractReference,
)


__all__ = [
    "LoopState",
    "AbstractAdjoint",
    "AbstractIntegrator",
    "AbstractController",
    "AbstractDistribution",
    "AbstractExogenous",
    "AbstractNetwork",
    "AbstractPlant",
    "AbstractReference",
    "AbstractRoad",
    "AbstractTrigger",
    "CylinderARCState",
    "EpsilonAdaptationState",
    "LQRDesignState",
    "FusedRK4",
    "NetworkState",
    "NetworkedState",
    "OneStateARCState",
    "TriggerDecision",
    "TriggerState",
    "TwoStateARCState",
    "ValveCancellationState",
    "ValveDemand",
    "check_finite",
    "check_in_range",
    "check_nonnegative",
    "check_positive",
    "integrate_fixed",
    "montecarlo_member",
    "num_samples",
    "rk4_adjoint_integrate",
    "unit_of",
]
