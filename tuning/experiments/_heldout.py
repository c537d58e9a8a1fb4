"""The held-out sets every design is scored on after a search, with keys of their own, and
what a design's scores on them say: its summary row, the paired differences between designs,
the means that set a budget."""

import dataclasses
import math
from collections.abc import Callable, Sequence

import jax
import numpy as np

import jarc

from .._core import get_gain
from ._paired import paired_difference


#: The statistics of every held-out metric in a design's summary row.
STATISTICS = ("mean", "p90", "cvar90", "max")


def experiment_keys(seed: int):
    """The two root keys of an experiment of integer `seed`: `(tuning_key, heldout_key)`,
    disjoint by construction (`jax.random.split(jax.random.key(seed))`). `compare_designs`
    tunes and validates on the first; give the held-out sets keys of the second (as
    the papers' held-out sets do, `tuning.papers.quarter_car.heldout_sets`)."""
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
