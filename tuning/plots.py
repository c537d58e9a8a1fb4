"""The figures of tuning runs: a run's loss per step, anytime curves, time responses before
and after, a two-cost front. Each returns `(fig, axes)`; nothing is saved or shown."""

import math

import numpy as np

import jarc


def plot_loss(history: list, start_val_loss: float, searches: dict | None = None):
    """Training and validation loss per step of a `tune` run, and the best validation loss
    so far of each baseline search against its evaluations (`searches`: name ->
    `tuning.RunResult` of a black-box search, drawn on a twin axis). Returns `(fig, ax)`."""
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


def plot_front(front, *, title: str = "", labels: dict | None = None):
    """The front on log-log axes: the grid's points and front, the tuned points (annotated with
    their weights) and front, the problem's design, the compared designs and the hypervolume's
    reference point. `labels`: optional legend names (`paper`, `grid`, a compared design's
    label). Returns
    `(fig, ax)`."""
    import matplotlib.pyplot as plt

    labels = {"paper": "paper design", "grid": "grid", **(labels or {})}
    coords = front.coordinates()
    grid_coords = front.coordinates(front.grid["points"])
    x_name, y_name = front.axes
    paper_xy = (front.baseline[f"{x_name}_mean"], front.baseline[f"{y_name}_mean"])
    fig, ax = plt.subplots(figsize=(6.5, 4.8))
    if grid_coords:
        side = front.grid["points_per_axis"]
        ax.plot(*zip(*grid_coords), ".", color="0.75", label=f"{side}x{side} {labels['grid']}")
        ordered = [grid_coords[i] for i in front.grid["non_dominated"]]
        ax.step(*zip(*ordered), where="post", color="0.45", ls="--", label="grid front")
    ax.plot(*zip(*coords), "o", color="C0", alpha=0.4, label="tuned, one per weight")
    ordered = [coords[i] for i in front.non_dominated]
    ax.step(*zip(*ordered), "-o", where="post", color="C0", label="tuned front")
    for point, (x, y) in zip(front.points, coords):
        ax.annotate(f"{point['weight']:g}", (x, y), textcoords="offset points", xytext=(4, 4))
    ax.plot(*paper_xy, "s", color="C3", label=labels["paper"])
    for (label, row), marker in zip(front.compared.items(), "^vD<>p"):
        ax.plot(
            row[f"{x_name}_mean"], row[f"{y_name}_mean"], marker, label=labels.get(label, label)
        )
    ax.plot(*front.hypervolume["reference"], "x", color="k", label="hypervolume reference")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel(f"mean {x_name} (held-out)")
    ax.set_ylabel(f"mean {y_name} (held-out)")
    ax.legend(fontsize=7)
    ax.set_title(title)
    fig.tight_layout()
    return fig, ax


__all__ = ["plot_anytime", "plot_before_after", "plot_front", "plot_loss"]
