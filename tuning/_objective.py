"""The tuning loss of a batch of Monte Carlo members: scaled metric terms, a risk measure over
the batch, constraint penalties and a fixed price for a failed member."""

import math
import zlib

import equinox as eqx
import jax
import jax.numpy as jnp

import jarc
from jarc.stats import cvar


def _parse_alpha(text: str, spec: str) -> float:
    try:
        alpha = float(text)
    except ValueError:
        alpha = math.nan
    if not 0.0 < alpha < 1.0:
        raise ValueError(
            f"risk {spec!r}: the CVaR level alpha must be in (0, 1) (the tail holds the worst "
            f"1 - alpha of the members), got {text!r}; e.g. 'cvar:0.9'"
        )
    return alpha


def parse_risk(spec: str) -> tuple[float, float | None]:
    """A risk name to `(cvar_weight, alpha)`: `"mean"` -> `(0, None)`, `"cvar:A"` -> `(1, A)`,
    `"blend:W:A"` -> `(W, A)` (the statistic $(1 - W)\\,\\mathrm{mean} + W\\,\\mathrm{CVaR}_A$)."""
    parts = spec.split(":")
    if parts == ["mean"]:
        return 0.0, None
    if parts[0] == "cvar" and len(parts) == 2:
        return 1.0, _parse_alpha(parts[1], spec)
    if parts[0] == "blend" and len(parts) == 3:
        try:
            weight = float(parts[1])
        except ValueError:
            weight = math.nan
        if not 0.0 <= weight <= 1.0:
            raise ValueError(
                f"risk {spec!r}: the blend's CVaR weight must be in [0, 1], got {parts[1]!r}"
            )
        return weight, _parse_alpha(parts[2], spec)
    raise ValueError(
        f"risk must be 'mean', 'cvar:ALPHA' or 'blend:WEIGHT:ALPHA' (e.g. 'cvar:0.9', "
        f"'blend:0.5:0.9'), got {spec!r}"
    )


def risk_statistic(x, spec: str):
    """The risk statistic `spec` (`"mean"`, `"cvar:A"`, `"blend:W:A"`; `parse_risk`) of a 1-D
    sample, in JAX and differentiable (the CVaR is `jarc.stats.cvar`)."""
    weight, alpha = parse_risk(spec)
    mean = jnp.mean(x)
    if alpha is None or weight == 0.0:
        return mean
    tail = cvar(x, alpha)
    return tail if weight == 1.0 else (1.0 - weight) * mean + weight * tail


class Constraint(eqx.Module):
    """A soft constraint `risk(metric) <= limit` over a batch, priced by the hinge-squared
    penalty $w\\,\\max(0, (s - L)/L)^2$ on the violation relative to the limit $L$ (so a 10 %
    violation costs $0.01 w$ whatever the metric's unit).

    **Fields:** `metric` (a scenario metric name), `limit` (> 0, in the metric's unit),
    `risk` (the statistic over the batch, as `Objective.risk`; default `"mean"`), `weight`
    (>= 0, default 10).

    A failed member enters the statistic at the limit exactly (its frozen metrics never do): it
    neither violates nor relaxes the constraint, and it is paid for by the failure penalty.
    """

    metric: str = eqx.field(static=True)
    limit: float = eqx.field(static=True)
    risk: str = eqx.field(static=True, default="mean")
    weight: float = eqx.field(static=True, default=10.0)

    def __check_init__(self):
        parse_risk(self.risk)
        if not (math.isfinite(self.limit) and self.limit > 0):
            raise ValueError(
                f"constraint on {self.metric!r}: the limit must be finite and > 0 (in the "
                f"metric's unit), got {self.limit!r}"
            )
        if not (math.isfinite(self.weight) and self.weight >= 0):
            raise ValueError(
                f"constraint on {self.metric!r}: the weight must be finite and >= 0, got "
                f"{self.weight!r}"
            )

    def statistic(self, values):
        ok = values["ok"]
        metric = jnp.where(ok, values[self.metric], self.limit)
        return risk_statistic(metric, self.risk)

    def penalty(self, values):
        violation = jnp.maximum(0.0, (self.statistic(values) - self.limit) / self.limit)
        return self.weight * violation**2


# The default of seed 1's quarter car on the training members: a design that saturates the valve
# current more than 1 % of the time is not a design. (The instability indicator's limit of
# 2.5 N belongs to the paper's own sine-road test: `Certification`, `tuning.quarter_car_objective`.)
DEFAULT_CONSTRAINTS = (Constraint("current_saturation_fraction", 0.01),)

#: The key stream of a `Certification`'s members: `fold_in(key, CERTIFICATION_STREAM)` of the
#: training or validation key, so they never coincide with the training members of that key.
CERTIFICATION_STREAM = zlib.crc32(b"tuning.certification")


class Certification(eqx.Module):
    """Constraints checked on a scenario of their own: the design must pass a fixed test (for
    seed 1 the paper's: its sine road, where the instability indicator's 2.5 N limit was set)
    while the loss is scored on the training members (random roads, where the same limit means
    nothing: measured, the indicator's time-mean of the paper's gains is 3.1, 6.1 and 12.1 N on
    ISO 8608 A, B and C roads at 20 m/s, road-driven band content, not instability).

    **Fields:**

    - `scenario`: a `jarc.Scenario` (the test).
    - `uncertainty`: a `jarc.Uncertainty` over it (e.g. the plant's spread without the road).
    - `members` (static, >= 1): members per evaluation, drawn from `fold_in(key,
        CERTIFICATION_STREAM)` of the loss's key (so the training steps see fresh ones and the
        validation set a fixed set).
    - `constraints` (static): `Constraint`s on the test's metrics, each on its own risk
        statistic over the `members`.
    """

    scenario: object
    uncertainty: object
    members: int = eqx.field(static=True, default=4)
    constraints: tuple[Constraint, ...] = eqx.field(static=True, default=())

    def __check_init__(self):
        if isinstance(self.members, bool) or not isinstance(self.members, int) or self.members < 1:
            raise ValueError(
                f"Certification.members must be an integer >= 1 (members per evaluation), got "
                f"{self.members!r}"
            )
        if not self.constraints:
            raise ValueError("a Certification needs at least one Constraint")

    def values(self, gains, key):
        """The test's member values (`jarc.extend.montecarlo_member`, each leaf of shape
        `(members,)`) at `gains`, for the loss's `key`. Traceable."""
        member = jarc.extend.montecarlo_member(
            self.scenario, self.uncertainty, jax.random.fold_in(key, CERTIFICATION_STREAM)
        )
        _, values = jarc.batch_map(member, gains, jnp.arange(self.members))
        return values

    def penalty(self, values):
        """The sum of the constraints' penalties on the test's `values`."""
        return sum(c.penalty(values) for c in self.constraints)


class Objective(eqx.Module):
    """The loss of a batch of Monte Carlo members (`jarc.extend.montecarlo_member`'s `values`, each
    leaf of shape `(batch,)`):

    $$L = R\\Big(\\big[\\textstyle\\sum_j w_j\\, m_{ij} / s_j\\big]_i\\Big) + \\sum_c P_c,$$

    member $i$'s weighted sum of its metrics $m_{ij}$ over their scales $s_j$ (so each term is
    O(1)), the risk statistic $R$ over the batch (`risk`), plus each constraint's penalty $P_c$
    on its own statistic (`Constraint`). A failed member (`ok` False) has member loss
    `failure_penalty` instead, a constant with its gradient stopped: its frozen metrics never
    enter the loss or its gradient.

    **Fields** (static):

    - `terms`: `((metric, scale, weight), ...)`, the scale in the metric's unit; default
        `(("force_error_std", 100.0, 1.0),)` (force tracking, N, over 100 N).
    - `risk`: `"mean"`, `"cvar:A"` (the mean of the worst 1 - A of the members, A in (0, 1);
        the batch must hold a tail of at least one member) or `"blend:W:A"` ((1 - W) mean + W
        CVaR_A). Default `"mean"`.
    - `constraints`: `Constraint`s on the training members' metrics; default
        `current_saturation_fraction` <= 0.01 (the mean over the batch, weight 10).
    - `failure_penalty`: a failed member's loss, in units of the terms (default 10: ten times
        a member at the scales).
    - `certification`: a `Certification` (constraints on a test scenario of their own, run at
        every evaluation of the loss: `tuning.make_loss`), or None (default).

    `tuning.quarter_car_objective` builds seed 1's: force tracking, the saturation limit, and
    the paper's instability criterion (indicator time-mean < 2.5 N) on the paper's sine road.
    """

    terms: tuple[tuple[str, float, float], ...] = eqx.field(
        static=True, default=(("force_error_std", 100.0, 1.0),)
    )
    risk: str = eqx.field(static=True, default="mean")
    constraints: tuple[Constraint, ...] = eqx.field(static=True, default=DEFAULT_CONSTRAINTS)
    failure_penalty: float = eqx.field(static=True, default=10.0)
    certification: Certification | None = None

    def __check_init__(self):
        parse_risk(self.risk)
        if not self.terms:
            raise ValueError("an Objective needs at least one metric term (metric, scale, weight)")
        for term in self.terms:
            if len(term) != 3:
                raise ValueError(f"a term is (metric, scale, weight), got {term!r}")
            metric, scale, weight = term
            if not (math.isfinite(scale) and scale > 0):
                raise ValueError(
                    f"term {metric!r}: the scale must be finite and > 0 (in the metric's unit), "
                    f"got {scale!r}"
                )
            if not (math.isfinite(weight) and weight >= 0):
                raise ValueError(f"term {metric!r}: the weight must be >= 0, got {weight!r}")
        if not (math.isfinite(self.failure_penalty) and self.failure_penalty >= 0):
            raise ValueError(
                f"failure_penalty must be finite and >= 0, got {self.failure_penalty!r}"
            )

    def check(self, space) -> None:
        """ValueError for a degenerate objective over `space` (a `GainSpace`): tuning an entry
        of the LQ gain with force tracking as the only term, where shrinking $K$ shrinks the
        demanded force, so the optimum is no control at all."""
        lq = [n for n in space.names if n.split(".")[-1].startswith("lq_gain")]
        tracked = {metric for metric, _, weight in self.terms if weight > 0}
        if lq and tracked <= {"force_error_std"}:
            raise ValueError(
                f"tuning {lq} with force_error_std as the only term is degenerate: shrinking "
                "the LQ gain shrinks the demanded force and its tracking error with it (the "
                "optimum is no suspension); add a ride or handling term such as "
                "('body_acceleration_rms', 1.0, 1.0) or leave lq_gain out of the GainSpace"
            )

    def _check_metrics(self, values) -> None:
        needed = [m for m, _, _ in self.terms] + [c.metric for c in self.constraints] + ["ok"]
        missing = sorted(set(needed) - set(values))
        if missing:
            raise ValueError(
                f"the members' values lack {missing}; they hold {sorted(values)} (a scenario's "
                "metrics with 'ok')"
            )

    def member_losses(self, values):
        """Each member's loss, shape `(batch,)`: its weighted, scaled terms, or
        `failure_penalty` (gradient stopped) where it failed."""
        self._check_metrics(values)
        ok = values["ok"]
        total = 0.0
        for metric, scale, weight in self.terms:
            # the double where: a failed member's metric is replaced before it is used, so not
            # even a zero cotangent reaches its (possibly non-finite) frozen value
            safe = jnp.where(ok, values[metric], 0.0)
            total = total + weight * safe / scale
        penalty = jax.lax.stop_gradient(jnp.asarray(self.failure_penalty, dtype=total.dtype))
        return jnp.where(ok, total, penalty)

    def __call__(self, values, certification_values=None):
        """The scalar loss of a batch of members' `values` (JAX, differentiable), plus the
        certification's penalties on `certification_values` (`Certification.values`; required
        when the objective has a certification)."""
        loss = risk_statistic(self.member_losses(values), self.risk)
        for constraint in self.constraints:
            loss = loss + constraint.penalty(values)
        if self.certification is not None:
            if certification_values is None:
                raise ValueError(
                    "this Objective has a certification: pass its values "
                    "(objective.certification.values(gains, key)) as certification_values"
                )
            loss = loss + self.certification.penalty(certification_values)
        return loss

    def report(self, values, certification_values=None) -> dict[str, float]:
        """The loss and its parts as Python floats: `loss`, `risk` (the terms' risk statistic),
        per term `<metric>` (its mean over the members that did not fail, in the metric's
        unit), per constraint `<metric>_statistic` and `<metric>_penalty` (a certification's
        as `certification_<metric>_statistic` / `_penalty`), `failures` (count) and
        `failure_fraction`."""
        self._check_metrics(values)
        ok = values["ok"]
        out = {"loss": float(self(values, certification_values))}
        if self.certification is not None:
            for constraint in self.certification.constraints:
                name = f"certification_{constraint.metric}"
                out[f"{name}_statistic"] = float(constraint.statistic(certification_values))
                out[f"{name}_penalty"] = float(constraint.penalty(certification_values))
        out["risk"] = float(risk_statistic(self.member_losses(values), self.risk))
        for metric, _, _ in self.terms:
            out[metric] = float(
                jnp.sum(jnp.where(ok, values[metric], 0.0)) / jnp.maximum(jnp.sum(ok), 1)
            )
        for constraint in self.constraints:
            out[f"{constraint.metric}_statistic"] = float(constraint.statistic(values))
            out[f"{constraint.metric}_penalty"] = float(constraint.penalty(values))
        failures = int(jnp.sum(~ok))
        out["failures"] = failures
        out["failure_fraction"] = failures / int(ok.shape[0])
        return out
