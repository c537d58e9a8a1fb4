"""A cylinder ARC controller whose command reaches the valve over a network (seed 2).

Chen et al. 2025, Eq. (36): the actuator applies $\\mu(t_j)$ of the last *delivered* packet and
holds it until the next one arrives. `NetworkedController` wraps a `CylinderARC` (whose trigger
decides *when* to send, Eq. (33)) and an `AbstractNetwork` (which decides *whether* a sent packet
arrives, `docs/models/cylinder.md#29-limited-bandwidth-networks`) into one `AbstractController`, so
the engine runs the whole controller-network-actuator chain inside its `lax.scan`. `network_summary`
turns the recorded flags into per-rollout counts and inter-event statistics (Theorem 1: no Zeno
behaviour).
"""

import equinox as eqx
import jax.numpy as jnp

from .._core.custom_types import Array, Key, Scalar
from .._signals.network import (
    AbstractNetwork,
    ConstantOccupation,
    IdealNetwork,
    NetworkState,
    OccupationSchedule,
)
from .base import AbstractController
from .cylinder_arc import CylinderARC, CylinderARCGains, CylinderARCState


class NetworkedState(eqx.Module):
    """Explicit state of `NetworkedController`.

    - `inner`: the `CylinderARCState` of the wrapped controller.
    - `network`: the network's `NetworkState` (`network.init()`).
    - `actuator_command` (V): what the valve holds, the last delivered $\\mu(t_j)$ (Eq. 36);
      0 V before the first delivery.
    """

    inner: CylinderARCState
    network: NetworkState
    actuator_command: Scalar


class NetworkedController(AbstractController):
    """`inner` (a `CylinderARC`, whose `trigger` decides when to send) sending its command
    through `network` to a holding actuator.

    Every controller sample $t_k$:

    1. $p = $ `network.occupation(t_k)` (or `occupation_schedule(t_k)` when given: the
       bandwidth occupation the trigger sees, Eq. (37), %) goes to `inner.step(...,
       occupation=p)`;
    2. the packet `signals["transmit"]` of the inner trigger goes through
       `network.transmit(state, send, t_k, key_k)` with the engine's per-sample key;
    3. the actuator takes the packet's value if it was delivered, else holds (Eq. 36).

    Without an acknowledgement (`ack=False`, the default [A]) the trigger (33)
    compares $\\mu$ with the last *sent* value, which after a drop differs from what the
    valve holds; with `ack=True` it compares with the actuator's held value
    (`actuator_command=` of `CylinderARC.step`), so a lost packet is resent at the next
    sample where (33) still fires.

    The returned command (shape `(1,)`, V) is the actuator's held value; the engine's driver
    saturates it. Signals are the inner ones plus `delivered`, `dropped` (sent and lost),
    `occupation` (%) and `held_command` (V, the actuator value after this sample).

    **Fields:**

    - `inner`: the `CylinderARC`; its `trigger` (a `jarc.extend.AbstractTrigger`) is the event
      trigger of the chain.
    - `network`: an `AbstractNetwork` with the same `sample_period`.
    - `occupation_schedule`: optional `OccupationSchedule` overriding `network.occupation`
      (e.g. a congested background for Exp. 2 under a `RateCap`, which reports none), or a
      `ConstantOccupation` (its level a leaf, so a Monte Carlo can draw it).
    - `ack` (static): the trigger uses the actuator's held value.
    """

    inner: CylinderARC
    network: AbstractNetwork = eqx.field(default_factory=IdealNetwork)
    occupation_schedule: OccupationSchedule | ConstantOccupation | None = None
    ack: bool = eqx.field(static=True, default=False)

    def __check_init__(self):
        if not isinstance(self.inner, CylinderARC):
            raise TypeError(
                f"NetworkedController.inner must be a CylinderARC, got {type(self.inner)}"
            )
        a, b = float(self.inner.sample_period), float(self.network.sample_period)
        if abs(a - b) > 1e-12 * max(a, b):
            raise ValueError(
                f"NetworkedController: network.sample_period = {b!r} s must equal the "
                f"controller's sample_period = {a!r} s (one network evaluation per sample)"
            )

    @property
    def sample_period(self) -> float:
        """$T_s$ of the wrapped controller, s."""
        return self.inner.sample_period

    @property
    def differentiable_events(self) -> bool:
        """The inner controller's (its trigger's relaxation): the network decides only whether
        a sent packet arrives."""
        return self.inner.differentiable_events

    def linearisation_obstacle(self) -> str | None:
        """The inner controller's obstacle, else the network's: a network that drops packets
        (`RateCap`, `CongestionDropout`) decides by a hard count or draw."""
        inner = self.inner.linearisation_obstacle()
        if inner is not None:
            return inner
        if not isinstance(self.network, IdealNetwork):
            return (
                f"the {type(self.network).__name__} network delivers or drops each packet by a "
                "hard decision, which has no derivative; linearise over jarc.IdealNetwork()"
            )
        return None

    def default_gains(self) -> CylinderARCGains:
        """The inner controller's default gains."""
        return self.inner.default_gains()

    def validate(self, gains: CylinderARCGains) -> None:
        """The inner controller's checks (`CylinderARC.validate`), and the occupation
        schedule's own where it has them (a drawn `ConstantOccupation` level)."""
        self.inner.validate(gains)
        check = getattr(self.occupation_schedule, "validate", None)
        if check is not None:
            check()

    def occupation(self, t) -> Array:
        """Bandwidth occupation the trigger sees at `t` (s), %."""
        if self.occupation_schedule is not None:
            return self.occupation_schedule(t)
        return self.network.occupation(t)

    def init(self, gains: CylinderARCGains, measurement, reference) -> NetworkedState:
        """Inner state, fresh network state, actuator at 0 V."""
        return NetworkedState(
            inner=self.inner.init(gains, measurement, reference),
            network=self.network.init(),
            actuator_command=jnp.zeros(()),
        )

    def step(
        self,
        gains: CylinderARCGains,
        state: NetworkedState,
        measurement: Array,
        reference,
        key: Key,
    ) -> tuple[Array, NetworkedState, dict[str, Array]]:
        """One sample: trigger, network, actuator hold. **Returns** `(command, state,
        signals)`; `command` is the actuator's held value, V, shape `(1,)`."""
        t = state.inner.sample_index * self.sample_period
        occupation = self.occupation(t)
        ack = state.actuator_command if self.ack else None
        _, inner_state, signals = self.inner.step(
            gains,
            state.inner,
            measurement,
            reference,
            None,
            occupation=occupation,
            actuator_command=ack,
        )
        send = signals["transmit"]
        delivered, network_state = self.network.transmit(state.network, send, t, key)
        held = jnp.where(delivered, inner_state.trigger.sent_command, state.actuator_command)
        signals = {
            **signals,
            "delivered": delivered,
            "dropped": send & ~delivered,
            "occupation": jnp.asarray(occupation, dtype=float),
            "held_command": held,
        }
        new_state = NetworkedState(inner=inner_state, network=network_state, actuator_command=held)
        return jnp.reshape(held, (1,)), new_state, signals


__all__ = [
    "NetworkedController",
    "NetworkedState",
]
