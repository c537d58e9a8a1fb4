"""Control laws: the controller contract, LQ, filters, the quarter-car ARC family and its
remedies, the cylinder ARC and its event triggers, the networked wrapper and the Lyapunov
analysis."""

from .base import AbstractController as AbstractController
from .cylinder_arc import (
    PAPER_GAMMA as PAPER_GAMMA,
    TAMED_GAMMA as TAMED_GAMMA,
    CylinderARC as CylinderARC,
    CylinderARCGains as CylinderARCGains,
    CylinderARCState as CylinderARCState,
    alpha2 as alpha2,
    alpha2_derivatives as alpha2_derivatives,
    alpha2_parts as alpha2_parts,
    project_rate as project_rate,
    projected_update as projected_update,
    valve_gain_branches as valve_gain_branches,
)
from .filters import (
    DesiredForceFilter as DesiredForceFilter,
    design_bandpass as design_bandpass,
    rolling_std as rolling_std,
    sos_filter as sos_filter,
)
from .lq import PAPER_LQ_GAIN as PAPER_LQ_GAIN, lqr_gain as lqr_gain
from .lq_design import (
    LQRDesign as LQRDesign,
    LQRDesignGains as LQRDesignGains,
    LQRDesignState as LQRDesignState,
)
from .lyapunov import (
    error_system_matrix as error_system_matrix,
    lyapunov_rate_grid as lyapunov_rate_grid,
    plot_lyapunov_rate as plot_lyapunov_rate,
)
from .networked import NetworkedController as NetworkedController, NetworkedState as NetworkedState
from .one_state import (
    ARCGains as ARCGains,
    ForceModel as ForceModel,
    OneStateARC as OneStateARC,
    OneStateARCState as OneStateARCState,
    one_state_arc_law as one_state_arc_law,
    valve_current as valve_current,
)
from .remedies import (
    EpsilonAdaptation as EpsilonAdaptation,
    EpsilonAdaptationGains as EpsilonAdaptationGains,
    EpsilonAdaptationState as EpsilonAdaptationState,
    ValveCancellation as ValveCancellation,
    ValveCancellationState as ValveCancellationState,
)
from .schedule import (
    DEFAULT_INDICATOR_KNOTS as DEFAULT_INDICATOR_KNOTS,
    DEFAULT_SCHEDULE_VALUES as DEFAULT_SCHEDULE_VALUES,
    EpsilonSchedule as EpsilonSchedule,
    EpsilonScheduleGains as EpsilonScheduleGains,
    check_knots as check_knots,
    even_knots as even_knots,
    knot_values as knot_values,
    monotone_schedule as monotone_schedule,
)
from .triggers import (
    AbsoluteThresholdTrigger as AbsoluteThresholdTrigger,
    AbstractTrigger as AbstractTrigger,
    AdjustableTrigger as AdjustableTrigger,
    SigmoidRelaxation as SigmoidRelaxation,
    TimeTrigger as TimeTrigger,
    TriggerDecision as TriggerDecision,
    TriggerGains as TriggerGains,
    TriggerState as TriggerState,
    ValveDemand as ValveDemand,
    epsilon_from_occupation as epsilon_from_occupation,
    event_triggered as event_triggered,
    nussbaum as nussbaum,
    resolve_valve_branch as resolve_valve_branch,
    trigger_thresholds as trigger_thresholds,
)
from .two_state import (
    TwoStateARC as TwoStateARC,
    TwoStateARCGains as TwoStateARCGains,
    TwoStateARCState as TwoStateARCState,
    TwoStateModel as TwoStateModel,
)
