"""`tune` and `refine`: the gradient searches run by the driver with the arguments they take."""

import dataclasses
from collections.abc import Callable

import optax

from ..estimators import AbstractEstimator, Pathwise
from ._adam import Adam
from ._base import Checkpoints, RunResult
from ._driver import run
from ._refine import LevenbergMarquardt, TrustRegion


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
) -> RunResult:
    """Tune the gains of `problem.space` for `problem.objective` over `problem.uncertainty` by
    gradient descent: `tuning.search.run(tuning.search.Adam(steps, members, learning_rate,
    optimizer, estimator, patience, max_skipped), problem, ...)` (the search's docstring says
    how a step goes).

    **Arguments:** `problem` (a `tuning.Problem`; the start is its `base_gains`), the
    `tuning.search.Adam` fields, `validation_members` (the fixed validation set, >= 1), `key`
    (a PRNG key or an integer seed; split into the training and validation keys),
    `checkpoints` (a `tuning.Checkpoints`, or None), `callback` (called with each step's record
    after the step, in every process of a multi-process run), `compile_first` (compile the
    step and the validation loss, one step run and discarded, before the clock starts: then
    `wall_time` and `times` time the search alone and `compile_time` its compilation).

    Under `jax.distributed.initialize` every process calls `tune` with the same arguments: each
    batch is split over all the processes' devices (`jarc.batch_map` over `jax.devices()`), so
    a process runs its share of the members and the loss and the gradient are reduced by JAX
    collectives; the members, keys and loss are those of one process, and so are the results
    (to round-off). Only process 0 reads and writes the checkpoint directory; on resume it
    sends the checkpoint it loaded to the other processes.

    **Returns:** a `tuning.RunResult`.

    **Raises:** `ValueError` for bad arguments (naming the field, the value and the unit), and
    on resume for a checkpoint of a different problem (naming what differs: space, objective,
    scenario, uncertainty, key, steps, members, optimiser); `RuntimeError` after `max_skipped`
    non-finite steps in a row.
    """
    search = Adam(
        steps=steps,
        members=members,
        learning_rate=learning_rate,
        optimizer=optimizer,
        estimator=estimator,
        patience=patience,
        max_skipped=max_skipped,
    )
    return run(
        search,
        problem,
        key=key,
        validation_members=validation_members,
        checkpoints=checkpoints,
        callback=callback,
        compile="before" if compile_first else "clock",
    )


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
) -> RunResult:
    """Tune `problem` from one or several starts at once with step control by results:
    `tuning.search.run(method with steps, members, estimator, patience, resample, problem,
    starts=starts, ...)` (`tuning.search.TrustRegion`, `tuning.search.LevenbergMarquardt`: their
    docstrings say how a step goes and when it is accepted).

    **Arguments:** `problem`; `method` (its step control); `starts` (shape `(K, size)` in the
    space's coordinates, inside the box; default the problem's start alone); `steps`,
    `members`, `patience`, `resample` (the method's fields); `estimator` (`TrustRegion`: any
    `tuning.estimators` estimator, `Auto` checked at the first start; Levenberg-Marquardt takes
    the residuals' Jacobian and no other estimator); `validation_members`, `key`,
    `checkpoints`, `callback`, `compile_first` as in `tune`.

    **Returns:** a `tuning.RunResult` of the best start: its `history` records (per step)
    `loss` (the training loss at its point), `grad_norm`, `val_loss` (of its proposal),
    `accepted`, `radius` (the trust radius or the damping); `starts` holds every start's
    summary (start and best point, validation losses, accepted steps).
    """
    if not isinstance(method, TrustRegion | LevenbergMarquardt):
        raise ValueError(
            "method must be a tuning.search.TrustRegion or tuning.search.LevenbergMarquardt, "
            f"got {method!r}"
        )
    settings = dict(steps=steps, members=members, patience=patience, resample=resample)
    if isinstance(method, LevenbergMarquardt):
        if estimator != Pathwise():
            raise ValueError(
                "LevenbergMarquardt takes the residuals' forward-mode Jacobian: leave "
                "estimator at tuning.estimators.Pathwise(), or use TrustRegion with another "
                "estimator"
            )
    else:
        settings["estimator"] = estimator
    return run(
        dataclasses.replace(method, **settings),
        problem,
        key=key,
        validation_members=validation_members,
        starts=starts,
        checkpoints=checkpoints,
        callback=callback,
        compile="before" if compile_first else "clock",
    )
