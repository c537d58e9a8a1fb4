"""The tuning loop: optax steps on the pathwise gradient, validation, early stopping."""

import dataclasses
import os
import pathlib
import time
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np
import optax

from ._checkpoint import (
    clear_checkpoints,
    load_checkpoint,
    problem_fingerprint,
    save_checkpoint,
    share_checkpoint,
)
from ._estimators import _member_indices, make_loss
from ._smoothing import (
    AbstractEstimator,
    Auto,
    Blend,
    Pathwise,
    PerCoordinate,
    Smoothed,
    Truncated,
    _smoothed,
    check_estimators,
    choose,
    hybrid,
)


@dataclasses.dataclass(frozen=True)
class TuneResult:
    """What `tune` found.

    **Fields:**

    - `gains`: the best gains by validation loss (the base gains when no step beat them).
    - `z`: their tuning vector (NumPy, shape `(space.size,)`).
    - `best_step`: the step after which `gains` was reached (0: the start).
    - `best_val_loss`, `start_val_loss`: validation losses of `gains` and of the start.
    - `history`: one dict per step: `step` (1, 2, ...), `loss` (training loss before the
        step's update), `grad_norm` (of the raw gradient), `val_loss` (after the update; None
        for a skipped step), `skipped` (the loss or the gradient was not finite).
    - `skipped`: the number of skipped steps.
    - `stopped`: why the loop ended (`"steps"` or `"patience"`).
    - `traces`: how many times the training step was traced in this call (1 when nothing
        recompiled).
    - `wall_time`: seconds of this call, compilation included.
    - `resumed_from`: the checkpoint step this call resumed from (None: it started afresh).
    - `estimator`: the gradient estimator of each coordinate (`"pathwise"` / `"smoothed"`).
    - `estimator_report`: with `tuning.Auto()`, the `check_estimators` report it chose by
        (None otherwise).
    - `starts`: with several starts (`tuning.refine`), one summary per start (its start and
        best points, validation losses, accepted steps); None for one.
    - `times`: wall seconds since the call began when each step of this call ended (its
        validation included), for the anytime curve (not in the checkpoints: a resumed call
        times its own steps).
    - `compile_time`: with `compile_first`, the seconds spent tracing and compiling the
        step's programs (one step run and discarded) before the clock started, left out of
        `wall_time` and `times`; 0 otherwise.
    """

    gains: object
    z: np.ndarray
    best_step: int
    best_val_loss: float
    start_val_loss: float
    history: list
    skipped: int
    stopped: str
    traces: int
    wall_time: float
    resumed_from: int | None = None
    estimator: tuple[str, ...] = ()
    estimator_report: dict | None = None
    starts: list | None = None
    times: list | None = None
    compile_time: float = 0.0


def _compile_first(*calls) -> float:
    """Run each `(function, args)` once and wait for it: the seconds their compilation (and
    one discarded evaluation each) takes, which `compile_first` leaves out of the clock."""
    began = time.perf_counter()
    for function, args in calls:
        jax.block_until_ready(function(*args))
    return time.perf_counter() - began


def default_optimizer(steps: int, learning_rate: float = 0.05) -> optax.GradientTransformation:
    """Adam on a cosine-decayed rate (from `learning_rate` to 10 % of it over `steps`) after
    clipping the gradient's global norm to 1: with $z$ in log coordinates a step changes a gain
    by at most ~`learning_rate` relative (5 % by default), whatever the loss's scale."""
    schedule = optax.cosine_decay_schedule(learning_rate, decay_steps=max(steps, 1), alpha=0.1)
    return optax.chain(optax.clip_by_global_norm(1.0), optax.adam(schedule))


@dataclasses.dataclass(frozen=True)
class Checkpoints:
    """Where and how often `tune` keeps its loop state on disk.

    **Fields:**

    - `directory`: the checkpoint directory (created when needed). Checkpoints (the point, the
        optimiser state, the best point and its validation loss, the counters, the history)
        are written atomically every `every` steps, at the end and on `KeyboardInterrupt`; the
        last two are kept.
    - `every`: steps between checkpoints (>= 1).
    - `resume`: continue from the newest sound checkpoint in `directory` (a corrupt one is
        skipped with a warning and the one before it used; none: start afresh). The resumed
        run takes the same steps with the same keys, so it ends with bit-identical results to
        an uninterrupted one. Without `resume` the directory's checkpoints are replaced.
    """

    directory: str | os.PathLike
    every: int = 5
    resume: bool = False

    def __post_init__(self):
        if isinstance(self.every, bool) or not isinstance(self.every, int) or self.every < 1:
            raise ValueError(
                f"Checkpoints.every must be an integer >= 1 (steps), got {self.every!r}"
            )
        object.__setattr__(self, "directory", pathlib.Path(self.directory))


def tune(
    problem,
    *,
    steps: int = 50,
    members: int = 8,
    validation_members: int = 16,
    key=0,
    optimizer: optax.GradientTransformation | None = None,
    learning_rate: float = 0.05,
    estimator: AbstractEstimator = Pathwise(),
    patience: int = 10,
    max_skipped: int = 5,
    checkpoints: Checkpoints | None = None,
    callback: Callable[[dict], None] | None = None,
    compile_first: bool = False,
) -> TuneResult:
    """Tune the gains of `problem.space` for `problem.objective` over `problem.uncertainty` by
    gradient descent.

    Step $t$ (1, 2, ...) draws its training members from `fold_in(train_key, t)`: members 0
    .. `members` - 1 of that key (common random numbers within a step, fresh members every
    step). Its gradient (`estimator`) goes through `optimizer`, and the new point is projected
    onto the space's box. After every step the loss of a fixed validation set
    (`validation_members` members of its own key) decides the best point; `patience` steps
    without a better validation loss end the loop. A step whose loss or gradient is not finite
    is skipped (the point and the optimiser state stay) and counted; `max_skipped` in a row
    raise. The step and the validation loss are each compiled once.

    **Arguments:**

    - `problem`: a `tuning.Problem`; the start is its `base_gains` (the paper's gains).
    - `steps`: the most optimiser steps (>= 1).
    - `members`, `validation_members`: batch sizes (>= 1; a CVaR risk needs a tail of at least
        one member in both).
    - `key`: a PRNG key or an integer seed; split into the training and validation keys.
    - `optimizer`: an `optax.GradientTransformation` on $z$; default `default_optimizer(steps,
        learning_rate)`.
    - `estimator`: `tuning.Pathwise()` (default; reverse mode through the rollouts' discrete
        adjoint), `tuning.Smoothed(pairs, sigma)` (antithetic Gaussian smoothing of the exact
        loss), `tuning.PerCoordinate(("pathwise", "smoothed", ...))` (`hybrid`),
        `tuning.Truncated(window)` (the short-window pathwise gradient), `tuning.Blend(...)`
        (the inverse-variance blend of pathwise and smoothed per coordinate), or
        `tuning.Auto()`: `check_estimators` on the validation members at the start chooses per
        coordinate (`choose`), and the report is kept in the result.
    - `patience`: steps without a better validation loss before stopping (>= 1).
    - `max_skipped`: non-finite steps in a row before raising (>= 1).
    - `checkpoints`: a `tuning.Checkpoints` (directory, every, resume), or None: no
        checkpoints.
    - `callback`: called with each step's history record after the step (e.g. progress), in
        every process of a multi-process run.
    - `compile_first`: compile the step and the validation loss (one step run and discarded)
        before the clock starts, so that `wall_time` and `times` time the search alone and
        `compile_time` its compilation (what a race against searches whose programs are
        compiled before their clocks start needs, `compare_designs(compile_first=True)`).

    Under `jax.distributed.initialize` every process calls `tune` with the same arguments: each
    batch is split over all the processes' devices (`jarc.batch_map` over `jax.devices()`), so
    a process runs its share of the members and the loss and the gradient are reduced by JAX
    collectives; the members, keys and loss are those of one process, and so are the results
    (to round-off: each device runs a smaller batch). Only process 0 reads and writes the
    checkpoint directory (it need not be shared); on resume it sends the checkpoint it loaded
    to the other processes.

    **Returns:** a `TuneResult`.

    **Raises:** `ValueError` for bad arguments, and on resume for a checkpoint of a different
    problem (the message names what differs: space, objective, scenario, uncertainty, key,
    steps, members, optimiser); `RuntimeError` after `max_skipped` non-finite steps in a row.
    """
    start_time = time.perf_counter()
    for name, value in (
        ("steps", steps),
        ("members", members),
        ("validation_members", validation_members),
        ("patience", patience),
        ("max_skipped", max_skipped),
    ):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
    if not isinstance(estimator, (Pathwise, Smoothed, PerCoordinate, Truncated, Blend, Auto)):
        raise ValueError(
            "estimator must be tuning.Pathwise(), tuning.Smoothed(pairs, sigma), "
            "tuning.PerCoordinate(...), tuning.Truncated(window), tuning.Blend(...) or "
            f"tuning.Auto(), got {estimator!r}"
        )
    if checkpoints is not None and not isinstance(checkpoints, Checkpoints):
        raise ValueError(f"checkpoints must be a tuning.Checkpoints or None, got {checkpoints!r}")
    space = problem.space
    pairs = getattr(estimator, "pairs", 8)
    sigma = getattr(estimator, "sigma", 0.05)
    key = jax.random.key(key) if isinstance(key, int) else key
    train_key, validation_key = jax.random.split(key)
    loss = make_loss(problem)
    validation_indices = _member_indices(validation_members)
    choice, report = _estimator_choice(
        estimator,
        loss,
        problem.start,
        validation_key,
        validation_indices,
        space.names,
        problem=problem,
    )
    fingerprint = problem_fingerprint(
        problem,
        key=key,
        steps=steps,
        members=members,
        validation_members=validation_members,
        optimizer=f"default(learning_rate={learning_rate!r})" if optimizer is None else "custom",
        patience=patience,
        max_skipped=max_skipped,
    )
    if "smoothed" in choice or "blend" in choice:
        fingerprint = {**fingerprint, "estimator": list(choice), "pairs": pairs, "sigma": sigma}
    else:
        fingerprint = {**fingerprint, "estimator": list(choice)}
    if "truncated" in choice or "blend" in choice:
        fingerprint["window"] = getattr(estimator, "window", None)
    if "blend" in choice:
        fingerprint["confidence"] = estimator.confidence
    optimizer = default_optimizer(steps, learning_rate) if optimizer is None else optimizer
    train_members = _member_indices(members)
    traces = [0]
    smoothing_key = jax.random.fold_in(train_key, _SMOOTHING_STREAM)
    scalar_loss = lambda z, k: loss(z, k, train_members)[0]

    def gradient(z, step_key, step):
        if set(choice) == {"pathwise"}:
            return jax.value_and_grad(scalar_loss)(z, step_key)
        noise_key = jax.random.fold_in(smoothing_key, step)
        return _estimate(choice, estimator, problem, loss, z, step_key, train_members, noise_key)

    @jax.jit
    def train_step(z, opt_state, step):
        traces[0] += 1  # Python side effect: runs once per trace, never per call
        # the step number is data, so every step's key is computed in the one compiled step
        step_key = jax.random.fold_in(train_key, step)
        value, grad = gradient(z, step_key, step)
        finite = jnp.isfinite(value) & jnp.all(jnp.isfinite(grad))
        safe_grad = jnp.where(finite, grad, 0.0)
        updates, new_state = optimizer.update(safe_grad, opt_state, z)
        new_z = space.project(optax.apply_updates(z, updates))
        keep = lambda new, old: jnp.where(finite, new, old)
        new_z = keep(new_z, z)
        new_state = jax.tree_util.tree_map(keep, new_state, opt_state)
        return new_z, new_state, value, jnp.linalg.norm(grad), finite

    @jax.jit
    def validation_loss(z):
        return loss(z, validation_key, validation_indices)[0]

    # The loop's arrays live on the host between steps (they are a few numbers): every call of
    # the compiled step then sees the same kind of input, whereas the step's own outputs carry
    # the device layout of its batch split (over several CPU devices a different sharding than
    # a fresh array's, which would compile the step a second time).
    z = np.asarray(problem.start)
    opt_state = jax.device_get(optimizer.init(z))
    # the loop state: arrays (to the checkpoint's payload) and JSON values (to its manifest)
    arrays = {"z": z, "opt_state": opt_state, "best_z": z}
    loop = None
    resumed_from = None
    # process 0 alone touches the checkpoints (the others' directory may be another one)
    writer = jax.process_index() == 0
    directory = None if checkpoints is None else checkpoints.directory
    checkpoint_every = steps if checkpoints is None else checkpoints.every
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
            (train_step, (arrays["z"], arrays["opt_state"], np.int32(1))),
            (validation_loss, (arrays["z"],)),
        )
        start_time += compile_time
    if loop is None:
        loop = {
            "step": 0,
            "start_val": float(validation_loss(z)),
            "best_val": None,
            "best_step": 0,
            "history": [],
            "skipped": 0,
            "in_a_row": 0,
            "since_best": 0,
            "stopped": None,
        }
        loop["best_val"] = loop["start_val"]

    def checkpoint():
        if directory is not None and writer:
            save_checkpoint(directory, loop["step"], arrays, loop, fingerprint)

    saved_at = resumed_from
    times = []
    try:
        while loop["stopped"] is None and loop["step"] < steps:
            arrays, loop = _one_step(
                arrays, loop, train_step, validation_loss, patience, max_skipped
            )
            times.append(time.perf_counter() - start_time)
            if callback is not None:
                callback(loop["history"][-1])
            if loop["step"] % checkpoint_every == 0:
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
    # host-local values: under several processes the loop's arrays span all their devices
    best_z = np.asarray(arrays["best_z"])
    return TuneResult(
        gains=problem.gains(jnp.asarray(best_z)),
        z=best_z,
        best_step=loop["best_step"],
        best_val_loss=loop["best_val"],
        start_val_loss=loop["start_val"],
        history=[dict(r) for r in loop["history"]],
        skipped=loop["skipped"],
        stopped=loop["stopped"],
        traces=traces[0],
        wall_time=time.perf_counter() - start_time,
        resumed_from=resumed_from,
        estimator=choice,
        estimator_report=report,
        times=times,
        compile_time=compile_time,
    )


# The smoothed estimator's perturbations of step t: fold_in(fold_in(train_key, this), t).
_SMOOTHING_STREAM = 0x5304


def _one_step(arrays, loop, train_step, validation_loss, patience, max_skipped):
    """Step `loop["step"] + 1` of `tune`: the new `(arrays, loop)`, built aside and returned
    whole, so an interrupt mid-step leaves the previous state intact (and checkpointable)."""
    step = loop["step"] + 1
    z, opt_state, value, grad_norm, finite = jax.device_get(
        train_step(arrays["z"], arrays["opt_state"], np.int32(step))
    )
    finite = bool(finite)
    record = {
        "step": step,
        "loss": float(value),
        "grad_norm": float(grad_norm),
        "val_loss": None,
        "skipped": not finite,
    }
    loop = {**loop, "step": step, "history": loop["history"] + [record]}
    if not finite:
        in_a_row = loop["in_a_row"] + 1
        if in_a_row >= max_skipped:
            raise RuntimeError(
                f"{in_a_row} tuning steps in a row (steps {step - in_a_row + 1}-{step}) had a "
                f"non-finite loss or gradient (last loss {float(value)}, gradient norm "
                f"{float(grad_norm)}); narrow the GainSpace bounds, lower the learning rate, "
                "or check the scenario with jarc.montecarlo at the current gains"
            )
        # the point and the optimiser state stay (train_step kept them)
        return arrays, {**loop, "skipped": loop["skipped"] + 1, "in_a_row": in_a_row}
    val = float(validation_loss(z))
    record["val_loss"] = val
    arrays = {**arrays, "z": z, "opt_state": opt_state}
    loop = {**loop, "in_a_row": 0}
    if val < loop["best_val"]:
        arrays = {**arrays, "best_z": z}
        return arrays, {**loop, "best_val": val, "best_step": step, "since_best": 0}
    since_best = loop["since_best"] + 1
    loop = {**loop, "since_best": since_best}
    if since_best >= patience:
        loop["stopped"] = "patience"
    return arrays, loop


def validation_loss(
    problem, *, key=0, validation_members: int = 16, batch: int | None = None
) -> Callable:
    """The validation loss `tune(..., key=key, validation_members=...)` selects by, as a
    compiled function `val_loss(z) -> float` of the tuning vector: the baselines
    (`random_search`, `cma_search`, `grid_search`) given it select on the same members as the
    gradient run of the same key, so their validation losses compare directly.

    With `batch` (>= 1), a function `val_losses(Z) -> np.ndarray` of a block of points (shape
    `(k, size)`, any k): the block is scored in compiled calls of `batch` points at once (the
    last one padded), one `jax.vmap` over the points of the validation members' batch, so a
    search that asks for a population at a time (CMA-ES, a random search) gets it in a few
    wide calls. Equal to the one-point function's values to round-off (the batch width changes
    how XLA vectorises the members, not what they compute)."""
    if (
        isinstance(validation_members, bool)
        or not isinstance(validation_members, int)
        or (validation_members < 1)
    ):
        raise ValueError(f"validation_members must be an integer >= 1, got {validation_members!r}")
    key = jax.random.key(key) if isinstance(key, int) else key
    _, validation_key = jax.random.split(key)
    loss = make_loss(problem)
    indices = _member_indices(validation_members)
    one = lambda z: loss(z, validation_key, indices)[0]
    if batch is None:
        compiled = jax.jit(one)
        return lambda z: float(compiled(np.asarray(z, dtype=float)))
    if isinstance(batch, bool) or not isinstance(batch, int) or batch < 1:
        raise ValueError(f"batch must be None or an integer >= 1 (points per call), got {batch!r}")
    block = jax.jit(jax.vmap(one))

    def val_losses(Z):
        Z = np.atleast_2d(np.asarray(Z, dtype=float))
        out = []
        for start in range(0, Z.shape[0], batch):
            chunk = Z[start : start + batch]
            padded = np.concatenate([chunk, np.repeat(chunk[-1:], batch - len(chunk), axis=0)])
            out.append(np.asarray(block(padded))[: len(chunk)])
        return np.concatenate(out)

    return val_losses


def _estimate(choice, estimator, problem, loss, z, key, members, noise_key):
    """`(loss, grad)` at `z` on `members` of `key` with the estimator `choice[j]` names for
    coordinate $j$ (`hybrid`), each estimate computed once: `"pathwise"`, `"smoothed"`
    (antithetic pairs drawn from `noise_key`), `"truncated"` (`estimator.window`) and
    `"blend"` (its own pathwise or truncated part and smoothed part, which the other
    coordinates then share). Traceable."""
    from ._blend import _blend_parts
    from ._truncated import truncate

    pairs = getattr(estimator, "pairs", 8)
    sigma = jnp.asarray(getattr(estimator, "sigma", 0.05), z.dtype)
    window = getattr(estimator, "window", None)
    grads, value = {}, None
    if "blend" in choice:
        value, grads["blend"], parts = _blend_parts(
            problem, loss, z, key, members, sigma, noise_key, pairs, window, estimator.confidence
        )
        grads["truncated" if window is not None else "pathwise"] = parts["pathwise"]
    if "smoothed" in choice:
        value, grads["smoothed"] = _smoothed(loss, z, key, members, sigma, noise_key, pairs)
    for name, source in (("pathwise", problem), ("truncated", None)):
        if name in choice and name not in grads:
            if source is None:
                source = truncate(problem, window)
            first = make_loss(source)
            value_here, grads[name] = jax.value_and_grad(lambda z: first(z, key, members)[0])(z)
            value = value_here if value is None else value
    return value, hybrid(
        choice,
        grads.get("pathwise"),
        grads.get("smoothed"),
        **{name: grads[name] for name in ("truncated", "blend") if name in grads},
    )


def _estimator_choice(
    estimator, loss, start, validation_key, validation_indices, names, *, problem=None
):
    """The per-gain estimator choice of `estimator` and `check_estimators`' report (None unless
    `Auto`, which checks at `start` on the validation members), shared by `tune` and
    `tuning.refine`. Without `problem` (the refinement's steps take the pathwise and the
    smoothed estimates only) a truncated or blended choice is a `ValueError`."""
    if problem is None:
        needs = isinstance(estimator, (Truncated, Blend)) or (
            isinstance(estimator, Auto) and (estimator.window is not None or estimator.blend)
        )
        if needs:
            raise ValueError(
                f"estimator={estimator!r}: this tuner takes the pathwise and smoothed "
                "estimates only (tuning.Pathwise, tuning.Smoothed, tuning.PerCoordinate, "
                "tuning.Auto() without window or blend); tuning.tune takes the truncated and "
                "blended ones"
            )
    if not isinstance(estimator, Auto):
        return estimator.choice(names), None
    extra = {}
    smoothing_key = jax.random.fold_in(validation_key, 1)
    if estimator.window is not None:
        from ._truncated import truncated_loss_and_grad

        _, extra["truncated"] = truncated_loss_and_grad(
            problem, validation_key, validation_indices, window=estimator.window, z=start
        )
    if estimator.blend:
        from ._blend import blend_loss_and_grad

        _, extra["blend"], _ = blend_loss_and_grad(
            problem,
            start,
            validation_key,
            validation_indices,
            pairs=estimator.pairs,
            sigma=estimator.sigma,
            smoothing_key=smoothing_key,
            window=estimator.window,
            confidence=estimator.confidence,
        )
    report = check_estimators(
        loss,
        start,
        validation_key,
        validation_indices,
        windows=estimator.windows,
        points=estimator.points,
        tolerance=estimator.tolerance,
        pairs=getattr(estimator, "pairs", 8),
        sigma=getattr(estimator, "sigma", 0.05),
        smoothing_key=smoothing_key,
        names=names,
        extra=extra,
    )
    return choose(report, fallback="blend" if estimator.blend else "smoothed"), report
