"""One estimator per coordinate, each distinct estimator computed once per estimate."""

import dataclasses

import jax.numpy as jnp

from ._base import AbstractEstimator, Estimate
from ._blend import Blend
from ._pathwise import Pathwise
from ._smoothed import Smoothed


def _value_rank(estimator) -> int:
    """Which estimate's value a mixed estimate reports (the lowest rank present): a smoothed
    estimate's (its batch holds $z$ itself), else a blend's, else the full pathwise one's,
    else a windowed one's. All are the same loss of the same members."""
    if isinstance(estimator, Smoothed):
        return 0
    if isinstance(estimator, Blend):
        return 1
    return 2 if estimator.window is None else 3


@dataclasses.dataclass(frozen=True)
class PerCoordinate(AbstractEstimator):
    """Coordinate $j$'s gradient from `estimators[j]` (a `Pathwise`, `Smoothed` or `Blend`),
    e.g. the pathwise gradient on the smooth gains and the smoothed one on a trigger's
    thresholds. Each distinct estimator runs once per estimate, and a `Pathwise` equal to a
    `Blend`'s first estimate takes the blend's own pathwise part rather than another reverse
    pass. The value is the loss of the members (from the smoothed estimate's batch when
    there is one)."""

    estimators: tuple[AbstractEstimator, ...]

    def __post_init__(self):
        object.__setattr__(self, "estimators", tuple(self.estimators))
        if not self.estimators:
            raise ValueError("PerCoordinate.estimators must name one estimator per coordinate")
        wrong = [e for e in self.estimators if not isinstance(e, Pathwise | Smoothed | Blend)]
        if wrong:
            raise ValueError(
                "PerCoordinate.estimators must be tuning.estimators.Pathwise, Smoothed or Blend "
                f"objects, one per coordinate, got {wrong[0]!r}"
            )

    @property
    def distinct(self) -> tuple[AbstractEstimator, ...]:
        """The distinct estimators, in order of first use."""
        return tuple(dict.fromkeys(self.estimators))

    def check_size(self, size: int) -> None:
        if len(self.estimators) != size:
            raise ValueError(
                f"PerCoordinate names {len(self.estimators)} estimators for a space of {size} "
                "gains: give one per gain"
            )

    def __call__(self, loss, z, key, members, *, noise=None, variance: bool = False) -> Estimate:
        self.check_size(z.shape[0])
        distinct = self.distinct
        if len(distinct) == 1:
            return distinct[0](loss, z, key, members, noise=noise, variance=variance)
        estimates = {}
        for blend in (e for e in distinct if isinstance(e, Blend)):
            estimates[blend] = blend(loss, z, key, members, noise=noise)
            if blend.first in distinct and blend.first not in estimates:
                parts = estimates[blend].parts
                estimates[blend.first] = Estimate(estimates[blend].value, parts["pathwise"])
        for estimator in distinct:
            if estimator not in estimates:
                estimates[estimator] = estimator(
                    loss, z, key, members, noise=noise, variance=variance
                )
        value = estimates[min(distinct, key=_value_rank)].value
        grad = estimates[self.estimators[0]].grad
        for estimator, estimate in estimates.items():
            mask = jnp.asarray([e == estimator for e in self.estimators])
            grad = jnp.where(mask, estimate.grad, grad)
        return Estimate(value, grad)

    def rollouts_per_member(self) -> int:
        distinct = self.distinct
        shared = {b.first for b in distinct if isinstance(b, Blend)}
        return sum(e.rollouts_per_member() for e in distinct if e not in shared)

    def check(self, problem) -> None:
        self.check_size(problem.space.size)
        for estimator in self.distinct:
            estimator.check(problem)

    def labels(self, size: int) -> tuple[str, ...]:
        self.check_size(size)
        return tuple(e.labels(1)[0] for e in self.estimators)

    def fingerprint(self) -> dict:
        """Every distinct estimator's settings; a setting two of them give different values
        (two windows, say) is the list of its values in order of use."""
        values: dict = {}
        for estimator in self.distinct:
            for name, value in estimator.fingerprint().items():
                if value not in values.setdefault(name, []):
                    values[name].append(value)
        return {name: v[0] if len(v) == 1 else v for name, v in values.items()}
