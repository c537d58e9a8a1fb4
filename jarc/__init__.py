"""jarc: differentiable simulation of electro-hydraulic systems under Adaptive Robust Control."""

from ._arc_force import (
    ARCGains as ARCGains,
    ForceModel as ForceModel,
    OneStateARC as OneStateARC,
    one_state_arc_law as one_state_arc_law,
    valve_current as valve_current,
)
from ._controller import AbstractController as AbstractController
from ._engine import Rollout as Rollout, simulate as simulate
from ._filters import (
    DesiredForceFilter as DesiredForceFilter,
    design_bandpass as design_bandpass,
    rolling_std as rolling_std,
    sos_filter as sos_filter,
    sos_init as sos_init,
    sos_step as sos_step,
    zoh_discretize as zoh_discretize,
)
from ._hardware import CurrentDriver as CurrentDriver, SensorChain as SensorChain
from ._lq import (
    PAPER_LQ_GAIN as PAPER_LQ_GAIN,
    lq_force_demand as lq_force_demand,
    lqr_gain as lqr_gain,
)
from ._metrics import (
    current_saturation_fraction as current_saturation_fraction,
    force_error_std as force_error_std,
    instability_indicator as instability_indicator,
    quarter_car_metrics as quarter_car_metrics,
    rms as rms,
)
from ._plant import AbstractPlant as AbstractPlant
from ._plots import plot_force_tracking as plot_force_tracking
from ._quarter_car import QuarterCar as QuarterCar
from ._roads import (
    ISO8608_CLASSES as ISO8608_CLASSES,
    AbstractRoad as AbstractRoad,
    BumpRoad as BumpRoad,
    ISO8608Road as ISO8608Road,
    PiecewiseRoad as PiecewiseRoad,
    SineRoad as SineRoad,
)
from ._solver import FusedRK4 as FusedRK4


__version__ = "0.1.0"
