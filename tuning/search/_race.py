"""Searches raced on one problem and one validation set, each on its own clock, with their
compilation treated alike and budgets matched to one another."""

from collections.abc import Callable, Mapping

import jax

from ._base import AbstractSearch, Budget, Checkpoints, Context, Programs, RunResult
from ._driver import COMPILE, run


def _order(searches, budgets) -> list[str]:
    """The names in the order they run: a search whose budget matches another's after it."""
    for name, budget in budgets.items():
        if name not in searches:
            raise ValueError(f"race: a budget for {name!r}, which is not one of the searches")
    for name, search in searches.items():
        budget = budgets.get(name) or Budget()
        if budget.match is None:
            if not search.finite() and budget.evaluations is None and budget.seconds is None:
                raise ValueError(
                    f"race: {name!r} ({type(search).__name__}) has no end of its own: give it a "
                    "Budget of evaluations or seconds, or match it to a search that ends"
                )
            continue
        target = budget.match
        if target not in searches:
            raise ValueError(
                f"race: {name!r} matches the budget of {target!r}, which is not one of the "
                f"searches {list(searches)}"
            )
        if target == name or (budgets.get(target) or Budget()).match is not None:
            raise ValueError(
                f"race: {name!r} matches {target!r}, whose own budget is matched: match a "
                "search that runs on a clock of its own (its steps, candidates or a Budget)"
            )
        target_budget = budgets.get(target) or Budget()
        if not searches[target].finite() and target_budget == Budget():
            raise ValueError(
                f"race: {name!r} matches {target!r}, which has no end of its own (no clock to "
                "match): give it a Budget of evaluations or seconds"
            )
    free = [n for n in searches if (budgets.get(n) or Budget()).match is None]
    return free + [n for n in searches if n not in free]


def race(
    searches: Mapping[str, AbstractSearch],
    problem,
    *,
    budgets: Mapping[str, Budget] | None = None,
    key=0,
    validation_members: int = 16,
    compile: str = "before",
    checkpoints: Mapping[str, Checkpoints] | None = None,
    callbacks: Mapping[str, Callable[[dict], None]] | None = None,
    log: Callable[[str], None] | None = None,
) -> dict[str, RunResult]:
    """Run every search of `searches` (`{name: search}`) on `problem` with the same key and
    validation members (so their validation losses compare directly), each on its own clock.

    - **Compilation**, alike for all: `compile="before"` (default) compiles every search's
      programs before its clock starts (their seconds in `RunResult.compile_time`; the
      validation programs are shared, compiled once by the first search that needs them);
      `"clock"` puts each search's compilation on its clock, every search building its own
      programs (none inherits another's compiled validation loss).
    - **Budgets** (`{name: Budget}`; a search without one runs to its own end):
      `Budget(match=other)` gives a search the wall seconds `other` took on its clock (it
      runs after `other`); over several processes, `other`'s rollouts in evaluations instead
      (every process must take the same evaluations, and wall clocks differ between hosts).
    - `checkpoints`, `callbacks`: per search name; `log` receives one line per search.

    **Returns:** `{name: RunResult}` in the order of `searches`.

    **Raises:** `ValueError` before any work for a budget that cannot be matched: a match to
    a search not in the race, to one whose own budget is matched, or to one with no end of its
    own (no clock to match), or a search with no end and no budget.
    """
    if not searches:
        raise ValueError("race: give at least one search")
    for name, search in searches.items():
        if not isinstance(search, AbstractSearch):
            raise ValueError(f"race: {name!r} is not a tuning.search search, got {search!r}")
    if compile not in COMPILE:
        raise ValueError(f"compile must be one of {COMPILE}, got {compile!r}")
    budgets = dict(budgets or {})
    order = _order(searches, budgets)
    log = log or (lambda line: None)
    shared = None
    if compile == "before":
        context = Context(problem, key=key, validation_members=validation_members)
        shared = Programs(problem, context.validation_key, context.validation_indices)
        per_evaluation = context.members_per_evaluation
    else:
        per_evaluation = Context(
            problem, key=key, validation_members=validation_members
        ).members_per_evaluation
    results = {}
    for name in order:
        budget = budgets.get(name)
        if budget is not None and budget.match is not None:
            reference = results[budget.match]
            if jax.process_count() > 1:
                budget = Budget(evaluations=max(1, reference.rollouts // per_evaluation))
            else:
                budget = Budget(seconds=max(reference.wall_time, 1e-9))
        if budget is not None and budget != Budget():
            spent = (
                f"{budget.seconds:.1f} s" if budget.seconds else f"{budget.evaluations} evaluations"
            )
            log(f"baseline {name}: {spent} on the validation set")
        results[name] = run(
            searches[name],
            problem,
            key=key,
            validation_members=validation_members,
            budget=budget,
            checkpoints=(checkpoints or {}).get(name),
            callback=(callbacks or {}).get(name),
            compile=compile,
            programs=shared,
            log=log,
        )
    return {name: results[name] for name in searches}
