"""The distributions a `jarc.Uncertainty` draws each parameter from, and the ISO 8608 class mix
of a random road."""

from ._montecarlo import (
    Choice as Choice,
    Fixed as Fixed,
    LogNormal as LogNormal,
    Normal as Normal,
    RelativeUniform as RelativeUniform,
    Uniform as Uniform,
    iso8608_class_mix as iso8608_class_mix,
)


__all__ = [
    "Choice",
    "Fixed",
    "LogNormal",
    "Normal",
    "RelativeUniform",
    "Uniform",
    "iso8608_class_mix",
]
