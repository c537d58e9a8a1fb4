"""Comparing designs: a race of searches on one validation set, every design scored on the
same held-out members, the summary rows and the paired differences, as one library call
(`compare_designs`) that returns a `Comparison`."""

import dataclasses
import time
from collections.abc import Callable, Mapping, Sequence

import jax
import numpy as np

from .._core import Problem
from ..search import AbstractSearch, Budget, Checkpoints, RunResult, race
from ..search._base import Programs
from ._heldout import (
    HeldoutSet,
    design_summary,
    experiment_keys,
    paired_differences,
    score_design,
)


@dataclasses.dataclass(frozen=True)
class Design:
    """A design in a comparison: its `gains`, what its search cost (`rollouts`, `seconds`, the
    search's `evaluations`: a gradient run's steps) before any held-out member."""

    gains: object
    rollouts: int = 0
    seconds: float = 0.0
    evaluations: int = 0


@dataclasses.dataclass(frozen=True)
class Comparison:
    """What `compare_designs` found.

    **Fields:**

    - `problem`: the `Problem` tuned.
    - `result`: the `"tuned"` search's `RunResult`; `screen`: its screen's (None without one);
        `searches`: every other search's `RunResult`.
    - `designs`: `"paper"` (the problem's base gains), `"tuned"` and each other search, as
        `Design`s.
    - `sets`: the `HeldoutSet`s; `runs[design][set]`: their `jarc.MonteCarloResult`s.
    - `summaries[design]`: one row per design with the same keys (`design_summary`): the gains,
        per set its metrics' statistics, failures and limits, the validation loss, the
        rollouts and seconds (search and held-out members).
    - `paired[set][metric]["tuned - <design>"]`: `paired_difference` of tuned minus every other
        design on the members both kept.
    - `settings`: the run's settings, for the record.
    - `tuning_rollouts`: the tuned search's forward rollouts (screen, steps, validations).
    - `timing`: wall seconds of every search (`<name>_s`; the tuned one's as `tuner_s`, its
        compilation off the clock as `tuner_compile_s`), the held-out sets and the whole call.
    - `anytime`: per search its best validation loss against its wall seconds,
        `[[seconds, best], ...]`.
    """

    problem: Problem
    result: RunResult
    screen: RunResult | None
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
        screen_seconds = 0.0 if screen is None else screen.wall_time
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
            "seconds": result.wall_time - screen_seconds,
            "traces": result.traces,
            "screened": 0 if screen is None else screen.evaluations,
            "screen_seconds": screen_seconds,
        }

    def to_json(self) -> dict:
        """The comparison as JSON values (`summary.json`'s common part): `tuned_gains`,
        `estimator` (per gain), `tuning` (`record`), `heldout` (per set its members, horizon,
        prefix and description), `baseline` (the paper's design), `tuned` and each other search
        (the rows of `summaries`), `paired`, `timing`, `anytime`."""
        rows = {("baseline" if k == "paper" else k): v for k, v in self.summaries.items()}
        return {
            "tuned_gains": list(self.problem.space.names),
            "estimator": list(self.result.labels),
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


def compare_designs(
    problem: Problem,
    heldout: Sequence[HeldoutSet],
    *,
    searches: Mapping[str, AbstractSearch],
    budgets: Mapping[str, Budget] | None = None,
    seed: int = 0,
    validation_members: int = 16,
    compile: str = "clock",
    checkpoints: Checkpoints | None = None,
    callback: Callable[[dict], None] | None = None,
    log: Callable[[str], None] | None = None,
    heldout_dir=None,
    settings: dict | None = None,
) -> Comparison:
    """Race `searches` on `problem` (`tuning.search.race`: one validation set, the key
    `experiment_keys(seed)[0]`, compilation alike for all), then score the paper's design
    (the problem's base gains) and every search's on the same held-out members.

    1. **The race**: `searches` must hold `"tuned"` (the design under comparison, e.g. a
       `tuning.search.Screened` gradient search) and any others (`"random"`, `"cma"`, ...);
       `budgets` per name, e.g. `{"random": Budget(match="tuned")}` for equal wall time or
       `Budget(evaluations=N)`; `checkpoints` and `callback` are the tuned search's.
    2. **Held out**: every design on every set of `heldout` (`score_design`), a summary row per
       design (`design_summary`, with its validation loss, evaluations, rollouts and seconds)
       and the paired differences of tuned minus each other design (`paired_differences`,
       bootstrap seed `seed`), with `<prefix>failures_where_paper_holds` per set. An empty
       `heldout` compares the searches alone (their validation losses and anytime curves).

    No printing and no files: `log` receives one line per stage; over several processes
    `heldout_dir` (a directory every process can write) merges the held-out sets. `settings`
    (JSON values) is kept in the comparison's record.

    **Returns:** a `Comparison`.
    """
    began = time.perf_counter()
    if "tuned" not in searches:
        raise ValueError(f"searches must hold 'tuned' (the design compared), got {list(searches)}")
    heldout = tuple(heldout)
    log = log or (lambda line: None)
    tuning_key, _ = experiment_keys(seed)
    results = race(
        searches,
        problem,
        budgets=budgets,
        key=tuning_key,
        validation_members=validation_members,
        compile=compile,
        checkpoints=None if checkpoints is None else {"tuned": checkpoints},
        callbacks=None if callback is None else {"tuned": callback},
        log=log,
    )
    result = results["tuned"]
    others = {name: r for name, r in results.items() if name != "tuned"}
    designs = {
        "paper": Design(problem.base_gains),
        "tuned": Design(result.gains, result.rollouts, result.wall_time, len(result.history)),
        **{n: Design(r.gains, r.rollouts, r.wall_time, r.evaluations) for n, r in others.items()},
    }
    runs, summaries, heldout_seconds = _score(
        problem, heldout, designs, tuning_key, validation_members, heldout_dir
    )
    paired = paired_differences(heldout, runs, seed=seed)
    timing = {
        "tuner_s": result.wall_time,
        **({"tuner_compile_s": result.compile_time} if compile == "before" else {}),
        **{f"{name}_s": r.wall_time for name, r in others.items()},
        "heldout_s": heldout_seconds,
        "total_s": time.perf_counter() - began,
    }
    record = {
        "validation_members": validation_members,
        "horizon_s": problem.scenario.horizon,
        "seed": seed,
        "processes": jax.process_count(),
        "compile": compile,
        "starts": 1 if result.starts is None else len(result.starts),
        **(settings or {}),
    }
    return Comparison(
        problem=problem,
        result=result,
        screen=result.screen,
        searches=others,
        designs=designs,
        sets=heldout,
        runs=runs,
        summaries=summaries,
        paired=paired,
        settings=record,
        tuning_rollouts=result.rollouts,
        timing=timing,
        anytime={name: r.anytime for name, r in results.items()},
    )


def _score(problem, heldout, designs, key, validation_members, heldout_dir):
    """Every design on every held-out set: `(runs, summaries, seconds)`, each summary with
    the design's validation loss and its failures where the paper's design holds."""
    from ..search._base import Context

    context = Context(problem, key=key, validation_members=validation_members)
    val_loss = Programs(problem, context.validation_key, context.validation_indices).one()
    space = problem.space
    runs, summaries, seconds = {}, {}, 0.0
    held = sum(s.members for s in heldout)
    for label, design in designs.items():
        started = time.perf_counter()
        runs[label] = score_design(
            heldout, design.gains, out=None if heldout_dir is None else heldout_dir / label
        )
        spent = time.perf_counter() - started
        seconds += spent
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
    # the rule of a stress set: a design may not fail where the paper's design holds
    for label in runs:
        for s in heldout:
            holds = np.asarray(runs["paper"][s.name].ok)
            failed = ~np.asarray(runs[label][s.name].ok)
            summaries[label][f"{s.prefix}failures_where_paper_holds"] = int(np.sum(failed & holds))
    return runs, summaries, seconds
