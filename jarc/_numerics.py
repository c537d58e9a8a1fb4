"""Gradient-safe elementary functions (the "double where" pattern)."""

import jax
import jax.numpy as jnp


def safe_sqrt(x):
    """$\\sqrt{\\max(x, 0)}$ whose gradient is finite everywhere (zero where $x \\le 0$).

    The inner `where` keeps the untaken branch away from $\\sqrt{0}$, whose derivative is
    infinite and would otherwise turn a zero cotangent into NaN.
    """
    positive = x > 0
    return jnp.where(positive, jnp.sqrt(jnp.where(positive, x, 1.0)), 0.0)


def safe_divide(numerator, denominator, fallback=0.0):
    """`numerator / denominator`, with `fallback` (and a zero gradient) where the denominator is 0."""
    nonzero = denominator != 0
    return jnp.where(nonzero, numerator / jnp.where(nonzero, denominator, 1.0), fallback)


@jax.custom_jvp
def straight_through(hard, soft):
    """Forward value `hard`, derivative that of `soft` (straight-through estimator).

    Used for quantisers: the simulation is exact, the gradient treats the quantiser as the
    identity. Its bias is at most one quantisation step per sample.
    """
    return hard


@straight_through.defjvp
def _straight_through_jvp(primals, tangents):
    hard, soft = primals
    _, dsoft = tangents
    return hard, dsoft


def quantize(x, step, low, high):
    """Round `x` to the grid `low + k * step` inside `[low, high]` (uniform ADC/DAC).

    Forward: exact quantiser with clipping. Backward: straight-through inside the range
    (derivative 1) and zero outside it (the clip is a real saturation).
    """
    clipped = jnp.clip(x, low, high)
    hard = low + jnp.round((clipped - low) / step) * step
    return straight_through(hard, clipped)
