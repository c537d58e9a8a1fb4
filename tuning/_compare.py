"""Comparing designs: the screen, the gradient run, the baseline searches at equal wall time,
the held-out sets every design is scored on, and the paired differences between designs, as
one library call (`compare_designs`) that returns a `Comparison`."""

import dataclasses
import math
import time
from collections.abc import Callable, Sequence

import jax
import numpy as np

import jarc

from ._baselines import SearchResult, cma_search, grid_search, random_search
from ._gains import get_gain
from ._loop import Checkpoints, TuneResult, tune, validation_loss
from ._problem import Problem
from ._refine import LevenbergMarquardt, refine
from ._report import paired_difference
from ._smoothing import AbstractEstimator, Pathwise


#: The baseline searches `compare_designs` knows.
BASELINES = ("random", "cma", "grid")
#: The statistics of every held-out metric in a design's summary row.
STATISTICS = ("mean", "p90", "cvar90", "max")


def experiment_keys(seed: int):
    """The two root keys of an experiment of integer `seed`: `(tuning_key, heldout_key)`,
    disjoint by construction (`jax.random.split(jax.random.key(seed))`). `compare_designs`
    tunes and validates on the first; give the held-out sets keys of the second (as
    `tuning.quarter_car_heldout_sets` and `tuning.cylinder_heldout_sets` do)."""
    tuning_key, heldout_key = jax.random.split(jax.random.key(seed))
    return tuning_key, heldout_key


@dataclasses.dataclass(frozen=True)
class HeldoutSet:
    """Members every design is scored on after the search, with a key of their own.

    **Fields:**

    - `name`: the set's name (`runs[design][name]`, `paired[name]`).
    - `scenario`, `uncertainty`: the `jarc.Scenario` and the `jarc.Uncertainty` it draws from.
    - `members`: members (>= 1); `key`: their key (member $i$ is `fold_in(key, i)`).
    - `metrics`: the metrics reported as `<prefix><metric>_<stat>` (`STATISTICS`).
    - `prefix`: the summary keys' prefix (`""` for the main set).
    - `paired`: the metrics whose tuned-minus-other differences are reported
        (`paired_difference` on the members both designs kept).
    - `limits`: `{metric: limit}`: the fraction of members that did not fail and meet every
        limit (`<=`, in the metric's unit) is `<prefix>within_limits`.
    - `gains_of`: None, or a function of a design's gains giving the gains this set runs
        (e.g. the design with another adaptation rate).
    - `description`: what the set is, for reports.
    """

    name: str
    scenario: object
    uncertainty: object
    members: int
    key: object
    metrics: tuple[str, ...]
    prefix: str = ""
    paired: tuple[str, ...] = ()
    limits: dict = dataclasses.field(default_factory=dict)
    gains_of: Callable | None = None
    description: str = ""

    def __post_init__(self):
        if isinstance(self.members, bool) or not isinstance(self.members, int) or self.members < 1:
            raise ValueError(
                f"held-out set {self.name!r}: members must be an integer >= 1, got "
                f"{self.members!r} members"
            )
        object.__setattr__(self, "metrics", tuple(self.metrics))
        object.__setattr__(self, "paired", tuple(self.paired))
        object.__setattr__(self, "limits", dict(self.limits))

    def gains_for(self, gains):
        """The gains this set runs for a design's `gains`."""
        return gains if self.gains_of is None else self.gains_of(gains)


@dataclasses.dataclass(frozen=True)
class Design:
    """A design in a comparison: its `gains`, what its search cost (`rollouts`, `seconds`, the
    search's `evaluations`) before any held-out member."""

    gains: object
    rollouts: int = 0
    seconds: float = 0.0
    evaluations: int = 0


@dataclasses.dataclass(frozen=True)
class Comparison:
    """What `compare_designs` found.

    **Fields:**

    - `problem`: the `Problem` tuned.
    - `result`: the gradient run's `TuneResult`; `screen`: the screen's `SearchResult` (None
        without one); `searches`: each baseline's `SearchResult`.
    - `designs`: `"paper"` (the problem's base gains), `"tuned"` and each baseline, as `Design`s.
    - `sets`: the `HeldoutSet`s; `runs[design][set]`: their `jarc.MonteCarloResult`s.
    - `summaries[design]`: one row per design with the same keys (`design_summary`): the gains,
        per set its metrics' statistics, failures and limits, the validation loss, the
        rollouts and seconds (search and held-out members).
    - `paired[set][metric]["tuned - <design>"]`: `paired_difference` of tuned minus every other
        design on the members both kept.
    - `settings`: the run's settings (steps, members, learning rate, ...), for the record.
    - `tuning_rollouts`: the tuner's forward rollouts (screen, steps, validations).
    - `timing`: wall seconds of the tuner (screen included), each baseline, the held-out sets
        and the whole call.
    - `anytime`: per search (`"tuned"`: the screen then the gradient run; each baseline) its
        best validation loss against its wall seconds, `[[seconds, best], ...]` (the tuner's
        from the start of its screen, compilation included).
    """

    problem: Problem
    result: TuneResult
    screen: SearchResult | None
    searches: dict
    designs: dict
    sets: tuple
    runs: dict
    summaries: dict
    paired: dict
    settings: dict
    tuning_rollouts: int
    timing: dict
    anytime: dict = dataclasses.field(default_factory=dict)

    def record(self) -> dict:
        """The tuning run as JSON values: the settings and what the run did."""
        result, screen = self.result, self.screen
        return {
            **self.settings,
            "steps_taken": len(result.history),
            "best_step": result.best_step,
            "start_val_loss": result.start_val_loss,
            "best_val_loss": result.best_val_loss,
            "skipped": result.skipped,
            "stopped": result.stopped,
            "resumed_from": result.resumed_from,
            "rollouts": self.tuning_rollouts,
            "seconds": result.wall_time,
            "traces": result.traces,
            "screened": 0 if screen is None else screen.evaluations,
            "screen_seconds": 0.0 if screen is None else screen.seconds,
        }

    def to_json(self) -> dict:
        """The comparison as JSON values (`summary.json`'s common part): `tuned_gains`,
        `estimator`, `tuning` (`record`), `heldout` (per set its members, horizon, prefix
        and description), `baseline` (the paper's design), `tuned` and each baseline (the rows of
        `summaries`), `paired`, `timing`."""
        rows = {("baseline" if k == "paper" else k): v for k, v in self.summaries.items()}
        return {
            "tuned_gains": list(self.problem.space.names),
            "estimator": list(self.result.estimator),
            "tuning": self.record(),
            "heldout": {
                s.name: {
                    "members": s.members,
                    "horizon_s": s.scenario.horizon,
                    "prefix": s.prefix,
                    "description": s.description,
                }
                for s in self.sets
            },
            **rows,
            "paired": self.paired,
            "timing": self.timing,
            "anytime": self.anytime,
        }


#: Members per device per compiled call of a held-out set (`jarc.montecarlo`'s default); a
#: smaller set runs in one call of its own width.
HELDOUT_BLOCK = 128


def heldout_chunk(n: int, processes: int, name: str = "held-out set") -> int:
    """The chunk size of a held-out Monte Carlo of `n` members: `jarc.montecarlo`'s default
    (256) in one process; over several, a chunk for every process (a member's numbers do not
    depend on it).

    **Raises:** `ValueError` when `n` members cannot give every process a chunk of >= 2."""
    if processes == 1:
        return 256
    chunk = max(2, math.ceil(n / processes))
    while chunk > 2 and math.ceil(n / chunk) < processes:
        chunk -= 1
    if math.ceil(n / chunk) < processes:
        raise ValueError(
            f"{name}: {n} members cannot give each of {processes} processes a chunk of at "
            f"least 2 members; give >= {2 * processes - 1} members"
        )
    return chunk


def score_design(sets: Sequence[HeldoutSet], gains, *, out=None) -> dict:
    """Every held-out set's `jarc.montecarlo` of one design's `gains`: `{set name: result}`.
    With `out` (a directory every process can write; required over several processes) each
    set is merged through `out/<set name>/`."""
    processes = jax.process_count()
    devices = len(jax.local_devices())
    runs = {}
    for s in sets:
        chunk = heldout_chunk(s.members, processes, f"held-out set {s.name!r}")
        runs[s.name] = jarc.montecarlo(
            s.scenario,
            s.uncertainty,
            s.gains_for(gains),
            n=s.members,
            key=s.key,
            progress=False,
            chunk=chunk,
            # a small set in one narrow call, not padded to the default block's width
            block=min(HELDOUT_BLOCK, max(2, math.ceil(min(chunk, s.members) / devices))),
            out=None if out is None else out / s.name,
            overwrite=out is not None,  # the comparison's own scratch: a rerun replaces it
        )
    return runs


def design_summary(gains, names, sets, runs, **extra) -> dict:
    """One design's row of a comparison: `gains` (the tuned names' values), per set (prefix
    $p$) `<p><metric>_<stat>` for its metrics and `STATISTICS`, `<p>failure_fraction`,
    `<p>failures` and with limits `<p>within_limits`; from the first (main) set also
    `failure_ci_low`, `failure_ci_high` and `heldout_members`; then `extra` (e.g. the
    validation loss, the search's rollouts and seconds)."""
    row = {"gains": {n: float(get_gain(gains, n)) for n in names}}
    for s in sets:
        run, p = runs[s.name], s.prefix
        summary = run.summary
        for metric in s.metrics:
            for stat in STATISTICS:
                row[f"{p}{metric}_{stat}"] = summary[f"{metric}_{stat}"]
        row[f"{p}failure_fraction"] = summary["failure_fraction"]
        row[f"{p}failures"] = int(summary["failures"])
        if s.limits:
            ok = np.asarray(run.ok)
            within = ok.copy()
            for metric, limit in s.limits.items():
                within &= np.where(ok, run.metrics[metric], np.inf) <= limit
            row[f"{p}within_limits"] = float(np.mean(within))
    if sets:
        main = runs[sets[0].name].summary
        row.update(
            failure_ci_low=main["failure_ci_low"],
            failure_ci_high=main["failure_ci_high"],
            heldout_members=int(main["n"]),
        )
    row.update(extra)
    return row


def paired_differences(sets, runs, *, seed: int, first: str = "tuned") -> dict:
    """`paired[set][metric]["<first> - <design>"]`: `paired_difference` of design `first`
    minus every other design, for each set's `paired` metrics, on the members both kept; the
    bootstrap's resampling from `seed`."""
    out = {}
    for s in sets:
        if not s.paired:
            continue
        out[s.name] = {}
        reference = runs[first][s.name]
        for metric in s.paired:
            out[s.name][metric] = {
                f"{first} - {label}": paired_difference(
                    reference.metrics[metric],
                    design_runs[s.name].metrics[metric],
                    reference.ok,
                    design_runs[s.name].ok,
                    seed=seed,
                )
                for label, design_runs in runs.items()
                if label != first
            }
    return out


def probe_means(scenario, uncertainty, gains, metrics, *, n: int, key, out=None) -> dict:
    """The means of `metrics` over `n` members of `key` (`jarc.montecarlo`; NaN-free over the
    members that did not fail), e.g. the paper design's rate that sets a budget. Over several
    processes the members are shared out by chunks through `out` (required there) and process
    0's values are sent to every process, so that all of them build the same objective."""
    processes = jax.process_count()
    run = jarc.montecarlo(
        scenario,
        uncertainty,
        gains,
        n=n,
        key=key,
        progress=False,
        chunk=heldout_chunk(n, processes, "probe"),
        out=None if processes == 1 else out,
        overwrite=processes > 1,  # the probe's own scratch: a rerun replaces it
    )
    values = np.array(
        [np.nanmean(run.metrics[m]) if jax.process_index() == 0 else 0.0 for m in metrics]
    )
    if processes > 1:
        from jax.experimental import multihost_utils

        values = np.asarray(multihost_utils.broadcast_one_to_all(values))
    return {m: float(v) for m, v in zip(metrics, values)}


def _best_points(screened, z0, count: int):
    """The `count` best distinct points of the screen (the paper's design among them), best
    first; the start alone without a screen."""
    if isinstance(count, bool) or not isinstance(count, int) or count < 1:
        raise ValueError(f"starts must be an integer >= 1 (points), got {count!r}")
    if screened is None:
        return np.asarray(z0)[None, :]
    ranked = sorted(
        (h for h in screened.history if math.isfinite(h["loss"])), key=lambda h: h["loss"]
    )
    points = []
    for h in ranked:
        if not any(np.allclose(h["z"], p) for p in points):
            points.append(np.asarray(h["z"]))
        if len(points) == count:
            break
    return np.stack(points) if points else np.asarray(z0)[None, :]


def _search_curve(search) -> list:
    return [[h["seconds"], h["best_loss"]] for h in search.history]


def _tuner_curve(screened, result) -> list:
    """The tuner's best validation loss against its wall time: the screen's, then the gradient
    run's per step (offset by the screen's seconds)."""
    curve = [] if screened is None else _search_curve(screened)
    offset = 0.0 if screened is None else screened.seconds
    best = min([result.start_val_loss] + [c[1] for c in curve])
    for record, seconds in zip(result.history, result.times or []):
        if record["val_loss"] is not None and (
            record.get("accepted", True) or "accepted" not in record
        ):
            best = min(best, record["val_loss"])
        curve.append([offset + seconds, best])
    return curve


def _forwards_per_member(estimator: tuple[str, ...], pairs: int) -> int:
    """Rollouts per training member and step: one reverse pass for pathwise coordinates, 2
    pairs + 1 forwards for smoothed ones."""
    return (1 if "pathwise" in estimator else 0) + (2 * pairs + 1 if "smoothed" in estimator else 0)


def compare_designs(
    problem: Problem,
    heldout: Sequence[HeldoutSet],
    *,
    seed: int = 0,
    steps: int = 40,
    members: int = 8,
    validation_members: int = 16,
    learning_rate: float = 0.2,
    estimator: AbstractEstimator = Pathwise(),
    patience: int = 10,
    resample: bool = True,
    method=None,
    starts: int = 1,
    screen: int = 32,
    baselines: Sequence[str] = ("random", "cma"),
    baseline_evaluations: int | None = None,
    baseline_batch: int | None = None,
    cma_restarts: int = 0,
    checkpoints: Checkpoints | None = None,
    heldout_dir=None,
    callback: Callable[[dict], None] | None = None,
    log: Callable[[str], None] | None = None,
    compile_first: bool = False,
    screen_batch: int | None = None,
) -> Comparison:
    """Tune `problem`, search it by the `baselines` on the same validation set, and score the
    paper's, the tuned and the baselines' designs on the same held-out members.

    1. **The screen**: the paper's gains and `screen` random candidates (`random_search`, key
       `seed + 2`) on the validation set, one per call or `screen_batch` per call (as the
       baselines' `baseline_batch`); the best starts the gradient (0: the paper's).
    2. **The gradient run**: `tune` from there (`steps`, `members`, `validation_members`,
       `learning_rate`, `estimator`, `patience`, `checkpoints`; key: `experiment_keys(seed)[0]`;
       Adam), or with `method` (a `tuning.TrustRegion` or `tuning.LevenbergMarquardt`)
       `refine` from the screen's best `starts` points at once (step control on the
       validation loss and the stability margins; `resample=False`: the same training
       members at every step).
    3. **The baselines** on the same validation loss (`validation_loss`): `"random"`
       (`random_search`, key `seed + 1`), `"cma"` (`cma_search`, seed `seed + 1`), `"grid"`
       (`grid_search`, 2 gains), each for the tuner's wall time, screen and compilation
       included (the validation loss is compiled before any search's clock starts), or for
       `baseline_evaluations` evaluations each. Over several processes the budget is the
       tuner's rollouts in evaluations (wall clocks differ between hosts). With
       `baseline_batch`, random search and CMA-ES score `baseline_batch` points per call (a
       population at a time); `cma_restarts` IPOP restarts (CMA-ES at its strongest). With
       `compile_first`, the tuner's step programs are compiled before its clock starts too
       (`tune(compile_first=True)`; their seconds in `timing["tuner_compile_s"]`, present only
       then), so that every search's wall time is its evaluations alone; by default the
       tuner's clock includes its compilation and the baselines get those seconds as search
       time.
    4. **Held out**: every design on every set of `heldout` (`score_design`), a summary row per
       design (`design_summary`) and the paired differences of tuned minus each other design
       (`paired_differences`, bootstrap seed `seed`). An empty `heldout` compares the searches
       alone (their validation losses and anytime curves).

    An evaluation's rollouts count the certification's members (`Objective.certification`)
    beside the validation members. No printing and no files: `log` receives one line per
    stage, `callback` each step's history record (progress bars), `checkpoints` keeps the
    gradient run's state, and over several processes `heldout_dir` (a directory every process
    can write) merges the held-out sets.

    **Returns:** a `Comparison`.

    **Raises:** `ValueError` for an unknown baseline, a grid on a space that is not 2 gains, a
    screen < 0; and those of `tune` / `refine`.
    """
    began = time.perf_counter()
    baselines = tuple(baselines)
    wrong = [b for b in baselines if b not in BASELINES]
    if wrong:
        raise ValueError(f"baselines: unknown {wrong}; choose from {', '.join(BASELINES)}")
    if "grid" in baselines and problem.space.size != 2:
        raise ValueError(
            f"the grid baseline needs exactly 2 tuned gains (a plane, as seed 1's Fig. 16), got "
            f"{problem.space.size} ({', '.join(problem.space.names)}); use random or cma"
        )
    if isinstance(screen, bool) or not isinstance(screen, int) or screen < 0:
        raise ValueError(f"screen must be an integer >= 0 (random candidates), got {screen!r}")
    if baseline_evaluations is not None and (
        isinstance(baseline_evaluations, bool)
        or not isinstance(baseline_evaluations, int)
        or baseline_evaluations < 1
    ):
        raise ValueError(
            f"baseline_evaluations must be None or an integer >= 1, got {baseline_evaluations!r}"
        )
    heldout = tuple(heldout)
    log = log or (lambda line: None)
    processes = jax.process_count()
    space = problem.space
    tuning_key, _ = experiment_keys(seed)
    per_evaluation = sum(t.members for t in problem.objective.certifications)
    val_loss = validation_loss(problem, key=tuning_key, validation_members=validation_members)
    z0 = np.asarray(problem.start)
    members_per_evaluation = validation_members + per_evaluation
    start_problem, screened = problem, None
    screen_losses = None
    if screen_batch is not None:
        screen_losses = validation_loss(
            problem, key=tuning_key, validation_members=validation_members, batch=screen_batch
        )
    if compile_first:  # the screen's clock on compiled programs too
        val_loss(z0)
        if screen_losses is not None:
            screen_losses(z0[None, :])
    if screen:
        # a global look before the local descent: the best of the paper's gains and `screen`
        # random candidates on the validation set is the gradient's start (own key stream)
        screened = random_search(
            val_loss,
            space,
            candidates=screen + 1,
            key=seed + 2,
            z0=z0,
            members=members_per_evaluation,
            val_losses=screen_losses,
            batch=screen_batch or 1,
        )
        start_problem = problem.replace(base_gains=problem.gains(screened.best_z))
        start = ", ".join(
            f"{n}={float(get_gain(start_problem.base_gains, n)):.5g}" for n in space.names
        )
        log(
            f"screened {screened.evaluations} candidates in {screened.seconds:.1f} s: start at {start}"
        )
    if method is None:
        result = tune(
            start_problem,
            steps=steps,
            members=members,
            validation_members=validation_members,
            key=tuning_key,
            learning_rate=learning_rate,
            estimator=estimator,
            patience=patience,
            checkpoints=checkpoints,
            callback=callback,
            compile_first=compile_first,
        )
    else:
        result = refine(
            problem,
            method=method,
            starts=_best_points(screened, z0, starts),
            steps=steps,
            members=members,
            validation_members=validation_members,
            key=tuning_key,
            estimator=estimator,
            patience=patience,
            resample=resample,
            checkpoints=checkpoints,
            callback=callback,
            compile_first=compile_first,
        )
    if result.resumed_from is not None:
        log(f"resumed from the checkpoint of step {result.resumed_from}")
    if result.estimator_report is not None:
        log(
            "estimator per gain (check_estimators): "
            + ", ".join(f"{n}: {e}" for n, e in zip(space.names, result.estimator))
        )
    validated = sum(r["val_loss"] is not None for r in result.history)
    pairs = getattr(estimator, "pairs", 8)
    width = 1 if method is None else len(result.starts)
    forwards = (
        _forwards_per_member(result.estimator, pairs)
        if method is None or not isinstance(method, LevenbergMarquardt)
        else 1 + problem.space.size  # the residuals and one tangent per gain
    )
    tuning_rollouts = width * (
        len(result.history) * (members + per_evaluation) * forwards
        + (validated + 1) * (validation_members + per_evaluation)
    )
    tuner_seconds = result.wall_time + (screened.seconds if screened else 0.0)
    if screened:
        tuning_rollouts += screened.rollouts
    designs = {
        "paper": Design(problem.base_gains),
        "tuned": Design(result.gains, tuning_rollouts, tuner_seconds, len(result.history)),
    }
    searches = {}
    cap = baseline_evaluations or 100_000
    budget = None if baseline_evaluations else tuner_seconds
    if processes > 1 and baseline_evaluations is None:
        # every process must take the same evaluations: equal rollouts, not equal wall time
        cap, budget = max(1, tuning_rollouts // members_per_evaluation), None
    # one compiled batched loss serves the screen and the baselines when their batches agree
    val_losses = screen_losses if screen_batch == baseline_batch else None
    if baseline_batch is not None and val_losses is None:
        val_losses = validation_loss(
            problem, key=tuning_key, validation_members=validation_members, batch=baseline_batch
        )
    if baselines:
        # compiled before any search's clock starts: each search gets the tuner's whole wall
        # time (which includes the tuner's own compilation) for evaluations alone
        val_loss(z0)
        if val_losses is not None:
            val_losses(z0[None, :])
    for name in baselines:
        log(
            f"baseline {name}: "
            + (f"{budget:.1f} s" if budget else f"{cap} evaluations")
            + " on the validation set"
        )
        if name == "random":
            search = random_search(
                val_loss,
                space,
                candidates=cap,
                key=seed + 1,
                z0=z0,
                members=members_per_evaluation,
                max_seconds=budget,
                val_losses=val_losses,
                batch=baseline_batch or 1,
            )
        elif name == "cma":
            search = cma_search(
                val_loss,
                space,
                z0,
                budget_evaluations=cap,
                seed=seed + 1,
                members=members_per_evaluation,
                max_seconds=budget,
                val_losses=val_losses,
                restarts=cma_restarts,
            )
        else:
            side = max(2, int(math.isqrt(cap))) if baseline_evaluations else 8
            search = grid_search(
                val_loss, space, points_per_axis=side, members=members_per_evaluation
            )
        searches[name] = search
        designs[name] = Design(
            problem.gains(search.best_z), search.rollouts, search.seconds, search.evaluations
        )

    runs, summaries, heldout_seconds = {}, {}, 0.0
    held = sum(s.members for s in heldout)
    for label, design in designs.items():
        started = time.perf_counter()
        runs[label] = score_design(
            heldout, design.gains, out=None if heldout_dir is None else heldout_dir / label
        )
        spent = time.perf_counter() - started
        heldout_seconds += spent
        summaries[label] = design_summary(
            design.gains,
            space.names,
            heldout,
            runs[label],
            validation_loss=val_loss(space.to_vector(design.gains)),
            evaluations=int(design.evaluations),
            rollouts=int(design.rollouts + held),
            seconds=float(design.seconds + spent),
        )
    if "paper" in runs:
        # the rule of a stress set: a design may not fail where the paper's design holds
        for label in runs:
            for s in heldout:
                held = np.asarray(runs["paper"][s.name].ok)
                failed = ~np.asarray(runs[label][s.name].ok)
                summaries[label][f"{s.prefix}failures_where_paper_holds"] = int(
                    np.sum(failed & held)
                )
    paired = paired_differences(heldout, runs, seed=seed)
    anytime = {"tuned": _tuner_curve(screened, result)}
    anytime.update({name: _search_curve(search) for name, search in searches.items()})
    timing = {
        "tuner_s": tuner_seconds,
        **({"tuner_compile_s": result.compile_time} if compile_first else {}),
        **{f"{name}_s": designs[name].seconds for name in baselines},
        "heldout_s": heldout_seconds,
        "total_s": time.perf_counter() - began,
    }
    settings = {
        "steps": steps,
        "members": members,
        "validation_members": validation_members,
        "horizon_s": problem.scenario.horizon,
        "learning_rate": learning_rate,
        "seed": seed,
        "patience": patience,
        "processes": processes,
        "baselines": list(baselines),
        "baseline_evaluations": baseline_evaluations,
        "baseline_batch": baseline_batch,
        "screen_batch": screen_batch,
        "compile_first": compile_first,
        "cma_restarts": cma_restarts,
        "method": "adam" if method is None else type(method).__name__,
        "starts": 1 if method is None else len(result.starts),
        "resample": resample,
    }
    return Comparison(
        problem=problem,
        result=result,
        screen=screened,
        searches=searches,
        designs=designs,
        sets=heldout,
        runs=runs,
        summaries=summaries,
        paired=paired,
        settings=settings,
        tuning_rollouts=tuning_rollouts,
        timing=timing,
        anytime=anytime,
    )
