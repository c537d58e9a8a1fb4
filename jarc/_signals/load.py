"""The external load force on the cylinder rod (seed 2), as the engine's exogenous input."""

import jax.numpy as jnp

from .._core.custom_types import Array, ScalarLike
from .._core.numerics import leaf
from .._core.validation import check_finite, check_nonnegative
from .base import AbstractExogenous


class LoadForce(AbstractExogenous):
    """External load $F(t) = F_0 + a\\sin(2\\pi f t)$ on the rod, N; the true-plant load
    (`docs/models/cylinder.md#12-parameters`, [A]) by default: $-50 + 20\\sin(\\pi t)$.

    It is an exogenous input (the entry of the plant input `u` after the valve command), not a
    plant parameter. Fields are leaves, so a batch can draw them (`jax.vmap`).

    **Fields:** `mean` $F_0$ (N), `amplitude` $a$ (N), `frequency` $f$ (Hz).
    """

    mean: ScalarLike = leaf(-50.0)  # N
    amplitude: ScalarLike = leaf(20.0)  # N
    frequency: ScalarLike = leaf(0.5)  # Hz

    def force(self, t) -> Array:
        """$F(t)$, N, vectorised over any shape of `t` (s)."""
        t = jnp.asarray(t, dtype=float)
        return self.mean + self.amplitude * jnp.sin(2.0 * jnp.pi * self.frequency * t)

    def inputs(self, t) -> Array:
        """`F(t)[..., None]`, N: the engine's exogenous-input hook."""
        return self.force(t)[..., None]

    def validate(self) -> None:
        """Raise `ValueError` for a non-finite mean or amplitude or a negative frequency."""
        check_finite("LoadForce.mean", self.mean, "N")
        check_finite("LoadForce.amplitude", self.amplitude, "N")
        check_nonnegative("LoadForce.frequency", self.frequency, "Hz")
