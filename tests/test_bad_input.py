"""Property tests of bad input: every physical parameter of `jarc.QuarterCar` and
`jarc.SingleRodCylinder` that must be positive rejects any non-positive, NaN or infinite value
with a `ValueError` naming the field, the value and the unit, from the plant's `validate` and
from `jarc.validate` (the check every closed-loop run goes through). The plants still construct
with such values: a traced batch can hold a bad member, the engine flags it."""

import math

import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import example, given, settings, strategies as st

import jarc


# field -> unit, as the plants document them (SI)
QUARTER_CAR_POSITIVE = {
    "sprung_mass": "kg",
    "unsprung_mass": "kg",
    "suspension_stiffness": "N/m",
    "tyre_stiffness": "N/m",
    "servo_valve_time_constant": "s",
    "piston_area": "m^2",
    "orifice_coefficient": "m^3/(s N^0.5)",
    "chamber_volume": "m^3",
    "bulk_modulus": "Pa",
    "servo_valve_gain": "m/A",
    "supply_pressure": "Pa",
}
CYLINDER_POSITIVE = {
    "bore_diameter": "m",
    "rod_diameter": "m",
    "stroke": "m",
    "supply_pressure": "Pa",
    "mass": "kg",
    "bulk_modulus": "Pa",
    "dead_volume_1": "m^3",
    "dead_volume_2": "m^3",
    "valve_flow_gain_1": "m^3/(s V Pa^0.5)",
    "valve_flow_gain_2": "m^3/(s V Pa^0.5)",
    "command_limit": "V",
    "valve_time_constant": "s",
    "friction_sharpness": "s/m",
}
FIELDS = [(jarc.QuarterCar, f, u) for f, u in QUARTER_CAR_POSITIVE.items()] + [
    (jarc.SingleRodCylinder, f, u) for f, u in CYLINDER_POSITIVE.items()
]

# a nominal controller and gains for each plant: the plant's checks come first in jarc.validate
_QUARTER_CAR_CONTROLLER = jarc.OneStateARC.from_plant(jarc.QuarterCar())
_CYLINDER_CONTROLLER = jarc.CylinderARC()
CONTROLLERS = {
    jarc.QuarterCar: (_QUARTER_CAR_CONTROLLER, _QUARTER_CAR_CONTROLLER.default_gains()),
    jarc.SingleRodCylinder: (_CYLINDER_CONTROLLER, _CYLINDER_CONTROLLER.default_gains()),
}

NOT_POSITIVE = st.floats(max_value=0.0) | st.sampled_from([math.nan, math.inf, -math.inf])
# how a user passes a number: a Python float, a NumPy scalar, a JAX array
AS_NUMBER = st.sampled_from([float, np.float64, jnp.asarray])


@pytest.mark.parametrize(
    "plant_type, field, unit", FIELDS, ids=[f"{t.__name__}.{f}" for t, f, _ in FIELDS]
)
@settings(max_examples=15, deadline=None)
@given(value=NOT_POSITIVE, as_number=AS_NUMBER)
@example(value=-0.0, as_number=float)
@example(value=0.0, as_number=float)
@example(value=math.nan, as_number=float)
@example(value=math.inf, as_number=float)
def test_a_non_positive_parameter_is_a_clear_error(plant_type, field, unit, value, as_number):
    plant = plant_type(**{field: as_number(value)})  # constructs: the check is validate's
    controller, gains = CONTROLLERS[plant_type]
    for check in (plant.validate, lambda: jarc.validate(plant, controller, gains)):
        with pytest.raises(ValueError) as info:
            check()
        message = str(info.value)
        assert f"{plant_type.__name__}.{field} " in message, message
        # the value as given (sign of -0.0 kept, nan, inf), then the unit
        assert f"got {value!r} {unit}" in message, message
