"""The search interface, its run's context (keys, validation members, clock, budget,
compiled validation programs, checkpoints) and its result."""

import abc
import dataclasses
import math
import os
import pathlib
import time

import jax
import numpy as np

from .._core import (
    ConfigError,
    as_key,
    check_int,
    check_positive,
    clear_checkpoints,
    load_checkpoint,
    make_loss,
    member_indices,
    save_checkpoint,
    share_checkpoint,
    split_key,
)


@dataclasses.dataclass(frozen=True)
class Budget:
    """How much a run may spend, on the run's own clock: at most `evaluations` validation
    evaluations (points scored on the validation members), at most `seconds` of wall time
    (a step never starts after it is spent, and never before the first evaluation is it
    spent), or in a `tuning.search.race`, `match`: the wall seconds of the search of that
    name in the same race (over several processes, its evaluations instead: wall clocks
    differ between hosts). None of them: the search's own stopping rule alone (its steps,
    its patience, its candidates).

    **Raises:** `ValueError` for a count < 1 or seconds that are not > 0, or `match` beside
    seconds or evaluations.
    """

    evaluations: int | None = None
    seconds: float | None = None
    match: str | None = None

    def __post_init__(self):
        if self.evaluations is not None:
            check_int("evaluations", self.evaluations, 1, "validation evaluations", "Budget")
        if self.seconds is not None:
            check_positive("seconds", self.seconds, "s of wall time", "Budget")
        if self.match is not None:
            if not isinstance(self.match, str) or not self.match:
                raise ConfigError("Budget", "match", f"must name a search, got {self.match!r}")
            if self.seconds is not None or self.evaluations is not None:
                raise ConfigError(
                    "Budget",
                    "match",
                    "takes the budget of another search: give it alone, not beside seconds or "
                    "evaluations",
                )


@dataclasses.dataclass(frozen=True)
class Checkpoints:
    """Where and how often a run keeps its state on disk (the gradient searches: Adam, the
    trust region, Levenberg-Marquardt; a screen before one is rerun, being deterministic).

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
        check_int("every", self.every, 1, "steps", "Checkpoints")
        object.__setattr__(self, "directory", pathlib.Path(self.directory))


class Clock:
    """A run's wall clock: seconds since its start, less the seconds set aside for compiling
    programs off the clock."""

    def __init__(self):
        self.began = time.perf_counter()

    def __call__(self) -> float:
        return time.perf_counter() - self.began

    def exclude(self, seconds: float) -> None:
        self.began += seconds


class Programs:
    """The compiled validation programs of one problem, key and validation set, shared by the
    searches of a race that compile off the clock: the one-point loss and the batched losses
    of each batch width, each compiled once."""

    def __init__(self, problem, validation_key, validation_indices):
        self.loss = make_loss(problem)
        self.validation_key = validation_key
        self.validation_indices = validation_indices
        self._compiled: dict = {}

    def one(self):
        """`val_loss(z) -> float`, one point."""
        if "one" not in self._compiled:
            loss, key, indices = self.loss, self.validation_key, self.validation_indices
            compiled = jax.jit(lambda z: loss(z, key, indices)[0])
            self._compiled["one"] = compiled
        compiled = self._compiled["one"]
        return lambda z: float(compiled(np.asarray(z, dtype=float)))

    def jitted(self):
        """The one-point loss as a compiled function returning an array."""
        self.one()
        return self._compiled["one"]

    def batched(self, batch: int):
        """`val_losses(Z) -> np.ndarray` of a block of points (shape `(k, size)`), scored in
        compiled calls of `batch` points at once (the last one padded): one `jax.vmap` over
        the points of the validation members' batch. Equal to the one-point function's values
        to round-off (the batch width changes how XLA vectorises the members)."""
        check_int("batch", batch, 1, "points per call")
        name = ("batch", batch)
        if name not in self._compiled:
            loss, key, indices = self.loss, self.validation_key, self.validation_indices
            self._compiled[name] = jax.jit(jax.vmap(lambda z: loss(z, key, indices)[0]))
        block = self._compiled[name]

        def val_losses(Z):
            Z = np.atleast_2d(np.asarray(Z, dtype=float))
            out = []
            for start in range(0, Z.shape[0], batch):
                chunk = Z[start : start + batch]
                padded = np.concatenate([chunk, np.repeat(chunk[-1:], batch - len(chunk), axis=0)])
                out.append(np.asarray(block(padded))[: len(chunk)])
            return np.concatenate(out)

        return val_losses


class Context:
    """What `tuning.search.run` gives a search: the problem and its loss, the run's keys
    (`key`, split into `train_key` and `validation_key`), the validation members
    (`validation_indices`, and `members_per_evaluation`: them and the certifications'), the
    clock, the budget, the compiled validation programs, the compilation policy and the
    checkpoints. A search counts its validation evaluations here (`count`), which the budget
    and the rollout count read."""

    def __init__(
        self,
        problem,
        *,
        key,
        validation_members: int,
        budget: Budget | None = None,
        compile: str = "clock",
        programs: Programs | None = None,
        checkpoints: Checkpoints | None = None,
        log=None,
    ):
        self.problem = problem
        self.key = as_key(key)
        self.train_key, self.validation_key = split_key(self.key)
        self.validation_members = validation_members
        self.validation_indices = member_indices(validation_members)
        certified = sum(t.members for t in problem.objective.certifications)
        self.members_per_evaluation = validation_members + certified
        self.certification_members = certified
        self.budget = budget or Budget()
        self.compile_mode = compile
        self.programs = programs or Programs(problem, self.validation_key, self.validation_indices)
        self.checkpoints = checkpoints
        self.log = log or (lambda line: None)
        self.clock = Clock()
        self.compile_time = 0.0
        self.evaluations = 0
        self.writer = jax.process_index() == 0

    # -- the clock and the budget --

    def seconds(self) -> float:
        return self.clock()

    def count(self, evaluations: int) -> None:
        """Count `evaluations` points scored on the validation members."""
        self.evaluations += int(evaluations)

    def evaluations_left(self) -> int | None:
        if self.budget.evaluations is None:
            return None
        return max(0, self.budget.evaluations - self.evaluations)

    def out_of_time(self) -> bool:
        """Whether the budget's seconds are spent (never before the first evaluation)."""
        seconds = self.budget.seconds
        return seconds is not None and self.evaluations > 0 and self.clock() >= seconds

    def spent(self) -> bool:
        """Whether the budget is spent: no step starts after."""
        left = self.evaluations_left()
        return (left is not None and left <= 0) or self.out_of_time()

    def compile_off_clock(self, programs) -> None:
        """With the policy `"before"`, run each `(function, args)` once and wait for it, and
        take the seconds (their compilation and one discarded evaluation each) off the clock
        into `compile_time`; with `"clock"` nothing: they compile when first called, on the
        clock."""
        if self.compile_mode != "before" or not programs:
            return
        began = time.perf_counter()
        for function, args in programs:
            jax.block_until_ready(function(*args))
        spent = time.perf_counter() - began
        self.compile_time += spent
        self.clock.exclude(spent)

    # -- checkpoints (process 0 alone reads and writes them) --

    def resume(self, arrays, fingerprint: dict):
        """`(step, arrays, loop)` of the newest sound checkpoint of this run's problem, or None
        (none, or not resuming: the directory's checkpoints are then cleared)."""
        checkpoints = self.checkpoints
        if checkpoints is None:
            return None
        directory = checkpoints.directory
        if checkpoints.resume:
            load = lambda: load_checkpoint(directory, arrays, fingerprint)
            found = load() if jax.process_count() == 1 else share_checkpoint(load, arrays)
            if found is not None:
                step, arrays, loop = found
                return step, jax.device_get(arrays), loop
            return None
        if self.writer:
            clear_checkpoints(directory)
        return None

    def save(self, step: int, arrays, loop: dict, fingerprint: dict) -> None:
        if self.checkpoints is not None and self.writer:
            save_checkpoint(self.checkpoints.directory, step, arrays, loop, fingerprint)


class AbstractSearch(abc.ABC):
    """A search over a problem's tuning vector, gradient or black-box, as `tuning.search.run`
    drives it (after optimistix's solvers and evosax's strategies):

    - `init(context, starts)`: the search's state at its start points (`starts`, shape `(K,
      size)`, or None: the problem's start), its programs built (not yet compiled);
    - `programs(context, state)`: the `(function, args)` pairs the driver runs once to compile
      before the clock starts (with the policy `"before"`);
    - `start(context, state)`: the work before the first step (a checkpoint resumed, the start
      scored), on the clock;
    - `step(context, state)`: one step (a gradient step and its validation, a generation of
      candidates), counting its validation evaluations in the context;
    - `stopped(state)`: why the search has stopped on its own (`"steps"`, `"patience"`,
      `"candidates"`, ...), or None;
    - `best(state)`: `(z, validation loss)` of the best point so far (the anytime curve);
    - `record(state)`: the last step's record for a callback (a progress bar), or None;
    - `checkpoint(state)`: `(step, arrays, loop, fingerprint)` to save, or None (not
      checkpointable now);
    - `result(context, state)`: the fields of the `RunResult` the search adds (its history,
      its estimator, its starts, ...);
    - `rollouts(state)`: its training members' forward rollouts so far (a reverse pass
      counted as one; the validation evaluations are the context's);
    - `finite()`: whether it ends on its own, without a budget (a race matches budgets only
      to such a search).
    """

    name: str = "search"

    @abc.abstractmethod
    def init(self, context: Context, starts):
        raise NotImplementedError

    def programs(self, context: Context, state) -> tuple:
        return ()

    def start(self, context: Context, state):
        return state

    @abc.abstractmethod
    def step(self, context: Context, state):
        raise NotImplementedError

    @abc.abstractmethod
    def stopped(self, state) -> str | None:
        raise NotImplementedError

    @abc.abstractmethod
    def best(self, state) -> tuple[np.ndarray, float]:
        raise NotImplementedError

    def record(self, state) -> dict | None:
        return None

    def checkpoint(self, state):
        return None

    def result(self, context: Context, state) -> dict:
        return {}

    def rollouts(self, state) -> int:
        return 0

    def finite(self) -> bool:
        """Whether the search ends on its own (its steps, its candidates), without a budget."""
        return True


@dataclasses.dataclass(frozen=True)
class RunResult:
    """What a run found (`tuning.search.run`, `tuning.tune`, `tuning.refine`, one entry of a
    race).

    **Fields:**

    - `search`: the search's name (`"adam"`, `"levenberg-marquardt"`, `"trust-region"`,
        `"random"`, `"cma"`, `"grid"`, `"screened"`).
    - `gains`: the best gains by validation loss (the start's when nothing beat it); `z`: their
        tuning vector (NumPy, shape `(space.size,)`).
    - `best_val_loss`, `start_val_loss`: validation losses of `z` and of the start (None for a
        black-box search, whose first candidate may be the start).
    - `best_step`: the step after which `z` was reached (0: the start; for a black-box
        search, the evaluation).
    - `history`: the search's own records: one per step for a gradient search (`step`, `loss`:
        the training loss before the update, `grad_norm`, `val_loss`: after it, None for a
        skipped step, `skipped`; a refinement's also `accepted` and `radius`), one per
        evaluation for a black-box search (`evaluation`, `z`, `loss`, `best_loss`, `seconds`).
    - `evaluations`: points scored on the validation members; `rollouts`: every forward
        rollout of the run (training members, a reverse pass counted as one, and validation
        members with the certifications').
    - `wall_time`: seconds of the run on its clock (compilation included unless it was
        compiled off the clock); `compile_time`: seconds compiled off the clock.
    - `times`: the clock's seconds when each step ended; `anytime`: `[[seconds, best], ...]`,
        the best validation loss so far after each step.
    - `stopped`: why the run ended (the search's own reason, or `"budget"`).
    - `skipped`, `traces`, `resumed_from`: non-finite steps skipped, traces of the training
        step (1: nothing recompiled), the checkpoint step resumed from (None: afresh).
    - `estimator`: the gradient estimator the run used (resolved: `tuning.estimators.Auto`
        gives the estimator it chose), or None; `labels`: per gain the estimate it took
        (`"pathwise"`, `"smoothed"`, ..., `"levenberg-marquardt"`); `estimator_report`: the
        check's report that chose it (None without a check).
    - `starts`: a refinement's summary per start (start and best points, validation losses,
        accepted steps); None otherwise. `screen`: a screened search's screen's result.
    """

    search: str
    gains: object
    z: np.ndarray
    best_val_loss: float
    start_val_loss: float | None
    best_step: int
    history: list
    evaluations: int
    rollouts: int
    wall_time: float
    compile_time: float = 0.0
    times: list = dataclasses.field(default_factory=list)
    anytime: list = dataclasses.field(default_factory=list)
    stopped: str = "steps"
    skipped: int = 0
    traces: int = 0
    resumed_from: int | None = None
    estimator: object = None
    labels: tuple = ()
    estimator_report: dict | None = None
    starts: list | None = None
    screen: "RunResult | None" = None


def finite_or_inf(value: float) -> float:
    return value if math.isfinite(value) else math.inf
