"""Held-out comparisons of tuned designs: paired bootstrap intervals, the figures and the files
of a comparison."""

import json
import math

import numpy as np

import jarc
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


def plot_loss(history: list, start_val_loss: float, searches: dict | None = None):
    """Training and validation loss per step of a `tune` run, and the best validation loss
    so far of each baseline search against its evaluations (`searches`: name ->
    `SearchResult`, drawn on a twin axis). Returns `(fig, ax)`."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.5), constrained_layout=True)
    train = [(r["step"], r["loss"]) for r in history if not r["skipped"]]
    validation = [(0, start_val_loss)] + [
        (r["step"], r["val_loss"]) for r in history if r["val_loss"] is not None
    ]
    if train:
        ax.plot(*zip(*train), "o-", ms=3, label="training (the step's batch, before its update)")
    ax.plot(*zip(*validation), "s-", ms=3, label="validation (fixed members, after the update)")
    ax.set_xlabel("gradient step")
    ax.set_ylabel("loss")
    finite = [v for _, v in validation if math.isfinite(v)]
    if finite and max(finite) > 20 * min(finite) > 0:
        ax.set_yscale("log")
    handles, labels = ax.get_legend_handles_labels()
    if searches:
        twin = ax.twiny()
        for i, (name, search) in enumerate(searches.items()):
            best = [
                (h["evaluation"], h["best_loss"])
                for h in search.history
                if math.isfinite(h["best_loss"])
            ]
            if best:
                twin.step(
                    *zip(*best),
                    where="post",
                    ls="--",
                    color=f"C{i + 2}",
                    label=f"{name}: best validation (top axis: evaluations)",
                )
        twin.set_xlabel("baseline evaluation")
        more_handles, more_labels = twin.get_legend_handles_labels()
        handles, labels = handles + more_handles, labels + more_labels
    ax.set_title("jarc tune: loss")
    ax.grid(True, alpha=0.3)
    # one legend for both axes, where it hides the fewest points
    ax.legend(handles, labels, loc="best", fontsize=8, framealpha=0.85)
    return fig, ax


def plot_anytime(curves: dict, *, title: str = "best validation loss against wall time"):
    """Anytime curves: each search's best validation loss against wall seconds.

    **Arguments:** `curves`: `{search: [[seconds, best], ...]}` (one run, e.g.
    `Comparison.anytime`) or `{search: [curve, curve, ...]}` (several seeds: each seed's curve
    drawn thin and their median on a common time grid thick). Returns `(fig, ax)`."""
    import matplotlib.pyplot as plt

    def runs_of(value):
        if value and isinstance(value[0][0], int | float):
            return [np.asarray(value, dtype=float)]
        return [np.asarray(r, dtype=float) for r in value if len(r)]

    fig, ax = plt.subplots(figsize=(7, 4.5), constrained_layout=True)
    finite = []
    for i, (name, value) in enumerate(curves.items()):
        runs = runs_of(value)
        if not runs:
            continue
        color, many = f"C{i}", len(runs) > 1
        for r in runs:
            ax.step(
                r[:, 0],
                r[:, 1],
                where="post",
                color=color,
                alpha=0.3 if many else 1.0,
                lw=0.8 if many else 1.5,
                label=None if many else name,
            )
            finite += [v for v in r[:, 1] if np.isfinite(v)]
        if many:
            start = max(min(r[0, 0] for r in runs), 1e-3)
            grid = np.geomspace(start, max(r[-1, 0] for r in runs), 200)
            values = np.array([np.interp(grid, r[:, 0], r[:, 1], left=np.nan) for r in runs])
            ax.plot(
                grid,
                np.nanmedian(values, axis=0),
                color=color,
                lw=2.2,
                label=f"{name} (median of {len(runs)} seeds)",
            )
    ax.set_xscale("log")
    if finite and max(finite) > 20 * min(finite) > 0:
        ax.set_yscale("log")
    ax.set_xlabel("wall seconds (compilation included)")
    ax.set_ylabel("best validation loss so far")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    ax.set_title(title)
    return fig, ax


def plot_before_after(rollouts: dict, title: str):
    """The force-tracking error $F_a - F_d'$ over time of each design on the same runs
    (`rollouts`: panel title -> {design: `jarc.Rollout`}), one panel per run. Returns
    `(fig, axes)`."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(
        len(rollouts), 1, figsize=(8, 2.8 * len(rollouts)), squeeze=False, constrained_layout=True
    )
    for ax, (panel, runs) in zip(axes[:, 0], rollouts.items()):
        for design, rollout in runs.items():
            error = np.asarray(jarc.force_error(rollout))
            std = float(np.std(error))
            ax.plot(np.asarray(rollout.ts), error, lw=0.8, label=f"{design} (std {std:.1f} N)")
        ax.set_title(panel)
        ax.set_ylabel("F_a - F_d' (N)")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper right")
    axes[-1, 0].set_xlabel("t (s)")
    fig.suptitle(title)
    return fig, axes


def save_comparison(out, comparison, *, metric: str, unit: str, extra: dict | None = None) -> list:
    """Write a `Comparison`'s files to the directory `out` (created when needed):

    - `gains.json`: the tuned gains with the paper's values, units and bounds (`save_gains`);
    - `history.jsonl`: one line per gradient step (`TuneResult.history`);
    - `summary.json`: `extra` (the problem's own description) then `Comparison.to_json()`;
    - `samples.npz`: every member of every held-out set of every design
      (`baseline/...` for the paper's design, `<design>/<set>/...` beyond the main set);
    - `loss.png` (`plot_loss`), `anytime.png` (`plot_anytime` of the comparison's curves) and
      `heldout_ecdf.png` (the ECDF of `metric`, in `unit`, on the main held-out set,
      `jarc.plots.plot_ecdf`).

    **Returns:** the paths written.
    """
    import pathlib

    import matplotlib.pyplot as plt

    from jarc.io import write_json
    from jarc.plots import plot_ecdf

    from ._io import save_gains

    out = pathlib.Path(out)
    out.mkdir(parents=True, exist_ok=True)
    result, problem = comparison.result, comparison.problem
    main = comparison.sets[0].name if comparison.sets else None
    written = [save_gains(out / "gains.json", result.gains, problem.space, problem.base_gains)]
    with open(out / "history.jsonl", "w") as f:
        for record in result.history:
            f.write(json.dumps(record) + "\n")
    written.append(out / "history.jsonl")
    written.append(write_json(out / "summary.json", {**(extra or {}), **comparison.to_json()}))
    np.savez(
        out / "samples.npz",
        **{
            f"{label if label != 'paper' else 'baseline'}{'' if name == main else '/' + name}/{k}": v
            for label, sets in comparison.runs.items()
            for name, run in sets.items()
            for k, v in run.samples().items()
        },
    )
    written.append(out / "samples.npz")
    fig, _ = plot_loss(result.history, result.start_val_loss, comparison.searches)
    fig.savefig(out / "loss.png", dpi=110)
    plt.close(fig)
    written.append(out / "loss.png")
    fig, _ = plot_anytime(comparison.anytime)
    fig.savefig(out / "anytime.png", dpi=110)
    plt.close(fig)
    written.append(out / "anytime.png")
    if comparison.sets:
        fig, _ = plot_ecdf(
            {
                f"{label} gains": {"ok": sets[main].ok, **sets[main].metrics}
                for label, sets in comparison.runs.items()
            },
            metric,
            unit=unit,
        )
        fig.savefig(out / "heldout_ecdf.png", dpi=110)
        plt.close(fig)
        written.append(out / "heldout_ecdf.png")
    return written
