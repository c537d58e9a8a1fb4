"""Gradient-safe elementary functions (the "double where" pattern) and the leaf fields with their
units."""

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .units import UNIT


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


def as_leaf(value):
    """Python numbers (and lists of them) become float64 numpy arrays; arrays and tracers pass
    through.

    Equinox's filters (`eqx.filter_jit`, `eqx.filter_grad`, `eqx.partition(..., eqx.is_array)`)
    treat a Python float field as static structure: it would recompile on change and get no
    gradient. A numpy array is an array leaf for every filter, and its dtype is resolved by JAX
    at trace time (float64 under `jax_enable_x64`, float32 otherwise), as a Python float's is.
    """
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return np.asarray(value, dtype=float)
    if isinstance(value, (list, tuple)):
        return np.asarray(value, dtype=float)
    return value


def leaf(default=dataclasses.MISSING, *, unit: str | tuple[str, ...] | None = None):
    """A numeric `eqx.Module` field that is always an array leaf (see `as_leaf`).

    `unit` declares the field's unit once, in the field's metadata, where `jarc.extend.unit_of` reads
    it (and the tuner, the gains' files and the checks' messages from it): SI text such as
    `"N^2/s"`, `"-"` for a dimensionless number, or one unit per entry of an array field.
    """
    metadata = {} if unit is None else {UNIT: unit}
    if default is dataclasses.MISSING:
        return eqx.field(converter=as_leaf, metadata=metadata)
    return eqx.field(default=default, converter=as_leaf, metadata=metadata)


def unit_field(unit: str | tuple[str, ...], **kwargs):
    """`eqx.field(**kwargs)` with `unit` in the field's metadata, as `leaf(unit=...)` stores it,
    for a field `leaf` does not fit (an array field with its own converter or default
    factory)."""
    return eqx.field(metadata={UNIT: unit}, **kwargs)
