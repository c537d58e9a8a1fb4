"""The contracts of the loop's external signals: exogenous plant inputs and references."""

import abc

import equinox as eqx

from .._core.custom_types import Array


class AbstractExogenous(eqx.Module):
    """An exogenous plant input (road, load force): `inputs(t)` fills the entries of the plant
    input `u` after the actuator commands, in the plant's `input_names` order.

    The engine evaluates it once per sample on the whole time grid (vectorised over `t`), so it
    is never looked up inside the integrator. Its numeric fields are leaves: a batch of inputs
    is a `jax.vmap`.
    """

    @abc.abstractmethod
    def inputs(self, t) -> Array:
        """The exogenous inputs at times `t` (s), shape `t.shape + (n_exo,)`, SI units."""

    @abc.abstractmethod
    def validate(self) -> None:
        """Raise `ValueError` naming the field, value and unit of a non-physical setting.
        Skipped for traced leaves."""


class AbstractReference(eqx.Module):
    """A reference trajectory: `reference(ts)` returns a pytree whose leaves have a leading
    time axis; element $k$ is passed to the controller at sample $k$."""

    @abc.abstractmethod
    def __call__(self, t):
        """The reference at times `t` (s)."""

    @abc.abstractmethod
    def validate(self) -> None:
        """Raise `ValueError` naming the field, value and unit of a non-physical setting."""
