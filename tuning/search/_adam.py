"""Gradient descent through optax: Adam (or any `optax.GradientTransformation`) on a gradient
estimator's gradient, the best iterate by validation, early stopping."""

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import optax

from .._core import (
    ConfigError,
    check_int,
    is_number,
    make_loss,
    member_indices,
    problem_fingerprint,
)
from ..estimators import AbstractEstimator, Pathwise
from ._base import AbstractSearch, Context


# The smoothed estimator's perturbations of step t: fold_in(fold_in(train_key, this), t).
SMOOTHING_STREAM = 0x5304


def default_optimizer(steps: int, learning_rate: float = 0.05) -> optax.GradientTransformation:
    """Adam on a cosine-decayed rate (from `learning_rate` to 10 % of it over `steps`) after
    clipping the gradient's global norm to 1: with $z$ in log coordinates a step changes a gain
    by at most ~`learning_rate` relative (5 % by default), whatever the loss's scale."""
    schedule = optax.cosine_decay_schedule(learning_rate, decay_steps=max(steps, 1), alpha=0.1)
    return optax.chain(optax.clip_by_global_norm(1.0), optax.adam(schedule))


def check_estimator(owner: str, estimator) -> None:
    if not isinstance(estimator, AbstractEstimator):
        raise ConfigError(
            owner,
            "estimator",
            "must be a tuning.estimators estimator (Pathwise, Smoothed, Blend, PerCoordinate, "
            f"Auto), got {estimator!r}",
        )


@dataclasses.dataclass(frozen=True)
class Adam(AbstractSearch):
    """Gradient descent on the estimator's gradient through optax, the best iterate kept by
    the validation loss.

    Step $t$ (1, 2, ...) draws its training members from `fold_in(train_key, t)`: members 0
    .. `members` - 1 of that key (common random numbers within a step, fresh members every
    step). Its gradient (`estimator`) goes through `optimizer`, and the new point is projected
    onto the space's box. After every step the loss of the run's fixed validation set decides
    the best point; `patience` steps without a better validation loss end the run. A step
    whose loss or gradient is not finite is skipped (the point and the optimiser state stay)
    and counted; `max_skipped` in a row raise. The step and the validation loss are each
    compiled once.

    **Fields:**

    - `steps`: the most optimiser steps (>= 1; the default schedule decays over them).
    - `members`: training members per step (>= 1).
    - `learning_rate`: the default optimiser's rate (finite, > 0: a relative change per step of
        a gain in log coordinates).
    - `optimizer`: an `optax.GradientTransformation` on $z$; default `default_optimizer(steps,
        learning_rate)`.
    - `estimator`: a `tuning.estimators` estimator (default `Pathwise()`; `Auto()` chooses per
        gain at the start, on the validation members).
    - `patience`: steps without a better validation loss before stopping (>= 1).
    - `max_skipped`: non-finite steps in a row before raising (>= 1).

    A start given to the run as a point is turned into gains and back (`space.to_vector(
    problem.gains(start))`), as a screened design's gains are.

    **Raises:** `RuntimeError` after `max_skipped` non-finite steps in a row.
    """

    steps: int = 50
    members: int = 8
    learning_rate: float = 0.05
    optimizer: optax.GradientTransformation | None = None
    estimator: AbstractEstimator = Pathwise()
    patience: int = 10
    max_skipped: int = 5

    name = "adam"

    def __post_init__(self):
        check_int("steps", self.steps, 1, "optimiser steps", "Adam")
        check_int("members", self.members, 1, "members", "Adam")
        check_int("patience", self.patience, 1, "steps without a better validation", "Adam")
        check_int("max_skipped", self.max_skipped, 1, "non-finite steps in a row", "Adam")
        rate = self.learning_rate
        if not (is_number(rate) and math.isfinite(rate) and rate > 0):
            raise ConfigError(
                "Adam",
                "learning_rate",
                f"must be finite and > 0 (a relative change per step), got {rate!r}",
            )
        check_estimator("Adam", self.estimator)

    # -- the search interface --

    def init(self, context: Context, starts):
        problem = context.problem
        space = problem.space
        if starts is not None and starts.shape[0] != 1:
            raise ValueError(f"Adam runs from one start, got {starts.shape[0]} start points")
        self.estimator.check(problem)
        loss = make_loss(problem)
        z0 = problem.start if starts is None else space.to_vector(problem.gains(starts[0]))
        estimator, report = self.estimator.resolve(
            loss, z0, context.validation_key, context.validation_indices, names=space.names
        )
        labels = estimator.labels(space.size)
        fingerprint = problem_fingerprint(
            problem,
            key=context.key,
            steps=self.steps,
            members=self.members,
            validation_members=context.validation_members,
            optimizer=(
                f"default(learning_rate={self.learning_rate!r})"
                if self.optimizer is None
                else "custom"
            ),
            patience=self.patience,
            max_skipped=self.max_skipped,
        )
        fingerprint = {**fingerprint, "estimator": list(labels), **estimator.fingerprint()}
        if starts is not None:
            fingerprint["start"] = np.asarray(z0).tolist()
        optimizer = self.optimizer or default_optimizer(self.steps, self.learning_rate)
        train_members = member_indices(self.members)
        traces = [0]
        train_key = context.train_key
        smoothing_key = jax.random.fold_in(train_key, SMOOTHING_STREAM)

        @jax.jit
        def train_step(z, opt_state, step):
            traces[0] += 1  # Python side effect: runs once per trace, never per call
            # the step number is data, so every step's key is computed in the one compiled step
            step_key = jax.random.fold_in(train_key, step)
            noise = jax.random.fold_in(smoothing_key, step)
            value, grad = estimator(loss, z, step_key, train_members, noise=noise)[:2]
            finite = jnp.isfinite(value) & jnp.all(jnp.isfinite(grad))
            safe_grad = jnp.where(finite, grad, 0.0)
            updates, new_state = optimizer.update(safe_grad, opt_state, z)
            new_z = space.project(optax.apply_updates(z, updates))
            keep = lambda new, old: jnp.where(finite, new, old)
            new_z = keep(new_z, z)
            new_state = jax.tree_util.tree_map(keep, new_state, opt_state)
            return new_z, new_state, value, jnp.linalg.norm(grad), finite

        # The loop's arrays live on the host between steps (they are a few numbers): every call
        # of the compiled step then sees the same kind of input, whereas the step's own outputs
        # carry the device layout of its batch split (over several CPU devices a different
        # sharding than a fresh array's, which would compile the step a second time).
        z = np.asarray(z0)
        arrays = {"z": z, "opt_state": jax.device_get(optimizer.init(z)), "best_z": z}
        return {
            "train_step": train_step,
            "validation_loss": context.programs.jitted(),
            "traces": traces,
            "estimator": estimator,
            "labels": labels,
            "report": report,
            "fingerprint": fingerprint,
            "arrays": arrays,
            "loop": None,
            "resumed_from": None,
            "certified": context.certification_members,
        }

    def programs(self, context, state):
        arrays = state["arrays"]
        return (
            (state["train_step"], (arrays["z"], arrays["opt_state"], np.int32(1))),
            (state["validation_loss"], (arrays["z"],)),
        )

    def start(self, context, state):
        found = context.resume(state["arrays"], state["fingerprint"])
        if found is not None:
            step, arrays, loop = found
            return {**state, "arrays": arrays, "loop": loop, "resumed_from": step}
        start_val = float(state["validation_loss"](state["arrays"]["z"]))
        context.count(1)
        loop = {
            "step": 0,
            "start_val": start_val,
            "best_val": start_val,
            "best_step": 0,
            "history": [],
            "skipped": 0,
            "in_a_row": 0,
            "since_best": 0,
            "stopped": None,
        }
        return {**state, "loop": loop}

    def step(self, context, state):
        arrays, loop = self._one_step(state["arrays"], state["loop"], state)
        if loop["history"][-1]["val_loss"] is not None:
            context.count(1)
        return {**state, "arrays": arrays, "loop": loop}

    def stopped(self, state):
        loop = state["loop"]
        if loop["stopped"] is not None:
            return loop["stopped"]
        return "steps" if loop["step"] >= self.steps else None

    def best(self, state):
        return np.asarray(state["arrays"]["best_z"]), state["loop"]["best_val"]

    def record(self, state):
        history = state["loop"]["history"]
        return history[-1] if history else None

    def checkpoint(self, state):
        loop = state["loop"]
        if self.stopped(state) is not None and loop["stopped"] is None:
            loop = {**loop, "stopped": "steps"}
        return loop["step"], state["arrays"], loop, state["fingerprint"]

    def rollouts(self, state):
        loop = state["loop"]
        per_member = state["estimator"].rollouts_per_member()
        return len(loop["history"]) * (self.members + state["certified"]) * per_member

    def result(self, context, state):
        loop = state["loop"]
        return {
            "start_val_loss": loop["start_val"],
            "best_step": loop["best_step"],
            "history": [dict(r) for r in loop["history"]],
            "skipped": loop["skipped"],
            "traces": state["traces"][0],
            "resumed_from": state["resumed_from"],
            "estimator": state["estimator"],
            "labels": state["labels"],
            "estimator_report": state["report"],
        }

    def _one_step(self, arrays, loop, state):
        """Step `loop["step"] + 1`: the new `(arrays, loop)`, built aside and returned whole,
        so an interrupt mid-step leaves the previous state intact (and checkpointable)."""
        step = loop["step"] + 1
        z, opt_state, value, grad_norm, finite = jax.device_get(
            state["train_step"](arrays["z"], arrays["opt_state"], np.int32(step))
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
            if in_a_row >= self.max_skipped:
                raise RuntimeError(
                    f"{in_a_row} tuning steps in a row (steps {step - in_a_row + 1}-{step}) had "
                    f"a non-finite loss or gradient (last loss {float(value)}, gradient norm "
                    f"{float(grad_norm)}); narrow the GainSpace bounds, lower the learning rate, "
                    "or check the scenario with jarc.montecarlo at the current gains"
                )
            # the point and the optimiser state stay (train_step kept them)
            return arrays, {**loop, "skipped": loop["skipped"] + 1, "in_a_row": in_a_row}
        val = float(state["validation_loss"](z))
        record["val_loss"] = val
        arrays = {**arrays, "z": z, "opt_state": opt_state}
        loop = {**loop, "in_a_row": 0}
        if val < loop["best_val"]:
            arrays = {**arrays, "best_z": z}
            return arrays, {**loop, "best_val": val, "best_step": step, "since_best": 0}
        since_best = loop["since_best"] + 1
        loop = {**loop, "since_best": since_best}
        if since_best >= self.patience:
            loop["stopped"] = "patience"
        return arrays, loop
