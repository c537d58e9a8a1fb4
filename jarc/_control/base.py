"""The controller contract: structure in the module, tunable numbers in a separate gains pytree."""

import abc

import equinox as eqx

from .._core.custom_types import Array, Key


class AbstractController(eqx.Module):
    """A discrete-time controller running at `1 / sample_period`.

    The module holds structure and model knowledge; the numbers a user tunes live in a
    separate gains pytree passed to every call (as optax separates params from transforms),
    so `jax.grad` with respect to the gains is exactly what tuning differentiates.

    - `init(gains, measurement, reference) -> state`
    - `step(gains, state, measurement, reference, key) -> (command, state, signals)`
    - `validate(gains)`: the trace-time checks of the gains and the controller's model
    - `differentiable_events`: whether its event decisions carry a derivative (False unless a
      controller says otherwise)

    `command` is a 1-D array in the plant's command units (before the driver's saturation),
    `signals` a dict of scalar diagnostics recorded every sample.
    """

    sample_period: eqx.AbstractVar[float]

    @abc.abstractmethod
    def default_gains(self):
        """The gains pytree of the paper's design."""

    @abc.abstractmethod
    def init(self, gains, measurement: Array, reference):
        """Controller state at the first sample."""

    @abc.abstractmethod
    def step(self, gains, state, measurement: Array, reference, key: Key):
        """One sample: `(command, new_state, signals)`."""

    @property
    def differentiable_events(self) -> bool:
        """Whether the controller's event decisions (when a command is sent) carry a
        derivative: a relaxed event trigger's transmit weights (`signals["transmit_weight"]`).
        A Python bool fixed by the structure; metrics of the events, such as the transmission
        rate of `jarc.cylinder_metrics(differentiable_rate=...)`, follow it. False here: a
        controller without events, or with hard ones."""
        return False

    def linearisation_obstacle(self) -> str | None:
        """Why the closed loop cannot be linearised through this controller (a sentence naming
        the hard decision), or None when it can: the stability margins
        (`jarc.extend.loop_jacobian`) differentiate one sample of the loop, which a hard event
        decision (send or hold, accept or drop) has no derivative for. None here: a controller
        that is a smooth function of its measurements and state."""
        return None

    @abc.abstractmethod
    def validate(self, gains) -> None:
        """Raise `ValueError` naming the field, value and unit of a non-physical gain or model
        parameter. Skipped for traced leaves (`jarc.validate` calls it)."""
