"""What enters and leaves the loop besides the plant: roads, references, loads, the sensor
chain and driver, and the networks between controller and actuator."""

from .hardware import CurrentDriver as CurrentDriver, SensorChain as SensorChain
from .load import LoadForce as LoadForce
from .network import (
    AbstractNetwork as AbstractNetwork,
    CongestionDropout as CongestionDropout,
    ConstantOccupation as ConstantOccupation,
    IdealNetwork as IdealNetwork,
    NetworkState as NetworkState,
    OccupationSchedule as OccupationSchedule,
    RateCap as RateCap,
    WindowCount as WindowCount,
)
from .references import (
    ReferenceFamily as ReferenceFamily,
    SCurveReference as SCurveReference,
    SineReference as SineReference,
)
from .roads import (
    ISO8608_CLASSES as ISO8608_CLASSES,
    AbstractRoad as AbstractRoad,
    BumpRoad as BumpRoad,
    ISO8608Road as ISO8608Road,
    PiecewiseRoad as PiecewiseRoad,
    SineRoad as SineRoad,
    TabulatedRoad as TabulatedRoad,
    iso8608_road as iso8608_road,
)
