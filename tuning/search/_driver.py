"""The one driver of every search: the clock, the budget, the compilation policy, the
checkpoints, the callback and the anytime curve."""

from collections.abc import Callable

import numpy as np

from .._core import check_int
from ._base import AbstractSearch, Budget, Checkpoints, Context, Programs, RunResult


#: The compilation policies: a search's programs compiled before its clock starts, or on it.
COMPILE = ("before", "clock")


def check_run(search, budget, compile, checkpoints, callback) -> None:
    """The driver's own checks, before any work."""
    if not isinstance(search, AbstractSearch):
        raise ValueError(f"search must be a tuning.search search object, got {search!r}")
    if budget is not None and not isinstance(budget, Budget):
        raise ValueError(f"budget must be a tuning.search.Budget or None, got {budget!r}")
    if budget is not None and budget.match is not None:
        raise ValueError(
            f"Budget(match={budget.match!r}) matches another search of a race: give it to "
            "tuning.search.race, or give run seconds or evaluations"
        )
    if compile not in COMPILE:
        raise ValueError(f"compile must be one of {COMPILE}, got {compile!r}")
    if checkpoints is not None and not isinstance(checkpoints, Checkpoints):
        raise ValueError(f"checkpoints must be a tuning.Checkpoints or None, got {checkpoints!r}")
    if callback is not None and not callable(callback):
        raise ValueError(
            f"callback must be callable (it gets each step's record), got {callback!r}"
        )


def run(
    search: AbstractSearch,
    problem,
    *,
    key=0,
    validation_members: int = 16,
    budget: Budget | None = None,
    starts=None,
    checkpoints: Checkpoints | None = None,
    callback: Callable[[dict], None] | None = None,
    compile: str = "clock",
    programs: Programs | None = None,
    log: Callable[[str], None] | None = None,
) -> RunResult:
    """Run `search` on `problem` until it stops on its own or `budget` is spent.

    The driver owns what every search shares: the key (split into the training and the
    validation keys), the fixed validation members (`validation_members` of the validation
    key, plus the certifications' members of the objective), the clock, the budget, the
    compilation policy, the checkpoints, the callback and the anytime curve (the best
    validation loss after each step against the clock).

    **Arguments:**

    - `search`: a search object (`tuning.search.Adam`, `LevenbergMarquardt`, `TrustRegion`,
        `RandomSearch`, `GridSearch`, `CMAES`, `Screened`).
    - `problem`: a `tuning.Problem`.
    - `key`: a PRNG key or an integer seed.
    - `validation_members`: the validation set's size (>= 1).
    - `budget`: a `tuning.search.Budget` (evaluations or seconds), or None: the search's own
        stopping rule alone.
    - `starts`: start points, shape `(K, size)` in the space's coordinates (default: the
        problem's start); searches from one start take one row.
    - `checkpoints`: a `tuning.Checkpoints` (the gradient searches keep their state there).
    - `callback`: called with each step's record (e.g. a progress bar), in every process.
    - `compile`: `"clock"` (default): programs compile when first called, on the clock;
        `"before"`: every program the search names is compiled (run once and discarded)
        before its clock starts and its seconds are `compile_time`.
    - `programs`: compiled validation programs to share (a race's); default the run's own.
    - `log`: receives a line at each stage of a search (a screen's end, a resumed checkpoint,
        the estimator a check chose).

    **Returns:** a `RunResult`.
    """
    check_run(search, budget, compile, checkpoints, callback)
    check_int("validation_members", validation_members, 1, "members")
    context = Context(
        problem,
        key=key,
        validation_members=validation_members,
        budget=budget,
        compile=compile,
        programs=programs,
        checkpoints=checkpoints,
        log=log,
    )
    if starts is not None:
        starts = np.atleast_2d(np.asarray(starts, dtype=float))
    state = search.init(context, starts)
    context.compile_off_clock(search.programs(context, state))
    state = search.start(context, state)
    every = None if checkpoints is None else checkpoints.every
    saved = _step_of(search.checkpoint(state))
    times, anytime = [], []
    try:
        while search.stopped(state) is None and not context.spent():
            state = search.step(context, state)
            times.append(context.seconds())
            anytime.append([times[-1], float(search.best(state)[1])])
            record = search.record(state)
            if callback is not None and record is not None:
                callback(record)
            found = search.checkpoint(state)
            due = found is not None and every is not None and found[0] % every == 0
            if due and found[0] > 0 and found[0] != saved:
                context.save(*found)
                saved = found[0]
    except KeyboardInterrupt:
        _save_last(context, search.checkpoint(state), saved)
        raise
    _save_last(context, search.checkpoint(state), saved)
    fields = {
        "start_val_loss": None,
        "best_step": 0,
        "history": [],
        **search.result(context, state),
    }
    if fields.get("resumed_from") is not None:
        context.log(f"resumed from the checkpoint of step {fields['resumed_from']}")
    if fields.get("estimator_report") is not None:
        names = problem.space.names
        labels = fields.get("labels", ())
        context.log(
            "estimator per gain (check_estimators): "
            + ", ".join(f"{n}: {e}" for n, e in zip(names, labels))
        )
    z, best = search.best(state)
    stopped = search.stopped(state) or ("budget" if context.spent() else "steps")
    rollouts = search.rollouts(state) + context.evaluations * context.members_per_evaluation
    return RunResult(
        search=search.name,
        z=np.asarray(z),
        best_val_loss=float(best),
        evaluations=context.evaluations,
        rollouts=int(rollouts),
        wall_time=context.seconds(),
        compile_time=context.compile_time,
        times=times,
        anytime=anytime,
        stopped=stopped,
        **{"gains": problem.gains(np.asarray(z)), **fields},
    )


def _step_of(found):
    return None if found is None else found[0]


def _save_last(context, found, saved) -> None:
    """The checkpoint of the last step, unless it was just written (or no step was taken)."""
    if found is not None and found[0] != saved and found[0] > 0:
        context.save(*found)
