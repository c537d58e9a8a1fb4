"""jarc: differentiable simulation of electro-hydraulic systems under Adaptive Robust Control.

The everyday API is here: the two papers' plants, the sampled-data engine, the controllers,
the signals a run needs, the metrics, and the Monte Carlo. The rest lives in sub-namespaces
whose names say what they hold (`jarc.plants`, `jarc.signals`, `jarc.control`,
`jarc.metrics`, `jarc.stability`, `jarc.stats`, `jarc.distributions`, `jarc.plots`, `jarc.runtime`, `jarc.io`,
and `jarc.extend` for writing your own components); each has its `__all__`. The two papers'
studies are `jarc.studies.quarter_car` and `jarc.studies.cylinder`; the command line is
`jarc.cli` (also `python -m jarc`); gain tuning is the separate package `tuning`.
"""

from . import (
    control as control,
    distributions as distributions,
    extend as extend,
    io as io,
    metrics as metrics,
    plants as plants,
    plots as plots,
    runtime as runtime,
    signals as signals,
    stability as stability,
    stats as stats,
)
from ._control import (
    AbsoluteThresholdTrigger as AbsoluteThresholdTrigger,
    AdjustableTrigger as AdjustableTrigger,
    ARCGains as ARCGains,
    CylinderARC as CylinderARC,
    CylinderARCGains as CylinderARCGains,
    EpsilonAdaptation as EpsilonAdaptation,
    EpsilonAdaptationGains as EpsilonAdaptationGains,
    NetworkedController as NetworkedController,
    OneStateARC as OneStateARC,
    TimeTrigger as TimeTrigger,
    TriggerGains as TriggerGains,
    TwoStateARC as TwoStateARC,
    TwoStateARCGains as TwoStateARCGains,
    ValveCancellation as ValveCancellation,
)
from ._core.units import unit_of as unit_of
from ._engine import (
    Adaptive as Adaptive,
    AutodiffAdjoint as AutodiffAdjoint,
    DiscreteAdjoint as DiscreteAdjoint,
    FixedStep as FixedStep,
    Rollout as Rollout,
    batch_map as batch_map,
    simulate as simulate,
    use_cpu_cores as use_cpu_cores,
    use_cpu_devices as use_cpu_devices,
    validate as validate,
)
from ._metrics import (
    cylinder_metrics as cylinder_metrics,
    force_error as force_error,
    quarter_car_metrics as quarter_car_metrics,
)
from ._montecarlo import (
    MonteCarloResult as MonteCarloResult,
    Scenario as Scenario,
    SubstepCheck as SubstepCheck,
    Uncertainty as Uncertainty,
    check_substeps as check_substeps,
    montecarlo as montecarlo,
)
from ._plants import QuarterCar as QuarterCar, SingleRodCylinder as SingleRodCylinder
from ._signals import (
    CurrentDriver as CurrentDriver,
    IdealNetwork as IdealNetwork,
    ISO8608Road as ISO8608Road,
    RateCap as RateCap,
    SCurveReference as SCurveReference,
    SensorChain as SensorChain,
    SineRoad as SineRoad,
)
from ._version import __version__ as __version__


__all__ = [
    "ARCGains",
    "Adaptive",
    "AutodiffAdjoint",
    "AbsoluteThresholdTrigger",
    "AdjustableTrigger",
    "CurrentDriver",
    "CylinderARC",
    "CylinderARCGains",
    "DiscreteAdjoint",
    "EpsilonAdaptation",
    "EpsilonAdaptationGains",
    "FixedStep",
    "ISO8608Road",
    "IdealNetwork",
    "MonteCarloResult",
    "NetworkedController",
    "OneStateARC",
    "QuarterCar",
    "RateCap",
    "Rollout",
    "SCurveReference",
    "Scenario",
    "SensorChain",
    "SineRoad",
    "SingleRodCylinder",
    "SubstepCheck",
    "TimeTrigger",
    "TriggerGains",
    "TwoStateARC",
    "TwoStateARCGains",
    "Uncertainty",
    "ValveCancellation",
    "batch_map",
    "check_substeps",
    "control",
    "cylinder_metrics",
    "distributions",
    "extend",
    "force_error",
    "io",
    "metrics",
    "montecarlo",
    "plants",
    "plots",
    "quarter_car_metrics",
    "runtime",
    "signals",
    "simulate",
    "stability",
    "stats",
    "use_cpu_cores",
    "use_cpu_devices",
    "validate",
]
