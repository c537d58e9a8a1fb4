"""A gradient estimator that needs no derivative of the simulator: antithetic Gaussian smoothing
of the exact loss, its check with the pathwise gradient against least-squares slopes, and the
per-coordinate choice between the two."""

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np

from ._estimators import _member_indices


ESTIMATORS = ("pathwise", "smoothed")
#: Every estimator a per-coordinate choice may name (`hybrid`, `tune`): the short-window
#: pathwise gradient (`Truncated`) and the inverse-variance blend (`Blend`) too.
ALL_ESTIMATORS = ("pathwise", "smoothed", "truncated", "blend")

# A slope below this (per unit of z) has no meaningful relative error.
_FLAT_SLOPE = 1e-12


def _as_key(key):
    return jax.random.key(key) if isinstance(key, int) else key


def _check_positive(name: str, value, unit: str) -> None:
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be a finite number > 0 ({unit}), got {value!r}")


def _scalar(loss):
    return lambda z, key, members: loss(z, key, members)[0]


def _perturbed_losses(loss, points, key, members):
    """The exact loss at every row of `points` (shape `(count, size)`) on the same members: one
    `jax.vmap` over the rows."""
    return jax.vmap(_scalar(loss), in_axes=(0, None, None))(points, key, members)


def _smoothed(loss, z, key, members, sigma, smoothing_key, pairs):
    eps = jax.random.normal(smoothing_key, (pairs, z.shape[0]), dtype=z.dtype)
    # the pairs' + and - points and z itself, one batch of 2 pairs + 1 rollouts per member
    points = jnp.concatenate([z[None, :] + sigma * eps, z[None, :] - sigma * eps, z[None, :]])
    values = _perturbed_losses(loss, points, key, members)
    up, down = values[:pairs], values[pairs : 2 * pairs]
    grad = jnp.sum((up - down)[:, None] * eps, axis=0) / (2.0 * sigma * pairs)
    return values[-1], grad


_smoothed_jit = jax.jit(_smoothed, static_argnames=("loss", "pairs"))


def smoothed_loss_and_grad(
    loss, z, key, members, *, pairs: int = 8, sigma: float = 0.05, smoothing_key
):
    """The loss at $z$ and the antithetic Gaussian-smoothing estimate of its gradient, from
    forward rollouts of the exact simulator only:

    $$\\hat g = \\frac{1}{2 \\sigma K} \\sum_{k=1}^{K} \\big(L(z + \\sigma \\epsilon_k) -
    L(z - \\sigma \\epsilon_k)\\big)\\, \\epsilon_k, \\qquad \\epsilon_k \\sim N(0, I),$$

    $K$ = `pairs`, in the space's coordinates (per unit of log gain for a gain in log
    coordinates, so $\\sigma$ = 0.05 perturbs a gain by ~5 %). Every evaluation uses the same
    members of `key` (common random numbers), so the members' noise cancels in each difference.

    **Bias:** $\\hat g$ is an unbiased estimate of the gradient of the *smoothed* loss
    $L_\\sigma(z) = E[L(z + \\sigma \\epsilon)]$, not of $L$: for a quadratic the two agree, in
    general they differ by $O(\\sigma^2)$ (third derivatives of $L$). It averages over kinks,
    quantisation steps and failure edges of width below ~$\\sigma$, where the pathwise gradient
    is biased or meaningless. Its variance falls as $1/K$ (for a linear loss $\\hat g$ has
    covariance $(g g^T + |g|^2 I)/K$); a constant loss gives exactly zero.

    **Cost:** 2 `pairs` + 1 forward rollouts per member (the pairs and $z$ itself), in one
    batch (`jax.vmap` over the perturbed points); no reverse pass, so no adjoint memory.

    **Arguments:** `loss` (`loss(z, key, members) -> (scalar, values)`, as from
    `tuning.make_loss`; compiled once per `loss` object and `pairs`), `z` (shape
    `(space.size,)`), `key` (a PRNG key or an integer seed: the Monte Carlo members), `members`
    (a batch size n or a 1-D array of member indices), `pairs` (the number $K$ of antithetic
    pairs, > 0), `sigma` (the smoothing scale in units of $z$, > 0), `smoothing_key` (a PRNG
    key or an integer seed for the $\\epsilon_k$, independent of the members').

    **Returns:** `(loss, grad)`: the exact loss at $z$ (a scalar) and $\\hat g$ (shape
    `(space.size,)`, per unit of $z$).

    **Raises:** `ValueError` for `pairs` < 1 or `sigma` <= 0.
    """
    if isinstance(pairs, bool) or not isinstance(pairs, int) or pairs < 1:
        raise ValueError(f"pairs must be an integer >= 1 (antithetic pairs), got {pairs!r}")
    _check_positive("sigma", sigma, "units of z: log gain for a gain in log coordinates")
    z = jnp.asarray(z)
    if z.ndim != 1:
        raise ValueError(f"z must be a 1-D tuning vector, got shape {z.shape}")
    return _smoothed_jit(
        loss,
        z,
        _as_key(key),
        _member_indices(members),
        jnp.asarray(sigma, dtype=z.dtype),
        _as_key(smoothing_key),
        pairs=pairs,
    )


def hybrid(choice, pathwise, smoothed, **others):
    """The gradient taking coordinate $j$ from the estimator `choice[j]` names: `"pathwise"`
    (from `pathwise`) or `"smoothed"` (from `smoothed`), e.g. `choice = choose(report)`; with
    `others`, also `"truncated"` (`truncated=`) and `"blend"` (`blend=`).

    **Arguments:** `choice` (a sequence of estimator names, one per coordinate), `pathwise`,
    `smoothed` (gradients of shape `(len(choice),)`, either None where `choice` does not name
    it), `others` (`truncated`, `blend`: gradients of the same shape).

    **Returns:** an array of shape `(len(choice),)`. Traceable in the gradients.
    """
    choice = tuple(choice)
    unknown = sorted({c for c in choice if c not in ALL_ESTIMATORS})
    if unknown:
        raise ValueError(
            f"choice must name {', '.join(repr(e) for e in ALL_ESTIMATORS)} per coordinate, "
            f"got {unknown}"
        )
    extra = sorted(set(others) - set(ALL_ESTIMATORS[2:]))
    if extra:
        raise ValueError(f"hybrid takes truncated= and blend= gradients, got {extra}")
    grads = {"pathwise": pathwise, "smoothed": smoothed, **others}
    missing = sorted({c for c in choice if grads.get(c) is None})
    if missing:
        raise ValueError(f"choice names {missing} but no such gradient was given")
    grads = {name: jnp.asarray(grads[name]) for name in set(choice)}
    for name, grad in grads.items():
        if grad.shape != (len(choice),):
            raise ValueError(
                f"choice has {len(choice)} coordinates but the {name} gradient has shape "
                f"{grad.shape}"
            )
    out = grads[choice[0]]
    for name, grad in grads.items():
        out = jnp.where(jnp.asarray([c == name for c in choice]), grad, out)
    return out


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
    e.g. `{"truncated": ..., "blend": ...}` from `truncated_loss_and_grad` and
    `blend_loss_and_grad`; default none).

    **Returns:** a dict with `names`, `loss` (at $z$), `windows`, `estimators` (the names
    checked), `pathwise` and `smoothed` (and each of `extra`: per coordinate, per unit of
    $z$), `slopes` (per coordinate, one per window),
    `relative_error` (`{estimator: per coordinate, one per window}`; inf against a zero
    slope), `passes` (per
    coordinate, the estimators that passed), `reasons` (per coordinate, `{estimator: why it
    failed}`). `choose(report)` turns it into a per-coordinate choice.
    """
    if isinstance(points, bool) or not isinstance(points, int) or points < 2:
        raise ValueError(f"points must be an integer >= 2 (offsets per window), got {points!r}")
    windows = tuple(windows)
    if not windows:
        raise ValueError("windows must hold at least one half-width (units of z)")
    for window in windows:
        _check_positive("each window", window, "half-width in units of z")
    _check_positive("tolerance", tolerance, "relative error")
    key = _as_key(key)
    indices = _member_indices(members)
    z = jnp.asarray(z)
    size = z.shape[0]
    names = [f"z[{j}]" for j in range(size)] if names is None else list(names)
    if len(names) != size:
        raise ValueError(f"names has {len(names)} entries for a z of {size} coordinates")

    value, pathwise = jax.jit(jax.value_and_grad(_scalar(loss)))(z, key, indices)
    _, smoothed = smoothed_loss_and_grad(
        loss, z, key, indices, pairs=pairs, sigma=sigma, smoothing_key=smoothing_key
    )
    # rows: coordinate j, window w, offset t -> z + t e_j
    offsets = np.stack([np.linspace(-w, w, points) for w in windows])  # (windows, points)
    eye = np.eye(size)
    shifts = eye[:, None, None, :] * offsets[None, :, :, None]  # (size, windows, points, size)
    rows = z[None, :] + jnp.asarray(shifts.reshape(-1, size), dtype=z.dtype)
    sampled = jax.jit(_perturbed_losses, static_argnums=0)(loss, rows, key, indices)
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
    it). Feed it to `hybrid`."""
    return tuple(next((e for e in prefer if e in p), fallback) for p in report["passes"])


# --- the estimator a tuning run uses -----------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Pathwise:
    """The pathwise gradient: reverse mode through the rollouts' discrete adjoint
    (`loss_and_grad`), one reverse pass per member. Exact for the batch where the loss is
    smooth; biased at kinks, quantisation steps and failure edges."""

    def choice(self, names) -> tuple[str, ...]:
        return ("pathwise",) * len(names)


@dataclasses.dataclass(frozen=True)
class Smoothed:
    """Antithetic Gaussian smoothing of the exact loss (`smoothed_loss_and_grad`): `pairs`
    antithetic pairs (>= 1) at scale `sigma` (> 0, units of $z$: log gain for a gain in log
    coordinates), 2 `pairs` + 1 forward rollouts per member, the perturbations of step $t$
    drawn from the step's own key."""

    pairs: int = 8
    sigma: float = 0.05

    def __post_init__(self):
        if isinstance(self.pairs, bool) or not isinstance(self.pairs, int) or self.pairs < 1:
            raise ValueError(
                f"Smoothed.pairs must be an integer >= 1 (antithetic pairs), got {self.pairs!r}"
            )
        _check_positive(
            "Smoothed.sigma", self.sigma, "smoothing scale in units of z: log gain for a log gain"
        )

    def choice(self, names) -> tuple[str, ...]:
        return ("smoothed",) * len(names)


@dataclasses.dataclass(frozen=True)
class PerCoordinate:
    """One estimator per coordinate (`hybrid`): `estimators[j]` is `"pathwise"` or
    `"smoothed"` for gain $j$; the smoothed ones with `pairs` and `sigma` as `Smoothed`."""

    estimators: tuple[str, ...]
    pairs: int = 8
    sigma: float = 0.05

    def __post_init__(self):
        object.__setattr__(self, "estimators", tuple(self.estimators))
        unknown = sorted({e for e in self.estimators if e not in ESTIMATORS})
        if unknown or not self.estimators:
            raise ValueError(
                f"PerCoordinate.estimators names 'pathwise' or 'smoothed' per coordinate, got "
                f"{self.estimators!r}"
            )
        Smoothed(self.pairs, self.sigma)  # the same checks

    def choice(self, names) -> tuple[str, ...]:
        if len(self.estimators) != len(names):
            raise ValueError(
                f"PerCoordinate names {len(self.estimators)} estimators for the {len(names)} "
                f"gains {tuple(names)}: give one per gain"
            )
        return self.estimators


def _check_window(owner: str, window) -> None:
    if isinstance(window, bool) or not isinstance(window, (int, float)):
        raise ValueError(f"{owner}.window must be a number of seconds, got {window!r}")
    _check_positive(f"{owner}.window", window, "s, a whole number of controller samples")


@dataclasses.dataclass(frozen=True)
class Truncated:
    """The short-window pathwise gradient (`tuning.truncate`): reverse mode through the
    rollouts with the carried state's tangent cut every `window` seconds (> 0, a whole number
    of the controller's samples; the adjoint's `window`), one reverse pass per member as
    `Pathwise`. Bounded where the pathwise tangent explodes; biased by the paths through the
    state across window boundaries, small where the loop forgets its state within a
    window."""

    window: float = 0.05

    def __post_init__(self):
        _check_window("Truncated", self.window)

    def choice(self, names) -> tuple[str, ...]:
        return ("truncated",) * len(names)


@dataclasses.dataclass(frozen=True)
class Blend:
    """The inverse-variance blend per coordinate of the pathwise and the smoothed gradient
    (`tuning.blend`, `tuning.blend_loss_and_grad`), the variances measured at every step on
    its members: the pathwise estimate's weight is $v^s / (v^p + v^s)$, cut to 0 where the two
    differ by more than `confidence` (> 0) standard deviations. `pairs` (>= 2) and `sigma` as
    `Smoothed`; `window` (s, or None): blend the truncated gradient (`Truncated`) instead of
    the full pathwise one. One reverse pass plus 2 `pairs` forward rollouts per member."""

    pairs: int = 8
    sigma: float = 0.05
    confidence: float = 3.0
    window: float | None = None

    def __post_init__(self):
        Smoothed(self.pairs, self.sigma)
        if self.pairs < 2:
            raise ValueError(
                f"Blend.pairs must be an integer >= 2 (the smoothed estimate's variance needs "
                f"two pairs), got {self.pairs!r}"
            )
        _check_positive("Blend.confidence", self.confidence, "standard deviations")
        if self.window is not None:
            _check_window("Blend", self.window)

    def choice(self, names) -> tuple[str, ...]:
        return ("blend",) * len(names)


@dataclasses.dataclass(frozen=True)
class Auto:
    """The estimator per coordinate chosen by `check_estimators` at the start of a run, on
    the validation members (`choose`: pathwise where it passes, smoothed elsewhere); `pairs`,
    `sigma` as `Smoothed`, `windows`, `points`, `tolerance` as `check_estimators`. The report
    is kept in `TuneResult.estimator_report`.

    With `window` (s, or None: default), the truncated gradient (`Truncated(window)`) is
    checked too and taken where the pathwise gradient fails and it passes; with `blend`
    (default False), a coordinate where nothing first-order passes takes the blend
    (`Blend(pairs, sigma, confidence, window)`, checked and reported too) instead of the
    smoothed estimate alone."""

    pairs: int = 8
    sigma: float = 0.05
    windows: tuple[float, ...] = (0.05, 0.2)
    points: int = 5
    tolerance: float = 0.2
    window: float | None = None
    blend: bool = False
    confidence: float = 3.0

    def __post_init__(self):
        Smoothed(self.pairs, self.sigma)
        object.__setattr__(self, "windows", tuple(self.windows))
        if self.window is not None:
            _check_window("Auto", self.window)
        if not isinstance(self.blend, bool):
            raise ValueError(f"Auto.blend must be True or False, got {self.blend!r}")
        if self.blend:
            Blend(self.pairs, self.sigma, self.confidence, self.window)


#: What `tune(estimator=...)` accepts.
AbstractEstimator = Pathwise | Smoothed | PerCoordinate | Truncated | Blend | Auto
