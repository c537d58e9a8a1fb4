"""Anytime curves of searches raced on one clock: what a search holds at a given second, when it
first reaches a target, the table of one race measured against one search's final, and the
same race over several seeds (`anytime_study`)."""

import dataclasses
import math
import statistics
from collections.abc import Callable, Mapping, Sequence

from ..search import AbstractSearch, Budget
from ._compare import Comparison, compare_designs


def time_to(curve, target: float) -> float | None:
    """The first wall second at which the anytime curve `curve` (`[[seconds, best], ...]`, as
    `tuning.RunResult.anytime`) is at or below `target` (a validation loss), or None if it never
    is."""
    for seconds, best in curve:
        if best <= target:
            return float(seconds)
    return None


def best_at(curve, seconds: float) -> float:
    """The best validation loss the anytime curve `curve` holds at wall second `seconds` (the
    lowest of its points up to then): `inf` before its first point."""
    held = [best for t, best in curve if t <= seconds]
    return float(min(held)) if held else math.inf


def _ratio(a, b):
    """`a / b`, or None where either is missing, or `b` is zero or not finite."""
    if a is None or b is None or b == 0 or not math.isfinite(b):
        return None
    return a / b


def anytime_table(
    curves: Mapping[str, Sequence], *, reference: str = "cma", clock: str = "tuned"
) -> dict:
    """One race's anytime curves measured against one search's final.

    The target is `reference`'s final validation loss (by default CMA-ES's, the strongest
    baseline's), the budget `clock`'s last wall second (the tuner's, which the baselines are
    matched to). Per search of `curves`:

    - `final`: its last best validation loss (inf for an empty curve);
    - `time_to_target_s`: the first second it holds the target (`time_to`; None: never);
        `time_to_target_over_<reference>`: that over the seconds `reference` took to reach its
        own final; `time_to_target_over_budget`: over the budget;
    - `at_equal_time`: its best at the budget's last second (`best_at`);
        `at_equal_time_over_target`: that over the target.

    **Arguments:** `curves` (`{name: [[seconds, best], ...]}`, e.g.
    `tuning.experiments.Comparison.anytime`), `reference`, `clock` (names in `curves`).

    **Returns:** `{"target", "reference", "clock", "tuner_seconds" (the budget, s), "searches":
    {name: row}}`; a ratio is None where its denominator is missing or zero.

    **Raises:** `ValueError` when `reference` or `clock` is not in `curves` or its curve is
    empty.
    """
    for role, name in (("reference", reference), ("clock", clock)):
        if name not in curves:
            raise ValueError(
                f"anytime_table: the {role} search {name!r} is not among the curves "
                f"{sorted(curves)}"
            )
        if not len(curves[name]):
            raise ValueError(f"anytime_table: the {role} search {name!r} has an empty curve")
    target = float(curves[reference][-1][1])
    reference_time = time_to(curves[reference], target)
    budget = float(curves[clock][-1][0])
    rows = {}
    for name, curve in curves.items():
        reach = time_to(curve, target)
        at_budget = best_at(curve, budget)
        rows[name] = {
            "final": float(curve[-1][1]) if len(curve) else math.inf,
            "time_to_target_s": reach,
            f"time_to_target_over_{reference}": _ratio(reach, reference_time),
            "time_to_target_over_budget": _ratio(reach, budget),
            "at_equal_time": at_budget,
            "at_equal_time_over_target": _ratio(at_budget, target),
        }
    return {
        "target": target,
        "reference": reference,
        "clock": clock,
        "tuner_seconds": budget,
        "searches": rows,
    }


def _median(values) -> float | None:
    kept = [v for v in values if v is not None]
    return float(statistics.median(kept)) if kept else None


def anytime_medians(tables: Sequence[dict]) -> dict:
    """The medians over several races' `anytime_table`s (one per seed, the same searches and
    reference), per search: `reached_target` (the races in which it reached the target) of
    `seeds`, `median_time_over_<reference>` and `median_time_over_budget` (over the races in
    which it reached it; None if none), `median_at_equal_time_over_target`.

    **Raises:** `ValueError` for no tables, or tables of different searches or references.
    """
    tables = list(tables)
    if not tables:
        raise ValueError("anytime_medians: give at least one anytime_table")
    names, reference = list(tables[0]["searches"]), tables[0]["reference"]
    for table in tables[1:]:
        if list(table["searches"]) != names or table["reference"] != reference:
            raise ValueError(
                "anytime_medians: every table must hold the same searches and reference, got "
                f"{list(table['searches'])} ({table['reference']}) beside {names} ({reference})"
            )
    out = {}
    for name in names:
        rows = [t["searches"][name] for t in tables]
        out[name] = {
            "reached_target": sum(r["time_to_target_s"] is not None for r in rows),
            "seeds": len(rows),
            f"median_time_over_{reference}": _median(
                r[f"time_to_target_over_{reference}"] for r in rows
            ),
            "median_time_over_budget": _median(r["time_to_target_over_budget"] for r in rows),
            "median_at_equal_time_over_target": _median(
                r["at_equal_time_over_target"] for r in rows
            ),
        }
    return out


@dataclasses.dataclass(frozen=True)
class AnytimeStudy:
    """What `anytime_study` found.

    **Fields:**

    - `comparisons`: `{seed: tuning.experiments.Comparison}`, one race (and its held-out sets)
        per seed.
    - `tables`: `{seed: anytime_table}` of each race's curves.
    - `medians`: `anytime_medians` over the seeds.
    """

    comparisons: dict
    tables: dict
    medians: dict

    def to_json(self) -> dict:
        """The study as JSON values: per seed (keys as strings) its table with the `curves`,
        the `timing` and `wall_s` (the seed's whole race and held-out sets, s); the
        `medians`."""
        seeds = {}
        for seed, comparison in self.comparisons.items():
            seeds[str(seed)] = {
                **self.tables[seed],
                "curves": comparison.anytime,
                "timing": comparison.timing,
                "wall_s": comparison.timing["total_s"],
            }
        return {"seeds": seeds, "medians": self.medians}


def anytime_study(
    problem,
    seeds: Sequence[int],
    *,
    searches: Callable[[int], Mapping[str, AbstractSearch]],
    budgets: Mapping[str, Budget] | Callable[[int], Mapping[str, Budget]] | None = None,
    heldout: Callable[[int], Sequence] | None = None,
    reference: str = "cma",
    clock: str = "tuned",
    validation_members: int = 16,
    compile: str = "clock",
    settings: dict | None = None,
    log: Callable[[str], None] | None = None,
    on_seed: Callable[[int, Comparison, dict], None] | None = None,
) -> AnytimeStudy:
    """The same race of searches on `problem` over several seeds, measured by its anytime
    curves: per seed `compare_designs` (the seed's own validation members, training members
    and search draws), then `anytime_table` of its curves against `reference`'s final at
    `clock`'s wall time, and the medians over the seeds (`anytime_medians`).

    **Arguments:**

    - `problem`: a `tuning.Problem`.
    - `seeds`: the experiments' integer seeds (distinct), each the root of its race's keys
        (`experiment_keys(seed)`).
    - `searches`: `seed -> {name: search}`: the race of that seed (its searches' own draws
        may follow the seed, as `tuning.papers.Study`'s do); must hold `"tuned"`,
        `reference` and `clock`.
    - `budgets`: `{name: tuning.search.Budget}`, or `seed -> {name: Budget}`, e.g.
        `Budget(match="tuned")` for equal wall time.
    - `heldout`: `seed -> held-out sets` (`tuning.experiments.HeldoutSet`s, keys of the
        seed's held-out key); None: the searches alone, no held-out member.
    - `reference`, `clock`: as `anytime_table`'s.
    - `validation_members`, `compile`, `settings`, `log`: as `compare_designs`'s.
    - `on_seed(seed, comparison, table)`: called after each seed (e.g. to print it, or keep
        the seeds so far in a file).

    **Returns:** an `AnytimeStudy`.

    **Raises:** `ValueError` before any work for no seeds, a seed that is not a non-negative
    integer or is repeated, or a seed's race without `"tuned"`, `reference` or `clock`.
    """
    seeds = list(seeds)
    if not seeds:
        raise ValueError("anytime_study: give at least one seed")
    for seed in seeds:
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise ValueError(f"anytime_study: a seed must be an integer >= 0, got {seed!r}")
    if len(set(seeds)) != len(seeds):
        raise ValueError(f"anytime_study: a seed is repeated in {seeds}")
    races = {seed: dict(searches(seed)) for seed in seeds}
    for seed, race in races.items():
        missing = [n for n in dict.fromkeys(("tuned", reference, clock)) if n not in race]
        if missing:
            raise ValueError(
                f"anytime_study: the race of seed {seed} has no {missing} (it holds {list(race)})"
            )
    comparisons, tables = {}, {}
    for seed in seeds:
        comparison = compare_designs(
            problem,
            () if heldout is None else heldout(seed),
            searches=races[seed],
            budgets=budgets(seed) if callable(budgets) else budgets,
            seed=seed,
            validation_members=validation_members,
            compile=compile,
            settings=settings,
            log=log,
        )
        table = anytime_table(comparison.anytime, reference=reference, clock=clock)
        comparisons[seed], tables[seed] = comparison, table
        if on_seed is not None:
            on_seed(seed, comparison, table)
    medians = anytime_medians([tables[s] for s in seeds])
    return AnytimeStudy(comparisons=comparisons, tables=tables, medians=medians)
