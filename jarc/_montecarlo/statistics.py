"""Statistics of a batched Monte Carlo robustness run.

A run gives, per controller, one row per member: metric values, `ok` (False where the rollout
diverged), the failure time and the uncertain parameters drawn for the member. A failed member's
metrics are values of a frozen trajectory, so every statistic here is taken over the ok members
only; the failed ones are counted, and their rate gets a Wilson interval.

NumPy only (these run after the simulation, on host arrays) and deterministic. Every metric is
read as "larger is worse".
"""

import math
import operator
import statistics as _stdlib_statistics
from collections.abc import Mapping, Sequence

import jax
import jax.numpy as jnp
import numpy as np


# Relative slack on the CVaR tail size (1 - alpha) n: 0.1 * 10 is 0.9999999999999998 in floats,
# and is meant as one member.
_TAIL_SLACK = 1e-9


def _count(name: str, value, unit: str) -> int:
    """`value` as a Python int (bools refused), else a ValueError naming field, value and unit."""
    try:
        count = None if isinstance(value, bool | np.bool_) else operator.index(value)
    except TypeError:
        count = None
    if count is None:
        raise ValueError(f"{name} must be an integer, got {value!r} {unit}")
    return count


def _open_unit(name: str, value, unit: str) -> float:
    """`value` as a float in the open interval (0, 1), else a ValueError."""
    try:
        number = float(value)
    except (TypeError, ValueError):
        number = math.nan
    if isinstance(value, bool | np.bool_) or not 0.0 < number < 1.0:
        raise ValueError(f"{name} must lie in (0, 1), got {value!r} {unit}")
    return number


def _ok_mask(ok) -> np.ndarray:
    """`ok` as a 1-D boolean array of at least one member."""
    arr = np.asarray(ok)
    if arr.ndim != 1 or arr.shape[0] < 1:
        raise ValueError(f"ok must be a 1-D array of at least one member, got shape {arr.shape}")
    if arr.dtype != np.bool_:
        raise ValueError(f"ok must be a boolean array (True = the member ran), got {arr.dtype}")
    return arr


def _member_values(name: str, values, n: int) -> np.ndarray:
    """`values` as a float array of shape (n,), one entry per member."""
    arr = np.asarray(values, dtype=float)
    if arr.shape != (n,):
        raise ValueError(f"{name} must hold one value per member, shape ({n},), got {arr.shape}")
    return arr


def _finite_on_ok(name: str, values: np.ndarray, ok: np.ndarray) -> None:
    """A non-finite value of an ok member would poison every statistic: refuse it."""
    bad = np.flatnonzero(ok & ~np.isfinite(values))
    if bad.size:
        raise ValueError(
            f"{name} must be finite on the ok members, got {values[bad[:5]].tolist()} at "
            f"member(s) {bad[:5].tolist()}{' ...' if bad.size > 5 else ''}"
        )


def _percent_label(level: float) -> str:
    """0.9 -> "90", 0.975 -> "97.5" (the suffix of `p90`, `cvar97.5`)."""
    return format(round(100.0 * level, 6), "g")


def wilson_interval(failures: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval of a failure probability from `failures` failed members of `n`.

    With $\\hat p = k/n$ and $z$ the two-sided standard-normal quantile of `confidence`,

    $$\\frac{\\hat p + z^2/(2n)}{1 + z^2/n} \\pm \\frac{z}{1 + z^2/n}
    \\sqrt{\\frac{\\hat p(1-\\hat p)}{n} + \\frac{z^2}{4n^2}}$$

    (Wilson 1927; `scipy.stats.binomtest(k, n).proportion_ci(method="wilson")`). Unlike the
    normal (Wald) interval it stays inside [0, 1] and does not collapse at $k = 0$: with zero
    failures the observed rate 0 is no measurement, only `high` says something (the failure
    probability is below it at this confidence) and `low` is exactly 0. Likewise `high` is
    exactly 1 when every member failed.

    **Arguments:**

    - `failures`: number of failed members, an integer in [0, n].
    - `n`: number of members, an integer >= 1.
    - `confidence`: two-sided confidence level, in (0, 1).

    **Returns:**

    `(low, high)`, probabilities as Python floats.

    **Raises:**

    `ValueError` naming the field, the value and the unit for a bad input.
    """
    n = _count("n", n, "members")
    if n < 1:
        raise ValueError(f"n must be an integer >= 1, got {n} members")
    failures = _count("failures", failures, "members")
    if not 0 <= failures <= n:
        raise ValueError(f"failures must lie in [0, n] = [0, {n}], got {failures} members")
    confidence = _open_unit("confidence", confidence, "(probability)")
    z = _stdlib_statistics.NormalDist().inv_cdf(0.5 + 0.5 * confidence)
    rate = failures / n
    shrink = 1.0 + z * z / n
    centre = (rate + z * z / (2 * n)) / shrink
    half_width = z / shrink * math.sqrt(rate * (1.0 - rate) / n + z * z / (4 * n * n))
    # At k = 0 (k = n) centre and half-width agree analytically; round-off must not leave a
    # 1e-18 lower bound (an upper bound just below 1).
    low = 0.0 if failures == 0 else max(0.0, centre - half_width)
    high = 1.0 if failures == n else min(1.0, centre + half_width)
    return low, high


def cvar_tail(n: int, alpha: float) -> tuple[int, float]:
    """The tail of the empirical CVaR of `n` members at level `alpha` (`cvar`): $m = (1 -
    \\alpha) n$ members, as its whole part $\\lfloor m \\rfloor$ (the largest values that count
    fully) and the fraction $m - \\lfloor m \\rfloor$ the next one is weighted by. A tail within
    1e-9 of a whole number counts as whole (0.9 * 20 is 17.999999999999996 in floats), so the
    NumPy `cvar` and a JAX one (`tuning.cvar`, through `jax.lax.top_k`) split alike.

    **Returns:** `(whole, fraction)`, `whole` an int in [1, n], `fraction` in [0, 1).

    **Raises:** `ValueError` for `alpha` outside (0, 1) or a tail of fewer than one member.
    """
    alpha = _open_unit("alpha", alpha, "(probability level)")
    tail = (1.0 - alpha) * n
    if tail < 1.0 - _TAIL_SLACK:
        raise ValueError(
            f"the CVaR tail (1 - alpha) * n must hold at least one member, got (1 - {alpha}) * "
            f"{n} = {tail:.6g} members; use alpha <= {1.0 - 1.0 / n:.6g} or at least "
            f"{math.ceil(1.0 / (1.0 - alpha) - _TAIL_SLACK)} members"
        )
    whole = min(n, math.floor(tail + _TAIL_SLACK))
    fraction = tail - whole
    if fraction < _TAIL_SLACK * max(1.0, tail):
        fraction = 0.0
    return whole, fraction


def cvar(x, alpha: float = 0.9):
    """Conditional value at risk of a "larger is worse" sample: the mean of its worst
    $(1 - \\alpha)$ tail. One definition for the Monte Carlo's reports and the tuner's risk.

    Defined on the empirical distribution of the sample in the Rockafellar-Uryasev form

    $$\\mathrm{CVaR}_\\alpha = v + \\frac{1}{(1-\\alpha) n} \\sum_i (x_i - v)^+,$$

    with $v$ the lower $\\alpha$-quantile (value at risk: the smallest $x_i$ with at least
    $\\alpha n$ members at or below it). For $x_{(1)} \\le \\dots \\le x_{(n)}$ and a tail of
    $m = (1-\\alpha) n$ members this is the mean of the $\\lfloor m \\rfloor$ largest values
    with the next one weighted by the fraction $m - \\lfloor m \\rfloor$:

    $$\\mathrm{CVaR}_\\alpha = \\frac{1}{m}\\Big(\\sum_{i > n - \\lfloor m \\rfloor} x_{(i)} +
    (m - \\lfloor m \\rfloor)\\, x_{(n - \\lfloor m \\rfloor)}\\Big).$$

    When $m$ is whole it is the plain mean of the $m$ largest values (n = 20, alpha = 0.9: the
    mean of the two largest). It is continuous in `alpha` and does not depend on a quantile
    interpolation rule. (Rockafellar & Uryasev, "Conditional value-at-risk for general loss
    distributions", J. Banking & Finance 26, 2002.)

    A JAX array or tracer is reduced in JAX (`jax.lax.top_k`: traceable, differentiable, its
    gradient reaching the tail's members only; a tuner's risk over a batch); anything else in
    NumPy float64 (a report's statistic, a Python float). The two agree to round-off.

    **Arguments:**

    - `x`: the sample, a 1-D array (same unit as the result); finite where it is concrete.
    - `alpha`: the level, a Python float in (0, 1); the tail holds the worst `1 - alpha` of the
        sample.

    **Returns:** the CVaR in the unit of `x`: a Python float for a NumPy sample, a JAX scalar
    for a JAX one.

    **Raises:** `ValueError` for `alpha` outside (0, 1), an empty or non-1-D sample, a concrete
    non-finite sample, or a tail of fewer than one member ($(1-\\alpha) n < 1$: e.g. fewer than
    10 members at alpha = 0.9).
    """
    alpha = _open_unit("alpha", alpha, "(probability level)")
    traced = isinstance(x, jax.Array | jax.core.Tracer)
    shape = np.shape(x)
    if len(shape) != 1 or shape[0] < 1:
        raise ValueError(f"x must be a 1-D sample of at least one member, got shape {shape}")
    whole, fraction = cvar_tail(shape[0], alpha)
    if traced:
        if not isinstance(x, jax.core.Tracer) and not bool(jnp.all(jnp.isfinite(x))):
            raise ValueError(f"x must be finite, got {x}")
        top, _ = jax.lax.top_k(x, whole + (1 if fraction > 0.0 else 0))
        total = jnp.sum(top[:whole])
        if fraction > 0.0:
            total = total + fraction * top[whole]
        return total / (whole + fraction)
    values = np.asarray(x, dtype=float)
    if not np.all(np.isfinite(values)):
        raise ValueError(f"x must be finite, got non-finite values {values[~np.isfinite(values)]}")
    n = values.size
    ordered = np.sort(values)
    total = float(np.sum(ordered[n - whole :]))
    if fraction > 0.0:
        total += fraction * float(ordered[n - whole - 1])
    return total / (whole + fraction)


def _failure_note(failures: int, n: int, low: float, high: float, confidence: float) -> str:
    level = f"{_percent_label(confidence)}%"
    if failures == 0:
        return (
            f"0 of {n} members failed: an upper bound only, the failure probability is below "
            f"{high:.3g} (Wilson {level}); 0 is not a measured rate"
        )
    return (
        f"{failures} of {n} members failed ({failures / n:.3g}); Wilson {level} interval "
        f"[{low:.3g}, {high:.3g}]"
    )


def summarize(
    metrics: Mapping[str, np.ndarray],
    ok,
    *,
    quantiles: Sequence[float] = (0.5, 0.9, 0.99),
    cvar_level: float = 0.9,
    confidence: float = 0.95,
) -> dict:
    """Summary of one controller's Monte Carlo run: the failure rate with its Wilson interval and,
    per metric, statistics over the ok members only.

    A failed member (`ok` False) enters the failure count and nothing else: its metric values
    (a frozen trajectory's, possibly 0 or huge) never move a statistic.

    **Arguments:**

    - `metrics`: metric name -> array of shape (n,), one value per member (finite on the ok
        members; anything on the failed ones).
    - `ok`: boolean array of shape (n,), False where the member diverged.
    - `quantiles`: levels in (0, 1) reported as `<metric>_p50`, `<metric>_p90`, ... (NumPy's
        default linear interpolation between order statistics).
    - `cvar_level`: the level of `<metric>_cvar90` (the suffix follows the level), see
        `cvar`.
    - `confidence`: the two-sided level of the Wilson interval.

    **Returns:**

    A flat, JSON-ready dict (Python ints, floats, bools, strings and None; never NaN):

    - `n`, `failures`, `ok_count`; `failure_fraction`; `failure_ci_low`, `failure_ci_high`
        (`wilson_interval`), `failure_confidence`; `failure_upper_bound_only` (True with zero
        failures: then only `failure_ci_high` is informative) and `failure_note` (the same in
        words).
    - per metric: `<metric>_count` (the ok members), `<metric>_mean`, `<metric>_p50`,
        `<metric>_p90`, `<metric>_p99`, `<metric>_cvar90`, `<metric>_max`, `<metric>_min`, and
        `<metric>_note`: None when every value is there, else why some are None (every member
        failed: all of them; an ok sample too small for the CVaR tail: the CVaR).

    **Raises:**

    `ValueError` for mismatched shapes, a non-boolean `ok`, a non-finite value of an ok member,
    or a level outside (0, 1).
    """
    ok = _ok_mask(ok)
    n = ok.shape[0]
    levels = [_open_unit("quantiles", q, "(probability level)") for q in quantiles]
    cvar_level = _open_unit("cvar_level", cvar_level, "(probability level)")
    failures = int(n - np.count_nonzero(ok))
    low, high = wilson_interval(failures, n, confidence)
    summary: dict = {
        "n": n,
        "failures": failures,
        "ok_count": n - failures,
        "failure_fraction": failures / n,
        "failure_ci_low": low,
        "failure_ci_high": high,
        "failure_confidence": float(confidence),
        "failure_upper_bound_only": failures == 0,
        "failure_note": _failure_note(failures, n, low, high, float(confidence)),
    }
    cvar_key = f"cvar{_percent_label(cvar_level)}"
    for name, raw in metrics.items():
        values = _member_values(f"metrics[{name!r}]", raw, n)
        _finite_on_ok(f"metrics[{name!r}]", values, ok)
        sample = values[ok]
        count = int(sample.size)
        stats: dict = {"count": count, "mean": None}
        stats.update({f"p{_percent_label(q)}": None for q in levels})
        stats.update({cvar_key: None, "max": None, "min": None, "note": None})
        if count == 0:
            stats["note"] = f"every one of the {n} members failed: no ok member to summarise"
        else:
            stats["mean"] = float(np.mean(sample))
            for q in levels:
                stats[f"p{_percent_label(q)}"] = float(np.quantile(sample, q))
            stats["max"] = float(np.max(sample))
            stats["min"] = float(np.min(sample))
            if (1.0 - cvar_level) * count >= 1.0 - _TAIL_SLACK:
                stats[cvar_key] = cvar(sample, cvar_level)
            else:
                stats["note"] = (
                    f"{cvar_key} needs at least {math.ceil(1.0 / (1.0 - cvar_level) - _TAIL_SLACK)}"
                    f" ok members for a tail of one member, got {count}"
                )
        summary.update({f"{name}_{key}": value for key, value in stats.items()})
    return summary


def _draw_arrays(draws: Mapping[str, np.ndarray], n: int) -> dict[str, np.ndarray]:
    return {name: _member_values(f"draws[{name!r}]", value, n) for name, value in draws.items()}


def worst_members(
    metric_values,
    ok,
    draws: Mapping[str, np.ndarray],
    k: int = 5,
    *,
    failure_time=None,
    failures_first: bool = True,
) -> list[dict]:
    """The `k` worst members of a run for one metric ("larger is worse"), with the draws that
    produced them.

    Failed members come first when `failures_first` (earliest failure first where
    `failure_time` is given, else by index), then the ok members by decreasing metric value
    (ties by index); with `failures_first=False` the ok members come first and the failed ones
    after them. A failed member's metric value is never reported or compared.

    **Arguments:**

    - `metric_values`: array of shape (n,), one value per member.
    - `ok`: boolean array of shape (n,), False where the member diverged.
    - `draws`: parameter name -> array of shape (n,): the uncertain parameters of each member.
    - `k`: how many members, an integer >= 1 (all n when k > n).
    - `failure_time`: optional array of shape (n,), s (inf where ok).
    - `failures_first`: rank the failed members as the worst.

    **Returns:**

    A list of at most `k` dicts, worst first, each with `rank` (1 = worst), `index` (the member's
    row), `ok`, `value` (the metric; None for a failed member), `failure_time` (s; None for an
    ok member or when not given) and `draws` (name -> the member's value), JSON-ready.
    """
    ok = _ok_mask(ok)
    n = ok.shape[0]
    values = _member_values("metric_values", metric_values, n)
    _finite_on_ok("metric_values", values, ok)
    parameters = _draw_arrays(draws, n)
    k = _count("k", k, "members")
    if k < 1:
        raise ValueError(f"k must be an integer >= 1, got {k} members")
    times = None if failure_time is None else _member_values("failure_time", failure_time, n)
    index = np.arange(n)
    failed = index[~ok]
    if times is not None:
        failed = failed[np.argsort(times[failed], kind="stable")]
    passed = index[ok]
    passed = passed[np.argsort(-values[passed], kind="stable")]
    order = np.concatenate([failed, passed] if failures_first else [passed, failed])
    ranked = []
    for rank, member in enumerate(order[:k], start=1):
        member = int(member)
        member_ok = bool(ok[member])
        time = None if member_ok or times is None else float(times[member])
        ranked.append(
            {
                "rank": rank,
                "index": member,
                "ok": member_ok,
                "value": float(values[member]) if member_ok else None,
                "failure_time": time,
                "draws": {name: float(p[member]) for name, p in parameters.items()},
            }
        )
    return ranked


def _average_ranks(x: np.ndarray) -> np.ndarray:
    """Ranks 1..n with ties sharing their average rank (as `scipy.stats.rankdata`)."""
    order = np.argsort(x, kind="stable")
    ranks = np.empty(x.size)
    ranks[order] = np.arange(1, x.size + 1)
    _, group, counts = np.unique(x, return_inverse=True, return_counts=True)
    sums = np.bincount(group, weights=ranks)
    return sums[group] / counts[group]


def _spearman(x: np.ndarray, y: np.ndarray) -> float:
    """Spearman rank correlation; 0 when either sample is constant or has < 3 members."""
    if x.size < 3:
        return 0.0
    rx, ry = _average_ranks(x), _average_ranks(y)
    rx, ry = rx - rx.mean(), ry - ry.mean()
    denominator = math.sqrt(float(np.sum(rx * rx) * np.sum(ry * ry)))
    if denominator == 0.0:
        return 0.0
    return float(np.sum(rx * ry)) / denominator


def _failure_rate_split(x: np.ndarray, ok: np.ndarray) -> float:
    """Failure rate of the members above the median of `x` minus that of those below (members
    at the median in neither); 0 when a half is empty."""
    median = np.median(x)
    upper, lower = x > median, x < median
    if not upper.any() or not lower.any():
        return 0.0
    return float(np.mean(~ok[upper]) - np.mean(~ok[lower]))


def parameter_importance(metric_values, ok, draws: Mapping[str, np.ndarray]) -> list[tuple]:
    """A simple ranking of which uncertain parameters matter most for one metric and for the
    failures (e.g. to pick the two axes of `plot_failure_map`).

    The score of parameter $p$ is

    $$|\\rho_S(p, \\text{metric})| + |r_{\\text{fail}}(p > \\tilde p) -
    r_{\\text{fail}}(p < \\tilde p)|,$$

    the absolute Spearman rank correlation between the parameter and the metric over the ok
    members (0 with fewer than 3 of them or a constant sample), plus the absolute difference in
    failure rate between the members above and below the parameter's median $\\tilde p$ over
    all members. Each term lies in [0, 1], the score in [0, 2]. It is a screening heuristic,
    not a variance-based sensitivity index: it sees monotone effects only, and with rare
    failures their term stays small (at most twice the failure fraction).

    **Arguments:**

    - `metric_values`: array of shape (n,), one value per member.
    - `ok`: boolean array of shape (n,), False where the member diverged.
    - `draws`: parameter name -> array of shape (n,).

    **Returns:**

    `[(name, score), ...]`, most important first (ties by name), scores as Python floats.
    """
    ok = _ok_mask(ok)
    n = ok.shape[0]
    values = _member_values("metric_values", metric_values, n)
    _finite_on_ok("metric_values", values, ok)
    parameters = _draw_arrays(draws, n)
    for name, p in parameters.items():
        if not np.all(np.isfinite(p)):
            raise ValueError(f"draws[{name!r}] must be finite, got {p[~np.isfinite(p)][:5]}")
    scores = [
        (
            name,
            abs(_spearman(p[ok], values[ok])) + abs(_failure_rate_split(p, ok)),
        )
        for name, p in parameters.items()
    ]
    return sorted(scores, key=lambda item: (-item[1], item[0]))


__all__ = ["cvar", "parameter_importance", "summarize", "wilson_interval", "worst_members"]
