"""The estimators' check: the pathwise and the smoothed gradient (and any other estimate)
against least-squares slopes of the exact loss, coordinate by coordinate, and the
per-coordinate choice it supports."""

import math

import jax
import jax.numpy as jnp
import numpy as np

from .._core import as_key, check_int, check_positive, member_indices
from ._smoothed import perturbed_losses, smoothed_loss_and_grad


# A slope below this (per unit of z) has no meaningful relative error.
_FLAT_SLOPE = 1e-12


def _relative_error(estimate: float, slope: float) -> float:
    if abs(slope) < _FLAT_SLOPE:  # undefined: 0 where the estimate is flat too
        return 0.0 if abs(estimate) < _FLAT_SLOPE else math.inf
    return abs(estimate - slope) / abs(slope)


def _least_squares_slope(offsets, values):
    centred = offsets - np.mean(offsets)
    return float(np.sum(centred * (values - np.mean(values))) / np.sum(centred**2))


def check_estimators(
    loss,
    z,
    key,
    members,
    *,
    windows=(0.05, 0.2),
    points: int = 5,
    tolerance: float = 0.2,
    pairs: int = 8,
    sigma: float = 0.05,
    smoothing_key=0,
    names=None,
    extra=None,
) -> dict:
    """Check the pathwise and the smoothed gradient against the least-squares slope of the
    exact loss, coordinate by coordinate, on the same members.

    For coordinate $j$ and each window $w$, the exact loss is sampled at `points` equally spaced
    offsets in $[-w, w]$ along $e_j$ (space coordinates: $w$ = 0.05 is a ~5 % change of a gain
    in log coordinates), and the slope of the least-squares line through them is the
    reference; unlike a two-point difference it averages the sensor's quantisation steps.
    An estimator passes coordinate $j$ when its relative error $|g_j - s| / |s|$ is at most
    `tolerance` at every window. The smaller window measures the local slope, the larger one
    what a step of the optimiser sees; when the two slopes disagree the loss is curved or
    rough at that scale and no estimator can pass both. All offsets of all coordinates and
    windows run in one batch.

    **Arguments:** `loss`, `z`, `key`, `members` as in `smoothed_loss_and_grad`; `windows`
    (half-widths > 0, units of $z$), `points` (>= 2 offsets per window), `tolerance` (relative
    error, default 0.2), `pairs`, `sigma`, `smoothing_key` (for the smoothed estimate),
    `names` (one per coordinate, e.g. `space.names`; default `z[0]`, `z[1]`, ...), `extra`
    (further estimates at $z$ on the same members to check the same way, `{name: gradient}`,
    e.g. `{"truncated": ..., "blend": ...}` from `tuning.estimators.Pathwise(window=W)` and `tuning.estimators.Blend()`; default none).

    **Returns:** a dict with `names`, `loss` (at $z$), `windows`, `estimators` (the names
    checked), `pathwise` and `smoothed` (and each of `extra`: per coordinate, per unit of
    $z$), `slopes` (per coordinate, one per window),
    `relative_error` (`{estimator: per coordinate, one per window}`; inf against a zero
    slope), `passes` (per
    coordinate, the estimators that passed), `reasons` (per coordinate, `{estimator: why it
    failed}`). `choose(report)` turns it into a per-coordinate choice.
    """
    check_int("points", points, 2, "offsets per window")
    windows = tuple(windows)
    if not windows:
        raise ValueError("windows must hold at least one half-width (units of z)")
    for window in windows:
        check_positive("each window", window, "half-width in units of z")
    check_positive("tolerance", tolerance, "relative error")
    key = as_key(key)
    indices = member_indices(members)
    z = jnp.asarray(z)
    size = z.shape[0]
    names = [f"z[{j}]" for j in range(size)] if names is None else list(names)
    if len(names) != size:
        raise ValueError(f"names has {len(names)} entries for a z of {size} coordinates")

    value, pathwise = jax.jit(jax.value_and_grad(lambda z, k, m: loss(z, k, m)[0]))(z, key, indices)
    _, smoothed = smoothed_loss_and_grad(
        loss, z, key, indices, pairs=pairs, sigma=sigma, smoothing_key=smoothing_key
    )
    # rows: coordinate j, window w, offset t -> z + t e_j
    offsets = np.stack([np.linspace(-w, w, points) for w in windows])  # (windows, points)
    eye = np.eye(size)
    shifts = eye[:, None, None, :] * offsets[None, :, :, None]  # (size, windows, points, size)
    rows = z[None, :] + jnp.asarray(shifts.reshape(-1, size), dtype=z.dtype)
    sampled = jax.jit(perturbed_losses, static_argnums=0)(loss, rows, key, indices)
    sampled = np.asarray(sampled).reshape(size, len(windows), points)

    estimates = {"pathwise": np.asarray(pathwise), "smoothed": np.asarray(smoothed)}
    for name, grad in (extra or {}).items():
        if name in estimates:
            raise ValueError(f"extra: {name!r} is checked already; name the estimate otherwise")
        grad = np.asarray(grad, dtype=float)
        if grad.shape != (size,):
            raise ValueError(f"extra: the {name} gradient has shape {grad.shape}, not ({size},)")
        estimates[name] = grad
    checked = tuple(estimates)
    slopes, errors, passes, reasons = [], {e: [] for e in checked}, [], []
    for j in range(size):
        slope_j = [_least_squares_slope(offsets[i], sampled[j, i]) for i in range(len(windows))]
        slopes.append(slope_j)
        passed, why = [], {}
        for estimator in checked:
            g = float(estimates[estimator][j])
            error_j = [_relative_error(g, s) for s in slope_j]
            errors[estimator].append(error_j)
            problems = []
            for w, s, e in zip(windows, slope_j, error_j):
                if not np.isfinite(g):
                    problems = [f"the estimate is not finite ({g})"]
                    break
                if abs(s) < _FLAT_SLOPE and e > tolerance:
                    problems.append(
                        f"the loss is flat at window {w:g} (slope {s:.3g}) but the estimate is "
                        f"{g:.4g}: quantised or piecewise constant at that scale"
                    )
                elif e > tolerance:
                    problems.append(
                        f"{g:.4g} against the slope {s:.4g} at window {w:g}: relative error "
                        f"{e:.2g} > {tolerance:g}"
                    )
            if problems:
                why[estimator] = "; ".join(problems)
            else:
                passed.append(estimator)
        passes.append(passed)
        reasons.append(why)
    return {
        "names": names,
        "loss": float(value),
        "windows": list(windows),
        "estimators": list(checked),
        **{name: [float(g) for g in estimates[name]] for name in checked},
        "slopes": slopes,
        "relative_error": errors,
        "passes": passes,
        "reasons": reasons,
    }


def choose(report, *, prefer=("pathwise", "truncated"), fallback="smoothed") -> tuple[str, ...]:
    """The estimator per coordinate from a `check_estimators` report: the first of `prefer`
    that passed there (default `"pathwise"`, exact for the batch and one reverse pass, then
    `"truncated"` where it was checked), else `fallback` (default `"smoothed"`, also where
    nothing passed: the smoothed estimate at least follows the loss at the scale $\\sigma$;
    `"blend"` weighs the pathwise estimate in per step by its variance instead of dropping
    it). `tuning.estimators.Auto` turns the names into estimators."""
    return tuple(next((e for e in prefer if e in p), fallback) for p in report["passes"])
