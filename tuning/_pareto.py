"""Two-objective fronts: the non-dominated set of designs scored on two costs (both
minimised), its hypervolume, and the sweep that traces a front by tuning one design per
weight (`pareto_sweep`), for tracking-versus-communication trade-offs."""

import dataclasses
import pathlib
import time

import numpy as np

import jarc


def _points(points) -> np.ndarray:
    array = np.asarray(points, dtype=float)
    if array.ndim != 2 or array.shape[1] != 2:
        raise ValueError(
            f"points must have shape (n, 2) (two costs per design), got shape {array.shape}"
        )
    return array


def pareto_front(points) -> list[int]:
    """The indices of the designs no other design dominates, both costs minimised: point $i$ is
    dominated when some $j$ is no worse in both costs and better in one. A point with a
    non-finite cost (a failed design) is never on the front. Equal points are all kept.

    **Arguments:** `points` (shape `(n, 2)`, e.g. mean transmissions/s and mean $\\int z_1^2$).

    **Returns:** the front's indices in increasing order of the first cost (then the second).
    """
    array = _points(points)
    finite = np.all(np.isfinite(array), axis=1)
    keep = []
    for i in np.flatnonzero(finite):
        a = array[i]
        others = array[finite]
        dominated = np.any(np.all(others <= a, axis=1) & np.any(others < a, axis=1))
        if not dominated:
            keep.append(int(i))
    return sorted(keep, key=lambda i: (array[i, 0], array[i, 1]))


def hypervolume_2d(points, reference) -> float:
    """The area dominated by `points` and bounded by `reference`, both costs minimised: the
    measure of $\\{y : \\exists p,\\ p \\le y \\le r\\}$ (the 2-D hypervolume indicator).
    Points not strictly better than the reference in both costs add nothing; non-finite ones
    are ignored. In the costs' units multiplied (e.g. mm^2 s x 1/s).

    **Arguments:** `points` (shape `(n, 2)`), `reference` (two finite costs, e.g. 1.1x a
    baseline design's).

    **Returns:** the area (0.0 when no point is better than the reference in both costs).
    """
    array = _points(points)
    ref = np.asarray(reference, dtype=float)
    if ref.shape != (2,) or not np.all(np.isfinite(ref)):
        raise ValueError(f"reference must be two finite costs, got {reference!r}")
    inside = array[np.all(np.isfinite(array), axis=1) & np.all(array < ref, axis=1)]
    if len(inside) == 0:
        return 0.0
    front = inside[pareto_front(inside)]
    # sweep in increasing first cost: each front point adds the strip up to the next one's
    area, ceiling = 0.0, ref[1]
    for x, y in front:
        if y < ceiling:
            area += (ref[0] - x) * (ceiling - y)
            ceiling = y
    return float(area)


def dominates(a, b) -> bool:
    """Whether design `a` dominates design `b` (two costs each, minimised): no worse in both
    and better in at least one."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return bool(np.all(np.isfinite(a)) and np.all(a <= b) and np.any(a < b))


# --- the sweep ------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class ParetoResult:
    """What `pareto_sweep` found.

    **Fields:**

    - `axes`: the two held-out metrics (costs, both minimised), e.g. `("transmissions_per_s",
        "l2sq_mm2_s")`.
    - `baseline`: the problem's base design's point (`gains`, `<metric>_mean`, `<metric>_cvar90`
        of the set's metrics, `failure_fraction`).
    - `points`: one per weight, in increasing order: the point's keys plus `weight`,
        `paired_vs_paper` (`paired_difference` in both axes), `dominates_paper_beyond_intervals`,
        the run's `best_val_loss`, `start_val_loss`, `best_step`, `steps_taken`,
        `learning_rate`, `seconds`.
    - `non_dominated`, `distinct_front_points`, `dominating_the_paper`,
        `dominating_the_paper_beyond_intervals`: indices into `points` (the count for
        `distinct_front_points`: distinct at 6 significant digits).
    - `grid`: the threshold grid's `points` (each with its `gains`), its `non_dominated`
        indices (with their paired differences), `points_per_axis`, `gains` (the names).
    - `hypervolume`: `reference` (`reference_factor` x the paper design's coordinates),
        `tuned`, `grid`, `tuned_over_grid`.
    - `compared`: other designs' points on the same members (e.g. other controllers).
    - `results`: each weight's `TuneResult`; `timing`: seconds of the tunings, the grid, all.
    """

    axes: tuple[str, str]
    baseline: dict
    points: list
    non_dominated: list
    distinct_front_points: int
    dominating_the_paper: list
    dominating_the_paper_beyond_intervals: list
    grid: dict
    hypervolume: dict
    compared: dict
    results: list
    timing: dict

    def coordinates(self, rows=None) -> list[tuple[float, float]]:
        """The `(axes[0] mean, axes[1] mean)` of `rows` (default the tuned points)."""
        rows = self.points if rows is None else rows
        return [(r[f"{self.axes[0]}_mean"], r[f"{self.axes[1]}_mean"]) for r in rows]

    def to_json(self) -> dict:
        """Everything but the `TuneResult`s, as JSON values (`pareto.json`)."""
        out = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        out.pop("results")
        out["axes"] = list(self.axes)
        return out


def _beyond_intervals(paired: dict) -> bool:
    """Whether a design is better than the paper's in both coordinates beyond the paired
    intervals: each mean difference's whole interval below 0."""
    return all(p["mean_ci_high"] is not None and p["mean_ci_high"] < 0 for p in paired.values())


def pareto_sweep(
    problem,
    weights,
    objective_for,
    heldout,
    *,
    axes: tuple[str, str] = ("transmissions_per_s", "l2sq_mm2_s"),
    seed: int = 0,
    steps: int = 80,
    patience: int = 25,
    members: int = 8,
    validation_members: int = 16,
    learning_rate: float = 0.3,
    warm_start_rate: float = 1.0 / 3.0,
    estimator=None,
    checkpoints_dir=None,
    checkpoint_every: int = 5,
    resume: bool = False,
    grid_gains=(),
    grid_points: int = 8,
    compared: dict | None = None,
    reference_factor: float = 1.1,
    log=None,
) -> ParetoResult:
    """A two-cost front: one tuning run per weight, warm-started from its neighbour, beside a
    grid over some gains and other designs, all on the same held-out members.

    1. For each of `weights` in increasing order: `tune` of `problem` with the objective
       `objective_for(weight)`, from the previous weight's gains (the first from the
       problem's), at `learning_rate` (the first) or `warm_start_rate` x it (the rest: a fine
       adjustment from a neighbour's optimum, where Adam's first steps move every gain by about
       the rate), the estimator per gain the first run chose (`estimator`, default
       `tuning.Auto()`) kept for the rest; checkpoints per weight in
       `checkpoints_dir/weight-<w>` (`resume` continues them).
    2. The grid: `grid_points` values per gain of `grid_gains` (log-spaced over the space's
       bounds, the other gains at the problem's), every combination.
    3. Every design (the problem's own, each weight's, the grid's) on `heldout` (a
       `HeldoutSet`: members, key and scenario), and each `compared[label] = (scenario, gains,
       names)` on the same members under that scenario.
    4. The coordinates `(mean axes[0], mean axes[1])`, the tuned and the grid's non-dominated
       sets (`pareto_front`), their hypervolumes (`hypervolume_2d`) against `reference_factor`
       x the problem's design's coordinates, and the paired differences from the problem's
       design of every front point.

    `log` receives one line per weight. No printing, no files.

    **Returns:** a `ParetoResult`.
    """
    from ._compare import experiment_keys
    from ._gains import get_gain
    from ._loop import Checkpoints, tune
    from ._report import paired_difference
    from ._smoothing import Auto, PerCoordinate

    began = time.perf_counter()
    log = log or (lambda line: None)
    weights = sorted(set(float(w) for w in weights))
    if len(weights) < 2:
        raise ValueError(f"weights: a front needs at least 2 distinct weights, got {weights}")
    if grid_gains and (
        isinstance(grid_points, bool) or not isinstance(grid_points, int) or grid_points < 2
    ):
        raise ValueError(f"grid_points must be an integer >= 2, got {grid_points!r}")
    space = problem.space
    unknown = [n for n in grid_gains if n not in space.names]
    if unknown:
        raise ValueError(f"grid_gains: {unknown} are not gains of the space {space.names}")
    tuning_key, _ = experiment_keys(seed)
    metrics = heldout.metrics

    def run_on(scenario, gains):
        return jarc.montecarlo(
            scenario, heldout.uncertainty, gains, n=heldout.members, key=heldout.key, progress=False
        )

    def point_of(run, gains, names):
        s = run.summary
        return {
            "gains": {n: float(get_gain(gains, n)) for n in names},
            **{f"{m}_{k}": s[f"{m}_{k}"] for m in metrics for k in ("mean", "cvar90")},
            "failure_fraction": s["failure_fraction"],
        }

    paper_run = run_on(heldout.scenario, problem.base_gains)
    paper = point_of(paper_run, problem.base_gains, space.names)

    def versus_paper(run) -> dict:
        paired = {
            metric: paired_difference(
                run.metrics[metric],
                paper_run.metrics[metric],
                run.ok,
                paper_run.ok,
                seed=seed,
            )
            for metric in axes
        }
        return {
            "paired_vs_paper": paired,
            "dominates_paper_beyond_intervals": _beyond_intervals(paired),
        }

    points, results, tuning_seconds = [], [], 0.0
    current = problem
    estimator = Auto() if estimator is None else estimator
    rate = learning_rate
    for weight in weights:
        weighted = current.replace(objective=objective_for(weight))
        checkpoints = None
        if checkpoints_dir is not None:
            checkpoints = Checkpoints(
                pathlib.Path(checkpoints_dir) / f"weight-{weight:g}",
                every=checkpoint_every,
                resume=resume,
            )
        result = tune(
            weighted,
            steps=steps,
            members=members,
            validation_members=validation_members,
            key=tuning_key,
            learning_rate=rate,
            estimator=estimator,
            patience=patience,
            checkpoints=checkpoints,
        )
        results.append(result)
        tuning_seconds += result.wall_time
        current = problem.replace(base_gains=result.gains)  # the next weight's warm start
        pairs = getattr(estimator, "pairs", 8)
        sigma = getattr(estimator, "sigma", 0.05)
        estimator = PerCoordinate(result.estimator, pairs, sigma)
        run = run_on(heldout.scenario, result.gains)
        point = {
            "weight": weight,
            **point_of(run, result.gains, space.names),
            **versus_paper(run),
            "best_val_loss": result.best_val_loss,
            "start_val_loss": result.start_val_loss,
            "best_step": result.best_step,
            "steps_taken": len(result.history),
            "learning_rate": rate,
            "seconds": result.wall_time,
        }
        points.append(point)
        rate = learning_rate * warm_start_rate
        log(
            f"weight {weight:g}: {axes[1]} {point[f'{axes[1]}_mean']:.4g}, {axes[0]} "
            f"{point[f'{axes[0]}_mean']:.4g} ({result.wall_time:.0f} s)"
        )

    grid_start = time.perf_counter()
    grid, grid_runs = [], []
    if grid_gains:
        lower, upper = space.coordinate_bounds()
        z0 = np.asarray(problem.start)
        index = [space.names.index(n) for n in grid_gains]
        values = [np.linspace(lower[i], upper[i], grid_points) for i in index]
        for combo in np.array(np.meshgrid(*values, indexing="ij")).reshape(len(index), -1).T:
            z = z0.copy()
            z[index] = combo
            gains = problem.gains(z)
            grid_runs.append(run_on(heldout.scenario, gains))
            grid.append(point_of(grid_runs[-1], gains, tuple(grid_gains)))
    grid_seconds = time.perf_counter() - grid_start
    others = {
        label: point_of(run_on(scenario, gains), gains, names)
        for label, (scenario, gains, names) in (compared or {}).items()
    }

    def coordinates(rows):
        return [(r[f"{axes[0]}_mean"], r[f"{axes[1]}_mean"]) for r in rows]

    coords, grid_coords = coordinates(points), coordinates(grid)
    paper_xy = (paper[f"{axes[0]}_mean"], paper[f"{axes[1]}_mean"])
    reference = [reference_factor * v for v in paper_xy]
    front = pareto_front(coords)
    grid_front = pareto_front(grid_coords) if grid else []
    for i in grid_front:
        grid[i].update(versus_paper(grid_runs[i]))
    hv = hypervolume_2d(coords, reference)
    grid_hv = hypervolume_2d(grid_coords, reference) if grid else None
    distinct = len({(f"{x:.6g}", f"{y:.6g}") for x, y in (coords[i] for i in front)})
    return ParetoResult(
        axes=tuple(axes),
        baseline=paper,
        points=points,
        non_dominated=front,
        distinct_front_points=distinct,
        dominating_the_paper=[i for i in front if dominates(coords[i], paper_xy)],
        dominating_the_paper_beyond_intervals=[
            i for i in front if points[i]["dominates_paper_beyond_intervals"]
        ],
        grid={
            "points_per_axis": grid_points if grid else 0,
            "gains": list(grid_gains),
            "points": grid,
            "non_dominated": grid_front,
        },
        hypervolume={
            "reference": reference,
            "relative_to_paper": reference_factor,
            "tuned": hv,
            "grid": grid_hv,
            "tuned_over_grid": None if not grid_hv else hv / grid_hv,
        },
        compared=others,
        results=results,
        timing={
            "tuning_s": tuning_seconds,
            "grid_s": grid_seconds,
            "total_s": time.perf_counter() - began,
        },
    )


def plot_front(front: ParetoResult, *, title: str = "", labels: dict | None = None):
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
