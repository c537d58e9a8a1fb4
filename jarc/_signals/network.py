"""Bandwidth-limited networks between an event-triggered controller and its actuator (seed 2).

The paper (Chen et al., seed 2) sends the control over an RS-422 bus shared with other nodes and
says that under load packets "lose ... stochastically", and in Exp. 2 that "if the updating
frequency exceeds a set value, the data sent is supposed to drop out". It gives no loss model; the
models here are ours (`docs/models/cylinder.md#29-limited-bandwidth-networks`), each a parameter
set.

Every network is an `eqx.Module` with explicit state (a `NetworkState`): `init()` and
`transmit(state, send, t, key) -> (delivered, state)`, evaluated once per controller sample.
The own send rate $r(t)$ is the number of packets sent in the sliding window $(t - W_r, t]$,
kept exactly in a ring buffer of `rate_window` samples (a `WindowCount`).
"""

import abc

import equinox as eqx
import jax
import jax.numpy as jnp

from .._core.custom_types import Array, Bool, Int, ScalarLike
from .._core.numerics import leaf
from .._core.validation import check_in_range, check_positive


class OccupationSchedule(eqx.Module):
    """Background bandwidth occupation $p(t)$ in percent: `levels[i]` from `switch_times[i]` on.

    Exp. 1 default: 20 % for $t < 15$ s (idle), 80 % after (congested) [A]
    (`docs/models/cylinder.md#29-limited-bandwidth-networks`).
    """

    switch_times: tuple[float, ...] = eqx.field(static=True, default=(0.0, 15.0))
    levels: tuple[float, ...] = eqx.field(static=True, default=(20.0, 80.0))

    def __check_init__(self):
        if len(self.switch_times) != len(self.levels) or not self.levels:
            raise ValueError("OccupationSchedule needs one level per switch time")
        for level in self.levels:
            check_in_range("bandwidth occupation", level, 0.0, 100.0, "%")

    def __call__(self, t):
        """$p(t)$, %."""
        level = jnp.asarray(self.levels[0], dtype=float)
        for start, value in zip(self.switch_times[1:], self.levels[1:]):
            level = jnp.where(t >= start, value, level)
        return level


class ConstantOccupation(eqx.Module):
    """A constant background bandwidth occupation $p$ in percent, held as a JAX leaf.

    `OccupationSchedule` keeps its switch times and levels static (they shape the program); this
    one's `level` is data, so a Monte Carlo can draw it per member inside one `jax.vmap`: as
    `NetworkedController.occupation_schedule` it is the parameter
    `controller.occupation_schedule.level` of a `jarc.Uncertainty` (what the ET-ARC and C1
    triggers see through Eq. (37): $\\epsilon_j = p/100$ for $p \\in [10, 100]$ %).

    **Fields:** `level` (%, in [0, 100]; default 80, the Exp. 2 background of
    `docs/models/cylinder.md#29-limited-bandwidth-networks`).
    """

    level: ScalarLike = leaf(80.0)  # %

    def __check_init__(self):
        self.validate()

    def __call__(self, t):
        """$p(t) = $ `level` at every time of `t` (s), %."""
        return jnp.broadcast_to(jnp.asarray(self.level, dtype=float), jnp.shape(t))

    def validate(self) -> None:
        """Raise `ValueError` for a level outside [0, 100] % (skipped for a traced leaf)."""
        check_in_range("ConstantOccupation.level", self.level, 0.0, 100.0, "%")


class WindowCount(eqx.Module):
    """How many of the last `ring.shape[0]` samples carried a packet, kept exactly.

    - `ring` (bool, one entry per sample of the window): the flags, oldest overwritten first.
    - `count`: the number of True entries of `ring`.
    - `index`: where the next flag is written.
    """

    ring: Bool[Array, " window"]
    count: Int[Array, ""]
    index: Int[Array, ""]

    @classmethod
    def empty(cls, samples: int) -> "WindowCount":
        """A window of `samples` samples with no packet in it."""
        return cls(
            ring=jnp.zeros(samples, dtype=bool),
            count=jnp.array(0, dtype=int),
            index=jnp.array(0, dtype=int),
        )

    def push(self, flag) -> "WindowCount":
        """The window one sample later, with `flag` (bool) as the newest sample."""
        old = self.ring[self.index]
        return WindowCount(
            ring=self.ring.at[self.index].set(flag),
            count=self.count + flag.astype(int) - old.astype(int),
            index=(self.index + 1) % self.ring.shape[0],
        )


class NetworkState(eqx.Module):
    """Explicit state of an `AbstractNetwork`.

    - `sent`: the own packets sent over the last `rate_window` s (the rate $r(t)$).
    - `delivered`: the packets delivered over the last `cap_window` s (`RateCap`'s window
      mode); `None` for the networks that do not count them.
    """

    sent: WindowCount
    delivered: WindowCount | None = None


class AbstractNetwork(eqx.Module):
    """A channel from controller to actuator, evaluated once per controller sample."""

    sample_period: eqx.AbstractVar[float]
    rate_window: eqx.AbstractVar[float]

    @property
    def window_samples(self) -> int:
        return max(1, int(round(self.rate_window / self.sample_period)))

    def init(self) -> NetworkState:
        """No packet sent yet: an empty window of the last `window_samples` send flags."""
        return NetworkState(sent=WindowCount.empty(self.window_samples))

    def _push(self, state: NetworkState, send) -> NetworkState:
        return NetworkState(sent=state.sent.push(send), delivered=state.delivered)

    def own_rate(self, state: NetworkState):
        """$r(t)$: own packets per second over the sliding window (including this sample)."""
        return state.sent.count / (self.window_samples * self.sample_period)

    @abc.abstractmethod
    def transmit(self, state, send, t, key):
        """`(delivered, new_state)` for a packet sent (`send=True`) at time `t`."""

    def occupation(self, t):
        """Bandwidth occupation seen by the trigger, % (0 when the network reports none)."""
        return jnp.zeros_like(jnp.asarray(t, dtype=float))


class IdealNetwork(AbstractNetwork):
    """Unlimited bandwidth: every packet sent arrives (Table I's "infinite bandwidth" rows)."""

    sample_period: float = eqx.field(static=True, default=1e-3)
    rate_window: float = eqx.field(static=True, default=1.0)
    occupation_schedule: OccupationSchedule | None = None

    def transmit(self, state, send, t, key):
        del t, key
        return send, self._push(state, send)

    def occupation(self, t):
        if self.occupation_schedule is None:
            return super().occupation(t)
        return self.occupation_schedule(t)


class CongestionDropout(AbstractNetwork):
    """Exp. 1: load-dependent loss. A packet is lost with probability
    $q = \\mathrm{clip}((p/100 + r/R_{tot} - \\rho_{thr})/(1 - \\rho_{thr}), 0, 1)$,
    so idle (20 %) loses nothing below 1100 packets/s and congestion (80 %) loses
    $0.2 + r/500$: a trigger that sends more loses more
    (`docs/models/cylinder.md#29-limited-bandwidth-networks`)."""

    sample_period: float = eqx.field(static=True, default=1e-3)
    rate_window: float = eqx.field(static=True, default=1.0)
    occupation_schedule: OccupationSchedule = OccupationSchedule()
    channel_capacity: ScalarLike = leaf(2000.0)  # packets/s, R_tot
    load_threshold: ScalarLike = leaf(0.75)  # rho_thr

    def __check_init__(self):
        check_positive("CongestionDropout.channel_capacity", self.channel_capacity, "packets/s")
        check_in_range("CongestionDropout.load_threshold", self.load_threshold, 0.0, 0.999, "")

    def loss_probability(self, state, t):
        """$q(t)$ for the next packet, given the own rate in `state` and $p(t)$."""
        load = self.occupation_schedule(t) / 100.0 + self.own_rate(state) / self.channel_capacity
        return jnp.clip((load - self.load_threshold) / (1.0 - self.load_threshold), 0.0, 1.0)

    def transmit(self, state, send, t, key):
        state = self._push(state, send)
        lost = jax.random.uniform(key) < self.loss_probability(state, t)
        return send & ~lost, state

    def occupation(self, t):
        return self.occupation_schedule(t)


class RateCap(AbstractNetwork):
    """Exp. 2: the channel carries at most `max_rate` updates per second.

    - `mode="stochastic"` (default, the paper's "lose ... stochastically"): a packet arrives with
      probability $\\min(1, f_{cap}/r(t))$, $r$ the own rate over the last `rate_window` s;
    - `mode="window"`: deterministic; a packet arrives only if fewer than
      $f_{cap}W$ packets arrived in the last `cap_window` s ($W$ = 0.1 s: 25 packets at 250 Hz).

    Default $f_{cap}$ = 250 Hz: between the ET-ARC trigger rate and the 1 kHz of the time-triggered
    laws (the paper gives no number; `docs/models/cylinder.md#29-limited-bandwidth-networks`).
    """

    sample_period: float = eqx.field(static=True, default=1e-3)
    rate_window: float = eqx.field(static=True, default=1.0)
    max_rate: ScalarLike = leaf(250.0)  # updates/s
    mode: str = eqx.field(static=True, default="stochastic")
    cap_window: float = eqx.field(static=True, default=0.1)

    def __check_init__(self):
        check_positive("RateCap.max_rate", self.max_rate, "updates/s")
        if self.mode not in ("stochastic", "window"):
            raise ValueError(f"RateCap.mode must be 'stochastic' or 'window', got {self.mode!r}")

    def init(self) -> NetworkState:
        """The send window and an empty window of the last `cap_window` s of deliveries."""
        n = max(1, int(round(self.cap_window / self.sample_period)))
        return NetworkState(sent=super().init().sent, delivered=WindowCount.empty(n))

    def transmit(self, state, send, t, key):
        del t
        state = self._push(state, send)
        if self.mode == "stochastic":
            rate = jnp.maximum(self.own_rate(state), 1e-9)
            delivered = send & (jax.random.uniform(key) < jnp.minimum(1.0, self.max_rate / rate))
        else:
            budget = self.max_rate * state.delivered.ring.shape[0] * self.sample_period
            delivered = send & (state.delivered.count < budget)
        return delivered, NetworkState(sent=state.sent, delivered=state.delivered.push(delivered))
