"""The plants: the two papers' electro-hydraulic systems, each a differentiable
`vector_field(t, y, u)` that works as a `diffrax.ODETerm` as it is (`docs/models/`)."""

from ._plants import (
    QuarterCar as QuarterCar,
    SingleRodCylinder as SingleRodCylinder,
)


__all__ = [
    "QuarterCar",
    "SingleRodCylinder",
]
