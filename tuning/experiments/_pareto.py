"""Two-objective fronts: the non-dominated set of designs scored on two costs (both
minimised), its hypervolume, and the sweep that traces a front by tuning one design per
weight (`pareto_sweep`), for tracking-versus-communication trade-offs."""

import dataclasses
import pathlib
import time

import numpy as np

import jarc

from .._core import get_gain
from ..estimators import Auto
from ..search import Checkpoints, tune
from ._heldout import experiment_keys
from ._paired import paired_difference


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
    began = time.perf_counter()
    log = log or (lambda line: None)
    weights = sorted(set(float(w) for w in weights))
    if len(weights) < 2:
        raise ValueError(f"weights: a front needs at least 2 distinct weights, got {weights}")
    if grid_gains and (
        isinstance(grid_points, bool) or not isinstance(grid_points, int) or grid_points < 2
    ):
        raise ValueError(f"grid_points must be an integer >= 2, got {grid_points!r}")
    unknown = [n for n in grid_gains if n not in problem.space.names]
    if unknown:
        raise ValueError(f"grid_gains: {unknown} are not gains of the space {problem.space.names}")
    scorer = _Scorer(heldout, axes, seed, problem)
    runs = dict(
        steps=steps,
        members=members,
        validation_members=validation_members,
        key=experiment_keys(seed)[0],
        patience=patience,
    )
    files = (checkpoints_dir, checkpoint_every, resume)
    rates = (learning_rate, warm_start_rate)
    points, results = _sweep(
        problem, weights, objective_for, scorer, runs, rates, estimator, files, log
    )
    grid_start = time.perf_counter()
    grid, grid_runs = _grid(problem, grid_gains, grid_points, scorer)
    grid_seconds = time.perf_counter() - grid_start
    others = {
        label: scorer.point(scorer.run(scenario, gains), gains, names)
        for label, (scenario, gains, names) in (compared or {}).items()
    }
    timing = {
        "tuning_s": sum(r.wall_time for r in results),
        "grid_s": grid_seconds,
        "total_s": None,
    }
    front = _front(scorer, points, grid, grid_runs, grid_gains, grid_points, reference_factor)
    timing["total_s"] = time.perf_counter() - began
    return ParetoResult(compared=others, results=results, timing=timing, **front)


class _Scorer:
    """A front's held-out scoring: every design on the same members of `heldout`, its point
    (the axes' means and CVaRs, the failures) and its paired differences from the problem's
    design."""

    def __init__(self, heldout, axes, seed, problem):
        self.heldout, self.axes, self.seed = heldout, tuple(axes), seed
        self.paper_run = self.run(heldout.scenario, problem.base_gains)
        self.paper = self.point(self.paper_run, problem.base_gains, problem.space.names)

    def run(self, scenario, gains):
        held = self.heldout
        return jarc.montecarlo(
            scenario, held.uncertainty, gains, n=held.members, key=held.key, progress=False
        )

    def point(self, run, gains, names) -> dict:
        s = run.summary
        metrics = self.heldout.metrics
        return {
            "gains": {n: float(get_gain(gains, n)) for n in names},
            **{f"{m}_{k}": s[f"{m}_{k}"] for m in metrics for k in ("mean", "cvar90")},
            "failure_fraction": s["failure_fraction"],
        }

    def versus_paper(self, run) -> dict:
        paper = self.paper_run
        paired = {
            metric: paired_difference(
                run.metrics[metric], paper.metrics[metric], run.ok, paper.ok, seed=self.seed
            )
            for metric in self.axes
        }
        return {
            "paired_vs_paper": paired,
            "dominates_paper_beyond_intervals": _beyond_intervals(paired),
        }

    def coordinates(self, rows) -> list:
        return [(r[f"{self.axes[0]}_mean"], r[f"{self.axes[1]}_mean"]) for r in rows]


def _sweep(problem, weights, objective_for, scorer, runs, rates, estimator, files, log):
    """One `tune` per weight in increasing order, warm-started from the previous weight's
    gains, the first run's estimator (resolved) kept for the rest: `(points, results)`."""
    directory, every, resume = files
    learning_rate, warm_start_rate = rates
    points, results = [], []
    current = problem
    estimator = Auto() if estimator is None else estimator
    rate = learning_rate
    x, y = scorer.axes
    for weight in weights:
        checkpoints = None
        if directory is not None:
            where = pathlib.Path(directory) / f"weight-{weight:g}"
            checkpoints = Checkpoints(where, every=every, resume=resume)
        result = tune(
            current.replace(objective=objective_for(weight)),
            learning_rate=rate,
            estimator=estimator,
            checkpoints=checkpoints,
            **runs,
        )
        results.append(result)
        current = problem.replace(base_gains=result.gains)  # the next weight's warm start
        estimator = result.estimator  # the first run's choice, resolved, kept for the rest
        run = scorer.run(scorer.heldout.scenario, result.gains)
        point = {
            "weight": weight,
            **scorer.point(run, result.gains, problem.space.names),
            **scorer.versus_paper(run),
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
            f"weight {weight:g}: {y} {point[f'{y}_mean']:.4g}, {x} {point[f'{x}_mean']:.4g} "
            f"({result.wall_time:.0f} s)"
        )
    return points, results


def _grid(problem, grid_gains, grid_points, scorer):
    """`grid_points` values per gain of `grid_gains` (over the space's bounds, the others at
    the problem's), every combination scored: `(points, runs)`."""
    grid, grid_runs = [], []
    if not grid_gains:
        return grid, grid_runs
    space = problem.space
    lower, upper = space.coordinate_bounds()
    z0 = np.asarray(problem.start)
    index = [space.names.index(n) for n in grid_gains]
    values = [np.linspace(lower[i], upper[i], grid_points) for i in index]
    for combo in np.array(np.meshgrid(*values, indexing="ij")).reshape(len(index), -1).T:
        z = z0.copy()
        z[index] = combo
        gains = problem.gains(z)
        grid_runs.append(scorer.run(scorer.heldout.scenario, gains))
        grid.append(scorer.point(grid_runs[-1], gains, tuple(grid_gains)))
    return grid, grid_runs


def _front(scorer, points, grid, grid_runs, grid_gains, grid_points, reference_factor) -> dict:
    """The fronts of the tuned points and of the grid, their hypervolumes and the paired
    differences of the grid's front points: `ParetoResult`'s fields but `compared`,
    `results`, `timing`."""
    paper = scorer.paper
    coords, grid_coords = scorer.coordinates(points), scorer.coordinates(grid)
    paper_xy = scorer.coordinates([paper])[0]
    reference = [reference_factor * v for v in paper_xy]
    front = pareto_front(coords)
    grid_front = pareto_front(grid_coords) if grid else []
    for i in grid_front:
        grid[i].update(scorer.versus_paper(grid_runs[i]))
    hv = hypervolume_2d(coords, reference)
    grid_hv = hypervolume_2d(grid_coords, reference) if grid else None
    distinct = len({(f"{x:.6g}", f"{y:.6g}") for x, y in (coords[i] for i in front)})
    return dict(
        axes=scorer.axes,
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
    )
