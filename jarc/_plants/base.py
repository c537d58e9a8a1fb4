"""The plant contract shared by every jarc plant."""

import abc
from collections.abc import Callable
from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._core.custom_types import Array, Float, Input, State
from .._signals.hardware import CurrentDriver, SensorChain


class AbstractPlant(eqx.Module):
    """A continuous-time plant: $\\dot y = f(t, y, u)$ on a flat state vector.

    Every numeric field is an ordinary JAX leaf, so `jax.grad`, `jax.vmap` and `jax.jvp` reach
    the physical parameters, and declares its unit in its metadata (`jarc.extend.unit_of(plant,
    "bulk_modulus")`: `"Pa"`), where the plant's `validate` messages read it. `u` holds the held
    actuator command(s) followed by the exogenous inputs (road, load), in the order of
    `input_names`.

    The vector field is a drop-in `diffrax.ODETerm` vector field,
    `diffrax.ODETerm(lambda t, y, u: plant.vector_field(t, y, u))`, and
    `numpy_vector_field(u)` gives a `scipy.integrate.solve_ivp` right-hand side.

    A plant also names the sensor chain and the driver a closed loop runs with unless told
    otherwise (`default_sensor`, `default_driver`: what `jarc.simulate`, `jarc.validate` and
    `jarc.Scenario` use when given none).
    """

    state_names: ClassVar[tuple[str, ...]]
    input_names: ClassVar[tuple[str, ...]]
    #: number of leading entries of `u` that are actuator commands (the rest are exogenous)
    num_commands: ClassVar[int]

    @abc.abstractmethod
    def vector_field(self, t, y: State, u: Input) -> State:
        """$\\dot y = f(t, y, u)$."""

    @abc.abstractmethod
    def outputs(self, t, y: State, u: Input) -> dict[str, Array]:
        """Named physical outputs at one instant (accelerations, loads, ...), SI units."""

    @abc.abstractmethod
    def envelope_ok(self, y: State) -> Array:
        """Whether `y` is inside the physical envelope (finite and not absurdly far outside
        what the hardware can reach). Used to flag a diverging batch member."""

    @abc.abstractmethod
    def validate(self) -> None:
        """Raise `ValueError` naming the field, value and unit of any non-physical parameter.
        Skipped for traced leaves."""

    @abc.abstractmethod
    def check_state(self, y: State) -> None:
        """Raise `ValueError` naming the entry, value and unit unless `y` is a physical
        initial state. Skipped for traced values."""

    def default_sensor(self) -> SensorChain:
        """The sensor chain of a closed-loop run that is given none (`jarc.simulate`,
        `jarc.validate`, `jarc.Scenario`).

        This default samples every state ideally (no lag, noise or quantisation), the channels
        named as `state_names` without their units; jarc's plants override it with their
        papers' sensors.
        """
        names = tuple(name.split(" [")[0] for name in self.state_names)
        return SensorChain.ideal(tuple(range(len(names))), names)

    def default_driver(self) -> CurrentDriver:
        """The driver (saturation, DAC) between controller and plant of a closed-loop run that
        is given none (`jarc.simulate`, `jarc.validate`, `jarc.Scenario`).

        This default passes the command through unchanged (no saturation, no DAC); jarc's
        plants override it with their papers' drivers.
        """
        return CurrentDriver(saturate=False, dac=False)

    def vector_field_vjp(self, t, y: State, u: Input, cotangent: State) -> tuple[State, Input]:
        """$(\\bar y, \\bar u) = (v^\\top\\partial f/\\partial y, v^\\top\\partial f/\\partial u)$ for the
        cotangent $v$ of $\\dot y$ (the parameters' cotangent is not part of it).

        This default is reverse-mode autodiff. jarc's discrete-adjoint integrator
        (`jarc.DiscreteAdjoint`, `jarc.simulate`'s default with `jarc.FixedStep` and `FusedRK4`)
        calls it at every RK4 stage point in the backward pass. With it, the gradient costs
        about what `jarc.AutodiffAdjoint` costs. Overriding it with the derivative written out as element-wise code, which XLA
        fuses far better than the autodiff transpose, made the quarter car's gradient 1.5-1.7x
        faster (see `benchmarks/`). An override must equal this default to round-off (tested
        per plant).
        """
        _, pullback = jax.vjp(lambda y, u: self.vector_field(t, y, u), y, u)
        return pullback(cotangent)

    @classmethod
    def has_hand_written_vjp(cls) -> bool:
        """Whether the class overrides `vector_field_vjp`."""
        return cls.vector_field_vjp is not AbstractPlant.vector_field_vjp

    def linearize(
        self, y0: State, u0: Input, t: float = 0.0
    ) -> tuple[Float[Array, "state state"], Float[Array, "state input"]]:
        """Jacobians $(A, B) = (\\partial f/\\partial y, \\partial f/\\partial u)$ at `(y0, u0)`,
        by forward-mode autodiff.

        **Returns:** `(A, B)` with `A` of shape `(n_state, n_state)` and `B` of shape
        `(n_state, n_input)`.
        """
        y0 = jnp.asarray(y0, dtype=float)
        u0 = jnp.asarray(u0, dtype=float)
        a = jax.jacfwd(lambda y: self.vector_field(t, y, u0))(y0)
        b = jax.jacfwd(lambda u: self.vector_field(t, y0, u))(u0)
        return a, b

    def numpy_vector_field(self, u) -> Callable[[float, np.ndarray], np.ndarray]:
        """A `scipy.integrate.solve_ivp` right-hand side `fun(t, y)` with `u` held constant.

        The vector field is jit-compiled once per plant class (the plant and `u` are traced
        arguments, so a new `u` or new parameters do not recompile); returns numpy arrays.
        """
        u = jnp.asarray(u, dtype=float)

        def fun(t, y):
            dy = _jit_vector_field(
                self, jnp.asarray(t, dtype=float), jnp.asarray(y, dtype=float), u
            )
            return np.asarray(dy)

        return fun


@jax.jit
def _jit_vector_field(plant, t, y, u):
    return plant.vector_field(t, y, u)
