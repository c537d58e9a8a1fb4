"""Paired comparisons of two designs on the same held-out members: bootstrap intervals of the
difference of a larger-is-worse metric's mean and CVaR."""

import numpy as np

from jarc.stats import cvar


def paired_difference(
    a, b, ok_a, ok_b, *, alpha: float = 0.9, resamples: int = 2000, confidence=0.95, seed=0
) -> dict:
    """Paired comparison of two designs on the same held-out members: design `a` minus design
    `b` of a larger-is-worse metric, for its mean and its CVaR at `alpha`, with percentile
    bootstrap intervals (members resampled with replacement, the same resample for both
    designs, so the members' common variation cancels).

    Only members that neither design failed enter (`pairs` says how many); failures are
    compared by their own counts and intervals, never by a frozen trajectory's metric.

    **Arguments:** `a`, `b` (shape `(n,)`, the metric per member), `ok_a`, `ok_b` (bool, shape
    `(n,)`), `alpha` (the CVaR level, in (0, 1)), `resamples` (>= 100), `confidence` (the
    interval's two-sided level), `seed` (the resampling's NumPy seed: same seed, same interval).

    **Returns:** a dict: `pairs`; `mean_difference`, `mean_ci_low`, `mean_ci_high`;
    `cvar_difference`, `cvar_ci_low`, `cvar_ci_high` (in the metric's unit; negative: `a` is
    better); `confidence`, `resamples`. The values are None when no member is shared (the
    CVaR's also when the pairs hold no tail of one member).
    """
    if not 0.0 < alpha < 1.0:
        raise ValueError(f"alpha must be in (0, 1) (CVaR level), got {alpha!r}")
    if isinstance(resamples, bool) or not isinstance(resamples, int) or resamples < 100:
        raise ValueError(f"resamples must be an integer >= 100, got {resamples!r}")
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    both = np.asarray(ok_a, dtype=bool) & np.asarray(ok_b, dtype=bool)
    a, b = a[both], b[both]
    out = {"pairs": int(both.sum()), "confidence": confidence, "resamples": resamples}
    names = (
        "mean_difference",
        "mean_ci_low",
        "mean_ci_high",
        "cvar_difference",
        "cvar_ci_low",
        "cvar_ci_high",
    )
    if len(a) == 0:
        return {**out, **dict.fromkeys(names)}
    rng = np.random.default_rng(seed)
    index = rng.integers(0, len(a), size=(resamples, len(a)))
    tail = 0.5 * (1.0 - confidence)
    low, high = 100.0 * tail, 100.0 * (1.0 - tail)
    mean_diffs = np.mean(a[index] - b[index], axis=1)
    out.update(
        mean_difference=float(np.mean(a - b)),
        mean_ci_low=float(np.percentile(mean_diffs, low)),
        mean_ci_high=float(np.percentile(mean_diffs, high)),
    )
    if (1.0 - alpha) * len(a) < 1.0 - 1e-9:  # no tail of one member: no CVaR to compare
        return {**out, "cvar_difference": None, "cvar_ci_low": None, "cvar_ci_high": None}
    cvar_diffs = np.array([cvar(a[i], alpha) - cvar(b[i], alpha) for i in index])
    return {
        **out,
        "cvar_difference": float(cvar(a, alpha) - cvar(b, alpha)),
        "cvar_ci_low": float(np.percentile(cvar_diffs, low)),
        "cvar_ci_high": float(np.percentile(cvar_diffs, high)),
    }
