"""What enters and leaves the loop besides the plant: roads, references, the load force, the
sensor chain and the current driver, and the networks between controller and valve."""

from ._signals import (
    ISO8608_CLASSES as ISO8608_CLASSES,
    BumpRoad as BumpRoad,
    CongestionDropout as CongestionDropout,
    ConstantOccupation as ConstantOccupation,
    CurrentDriver as CurrentDriver,
    IdealNetwork as IdealNetwork,
    ISO8608Road as ISO8608Road,
    LoadForce as LoadForce,
    OccupationSchedule as OccupationSchedule,
    PiecewiseRoad as PiecewiseRoad,
    RateCap as RateCap,
    ReferenceFamily as ReferenceFamily,
    SCurveReference as SCurveReference,
    SensorChain as SensorChain,
    SineReference as SineReference,
    SineRoad as SineRoad,
    TabulatedRoad as TabulatedRoad,
    WindowCount as WindowCount,
    iso8608_road as iso8608_road,
)


__all__ = [
    "BumpRoad",
    "CongestionDropout",
    "ConstantOccupation",
    "CurrentDriver",
    "ISO8608Road",
    "ISO8608_CLASSES",
    "IdealNetwork",
    "LoadForce",
    "OccupationSchedule",
    "PiecewiseRoad",
    "RateCap",
    "ReferenceFamily",
    "SCurveReference",
    "SensorChain",
    "SineReference",
    "SineRoad",
    "TabulatedRoad",
    "WindowCount",
    "iso8608_road",
]
