"""The integrator's substeps chosen by an accuracy budget: the fewest fixed RK4 substeps per
sample whose bias in every metric stays within a stated fraction of the Monte Carlo's own
sampling error."""

import dataclasses
import math
import time

import equinox as eqx
import jax
import numpy as np

from .._engine.options import FixedStep
from .runner import _as_key, _check_count, montecarlo
from .scenario import Scenario
from .uncertainty import Uncertainty


#: The default budget: an integration bias of at most half the Monte Carlo's standard error of
#: a metric's mean. A bias $b$ and a sampling error $s$ add in quadrature, so at $b = s/2$ the
#: run's total error is at most $\sqrt{1 + 1/4} = 1.12$ times its sampling error alone.
DEFAULT_FRACTION = 0.5

#: The substep counts tried by default, fewest first.
DEFAULT_CANDIDATES = (1, 2, 3, 4, 5, 6, 8, 10, 12, 16, 20)


@dataclasses.dataclass
class SubstepCheck:
    """The outcome of `jarc.check_substeps`.

    - `substeps`: the fewest candidate that holds the budget together with every larger
      candidate (None when the largest does not).
    - `reference`: the substeps of the reference run; `n`: the Monte Carlo size the budget is
      for; `fraction`: the budget as a fraction of the sampling error; `members`: the check's
      members (the first `members` members of the Monte Carlo with the same key).
    - `sample_period` (s): the controller's; the step of a candidate is `sample_period / N`.
    - `candidates`: `{N: {"passes", "ok_disagree", "metrics": {name: {...}}}}` for every
      candidate tried, fewest first (the search runs from the most substeps down and stops at
      the first that fails); per metric,
      in the metric's units: `bias` (the mean over the members of the candidate minus the
      reference), `bound` (`|bias|` plus two standard errors of that mean: the check's own
      uncertainty), `scatter` (the standard deviation of the per-member differences),
      `sampling_error` (the metric's standard deviation over the members / sqrt(`n`)), `max`
      (the largest per-member difference, for information); `share` =
      sqrt(`bound`^2 + `scatter`^2 / `n`) / `sampling_error`, the integrator's part of the
      mean's error against the sampling error, and `passes` (`share <= fraction`).
    - `seconds`: wall time of the check, compilation included.
    """

    substeps: int | None
    reference: int
    n: int
    fraction: float
    members: int
    sample_period: float
    candidates: dict
    seconds: float

    def to_json(self) -> dict:
        """The check as plain JSON values (for `summary.json`)."""
        return {
            "substeps": self.substeps,
            "step_s": None if self.substeps is None else self.sample_period / self.substeps,
            "reference": self.reference,
            "n": self.n,
            "fraction": self.fraction,
            "members": self.members,
            "rule": RULE,
            "candidates": {str(k): v for k, v in self.candidates.items()},
            "seconds": self.seconds,
        }


#: The rule in one sentence (recorded with every check).
RULE = (
    "fewest substeps N such that, at N and every larger candidate, no member's ok flag changes "
    "and, for every metric, "
    "sqrt(b^2 + sd(d)^2/n) <= fraction * sd(m_ref)/sqrt(n), with d = m_N - m_ref per member over "
    "the check's members and b = |mean(d)| + 2 sd(d)/sqrt(members)"
)


def _with_substeps(scenario: Scenario, substeps: int) -> Scenario:
    integrator = scenario.integrator
    return eqx.tree_at(
        lambda s: s.integrator,
        scenario,
        FixedStep(solver=integrator.solver, substeps=substeps, unroll=integrator.unroll),
    )


def _member_metrics(scenario, uncertainty, gains, key, members, devices):
    """The first `members` members of `jarc.montecarlo` with `key`, in one block per device."""
    block = max(2, -(-members // len(devices)))
    result = montecarlo(
        scenario,
        uncertainty,
        gains,
        n=members,
        key=key,
        chunk=max(2, members),
        block=block,
        devices=devices,
        progress=False,
    )
    return {"ok": result.ok, **result.metrics}


def _compare(candidate: dict, reference: dict, n: int, fraction: float) -> dict:
    ok_ref, ok_new = reference["ok"].astype(bool), candidate["ok"].astype(bool)
    both = ok_ref & ok_new
    metrics = {}
    for name in reference:
        if name == "ok":
            continue
        ref, new = reference[name], candidate[name]
        use = both & np.isfinite(ref) & np.isfinite(new)
        count = int(np.count_nonzero(use))
        if count < 2:
            metrics[name] = {"bias": None, "bound": None, "budget": None, "passes": False}
            continue
        diff = new[use] - ref[use]
        bias = float(np.mean(diff))
        scatter = float(np.std(diff, ddof=1))
        bound = abs(bias) + 2.0 * scatter / math.sqrt(count)
        sampling = float(np.std(ref[use], ddof=1)) / math.sqrt(n)
        # the integrator's share of the mean's error: its bias (bound) and the extra variance of
        # its member-to-member scatter, against the sampling error alone
        share_sq = bound**2 + scatter**2 / n
        metrics[name] = {
            "bias": bias,
            "bound": bound,
            "scatter": scatter,
            "sampling_error": sampling,
            "share": math.sqrt(share_sq) / sampling
            if sampling > 0
            else (0.0 if share_sq == 0 else math.inf),
            "max": float(np.max(np.abs(diff))),
        }
        metrics[name]["passes"] = bool(metrics[name]["share"] <= fraction)
    disagree = int(np.count_nonzero(ok_ref != ok_new))
    passes = disagree == 0 and all(m["passes"] for m in metrics.values())
    return {"passes": passes, "ok_disagree": disagree, "metrics": metrics}


def check_substeps(
    scenario: Scenario,
    uncertainty: Uncertainty,
    gains,
    *,
    n: int,
    fraction: float = DEFAULT_FRACTION,
    members: int = 64,
    candidates=DEFAULT_CANDIDATES,
    reference: int | None = None,
    key=0,
    devices=None,
) -> SubstepCheck:
    """The fewest fixed substeps per sample whose integration error is small against the
    sampling error of an `n`-member Monte Carlo of `scenario` under `uncertainty`.

    The rule: a Monte Carlo estimates each metric's distribution over the members, and its
    sampling error on a metric's mean is $s = \\sigma/\\sqrt n$ ($\\sigma$ the metric's spread
    over the members). A coarser integrator moves each member's metric by $d_i$: the mean of
    $d$ is a bias $b$ of every statistic, and the scatter of $d$ adds $\\mathrm{sd}(d)^2/n$ to the
    mean's variance. The check runs the first `members` members (member $i$ exactly as in
    `jarc.montecarlo` with the same `key`: its draw, road and sensor noise) with `reference`
    substeps and with each candidate, and picks the fewest substeps $N$ such that $N$ and every
    larger candidate hold the budget: no member changed its `ok` flag and, for every metric,

    $$\\sqrt{\\hat b^2 + \\mathrm{sd}(d)^2/n} \\le f\\,s, \\qquad
    \\hat b = |\\bar d| + 2\\,\\mathrm{sd}(d)/\\sqrt m,$$

    with $f$ = `fraction` and $\\hat b$ the bias with two standard errors of the check's own $m$
    members. With $f = 1/2$ the run's total error is at most $\\sqrt{1 + 1/4} = 1.12$ times its
    sampling error. Per-member differences need not be small: with quantised sensors a
    member's metrics move under round-off-level changes as under a new noise draw, which
    leaves the statistics unbiased; but a check of $m$ members can only bound the bias to
    $2\\,\\mathrm{sd}(d)/\\sqrt m$, so a scenario whose members scatter widely needs many
    members (or keeps a fine step).

    The budget shrinks as $1/\\sqrt n$: a larger run may need more substeps. What a check of
    $m$ members cannot see: a rare region of the uncertainty where the coarse step fails (a
    failure there is still flagged by the run's `ok`).

    **Arguments:**

    - `scenario`: a `jarc.Scenario` whose integrator is a `jarc.FixedStep` (its solver and
      unroll are kept; only the substeps change).
    - `uncertainty`: a `jarc.Uncertainty`; `gains`: the controller's gains.
    - `n`: the Monte Carlo's members (>= 1), which sets the budget.
    - `fraction`: the budget as a fraction of the sampling error (> 0, default 0.5: the total
      error at most 1.12 times the sampling error).
    - `members`: the check's members (>= 8): the first members of the Monte Carlo.
    - `candidates`: substep counts to try (integers >= 1), from the most down to the first that
      fails.
    - `reference`: the reference's substeps; default twice the largest candidate.
    - `key`: the Monte Carlo's key (an integer seed or a key); `devices`: as `jarc.batch_map`.

    **Returns:** a `jarc.SubstepCheck` (`substeps` None when no candidate holds the budget).
    """
    start = time.perf_counter()
    if not isinstance(scenario.integrator, FixedStep):
        raise TypeError(
            "check_substeps needs a scenario with integrator=jarc.FixedStep(...), got "
            f"{scenario.integrator!r}"
        )
    n = _check_count("n", n, 1, "members")
    members = _check_count("members", members, 8, "members")
    if not (isinstance(fraction, int | float) and math.isfinite(fraction) and fraction > 0):
        raise ValueError(
            f"fraction must be finite and > 0, got {fraction!r} (of the sampling error)"
        )
    counts = sorted({_check_count("candidates", c, 1, "substeps per sample") for c in candidates})
    if not counts:
        raise ValueError("candidates must hold at least one substep count")
    reference = 2 * counts[-1] if reference is None else reference
    reference = _check_count("reference", reference, 1, "substeps per sample")
    if reference <= counts[-1]:
        raise ValueError(
            f"reference must exceed every candidate, got reference={reference} and candidates "
            f"up to {counts[-1]} substeps per sample"
        )
    key = _as_key(key)
    scenario.validate(gains)
    uncertainty.validate(scenario)
    devices = list(jax.local_devices() if devices is None else devices)
    ref = _member_metrics(
        _with_substeps(scenario, reference), uncertainty, gains, key, members, devices
    )
    # from the most substeps down: the choice is the fewest of the candidates that all pass
    # from there up (a count that passes below a failing one passed by the luck of its members:
    # measured on the quarter car's cancellation, a rare one-sample current saturation that 2
    # and 3 substeps reproduced and 4 did not)
    results, chosen = {}, None
    for count in reversed(counts):
        values = _member_metrics(
            _with_substeps(scenario, count), uncertainty, gains, key, members, devices
        )
        results[count] = _compare(values, ref, n, float(fraction))
        if not results[count]["passes"]:
            break
        chosen = count
    results = dict(sorted(results.items()))
    return SubstepCheck(
        substeps=chosen,
        reference=reference,
        n=n,
        fraction=float(fraction),
        members=members,
        sample_period=float(scenario.controller.sample_period),
        candidates=results,
        seconds=time.perf_counter() - start,
    )
