"""Experiments over tuning problems, as functions returning result objects:
`compare_designs` (a race of searches, every design on the same held-out sets, summary rows
and paired differences) and `pareto_sweep` (a two-cost front, one tuning per weight), with the
held-out sets (`HeldoutSet`, `score_design`, `design_summary`, `paired_differences`,
`paired_difference`), the keys of an experiment (`experiment_keys`) and two-cost fronts
(`pareto_front`, `hypervolume_2d`, `dominates`)."""

from ._anytime import (
    AnytimeStudy as AnytimeStudy,
    anytime_medians as anytime_medians,
    anytime_study as anytime_study,
    anytime_table as anytime_table,
    best_at as best_at,
    time_to as time_to,
)
from ._compare import Comparison as Comparison, Design as Design, compare_designs as compare_designs
from ._fixed import (
    HeldoutComparison as HeldoutComparison,
    compare_fixed_designs as compare_fixed_designs,
)
from ._heldout import (
    STATISTICS as STATISTICS,
    HeldoutSet as HeldoutSet,
    design_summary as design_summary,
    experiment_keys as experiment_keys,
    heldout_chunk as heldout_chunk,
    paired_differences as paired_differences,
    probe_means as probe_means,
    score_design as score_design,
)
from ._paired import paired_difference as paired_difference
from ._pareto import (
    ParetoResult as ParetoResult,
    dominates as dominates,
    hypervolume_2d as hypervolume_2d,
    pareto_front as pareto_front,
    pareto_sweep as pareto_sweep,
)


__all__ = [
    "AnytimeStudy",
    "Comparison",
    "Design",
    "HeldoutComparison",
    "HeldoutSet",
    "ParetoResult",
    "STATISTICS",
    "anytime_medians",
    "anytime_study",
    "anytime_table",
    "best_at",
    "compare_designs",
    "compare_fixed_designs",
    "design_summary",
    "dominates",
    "experiment_keys",
    "heldout_chunk",
    "hypervolume_2d",
    "paired_difference",
    "paired_differences",
    "pareto_front",
    "pareto_sweep",
    "probe_means",
    "score_design",
    "time_to",
]
