"""Trace-time input checks: a bad value raises `ValueError` naming the field, the value and the unit.

Checks run on concrete values only. Under `jit`/`vmap` the leaves are tracers and are skipped: a
traced batch is never killed by an exception; a diverging member is flagged by the engine instead.
"""

import math

import jax
import numpy as np


def _concrete(value):
    """The value as a numpy array, or None when it is a tracer (inside jit/vmap/grad)."""
    if isinstance(value, jax.core.Tracer):
        return None
    try:
        return np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        return None


def _describe(arr: np.ndarray) -> str:
    if arr.ndim == 0:
        return repr(float(arr))
    return np.array2string(arr, precision=6, threshold=8)


def check_finite(name: str, value, unit: str) -> None:
    """Raise if any entry of `value` is NaN or infinite."""
    arr = _concrete(value)
    if arr is not None and not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {_describe(arr)} {unit}")


def check_positive(name: str, value, unit: str) -> None:
    """Raise if any entry of `value` is not a finite number > 0."""
    arr = _concrete(value)
    if arr is None:
        return
    check_finite(name, arr, unit)
    if not np.all(arr > 0):
        raise ValueError(f"{name} must be > 0, got {_describe(arr)} {unit}")


def check_nonnegative(name: str, value, unit: str) -> None:
    """Raise if any entry of `value` is not a finite number >= 0."""
    arr = _concrete(value)
    if arr is None:
        return
    check_finite(name, arr, unit)
    if not np.all(arr >= 0):
        raise ValueError(f"{name} must be >= 0, got {_describe(arr)} {unit}")


def check_in_range(name: str, value, low: float, high: float, unit: str) -> None:
    """Raise unless `low <= value <= high` (closed interval) everywhere."""
    arr = _concrete(value)
    if arr is None:
        return
    check_finite(name, arr, unit)
    if not np.all((arr >= low) & (arr <= high)):
        raise ValueError(f"{name} must lie in [{low}, {high}] {unit}, got {_describe(arr)} {unit}")


def check_tree_finite(name: str, tree, unit: str = "") -> None:
    """Raise if any leaf of `tree` holds NaN or inf; the message names the offending field path."""
    leaves = jax.tree_util.tree_flatten_with_path(tree)[0]
    for path, leaf in leaves:
        arr = _concrete(leaf)
        if arr is not None and not np.all(np.isfinite(arr)):
            field = name + jax.tree_util.keystr(path)
            raise ValueError(f"{field} must be finite, got {_describe(arr)} {unit}".rstrip())


#: The most controller samples one rollout may have: 2^31 - 1, the largest loop length and
#: array index XLA takes (a 12-day run at 2 kHz; far beyond any memory the record needs).
MAX_SAMPLES = 2**31 - 1


def num_samples(horizon: float, sample_rate: float) -> int:
    """Number of controller samples in `horizon` (s) at `sample_rate` (Hz); raise `ValueError`
    unless it is a whole number (to 1e-9)."""
    check_positive("sample_rate", sample_rate, "Hz")
    check_positive("horizon", horizon, "s")
    n = float(horizon) * float(sample_rate)
    if not n <= MAX_SAMPLES:
        raise ValueError(
            f"horizon x sample_rate must be at most {MAX_SAMPLES:.0e} samples (a rollout's "
            f"time axis), got horizon={horizon} s at sample_rate={sample_rate} Hz: {n:.3g} "
            "samples"
        )
    if not math.isclose(n, round(n), rel_tol=0.0, abs_tol=1e-9 * max(1.0, n)):
        raise ValueError(
            f"horizon must be a whole number of sample periods: horizon={horizon} s at "
            f"sample_rate={sample_rate} Hz gives {n} samples"
        )
    return int(round(n))
