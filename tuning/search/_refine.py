"""Step control by results: a trust region on the validation loss and the stability margins,
with the steepest-descent step of a gradient estimator or a Levenberg-Marquardt step on the
loss's residuals (forward-mode Jacobian through the rollouts), from several starts at once.

Every step proposes a point per start, scores every proposal on the fixed validation members
(one batch over the starts) and accepts a proposal only if it lowers that start's validation
loss and no validation member of it fails or crosses the stability margin's limit; an accepted
step widens the start's trust region (or lowers its damping), a rejected one narrows it (or
raises it) and the start stays where it was. So every point a start keeps is better on the
validation members than the one before it and stable on every one of them."""

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np

import jarc

from .._core import ConfigError, check_int, make_loss, member_indices, problem_fingerprint
from ..estimators import AbstractEstimator, Pathwise
from ._adam import SMOOTHING_STREAM, check_estimator
from ._base import AbstractSearch, Context


def _check_step_control(control, positive) -> None:
    owner = type(control).__name__
    for name in positive:
        value = getattr(control, name)
        if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
            raise ConfigError(owner, name, f"must be a finite number > 0, got {value!r}")
    check_int("steps", control.steps, 1, "steps", owner)
    check_int("members", control.members, 1, "members", owner)
    check_int("patience", control.patience, 1, "steps without an accepted step", owner)
    if not isinstance(control.resample, bool):
        raise ConfigError(owner, "resample", f"must be True or False, got {control.resample!r}")


@dataclasses.dataclass(frozen=True)
class _Refinement(AbstractSearch):
    """What the trust region and Levenberg-Marquardt share: the starts, the proposals scored
    on the validation members in one batch, acceptance by results."""

    def _control_fields(self) -> tuple:
        raise NotImplementedError

    def init(self, context: Context, starts):
        problem = context.problem
        space = problem.space
        starts = _checked_starts(space, problem.start if starts is None else starts)
        margin = _margin_check(self, problem.objective)
        if self.levenberg:
            # forward-mode derivatives through the rollouts
            problem = problem.with_adjoint(jarc.AutodiffAdjoint(False))
            estimator, report = None, None
            labels = ("levenberg-marquardt",) * space.size
        else:
            self.estimator.check(problem)
            estimator, report = self.estimator.resolve(
                make_loss(problem),
                jnp.asarray(starts[0]),
                context.validation_key,
                context.validation_indices,
                names=space.names,
            )
            labels = estimator.labels(space.size)
        traces = [0]
        propose, validate = self._programs(context, problem, estimator, margin, traces)
        K = starts.shape[0]
        first_scale = self.damping if self.levenberg else self.radius
        arrays = {"z": starts, "best_z": starts, "scale": np.full(K, first_scale)}
        fingerprint = problem_fingerprint(
            problem,
            key=context.key,
            steps=self.steps,
            members=self.members,
            validation_members=context.validation_members,
            optimizer=f"{type(self).__name__}{self._control_fields()!r}",
            patience=self.patience,
            max_skipped=0,
        )
        if not self.resample:
            fingerprint = {**fingerprint, "resample": False}
        extra = {} if estimator is None else estimator.fingerprint()
        fingerprint = {**fingerprint, "estimator": list(labels), "starts": starts.tolist(), **extra}
        return {
            "propose": propose,
            "validate": validate,
            "traces": traces,
            "estimator": estimator,
            "labels": labels,
            "report": report,
            "fingerprint": fingerprint,
            "arrays": arrays,
            "starts": starts,
            "margin": margin,
            "loop": None,
            "resumed_from": None,
            "certified": context.certification_members,
        }

    def _programs(self, context, problem, estimator, margin, traces):
        """The compiled proposal of every start (one batch over the starts) and the
        validation of the proposals (their loss, failures and margins)."""
        space, objective = problem.space, problem.objective
        loss = make_loss(problem)
        validation_key, validation_indices = context.validation_key, context.validation_indices
        train_members = member_indices(self.members)
        train_key = context.train_key
        smoothing_key = jax.random.fold_in(train_key, SMOOTHING_STREAM)
        lower, upper = space.coordinate_bounds()
        low, high = jnp.asarray(lower), jnp.asarray(upper)

        def residuals(z, step_key):
            gains = problem.gains(z)
            member = jarc.extend.montecarlo_member(problem.scenario, problem.uncertainty, step_key)
            _, values = jarc.batch_map(member, gains, train_members)
            return objective.residuals(values, objective.certification_values(gains, step_key))

        def propose_one(z, scale, step_key, step):
            if self.levenberg:
                r = residuals(z, step_key)
                J = jax.jacfwd(residuals)(z, step_key)
                value = jnp.sum(r**2)
                grad = 2.0 * J.T @ r
                delta = _levenberg_step(J, r, z, scale, low, high, self)
            else:
                noise = jax.random.fold_in(smoothing_key, step)
                value, grad = estimator(loss, z, step_key, train_members, noise=noise)[:2]
                direction = jnp.where(_held(z, grad, low, high), 0.0, grad)
                delta = -scale * direction / jnp.maximum(jnp.linalg.norm(direction), 1e-300)
            finite = (
                jnp.isfinite(value) & jnp.all(jnp.isfinite(grad)) & jnp.all(jnp.isfinite(delta))
            )
            proposal = space.project(z + jnp.where(finite, delta, 0.0))
            return proposal, value, jnp.linalg.norm(grad), finite

        @jax.jit
        def propose(z, scale, step):
            traces[0] += 1
            step_key = _step_key(train_key, step, self.resample)
            return jax.vmap(propose_one, in_axes=(0, 0, None, None))(z, scale, step_key, step)

        @jax.jit
        def validate(z):
            def one(z):
                value, values = loss(z, validation_key, validation_indices)
                failures = jnp.sum(~values["ok"])
                worst = jnp.max(values[margin[0]]) if margin is not None else jnp.zeros(())
                over = jnp.sum(values[margin[0]] > margin[1]) if margin is not None else 0
                return value, failures, worst, over

            return jax.vmap(one)(z)

        return propose, validate

    def programs(self, context, state):
        arrays = state["arrays"]
        return (
            (state["propose"], (arrays["z"], arrays["scale"], np.int32(1))),
            (state["validate"], (arrays["z"],)),
        )

    def start(self, context, state):
        found = context.resume(state["arrays"], state["fingerprint"])
        if found is not None:
            step, arrays, loop = found
            return {**state, "arrays": arrays, "loop": loop, "resumed_from": step}
        starts = state["starts"]
        value, failures, worst, over = jax.device_get(state["validate"](starts))
        context.count(starts.shape[0])
        K = starts.shape[0]
        loop = {
            "step": 0,
            "start_val": [float(v) for v in value],
            "current_val": [float(v) for v in value],
            "current_failures": [int(f) for f in failures],
            "current_worst": [float(w) for w in worst],
            "current_over": [int(o) for o in over],
            "best_step": [0] * K,
            "accepted": [0] * K,
            "since_best": [0] * K,
            "active": [True] * K,
            "history": [],
            "stopped": None,
        }
        return {**state, "loop": loop}

    def step(self, context, state):
        arrays, loop = _one_step(state, self)
        context.count(state["starts"].shape[0])
        return {**state, "arrays": arrays, "loop": loop}

    def stopped(self, state):
        loop = state["loop"]
        if loop["stopped"] is not None:
            return loop["stopped"]
        return "steps" if loop["step"] >= self.steps else None

    def best(self, state):
        loop = state["loop"]
        k = int(np.argmin(loop["current_val"]))
        return np.asarray(state["arrays"]["best_z"][k]), loop["current_val"][k]

    def record(self, state):
        return _best_record(state["loop"]) if state["loop"]["history"] else None

    def checkpoint(self, state):
        loop = state["loop"]
        if self.stopped(state) is not None and loop["stopped"] is None:
            loop = {**loop, "stopped": "steps"}
        return loop["step"], state["arrays"], loop, state["fingerprint"]

    def rollouts(self, state):
        loop = state["loop"]
        width = state["starts"].shape[0]
        if self.levenberg:  # the residuals and one tangent per gain
            per_member = 1 + state["starts"].shape[1]
        else:
            per_member = state["estimator"].rollouts_per_member()
        return width * len(loop["history"]) * (self.members + state["certified"]) * per_member

    def result(self, context, state):
        loop, arrays = state["loop"], state["arrays"]
        best = int(np.argmin(loop["current_val"]))
        history = [
            {
                "step": r["step"],
                "loss": r["loss"][best],
                "grad_norm": r["grad_norm"][best],
                "val_loss": r["val_loss"][best],
                "skipped": not r["finite"][best],
                "accepted": r["accepted"][best],
                "radius": r["scale"][best],
            }
            for r in loop["history"]
        ]
        starts = state["starts"]
        summaries = [
            {
                "start": starts[k].tolist(),
                "best": np.asarray(arrays["best_z"][k]).tolist(),
                "start_val_loss": loop["start_val"][k],
                "best_val_loss": loop["current_val"][k],
                "accepted_steps": loop["accepted"][k],
                "best_step": loop["best_step"][k],
                "validation_failures": loop["current_failures"][k],
                "worst_margin": loop["current_worst"][k],
            }
            for k in range(starts.shape[0])
        ]
        return {
            "start_val_loss": loop["start_val"][best],
            "best_step": loop["best_step"][best],
            "history": history,
            "skipped": sum(1 for r in history if r["skipped"]),
            "traces": state["traces"][0],
            "resumed_from": state["resumed_from"],
            "estimator": state["estimator"],
            "labels": state["labels"],
            "estimator_report": state["report"],
            "starts": summaries,
        }


@dataclasses.dataclass(frozen=True)
class TrustRegion(_Refinement):
    """Steepest descent in a trust region from one or several starts: the step of a start is
    $-r\\,g/\\|g\\|$ (length $r$ in the space's coordinates: a relative change of about $r$ for
    gains in log coordinates), $g$ the estimator's gradient on the step's training members;
    accepted as the module docstring says, $r \\leftarrow$ `grow` $r$ (at most `max_radius`) on
    acceptance, `shrink` $r$ on rejection. A start stops when $r$ < `min_radius` or after
    `patience` steps without an accepted one; the run stops when all have. The components of
    $g$ that would push a coordinate at a bound out of the box are dropped before the step is
    scaled (the projected gradient's direction).

    Step $t$ (1, 2, ...) draws its training members from `fold_in(train_key, t)` (common
    random numbers across the starts; with `resample=False` from `fold_in(train_key, 1)` at
    every step: every step fits the same sample-average loss, while acceptance still judges on
    the validation members).

    **Fields:** `radius` (the first $r$, > 0), `grow` (>= 1), `shrink` (in (0, 1)),
    `min_radius`, `max_radius` (> 0), `margin_metric` (the validation members' metric that
    must stay at or below `margin_limit`; None: the problem's first barrier's metric and
    limit, or no margin check without a barrier); `steps` (>= 1), `members` (training members
    per step, >= 1), `estimator` (any `tuning.estimators` estimator; `Auto` checks at the first
    start), `patience` (>= 1), `resample`.
    """

    radius: float = 0.2
    grow: float = 1.5
    shrink: float = 0.5
    min_radius: float = 1e-3
    max_radius: float = 1.0
    margin_metric: str | None = None
    margin_limit: float | None = None
    steps: int = 30
    members: int = 8
    estimator: AbstractEstimator = Pathwise()
    patience: int = 10
    resample: bool = True

    name = "trust-region"
    levenberg = False

    def __post_init__(self):
        _check_step_control(self, ("radius", "min_radius", "max_radius"))
        if not (self.grow >= 1.0 and 0.0 < self.shrink < 1.0):
            raise ValueError(
                f"TrustRegion: grow must be >= 1 and shrink in (0, 1), got {self.grow!r}, "
                f"{self.shrink!r}"
            )
        check_estimator("TrustRegion", self.estimator)

    def _control_fields(self) -> tuple:
        return (
            self.radius,
            self.grow,
            self.shrink,
            self.min_radius,
            self.max_radius,
            self.margin_metric,
            self.margin_limit,
        )


@dataclasses.dataclass(frozen=True)
class LevenbergMarquardt(_Refinement):
    """Levenberg-Marquardt on the loss's residuals (`Objective.residuals`, `loss =
    sum(r**2)`) from one or several starts: the step $\\Delta = -(J^TJ + \\lambda\\,(\\mathrm{diag}
    \\,J^TJ + \\mu I))^{-1} J^Tr$, $J$ the residuals' Jacobian in the space's coordinates by
    forward mode through the rollouts (one tangent per gain: `jax.jacfwd`, the rollouts run
    with `jarc.AutodiffAdjoint`), its length capped at `max_step`. The damping $\\lambda$ is the
    trust region: accepted as the module docstring says, $\\lambda \\leftarrow \\lambda$ /
    `decrease` on acceptance, `increase` $\\lambda$ on rejection; a start stops when
    $\\lambda$ > `max_damping`. Scale-invariant in the gains; for few of them it converges in
    tens of steps where a first-order method needs hundreds. A coordinate at a bound of the
    box whose descent direction $-J^Tr$ points out of it is held (an active set: its row and
    column leave the solve), so the others take the step the model gives them instead of one
    bent by the clip. Its members per step as `TrustRegion`'s.

    **Fields:** `damping` (the first $\\lambda$, > 0), `increase` (> 1), `decrease` (> 1),
    `floor` ($\\mu$, > 0, relative to the largest diagonal entry: a direction the residuals do
    not see stays bounded), `max_step` (> 0, units of $z$), `max_damping` (> 0),
    `margin_metric`, `margin_limit`, `steps`, `members`, `patience`, `resample` (as
    `TrustRegion`).
    """

    damping: float = 1e-2
    increase: float = 4.0
    decrease: float = 3.0
    floor: float = 1e-6
    max_step: float = 1.0
    max_damping: float = 1e6
    margin_metric: str | None = None
    margin_limit: float | None = None
    steps: int = 30
    members: int = 8
    patience: int = 10
    resample: bool = True

    name = "levenberg-marquardt"
    levenberg = True

    def __post_init__(self):
        _check_step_control(self, ("damping", "floor", "max_step", "max_damping"))
        if not (self.increase > 1.0 and self.decrease > 1.0):
            raise ValueError(
                f"LevenbergMarquardt: increase and decrease must be > 1, got {self.increase!r}, "
                f"{self.decrease!r}"
            )

    def _control_fields(self) -> tuple:
        return (
            self.damping,
            self.increase,
            self.decrease,
            self.floor,
            self.max_step,
            self.max_damping,
            self.margin_metric,
            self.margin_limit,
        )


def _checked_starts(space, starts) -> np.ndarray:
    """The start points (shape `(K, size)`) inside the box, or `ValueError`."""
    starts = np.atleast_2d(np.asarray(starts, dtype=float))
    if starts.ndim != 2 or starts.shape[1] != space.size:
        raise ValueError(
            f"starts must have shape (K, {space.size}) (one row per start, the space's "
            f"coordinates), got {starts.shape}"
        )
    lower, upper = space.coordinate_bounds()
    if np.any(starts < lower - 1e-12) or np.any(starts > upper + 1e-12):
        raise ValueError("every start must lie inside the space's bounds (its coordinates)")
    return np.clip(starts, lower, upper)


def _held(z, grad, lower, upper):
    """The coordinates at a bound of the box whose descent direction (`-grad`) leaves it: they
    stay where they are and the step is taken in the others (an active set), so a bound the
    optimum presses against does not bend the free coordinates' step."""
    return ((z <= lower) & (grad > 0)) | ((z >= upper) & (grad < 0))


def _levenberg_step(J, r, z, damping, lower, upper, method):
    """The Levenberg-Marquardt step of `LevenbergMarquardt`'s docstring at `z` from the
    residuals `r` and their Jacobian `J`, the held coordinates (`_held`) out of the solve and
    the step's length capped at `method.max_step`."""
    free = ~_held(z, J.T @ r, lower, upper)
    A = J.T @ J * (free[:, None] & free[None, :])
    diag = jnp.diag(A)
    floor = method.floor * jnp.maximum(jnp.max(diag), 1e-300)
    damped = A + damping * jnp.diag(diag + floor) + jnp.diag(jnp.where(free, 0.0, 1.0))
    delta = -jnp.linalg.solve(damped, jnp.where(free, J.T @ r, 0.0))
    length = jnp.linalg.norm(delta)
    return delta * jnp.minimum(1.0, method.max_step / jnp.maximum(length, 1e-300))


def _step_key(train_key, step, resample: bool):
    """The key of step `step`'s training members: its own, or with `resample=False` step 1's
    at every step."""
    return jax.random.fold_in(train_key, step if resample else 1)


def _margin_check(control, objective):
    """`(metric, limit)` of the margin every kept point must respect, or None."""
    if control.margin_metric is not None:
        if control.margin_limit is None:
            raise ValueError(f"{type(control).__name__}: margin_metric needs a margin_limit")
        return control.margin_metric, float(control.margin_limit)
    if objective.barriers:
        return objective.barriers[0].metric, float(objective.barriers[0].limit)
    return None


def _best_record(loop) -> dict:
    """The last step's record of the start that is best now, as `Adam`'s records read."""
    r = loop["history"][-1]
    k = int(np.argmin(loop["current_val"]))
    return {
        "step": r["step"],
        "loss": r["loss"][k],
        "grad_norm": r["grad_norm"][k],
        "val_loss": r["val_loss"][k],
        "skipped": not r["finite"][k],
        "accepted": r["accepted"][k],
    }


def _one_step(state, method):
    """Step `loop["step"] + 1`: the new `(arrays, loop)`, built aside and returned whole (an
    interrupt mid-step leaves the previous state intact and checkpointable)."""
    arrays, loop = state["arrays"], state["loop"]
    levenberg, patience, margin = method.levenberg, method.patience, state["margin"]
    step = loop["step"] + 1
    z, scale = np.asarray(arrays["z"]), np.asarray(arrays["scale"])
    proposal, value, grad_norm, finite = jax.device_get(state["propose"](z, scale, np.int32(step)))
    val, failures, worst, over = jax.device_get(state["validate"](proposal))
    K = z.shape[0]
    z, best_z, scale = z.copy(), np.asarray(arrays["best_z"]).copy(), scale.copy()
    loop = {k: (list(v) if isinstance(v, list) else v) for k, v in loop.items()}
    record = {
        "step": step,
        "loss": [float(v) for v in value],
        "grad_norm": [float(g) for g in grad_norm],
        "val_loss": [float(v) for v in val],
        "finite": [bool(f) for f in finite],
        "accepted": [False] * K,
        "scale": [float(s) for s in scale],
    }
    for k in range(K):
        if not loop["active"][k]:
            continue
        stable = failures[k] <= loop["current_failures"][k] and (
            failures[k] == 0 or failures[k] < loop["current_failures"][k]
        )
        if margin is not None:
            if loop["current_over"][k] == 0:
                stable = stable and over[k] == 0
            else:
                stable = stable and worst[k] <= loop["current_worst"][k]
        better = (
            bool(finite[k]) and math.isfinite(float(val[k])) and val[k] < loop["current_val"][k]
        )
        if better and stable:
            record["accepted"][k] = True
            z[k] = best_z[k] = proposal[k]
            loop["current_val"][k] = float(val[k])
            loop["current_failures"][k] = int(failures[k])
            loop["current_worst"][k] = float(worst[k])
            loop["current_over"][k] = int(over[k])
            loop["best_step"][k] = step
            loop["accepted"][k] += 1
            loop["since_best"][k] = 0
            if levenberg:
                scale[k] = scale[k] / method.decrease
            else:
                scale[k] = min(method.max_radius, scale[k] * method.grow)
        else:
            loop["since_best"][k] += 1
            scale[k] = scale[k] * (method.increase if levenberg else method.shrink)
        closed = scale[k] > method.max_damping if levenberg else scale[k] < method.min_radius
        if loop["since_best"][k] >= patience or closed:
            loop["active"][k] = False
    loop["step"] = step
    loop["history"] = loop["history"] + [record]
    if not any(loop["active"]):
        loop["stopped"] = "patience"
    return {"z": z, "best_z": best_z, "scale": scale}, loop
