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
import time
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

from ._checkpoint import (
    clear_checkpoints,
    load_checkpoint,
    problem_fingerprint,
    save_checkpoint,
    share_checkpoint,
)
from ._estimators import _member_indices, make_loss
from ._loop import (
    _SMOOTHING_STREAM,
    Checkpoints,
    TuneResult,
    _compile_first,
    _estimator_choice,
)
from ._smoothing import (
    AbstractEstimator,
    Pathwise,
    _smoothed,
    hybrid,
)


@dataclasses.dataclass(frozen=True)
class TrustRegion:
    """Steepest descent in a trust region: the step of a start is $-r\\,g/\\|g\\|$ (length $r$
    in the space's coordinates: a relative change of about $r$ for gains in log coordinates),
    $g$ the estimator's gradient on the step's training members; accepted as the module
    docstring says, $r \\leftarrow$ `grow` $r$ (at most `max_radius`) on acceptance, `shrink`
    $r$ on rejection. A start stops when $r$ < `min_radius`. The components of $g$ that
    would push a coordinate at a bound out of the box are dropped before the step is scaled
    (the projected gradient's direction).

    **Fields:** `radius` (the first $r$, > 0), `grow` (>= 1), `shrink` (in (0, 1)),
    `min_radius`, `max_radius` (> 0), `margin_metric` (the validation members' metric that
    must stay at or below `margin_limit`; None: the problem's first barrier's metric and
    limit, or no margin check without a barrier).
    """

    radius: float = 0.2
    grow: float = 1.5
    shrink: float = 0.5
    min_radius: float = 1e-3
    max_radius: float = 1.0
    margin_metric: str | None = None
    margin_limit: float | None = None

    def __post_init__(self):
        _check_step_control(self, ("radius", "min_radius", "max_radius"))
        if not (self.grow >= 1.0 and 0.0 < self.shrink < 1.0):
            raise ValueError(
                f"TrustRegion: grow must be >= 1 and shrink in (0, 1), got {self.grow!r}, "
                f"{self.shrink!r}"
            )


@dataclasses.dataclass(frozen=True)
class LevenbergMarquardt:
    """Levenberg-Marquardt on the loss's residuals (`Objective.residuals`, `loss =
    sum(r**2)`): the step $\\Delta = -(J^TJ + \\lambda\\,(\\mathrm{diag}\\,J^TJ + \\mu I))^{-1}
    J^Tr$, $J$ the residuals' Jacobian in the space's coordinates by forward mode through the
    rollouts (one tangent per gain: `jax.jacfwd`, the rollouts run with
    `jarc.AutodiffAdjoint`), its length capped at `max_step`. The damping $\\lambda$ is the
    trust region: accepted as the module docstring says, $\\lambda \\leftarrow \\lambda$ /
    `decrease` on acceptance, `increase` $\\lambda$ on rejection; a start stops when
    $\\lambda$ > `max_damping`. Scale-invariant in the gains; for few of them it converges in
    tens of steps where a first-order method needs hundreds. A coordinate at a bound of the
    box whose descent direction $-J^Tr$ points out of it is held (an active set: its row and
    column leave the solve), so the others take the step the model gives them instead of one
    bent by the clip.

    **Fields:** `damping` (the first $\\lambda$, > 0), `increase` (> 1), `decrease` (> 1),
    `floor` ($\\mu$, > 0, relative to the largest diagonal entry: a direction the residuals do
    not see stays bounded), `max_step` (> 0, units of $z$), `max_damping` (> 0),
    `margin_metric`, `margin_limit` (as `TrustRegion`).
    """

    damping: float = 1e-2
    increase: float = 4.0
    decrease: float = 3.0
    floor: float = 1e-6
    max_step: float = 1.0
    max_damping: float = 1e6
    margin_metric: str | None = None
    margin_limit: float | None = None

    def __post_init__(self):
        _check_step_control(self, ("damping", "floor", "max_step", "max_damping"))
        if not (self.increase > 1.0 and self.decrease > 1.0):
            raise ValueError(
                f"LevenbergMarquardt: increase and decrease must be > 1, got {self.increase!r}, "
                f"{self.decrease!r}"
            )


def _check_step_control(control, positive) -> None:
    for name in positive:
        value = getattr(control, name)
        if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
            raise ValueError(
                f"{type(control).__name__}.{name} must be a finite number > 0, got {value!r}"
            )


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


def refine(
    problem,
    *,
    method: TrustRegion | LevenbergMarquardt = LevenbergMarquardt(),
    starts=None,
    steps: int = 30,
    members: int = 8,
    validation_members: int = 16,
    key=0,
    estimator: AbstractEstimator = Pathwise(),
    patience: int = 10,
    resample: bool = True,
    checkpoints: Checkpoints | None = None,
    callback: Callable[[dict], None] | None = None,
    compile_first: bool = False,
) -> TuneResult:
    """Tune `problem` from one or several starts at once with step control by results.

    Step $t$ (1, 2, ...) draws its training members from `fold_in(train_key, t)` as `tune`
    does (common random numbers across the starts; with `resample=False` from
    `fold_in(train_key, 1)` at every step), proposes one point per start
    (`TrustRegion`: the estimator's gradient; `LevenbergMarquardt`: the residuals' forward-mode
    Jacobian) and scores all proposals on the fixed validation members in one batch. A
    proposal is accepted when it lowers its start's validation loss, no validation member of
    it fails, and, with a margin (the method's, or the objective's first `Barrier`), no
    validation member's margin exceeds its limit (or, for a start already over it, the
    largest margin does not grow). A start that goes `patience` steps without an accepted
    step, or whose trust region closes, stops; the run stops when all have. The start of the
    lowest validation loss gives the result.

    **Arguments:** `problem` (a `tuning.Problem`); `method`; `starts` (shape `(K, size)` in the
    space's coordinates, inside the box; default the problem's start alone); `steps`,
    `members`, `validation_members`, `key`, `estimator` (`TrustRegion` only; `Auto` checks
    the estimators at the first start), `patience`, `checkpoints`, `callback` as in `tune`;
    `resample` (default True): draw each step's training members anew; False keeps step 1's
    members for every step (common random numbers across the steps too: every step fits the
    same sample-average loss, the setting Gauss-Newton's model is exact for, while acceptance
    still judges on the validation members); `compile_first` as in `tune` (the proposal and
    the validation compiled before the clock starts, their seconds in `compile_time`).

    **Returns:** a `TuneResult` of the best start: its `history` records (per step) `loss`
    (the training loss at its point), `grad_norm`, `val_loss` (of its proposal),
    `accepted`, `radius` (the trust radius or the damping); `starts` holds every start's
    summary (start and best point, validation losses, accepted steps).
    """
    began = time.perf_counter()
    for name, value in (
        ("steps", steps),
        ("members", members),
        ("validation_members", validation_members),
        ("patience", patience),
    ):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
    if not isinstance(method, TrustRegion | LevenbergMarquardt):
        raise ValueError(
            f"method must be a tuning.TrustRegion or tuning.LevenbergMarquardt, got {method!r}"
        )
    space = problem.space
    if starts is None:
        starts = np.asarray(problem.start)[None, :]
    starts = np.asarray(starts, dtype=float)
    if starts.ndim != 2 or starts.shape[1] != space.size:
        raise ValueError(
            f"starts must have shape (K, {space.size}) (one row per start, the space's "
            f"coordinates), got {starts.shape}"
        )
    lower, upper = space.coordinate_bounds()
    if np.any(starts < lower - 1e-12) or np.any(starts > upper + 1e-12):
        raise ValueError("every start must lie inside the space's bounds (its coordinates)")
    starts = np.clip(starts, lower, upper)
    K = starts.shape[0]
    margin = _margin_check(method, problem.objective)
    levenberg = isinstance(method, LevenbergMarquardt)
    if levenberg:
        if not isinstance(estimator, Pathwise):
            raise ValueError(
                "LevenbergMarquardt takes the residuals' forward-mode Jacobian: leave "
                "estimator at tuning.Pathwise(), or use TrustRegion with another estimator"
            )
        # forward-mode derivatives through the rollouts
        import jarc

        problem = problem.with_adjoint(jarc.AutodiffAdjoint(False))
    key = jax.random.key(key) if isinstance(key, int) else key
    train_key, validation_key = jax.random.split(key)
    loss = make_loss(problem)
    objective = problem.objective
    validation_indices = _member_indices(validation_members)
    train_members = _member_indices(members)
    pairs, sigma = getattr(estimator, "pairs", 8), getattr(estimator, "sigma", 0.05)
    choice, report = _estimator_choice(
        estimator, loss, jnp.asarray(starts[0]), validation_key, validation_indices, space.names
    )
    smoothing_key = jax.random.fold_in(train_key, _SMOOTHING_STREAM)
    traces = [0]

    def residuals(z, step_key):
        gains = problem.gains(z)
        import jarc

        member = jarc.extend.montecarlo_member(problem.scenario, problem.uncertainty, step_key)
        _, values = jarc.batch_map(member, gains, train_members)
        return objective.residuals(values, objective.certification_values(gains, step_key))

    low, high = jnp.asarray(lower), jnp.asarray(upper)

    def propose_one(z, scale, step_key, step):
        if levenberg:
            r = residuals(z, step_key)
            J = jax.jacfwd(residuals)(z, step_key)
            value = jnp.sum(r**2)
            grad = 2.0 * J.T @ r
            delta = _levenberg_step(J, r, z, scale, low, high, method)
        else:
            scalar = lambda z, k: loss(z, k, train_members)[0]
            if "smoothed" not in choice:
                value, grad = jax.value_and_grad(scalar)(z, step_key)
            else:
                noise_key = jax.random.fold_in(smoothing_key, step)
                value, smooth = _smoothed(
                    loss, z, step_key, train_members, jnp.asarray(sigma, z.dtype), noise_key, pairs
                )
                grad = smooth
                if "pathwise" in choice:
                    grad = hybrid(choice, jax.grad(scalar)(z, step_key), smooth)
            direction = jnp.where(_held(z, grad, low, high), 0.0, grad)
            delta = -scale * direction / jnp.maximum(jnp.linalg.norm(direction), 1e-300)
        finite = jnp.isfinite(value) & jnp.all(jnp.isfinite(grad)) & jnp.all(jnp.isfinite(delta))
        proposal = space.project(z + jnp.where(finite, delta, 0.0))
        return proposal, value, jnp.linalg.norm(grad), finite

    @jax.jit
    def propose(z, scale, step):
        traces[0] += 1
        step_key = _step_key(train_key, step, resample)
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

    first_scale = method.damping if levenberg else method.radius
    arrays = {
        "z": starts,
        "best_z": starts,
        "scale": np.full(K, first_scale),
    }
    fingerprint = problem_fingerprint(
        problem,
        key=key,
        steps=steps,
        members=members,
        validation_members=validation_members,
        optimizer=f"{type(method).__name__}{dataclasses.astuple(method)!r}",
        patience=patience,
        max_skipped=0,
    )
    if not resample:
        fingerprint = {**fingerprint, "resample": False}
    fingerprint = {
        **fingerprint,
        "estimator": list(choice),
        "starts": starts.tolist(),
        **({"pairs": pairs, "sigma": sigma} if "smoothed" in choice else {}),
    }
    writer = jax.process_index() == 0
    directory = None if checkpoints is None else checkpoints.directory
    every = steps if checkpoints is None else checkpoints.every
    loop, resumed_from = None, None
    if directory is not None and checkpoints.resume:
        load = lambda: load_checkpoint(directory, arrays, fingerprint)
        found = load() if jax.process_count() == 1 else share_checkpoint(load, arrays)
        if found is not None:
            resumed_from, arrays, loop = found
            arrays = jax.device_get(arrays)
    elif directory is not None and writer:
        clear_checkpoints(directory)
    compile_time = 0.0
    if compile_first:
        compile_time = _compile_first(
            (propose, (arrays["z"], arrays["scale"], np.int32(1))),
            (validate, (arrays["z"],)),
        )
        began += compile_time
    if loop is None:
        value, failures, worst, over = jax.device_get(validate(starts))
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

    def checkpoint():
        if directory is not None and writer:
            save_checkpoint(directory, loop["step"], arrays, loop, fingerprint)

    saved_at = resumed_from
    times = []
    try:
        while loop["stopped"] is None and loop["step"] < steps:
            arrays, loop = _one_step(
                arrays, loop, propose, validate, method, levenberg, patience, margin
            )
            times.append(time.perf_counter() - began)
            if callback is not None:
                callback(_best_record(loop))
            if loop["step"] % every == 0:
                checkpoint()
                saved_at = loop["step"]
    except KeyboardInterrupt:
        if saved_at != loop["step"]:
            checkpoint()
        raise
    if loop["stopped"] is None:
        loop = {**loop, "stopped": "steps"}
    if saved_at != loop["step"]:
        checkpoint()
    best = int(np.argmin(loop["current_val"]))
    best_z = np.asarray(arrays["best_z"][best])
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
        for k in range(K)
    ]
    return TuneResult(
        gains=problem.gains(jnp.asarray(best_z)),
        z=best_z,
        best_step=loop["best_step"][best],
        best_val_loss=loop["current_val"][best],
        start_val_loss=loop["start_val"][best],
        history=history,
        skipped=sum(1 for r in history if r["skipped"]),
        stopped=loop["stopped"],
        traces=traces[0],
        wall_time=time.perf_counter() - began,
        resumed_from=resumed_from,
        estimator=choice if not levenberg else ("levenberg-marquardt",) * space.size,
        estimator_report=report,
        starts=summaries,
        times=times,
        compile_time=compile_time,
    )


def _best_record(loop) -> dict:
    """The last step's record of the start that is best now, as `tune`'s records read."""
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


def _one_step(arrays, loop, propose, validate, method, levenberg, patience, margin):
    """Step `loop["step"] + 1`: the new `(arrays, loop)`, built aside and returned whole (an
    interrupt mid-step leaves the previous state intact and checkpointable)."""
    step = loop["step"] + 1
    z, scale = np.asarray(arrays["z"]), np.asarray(arrays["scale"])
    proposal, value, grad_norm, finite = jax.device_get(propose(z, scale, np.int32(step)))
    val, failures, worst, over = jax.device_get(validate(proposal))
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
