"""A tuning problem: which gains move, how a batch of members is scored, the closed loop, its
Monte Carlo and the start, as one object every estimator, search and experiment takes; and its
loss as a pure function of the tuning vector."""

import dataclasses
import math

import jax

import jarc

from .gains import GainSpace
from .objective import Objective


@dataclasses.dataclass(frozen=True)
class Problem:
    """What is tuned, against what, over which members, from where.

    **Fields:**

    - `space`: a `GainSpace` (the tuned gains, their bounds and coordinates).
    - `objective`: an `Objective` (metric terms, risk, constraints, failure price and an
        optional certification).
    - `scenario`: a `jarc.Scenario` (the closed loop without its gains).
    - `uncertainty`: a `jarc.Uncertainty` over the scenario (the training, validation and
        screening members are draws of it).
    - `base_gains`: the controller's gains pytree: the start of a run and the value of every
        gain the space leaves alone.
    - `info`: JSON values describing how the problem was built, for reports (e.g. a budget
        measured on the paper's design); never read by the tuner.

    Built once per problem (`tuning.papers.quarter_car.problem`, `tuning.papers.cylinder.problem`
    build the papers'); `make_loss(problem)` is its loss as a pure function of the tuning vector.

    **Raises:** `ValueError` when the space does not fit the gains (a name that reaches no
    number, a start outside the bounds).
    """

    space: GainSpace
    objective: Objective
    scenario: jarc.Scenario
    uncertainty: jarc.Uncertainty
    base_gains: object
    info: dict = dataclasses.field(default_factory=dict)

    def __post_init__(self):
        if not isinstance(self.space, GainSpace):
            raise TypeError(f"Problem.space must be a tuning.GainSpace, got {self.space!r}")
        if not isinstance(self.objective, Objective):
            raise TypeError(f"Problem.objective must be a tuning.Objective, got {self.objective!r}")
        self.space.check(self.base_gains)

    @property
    def start(self):
        """The tuning vector of `base_gains` (shape `(space.size,)`)."""
        return self.space.to_vector(self.base_gains)

    def gains(self, z):
        """`base_gains` with the tuned gains set from the tuning vector `z` (traceable)."""
        return self.space.from_vector(z, self.base_gains)

    def replace(self, **changes) -> "Problem":
        """The same problem with some fields replaced (e.g. another objective)."""
        return dataclasses.replace(self, **changes)

    def _with_scenarios(self, change) -> "Problem":
        """The problem with `change(scenario)` applied to its scenario and to every
        certification's."""
        objective = self.objective
        if objective.certification is not None:
            tests = tuple(
                dataclasses.replace(t, scenario=change(t.scenario))
                for t in objective.certifications
            )
            single = not isinstance(objective.certification, tuple)
            objective = dataclasses.replace(objective, certification=tests[0] if single else tests)
        return self.replace(scenario=change(self.scenario), objective=objective)

    def with_adjoint(self, adjoint) -> "Problem":
        """The same problem with every rollout, the training members' and each
        certification's, under `adjoint` (a `jarc.extend.AbstractAdjoint`): e.g.
        `jarc.AutodiffAdjoint(False)` for forward-mode derivatives (`jax.jacfwd`, which the
        default `jarc.DiscreteAdjoint` does not support), as `tuning.search.LevenbergMarquardt`
        runs."""
        return self._with_scenarios(lambda s: dataclasses.replace(s, adjoint=adjoint))

    def windowed(self, window: float) -> "Problem":
        """The problem whose rollouts (the training members' and every certification's) carry
        the adjoint's `window`: their derivative's carried tangent (plant, sensor lags,
        controller state) is cut every `window` seconds, so `jax.grad` of
        `make_loss(problem.windowed(W))` is the short-window (truncated) pathwise gradient
        (`tuning.estimators.Pathwise(window=W)`). The loss's values are those of the problem
        exactly.

        **Raises:** `ValueError` for a window that is not a whole number >= 1 of the
        controller's samples.
        """
        owner = "truncated gradient"
        return self._with_scenarios(lambda s: _windowed_scenario(s, window, owner))


def _window_samples(window: float, sample_period: float, owner: str) -> int:
    """`window` (s) as a whole number of controller samples (>= 1)."""
    if not (isinstance(window, (int, float)) and not isinstance(window, bool)):
        raise ValueError(f"{owner}: window must be a number of seconds, got {window!r}")
    if not (math.isfinite(window) and window > 0):
        raise ValueError(f"{owner}: window must be finite and > 0 (s), got {window!r}")
    samples = window / sample_period
    whole = round(samples)
    if whole < 1 or abs(samples - whole) > 1e-6 * max(1.0, samples):
        raise ValueError(
            f"{owner}: window must be a whole number >= 1 of controller samples "
            f"({sample_period:g} s each), got {window!r} s = {samples:.6g} samples"
        )
    return whole


def _windowed_scenario(scenario, window: float, owner: str):
    """`scenario` with its adjoint's `window` set to `window` seconds of samples (its own
    adjoint, or the default rule's: `jarc.DiscreteAdjoint` for `jarc.FixedStep` with
    `jarc.extend.FusedRK4`, else `jarc.AutodiffAdjoint`)."""
    samples = _window_samples(window, scenario.controller.sample_period, owner)
    adjoint = scenario.adjoint
    if adjoint is None:
        integrator = scenario.integrator
        discrete = isinstance(integrator, jarc.FixedStep) and isinstance(
            integrator.solver, jarc.extend.FusedRK4
        )
        adjoint = jarc.DiscreteAdjoint() if discrete else jarc.AutodiffAdjoint()
    return dataclasses.replace(scenario, adjoint=dataclasses.replace(adjoint, window=samples))


class Loss:
    """The tuning loss of a `Problem` as a pure function: `loss(z, key, members) -> (scalar,
    values)` (`make_loss`). Kept with its `problem`, so an estimator can build the loss of a
    variant of it (`windowed`). Hashable by identity: a compiled program keyed on a `Loss`
    compiles once per loss object."""

    def __init__(self, problem: Problem):
        self.problem = problem

    def __call__(self, z, key, members):
        problem = self.problem
        objective = problem.objective
        gains = problem.gains(z)
        member = jarc.extend.montecarlo_member(problem.scenario, problem.uncertainty, key)
        _, values = jarc.batch_map(member, gains, members)
        if objective.certification is None:
            return objective(values), values
        certified = objective.certification_values(gains, key)
        return objective(values, certified), {**values, "certification": certified}

    def windowed(self, window: float) -> "Loss":
        """The loss of `problem.windowed(window)` (the same values; the truncated gradient)."""
        return Loss(self.problem.windowed(window))

    def scalar(self, z, key, members):
        """The loss's value alone."""
        return self(z, key, members)[0]


def make_loss(problem: Problem) -> Loss:
    """The tuning loss of `problem` (a `tuning.Problem`) as a pure function `loss(z, key,
    members) -> (scalar, values)`: the gains `problem.gains(z)` run on members `members` (a
    1-D array of member indices) of `key`'s Monte Carlo under `problem.uncertainty`
    (`jarc.extend.montecarlo_member`, batched by `jarc.batch_map`), scored by `problem.objective`.
    Member $i$ of `key` is the same member whatever the batch (its draw, road and sensor noise
    come from `fold_in(key, i)`): the same key and indices give common random numbers between
    evaluations. Traceable in `z` and `key`. With a certification (`Objective.certification`)
    its members run too, from their own stream of `key`, and `values["certification"]` holds
    their values.
    """
    if isinstance(problem, Loss):
        return problem
    if not isinstance(problem, Problem):
        raise TypeError(f"make_loss takes a tuning.Problem, got {type(problem).__name__}")
    return Loss(problem)


def split_key(key):
    """The training and validation keys of a run's `key` (`jax.random.split`)."""
    train_key, validation_key = jax.random.split(key)
    return train_key, validation_key
