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


def risk_weights(x, spec: str):
    """The weights $w_i$ with $\\sum_i w_i x_i$ = `risk_statistic(x, spec)` at `x` (shape
    `(n,)`): $1/n$ for the mean; for the CVaR of a tail of $m = (1 - \\alpha) n$ members,
    $1/m$ on the $\\lfloor m \\rfloor$ largest and $(m - \\lfloor m \\rfloor)/m$ on the next;
    the blend's mix of the two. The tail is the current one (ties broken by `jax.lax.top_k`)."""
    weight, alpha = parse_risk(spec)
    n = x.shape[0]
    mean = jnp.full(n, 1.0 / n, dtype=x.dtype)
    if alpha is None or weight == 0.0:
        return mean
    whole, fraction = jarc.stats.cvar_tail(n, alpha)
    _, order = jax.lax.top_k(x, whole + (1 if fraction > 0.0 else 0))
    tail = jnp.zeros(n, dtype=x.dtype).at[order[:whole]].set(1.0)
    if fraction > 0.0:
        tail = tail.at[order[whole]].set(fraction)
    tail = tail / (whole + fraction)
    return tail if weight == 1.0 else (1.0 - weight) * mean + weight * tail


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

    def residual(self, values):
        """$\\sqrt{w}\\max(0, (s - L)/L)$: the penalty is its square."""
        violation = jnp.maximum(0.0, (self.statistic(values) - self.limit) / self.limit)
        return jnp.sqrt(self.weight) * violation


#: The key stream of a `Certification`'s members: `fold_in(key, CERTIFICATION_STREAM)` of the
#: training or validation key, so they never coincide with the training members of that key.
CERTIFICATION_STREAM = zlib.crc32(b"tuning.certification")


class Barrier(eqx.Module):
    """A per-member barrier on a metric: $w\\,T\\,\\mathrm{softplus}((m_i - L)/T)$ added to
    member $i$'s loss, a failed member's included (its metric is computed on its trajectory up
    to the failure, which the engine keeps finite), so the gradient points away from the limit
    for every member, before and after it crosses: about 0 well below $L$, growing linearly by
    $w$ per unit of the metric above it, with a knee of width $T$.

    For the stability margin (`jarc.stability.Margins`: $\\max_k \\log\\mathrm{tr}P_N$ over the
    member's operating points) it is the barrier that lets the tuner see the instability edge:
    the margin grows smoothly as any mode of the linearised loop nears the unit circle.

    **Fields** (static): `metric` (a scenario metric), `limit` $L$ (in its unit), `weight`
    $w$ (>= 0, loss per unit of the metric), `temperature` $T$ (> 0, in the metric's unit).
    """

    metric: str = eqx.field(static=True)
    limit: float = eqx.field(static=True)
    weight: float = eqx.field(static=True, default=1.0)
    temperature: float = eqx.field(static=True, default=0.5)

    def __check_init__(self):
        for name, value, low in (("limit", self.limit, None), ("weight", self.weight, 0.0)):
            if not math.isfinite(value) or (low is not None and value < low):
                raise ValueError(
                    f"barrier on {self.metric!r}: {name} must be finite"
                    + (f" and >= {low:g}" if low is not None else "")
                    + f" (in the metric's unit), got {value!r}"
                )
        if not (math.isfinite(self.temperature) and self.temperature > 0):
            raise ValueError(
                f"barrier on {self.metric!r}: temperature must be finite and > 0 (in the "
                f"metric's unit), got {self.temperature!r}"
            )

    def member_terms(self, values):
        """Each member's barrier term, shape `(batch,)` (0 where the metric is not finite)."""
        metric = values[self.metric]
        finite = jnp.isfinite(metric)
        safe = jnp.where(finite, metric, self.limit)  # the double where
        term = (
            self.weight * self.temperature * jax.nn.softplus((safe - self.limit) / self.temperature)
        )
        return jnp.where(finite, term, 0.0)


def _safe_sqrt(x):
    """$\\sqrt{\\max(x, 0)}$ whose forward-mode derivative is finite everywhere: 0 where
    $x \\le 0$ (the double where). A CVaR's members outside the tail have weight 0, and
    $\\sqrt{w \\ell}$ at $w = 0$ has the tangent $0 / 0$: it made every Levenberg-Marquardt
    Jacobian of a CVaR loss NaN."""
    positive = x > 0.0
    return jnp.where(positive, jnp.sqrt(jnp.where(positive, x, 1.0)), 0.0)


def _failed_fraction(values):
    """The fraction of the members that failed, in the float dtype of the run (the mean of a
    boolean array is float32 in JAX even under x64); with `reference_ok` among the values
    (`Certification.reference`), only the members that failed where the reference held."""
    ok = values["ok"]
    failed = ~ok if "reference_ok" not in values else ~ok & values["reference_ok"]
    return jnp.sum(failed) / ok.shape[0]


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
    - `barriers` (static): `Barrier`s on the test members' metrics, their mean over the
        members added to the penalty (e.g. the stability margin on a stress set).
    - `failure_penalty` (static, >= 0): added times the fraction of the test's members that
        failed (0, the default: a failure enters each constraint at its limit, as in
        `Constraint`).
    - `reference` (optional): gains of the same controller whose failures excuse the
        design's: each evaluation also runs them on the same members (their gradient
        stopped), and the failure penalty counts only the members the design fails where
        the reference holds: the rule "no failure where the paper's design holds", not "fail
        less than the paper's design", which a stress set past the valve's speed turns into
        a pull away from the nominal optimum (measured on the cylinder: the paper's design
        fails on 40-47 % of its stress members over 10 s).

    An objective may hold several (`Objective.certification` a tuple): the $j$-th draws its
    members from `fold_in(key, CERTIFICATION_STREAM + j)`.
    """

    scenario: object
    uncertainty: object
    members: int = eqx.field(static=True, default=4)
    constraints: tuple[Constraint, ...] = eqx.field(static=True, default=())
    barriers: tuple[Barrier, ...] = eqx.field(static=True, default=())
    failure_penalty: float = eqx.field(static=True, default=0.0)
    reference: object = None

    def __check_init__(self):
        if isinstance(self.members, bool) or not isinstance(self.members, int) or self.members < 1:
            raise ValueError(
                f"Certification.members must be an integer >= 1 (members per evaluation), got "
                f"{self.members!r}"
            )
        if not (self.constraints or self.barriers or self.failure_penalty):
            raise ValueError(
                "a Certification needs at least one Constraint, Barrier or failure penalty"
            )
        if not (math.isfinite(self.failure_penalty) and self.failure_penalty >= 0):
            raise ValueError(
                f"Certification.failure_penalty must be finite and >= 0, got "
                f"{self.failure_penalty!r}"
            )

    def values(self, gains, key, index: int = 0):
        """The test's member values (`jarc.extend.montecarlo_member`, each leaf of shape
        `(members,)`) at `gains`, for the loss's `key` (`index`: the certification's place in
        its objective, which picks its key stream). Traceable."""
        stream = jax.random.fold_in(key, CERTIFICATION_STREAM + index)
        member = jarc.extend.montecarlo_member(self.scenario, self.uncertainty, stream)
        _, values = jarc.batch_map(member, gains, jnp.arange(self.members))
        if self.reference is not None:
            reference = jax.lax.stop_gradient(self.reference)
            _, held = jarc.batch_map(member, reference, jnp.arange(self.members))
            values = {**values, "reference_ok": held["ok"]}
        return values

    def penalty(self, values):
        """The constraints' penalties on the test's `values`, plus its barriers' mean over the
        members and the failure penalty times the failed fraction."""
        total = sum(c.penalty(values) for c in self.constraints)
        for barrier in self.barriers:
            total = total + jnp.mean(barrier.member_terms(values))
        if self.failure_penalty:
            total = total + self.failure_penalty * _failed_fraction(values)
        return total

    def residuals(self, values):
        """The penalty as a sum of squares (`Objective.residuals`)."""
        parts = [c.residual(values)[None] for c in self.constraints]
        n = values["ok"].shape[0]
        for barrier in self.barriers:
            parts.append(_safe_sqrt(barrier.member_terms(values) / n))
        if self.failure_penalty:
            parts.append(jnp.sqrt(self.failure_penalty * _failed_fraction(values))[None])
        return jnp.concatenate(parts) if parts else jnp.zeros(0)


class Objective(eqx.Module):
    """The loss of a batch of Monte Carlo members (`jarc.extend.montecarlo_member`'s `values`, each
    leaf of shape `(batch,)`):

    $$L = R\\Big(\\big[\\textstyle\\sum_j w_j\\, m_{ij} / s_j\\big]_i\\Big) + \\sum_c P_c,$$

    member $i$'s weighted sum of its metrics $m_{ij}$ over their scales $s_j$ (so each term is
    O(1)), the risk statistic $R$ over the batch (`risk`), plus each constraint's penalty $P_c$
    on its own statistic (`Constraint`). A failed member (`ok` False) has member loss
    `failure_penalty` instead, a constant with its gradient stopped: its frozen metrics never
    enter the loss or its gradient. Each `Barrier` adds a term to every member's loss, a
    failed member's included, whose gradient points away from its limit (the stability
    margin's: away from instability).

    **Fields** (static):

    - `terms`: `((metric, scale, weight), ...)`, the scale in the metric's unit (e.g.
        `(("force_error_std", 100.0, 1.0),)`: force tracking, N, over 100 N).
    - `risk`: `"mean"`, `"cvar:A"` (the mean of the worst 1 - A of the members, A in (0, 1);
        the batch must hold a tail of at least one member) or `"blend:W:A"` ((1 - W) mean + W
        CVaR_A). Default `"mean"`.
    - `constraints`: `Constraint`s on the training members' metrics; default none.
    - `failure_penalty`: a failed member's loss, in units of the terms (default 10: ten times
        a member at the scales).
    - `certification`: a `Certification` (constraints on a test scenario of their own, run at
        every evaluation of the loss: `tuning.make_loss`), a tuple of them, or None (default).
    - `barriers`: `Barrier`s on per-member metrics (e.g. the stability margin); default none.

    The objectives of the papers' problems are `tuning.papers.quarter_car.objective` (force
    tracking, the saturation limit, and the paper's instability criterion on its sine road)
    and `tuning.papers.cylinder.objective`.
    """

    terms: tuple[tuple[str, float, float], ...] = eqx.field(static=True)
    risk: str = eqx.field(static=True, default="mean")
    constraints: tuple[Constraint, ...] = eqx.field(static=True, default=())
    failure_penalty: float = eqx.field(static=True, default=10.0)
    certification: "Certification | tuple[Certification, ...] | None" = None
    barriers: tuple[Barrier, ...] = eqx.field(static=True, default=())

    @property
    def certifications(self) -> tuple:
        """The objective's certifications as a tuple (empty without one)."""
        if self.certification is None:
            return ()
        if isinstance(self.certification, Certification):
            return (self.certification,)
        return tuple(self.certification)

    def certification_values(self, gains, key):
        """Every certification's member values at `gains` for the loss's `key`: a dict for one
        certification, a tuple of dicts for several, None without one. Traceable."""
        tests = self.certifications
        if not tests:
            return None
        values = tuple(t.values(gains, key, index=j) for j, t in enumerate(tests))
        return values[0] if isinstance(self.certification, Certification) else values

    def _paired(self, certification_values):
        tests = self.certifications
        if not tests:
            return ()
        if certification_values is None:
            raise ValueError(
                "this Objective has a certification: pass its values "
                "(objective.certification_values(gains, key)) as certification_values"
            )
        if isinstance(self.certification, Certification):
            certification_values = (certification_values,)
        return tuple(zip(tests, certification_values))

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

    def _check_metrics(self, values) -> None:
        needed = [m for m, _, _ in self.terms] + [c.metric for c in self.constraints] + ["ok"]
        needed += [b.metric for b in self.barriers]
        missing = sorted(set(needed) - set(values))
        if missing:
            raise ValueError(
                f"the members' values lack {missing}; they hold {sorted(values)} (a scenario's "
                "metrics with 'ok')"
            )

    def member_losses(self, values):
        """Each member's loss, shape `(batch,)`: its weighted, scaled terms, or
        `failure_penalty` (gradient stopped) where it failed; plus every barrier's term, for
        a failed member too (its gradient then points away from the failure)."""
        self._check_metrics(values)
        ok = values["ok"]
        total = 0.0
        for metric, scale, weight in self.terms:
            # the double where: a failed member's metric is replaced before it is used, so not
            # even a zero cotangent reaches its (possibly non-finite) frozen value
            safe = jnp.where(ok, values[metric], 0.0)
            total = total + weight * safe / scale
        penalty = jax.lax.stop_gradient(jnp.asarray(self.failure_penalty, dtype=total.dtype))
        losses = jnp.where(ok, total, penalty)
        for barrier in self.barriers:
            losses = losses + barrier.member_terms(values)
        return losses

    def __call__(self, values, certification_values=None):
        """The scalar loss of a batch of members' `values` (JAX, differentiable), plus the
        certification's penalties on `certification_values` (`Certification.values`; required
        when the objective has a certification)."""
        loss = risk_statistic(self.member_losses(values), self.risk)
        for constraint in self.constraints:
            loss = loss + constraint.penalty(values)
        for test, test_values in self._paired(certification_values):
            loss = loss + test.penalty(test_values)
        return loss

    def residuals(self, values, certification_values=None):
        """The loss as a sum of squares, `loss == sum(residuals**2)` (JAX, differentiable): per
        member $\\sqrt{w_i \\ell_i}$ ($\\ell_i$ its member loss, $w_i$ its weight in the risk:
        $1/n$ for the mean, the tail's weights for the CVaR, their blend), then per constraint
        (a certification's included) $\\sqrt{W}\\max(0, (s - L)/L)$. The residual vector of a
        Gauss-Newton / Levenberg-Marquardt step (`tuning.LevenbergMarquardt`); the tail's
        weights are held at the current point (the CVaR is piecewise linear in the members)."""
        losses = self.member_losses(values)
        weights = jax.lax.stop_gradient(risk_weights(losses, self.risk))
        parts = [jnp.sqrt(weights) * _safe_sqrt(losses)]
        for constraint in self.constraints:
            parts.append(constraint.residual(values)[None])
        for test, test_values in self._paired(certification_values):
            parts.append(test.residuals(test_values))
        return jnp.concatenate(parts)

    def report(self, values, certification_values=None) -> dict[str, float]:
        """The loss and its parts as Python floats: `loss`, `risk` (the terms' risk statistic),
        per term `<metric>` (its mean over the members that did not fail, in the metric's
        unit), per constraint `<metric>_statistic` and `<metric>_penalty` (a certification's
        as `certification_<metric>_statistic` / `_penalty`), `failures` (count) and
        `failure_fraction`."""
        self._check_metrics(values)
        ok = values["ok"]
        out = {"loss": float(self(values, certification_values))}
        for j, (test, test_values) in enumerate(self._paired(certification_values)):
            prefix = "certification" if j == 0 else f"certification{j}"
            for constraint in test.constraints:
                name = f"{prefix}_{constraint.metric}"
                out[f"{name}_statistic"] = float(constraint.statistic(test_values))
                out[f"{name}_penalty"] = float(constraint.penalty(test_values))
            out[f"{prefix}_penalty"] = float(test.penalty(test_values))
        out["risk"] = float(risk_statistic(self.member_losses(values), self.risk))
        for metric, _, _ in self.terms:
            out[metric] = float(
                jnp.sum(jnp.where(ok, values[metric], 0.0)) / jnp.maximum(jnp.sum(ok), 1)
            )
        for constraint in self.constraints:
            out[f"{constraint.metric}_statistic"] = float(constraint.statistic(values))
            out[f"{constraint.metric}_penalty"] = float(constraint.penalty(values))
        for barrier in self.barriers:
            out[f"{barrier.metric}_barrier"] = float(jnp.mean(barrier.member_terms(values)))
        failures = int(jnp.sum(~ok))
        out["failures"] = failures
        out["failure_fraction"] = failures / int(ok.shape[0])
        return out
