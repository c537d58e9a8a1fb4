"""Fixed designs (a paper's, a tuned one from an earlier run, a hand-picked one) scored on the
same held-out members, with their summary rows and paired differences: the held-out half of
`compare_designs` without a race."""

import dataclasses
import time
from collections.abc import Mapping, Sequence

import numpy as np

from ._heldout import HeldoutSet, design_summary, paired_differences, score_design


@dataclasses.dataclass(frozen=True)
class HeldoutComparison:
    """What `compare_fixed_designs` found.

    **Fields:**

    - `designs`: `{name: gains}`, in the order given.
    - `sets`: the `HeldoutSet`s; `runs[design][set]`: their `jarc.MonteCarloResult`s.
    - `summaries[design]`: one row per design (`design_summary`'s keys, without `gains`),
        with `<prefix>failures_where_<reference>_holds` per set when a reference is given.
    - `paired[set][metric]["<first> - <design>"]`: `paired_difference` on the members both
        designs kept, for each set's `paired` metrics.
    - `timing`: seconds of each design's held-out runs (`<design>_s`) and of the whole call
        (`total_s`).
    """

    designs: dict
    sets: tuple
    runs: dict
    summaries: dict
    paired: dict
    timing: dict

    def to_json(self) -> dict:
        """The comparison as JSON values: `heldout` (per set its members, horizon, prefix and
        description), `designs` (the summary rows), `paired`, `timing`."""
        return {
            "heldout": {
                s.name: {
                    "members": s.members,
                    "horizon_s": s.scenario.horizon,
                    "prefix": s.prefix,
                    "description": s.description,
                }
                for s in self.sets
            },
            "designs": self.summaries,
            "paired": self.paired,
            "timing": self.timing,
        }


def compare_fixed_designs(
    designs: Mapping[str, object],
    sets: Sequence[HeldoutSet],
    *,
    seed: int = 0,
    first: str | None = None,
    reference: str | None = None,
    scenarios: Mapping[str, Mapping[str, object]] | None = None,
) -> HeldoutComparison:
    """Score every design of `designs` on every held-out set of `sets` (`score_design`: the
    same members for all, member $i$ of a set from `fold_in(set.key, i)`), then its summary
    row (`design_summary`) and the paired differences of `first` minus every other design
    (`paired_differences`, bootstrap seed `seed`).

    **Arguments:**

    - `designs`: `{name: gains}` (e.g. the paper's gains, `comparison.designs["tuned"].gains`
        of earlier runs).
    - `sets`: the held-out sets (at least one).
    - `seed`: the bootstrap's resampling seed.
    - `first`: the design whose differences against the others are paired (default the first
        of `designs`).
    - `reference`: a design whose holds count the others' failures: per set
        `<prefix>failures_where_<reference>_holds`, the members a design fails where
        `reference` does not (the rule of a stress set); None: not counted.
    - `scenarios`: `{design: {set name: scenario}}`: run a design on another scenario for a
        set, with the set's members unchanged (its key and uncertainty), e.g. a design of
        another controller or a longer horizon.

    **Returns:** a `HeldoutComparison`.

    **Raises:** `ValueError` before any work for no designs or no sets, a `first` or a
    `reference` that is not a design, or a scenario for an unknown design or set.
    """
    began = time.perf_counter()
    designs = dict(designs)
    sets = tuple(sets)
    if not designs:
        raise ValueError("compare_fixed_designs: give at least one design")
    if not sets or not all(isinstance(s, HeldoutSet) for s in sets):
        raise ValueError(
            f"compare_fixed_designs: sets must be one or more tuning.experiments.HeldoutSet, "
            f"got {sets!r}"
        )
    first = next(iter(designs)) if first is None else first
    for role, name in (("first", first), ("reference", reference)):
        if name is not None and name not in designs:
            raise ValueError(
                f"compare_fixed_designs: {role} {name!r} is not one of the designs {list(designs)}"
            )
    scenarios = dict(scenarios or {})
    names = {s.name for s in sets}
    for design, by_set in scenarios.items():
        unknown = sorted(set(by_set) - names)
        if design not in designs or unknown:
            raise ValueError(
                f"compare_fixed_designs: scenarios for {design!r} on {sorted(by_set)}: the "
                f"designs are {list(designs)}, the sets {sorted(names)}"
            )
    runs, summaries, timing = {}, {}, {}
    for name, gains in designs.items():
        own = scenarios.get(name, {})
        design_sets = tuple(
            dataclasses.replace(s, scenario=own[s.name]) if s.name in own else s for s in sets
        )
        started = time.perf_counter()
        runs[name] = score_design(design_sets, gains)
        timing[f"{name}_s"] = time.perf_counter() - started
        row = design_summary(gains, (), design_sets, runs[name], seconds=timing[f"{name}_s"])
        row.pop("gains")
        summaries[name] = row
    if reference is not None:
        for name in designs:
            for s in sets:
                holds = np.asarray(runs[reference][s.name].ok)
                failed = ~np.asarray(runs[name][s.name].ok)
                key = f"{s.prefix}failures_where_{reference}_holds"
                summaries[name][key] = int(np.sum(failed & holds))
    paired = paired_differences(sets, runs, seed=seed, first=first)
    timing["total_s"] = time.perf_counter() - began
    return HeldoutComparison(
        designs=designs,
        sets=sets,
        runs=runs,
        summaries=summaries,
        paired=paired,
        timing=timing,
    )
