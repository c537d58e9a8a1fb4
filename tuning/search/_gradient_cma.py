"""CMA-ES informed by the gradient: each generation, a gradient step (and its Newton-like
counterpart through the strategy's covariance) from the distribution's mean is injected into
the population, and recombines like the sampled candidates (Hansen, "Injecting External
Solutions Into CMA-ES", arXiv 1110.4181; pycma issues 321 and 344)."""

import concurrent.futures
import dataclasses
import math
import warnings

import jax
import jax.numpy as jnp
import numpy as np

from .._core import ConfigError, check_int, check_positive, make_loss, member_indices
from ..estimators import AbstractEstimator, Pathwise
from ._adam import SMOOTHING_STREAM, check_estimator
from ._blackbox import CMAES


#: The estimates an injection trusts (a coordinate whose check chose another is left to
#: CMA-ES alone).
TRUSTED = ("pathwise", "truncated", "blend")
#: The directions injected each generation.
INJECTIONS = ("gradient", "newton", "both")
# The key stream of the gradient's training members: fold_in(fold_in(train_key, this), g).
_GRADIENT_STREAM = 0x6CA


@dataclasses.dataclass(frozen=True)
class GradientCMAES(CMAES):
    """CMA-ES (`CMAES`, every field of it) that takes the gradient's information: before each
    generation's `ask`, the estimator's gradient $g$ at the distribution's mean $m$ on
    `members` training members of that generation's key, and the candidates

    - `"gradient"`: $m - c\\,g$,
    - `"newton"`: $m - c\\,C g$ ($C$ the strategy's covariance: a step in the metric the
      strategy has learned, Newton's where $C$ approximates the inverse Hessian),

    each scaled by pycma's rule so that it looks like a sample of the current distribution in
    Mahalanobis length ($c = \\chi/\\|\\cdot\\|_{C\\sigma^2}$, $\\chi$ the length of a
    standard normal vector), are injected (`CMAEvolutionStrategy.inject(..., force=True)`): they
    replace the first candidates of the population and are scored and recombined like them, so
    a good gradient pulls the mean and a bad one is ranked out. The gradient is taken in the
    space's coordinates at the mean's phenotype (inside the box; near a bound pycma's
    genotype-phenotype map bends the direction slightly, and the injected point is scored
    exactly like any other).

    Where `estimator` is a `tuning.estimators.Auto`, its check at the start decides which
    coordinates the injection trusts (`TRUSTED`: pathwise, truncated, blend): the others'
    components are zeroed, and with none trusted the search is CMA-ES alone.

    The gradient's program compiles in a background thread while the first generations run
    (under the compilation policy `"clock"`; off the clock with `"before"`): a generation
    injects only once it is ready, so no generation waits for it.

    **Fields** (beside `CMAES`'s): `estimator` (default `Pathwise()`), `members` (training
    members per gradient, >= 1), `inject` (`INJECTIONS`), `stop_sigma` (None, or a step size
    in units of $z$ below which the search stops, its overall standard deviation
    $\\sigma\\sqrt{\\max_i C_{ii}}$ spent: the place for a local polish,
    `Screened(then=LevenbergMarquardt(...), screen=GradientCMAES(...))`).
    """

    estimator: AbstractEstimator = Pathwise()
    members: int = 8
    inject: str = "both"
    stop_sigma: float | None = None

    name = "gradient-cma"

    def __post_init__(self):
        super().__post_init__()
        check_estimator("GradientCMAES", self.estimator)
        check_int("members", self.members, 1, "members", "GradientCMAES")
        if self.inject not in INJECTIONS:
            raise ConfigError(
                "GradientCMAES", "inject", f"must be one of {INJECTIONS}, got {self.inject!r}"
            )
        if self.stop_sigma is not None:
            check_positive(
                "stop_sigma", self.stop_sigma, "step size in units of z", "GradientCMAES"
            )

    def finite(self) -> bool:
        return False

    def init(self, context, starts):
        state = super().init(context, starts)
        problem = context.problem
        space = problem.space
        self.estimator.check(problem)
        loss = make_loss(problem)
        estimator, report = self.estimator.resolve(
            loss,
            jnp.asarray(state["start"]),
            context.validation_key,
            context.validation_indices,
            names=space.names,
        )
        labels = estimator.labels(space.size)
        trusted = np.asarray([label in TRUSTED for label in labels])
        train = member_indices(self.members)
        gradient_key = jax.random.fold_in(context.train_key, _GRADIENT_STREAM)

        def gradient(z, count):
            key = jax.random.fold_in(gradient_key, count)
            noise = jax.random.fold_in(key, SMOOTHING_STREAM)
            value, grad = estimator(loss, z, key, train, noise=noise)[:2]
            finite = jnp.isfinite(value) & jnp.all(jnp.isfinite(grad))
            return jnp.where(finite, grad, 0.0), finite

        program = jax.jit(gradient)
        args = (np.asarray(state["start"], dtype=float), np.int32(0))
        state.update(
            estimator=estimator,
            labels=labels,
            report=report,
            trusted=trusted,
            program=program,
            args=args,
            compiled=None,
            future=None,
            gradients=0,
            injected=0,
            certified=context.certification_members,
        )
        if trusted.any() and context.compile_mode == "clock":
            # the gradient compiles beside the first generations
            pool = concurrent.futures.ThreadPoolExecutor(max_workers=1)
            state["future"] = pool.submit(lambda: program.lower(*args).compile())
            pool.shutdown(wait=False)
        return state

    def programs(self, context, state):
        programs = super().programs(context, state)
        if state["trusted"].any():
            programs = programs + ((state["program"], state["args"]),)
        return programs

    def _gradient_ready(self, context, state):
        if not state["trusted"].any():
            return None
        if context.compile_mode == "before":
            return state["program"]
        if state["compiled"] is None and state["future"] is not None and state["future"].done():
            state["compiled"] = state["future"].result()
        return state["compiled"]

    def _inject(self, context, state) -> None:
        """Inject the gradient's candidates into the strategy's next population."""
        program = self._gradient_ready(context, state)
        strategy = state["strategy"]
        if program is None or strategy is None:
            return
        mean = np.asarray(strategy.mean, dtype=float)
        lower, upper = context.problem.space.coordinate_bounds()
        at = np.clip(mean, lower, upper)
        grad, finite = jax.device_get(program(at, np.int32(state["gradients"])))
        state["gradients"] += 1
        grad = np.where(state["trusted"], np.asarray(grad, dtype=float), 0.0)
        if not bool(finite) or not np.any(grad):
            return
        directions = []
        if self.inject in ("gradient", "both"):
            directions.append(grad)
        if self.inject in ("newton", "both"):
            directions.append(np.asarray(strategy.C, dtype=float) @ grad)
        solutions = []
        for direction in directions:
            if not np.all(np.isfinite(direction)) or not np.any(direction):
                continue
            scale = strategy._random_rescaling_factor_to_mahalanobis_size(direction)
            solutions.append(mean - scale * direction)
        if solutions:
            strategy.inject(solutions, force=True)
            state["injected"] += len(solutions)

    def step(self, context, state):
        state = dict(state)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            while state["strategy"] is None or state["strategy"].stop():
                if not self._next_run(context, state):
                    state["done"] = True
                    return state
            self._inject(context, state)
        state = super().step(context, state)
        strategy = state["strategy"]
        if self.stop_sigma is not None and strategy is not None:
            spread = strategy.sigma * math.sqrt(float(np.max(np.diag(strategy.C))))
            if spread < self.stop_sigma:
                state["done"] = True
        return state

    def rollouts(self, state):
        per_member = state["estimator"].rollouts_per_member()
        return state["gradients"] * (self.members + state["certified"]) * per_member

    def result(self, context, state):
        return {
            **super().result(context, state),
            "estimator": state["estimator"],
            "labels": state["labels"],
            "estimator_report": state["report"],
        }
