"""Continuous-time plants: the contract and the two papers' systems."""

from .base import AbstractPlant as AbstractPlant
from .cylinder import (
    SingleRodCylinder as SingleRodCylinder,
    smooth_sign as smooth_sign,
    smooth_sign_derivative as smooth_sign_derivative,
)
from .quarter_car import QuarterCar as QuarterCar
