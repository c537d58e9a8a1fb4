"""A tuning problem: which gains move, how a batch of members is scored, the closed loop, its
Monte Carlo and the start, as one object every tuner and experiment takes."""

import dataclasses

import jarc

from ._gains import GainSpace
from ._objective import Objective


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

    Built once per problem (`tuning.quarter_car_problem`, `tuning.cylinder_problem` build the
    seeds'); `make_loss(problem)` is its loss as a pure function of the tuning vector.

    **Raises:** `ValueError` when the space does not fit the gains (a name that reaches no
    number, a start outside the bounds) or the objective is degenerate over the space
    (`Objective.check`).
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
        self.objective.check(self.space)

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

    def with_adjoint(self, adjoint) -> "Problem":
        """The same problem with every rollout, the training members' and each
        certification's, under `adjoint` (a `jarc.extend.AbstractAdjoint`): e.g.
        `jarc.AutodiffAdjoint(False)` for forward-mode derivatives (`jax.jacfwd`, which the
        default `jarc.DiscreteAdjoint` does not support), as `tuning.LevenbergMarquardt` runs."""
        objective = self.objective
        if objective.certification is not None:
            tests = tuple(
                dataclasses.replace(t, scenario=dataclasses.replace(t.scenario, adjoint=adjoint))
                for t in objective.certifications
            )
            single = isinstance(objective.certification, type(tests[0]))
            objective = dataclasses.replace(objective, certification=tests[0] if single else tests)
        return self.replace(
            scenario=dataclasses.replace(self.scenario, adjoint=adjoint), objective=objective
        )
