"""Measurement chain and current driver between plant and controller (seed 1,
`docs/models/quarter_car.md#7-sensors-and-driver`)."""

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from .._core.custom_types import Array, Float, ScalarLike
from .._core.numerics import leaf, quantize
from .._core.validation import check_nonnegative, check_positive


class SensorChain(eqx.Module):
    """Sensors: first-order lag, additive noise, ADC quantisation, each switchable.

    Channel $i$ measures plant state `channels[i]`. With `lag=True` each channel runs through
    $1/(s/\\omega_d + 1)$, $\\omega_d = 2\\pi\\,$`lag_frequency` ("500 Hz first order system",
    seed 1, Section 3), integrated together with the plant; the noise sample $n_k$ (drawn from
    the rollout's key, std `noise_std`) is held at the lag input over each sample period, so the
    lag band-limits it. With `lag=False` the noise is added at the sample. With `quantize=True`
    the sample is rounded to `bits` over `[-full_scale, full_scale]` (straight-through gradient).

    Defaults are `SensorChain.quarter_car()`; the noise levels and ranges are ours
    (`docs/models/quarter_car.md#7-sensors-and-driver`), since the paper only says "noise at the
    level present in our experiment".
    """

    channels: tuple[int, ...] = eqx.field(static=True)
    names: tuple[str, ...] = eqx.field(static=True)
    noise_std: Float[Array, " channels"]
    full_scale: Float[Array, " channels"]
    lag_frequency: ScalarLike = leaf(500.0)  # Hz
    bits: int = eqx.field(static=True, default=12)
    lag: bool = eqx.field(static=True, default=True)
    noise: bool = eqx.field(static=True, default=True)
    quantize: bool = eqx.field(static=True, default=True)

    @classmethod
    def quarter_car(cls, *, lag=True, noise=True, quantize=True, **kwargs) -> "SensorChain":
        """X (4 states) and F_a: noise 1e-4 m, 2e-3 m/s, 1e-4 m, 2e-3 m/s, 2 N; 12-bit ADC over
        +-0.1 m, +-2 m/s, +-0.1 m, +-2 m/s, +-5000 N."""
        return cls(
            channels=(0, 1, 2, 3, 4),
            names=(
                "tyre_deflection",
                "wheel_velocity",
                "suspension_deflection",
                "body_velocity",
                "actuator_force",
            ),
            noise_std=np.array([1e-4, 2e-3, 1e-4, 2e-3, 2.0]),
            full_scale=np.array([0.1, 2.0, 0.1, 2.0, 5000.0]),
            lag=lag,
            noise=noise,
            quantize=quantize,
            **kwargs,
        )

    @classmethod
    def ideal(
        cls, channels: tuple[int, ...], names: tuple[str, ...] | None = None
    ) -> "SensorChain":
        """Perfect sampling of the given states: no lag, no noise, no quantisation."""
        n = len(channels)
        return cls(
            channels=tuple(channels),
            names=tuple(names or (f"y{i}" for i in channels)),
            noise_std=np.zeros(n),
            full_scale=np.full(n, np.inf),
            lag=False,
            noise=False,
            quantize=False,
        )

    @property
    def num_lag_states(self) -> int:
        return len(self.channels) if self.lag else 0

    def validate(self) -> None:
        check_nonnegative("SensorChain.noise_std", self.noise_std, "(channel units)")
        if self.lag:
            check_positive("SensorChain.lag_frequency", self.lag_frequency, "Hz")
        if self.quantize:
            check_positive("SensorChain.full_scale", self.full_scale, "(channel units)")
            if self.bits < 1:
                raise ValueError(f"SensorChain.bits must be >= 1, got {self.bits} bits")

    def lag_vector_field(self, plant_state, lag_state, noise_sample):
        """$\\dot z = \\omega_d(y_{channels} + n_k - z)$."""
        w = 2.0 * jnp.pi * self.lag_frequency
        target = plant_state[jnp.array(self.channels)] + noise_sample
        return w * (target - lag_state)

    def sample(self, plant_state, lag_state, noise_sample):
        """The controller's measurement at a sample instant."""
        if self.lag:
            raw = lag_state
        else:
            raw = plant_state[jnp.array(self.channels)] + noise_sample
        if self.quantize:
            step = 2.0 * self.full_scale / (2**self.bits - 1)
            raw = quantize(raw, step, -self.full_scale, self.full_scale)
        return raw


class CurrentDriver(eqx.Module):
    """Saturation and DAC between the controller and the valve.

    $|i| \\le$ `limit` (seed 1: 30 mA, Section 3) and, with `dac=True`, rounding to `bits` over
    `[-limit, limit]` (12-bit DAC, `docs/models/quarter_car.md#7-sensors-and-driver`). The
    saturation is exact (zero gradient when saturated); the DAC rounding has a straight-through
    gradient.
    """

    limit: ScalarLike = leaf(0.030)  # A
    bits: int = eqx.field(static=True, default=12)
    saturate: bool = eqx.field(static=True, default=True)
    dac: bool = eqx.field(static=True, default=True)

    def __check_init__(self):
        if self.dac and not self.saturate:
            raise ValueError(
                "CurrentDriver: dac=True saturates at the DAC range; pass dac=False with "
                "saturate=False for an unlimited current"
            )

    def validate(self) -> None:
        check_positive("CurrentDriver.limit", self.limit, "A")

    def __call__(self, command):
        """The current reaching the valve, A."""
        if self.dac:
            step = 2.0 * self.limit / (2**self.bits - 1)
            return quantize(command, step, -self.limit, self.limit)
        if self.saturate:
            return jnp.clip(command, -self.limit, self.limit)
        return command
