"""What every gradient estimator is: an object that computes an `Estimate` of the tuning loss
and its gradient at a point, on given members, and says what it costs and what identifies it."""

import abc
import dataclasses
from typing import NamedTuple


class Estimate(NamedTuple):
    """An estimate of the loss and its gradient at a point $z$.

    **Fields:**

    - `value`: the loss at $z$ (a scalar; the exact loss of the members, never smoothed).
    - `grad`: the gradient estimate, shape `(size,)`, per unit of $z$ (per unit of log gain
        for a gain in log coordinates).
    - `variance`: per coordinate, the variance of `grad` as an estimate (shape `(size,)`), or
        None when the estimator does not measure it (ask with `variance=True`).
    - `parts`: estimator-specific arrays (for a blend: its weights and both estimates), or
        None.
    """

    value: object
    grad: object
    variance: object = None
    parts: dict | None = None


@dataclasses.dataclass(frozen=True)
class AbstractEstimator(abc.ABC):
    """A gradient estimator of the tuning loss.

    `estimator(loss, z, key, members, *, noise=None, variance=False)` returns an `Estimate`:
    `loss` a `tuning.make_loss` loss (it carries its problem), `z` the point (shape
    `(size,)`), `key` the members' key, `members` a 1-D array of member indices, `noise` the
    key of the estimator's own random draws (the smoothed estimate's perturbations; default
    derived from `key`), `variance` whether to measure the estimate's variance too (its cost
    may differ: the pathwise estimate then runs every member on its own copy of $z$).
    Traceable: it runs inside a search's compiled step.

    Every estimator also reports `rollouts_per_member()` (forward rollouts per member and
    estimate, a reverse pass counted as one), `labels(size)` (per coordinate, the name of the
    estimate that coordinate takes, for reports) and `fingerprint()` (the JSON values that
    identify it in a checkpoint). `resolve(...)` turns it into the estimator a run uses
    (itself, or for `tuning.estimators.Auto` the per-coordinate choice of its check).
    """

    @abc.abstractmethod
    def __call__(self, loss, z, key, members, *, noise=None, variance: bool = False) -> Estimate:
        raise NotImplementedError

    @abc.abstractmethod
    def rollouts_per_member(self) -> int:
        raise NotImplementedError

    @abc.abstractmethod
    def labels(self, size: int) -> tuple[str, ...]:
        raise NotImplementedError

    def fingerprint(self) -> dict:
        """The JSON values identifying the estimator (its settings)."""
        return {}

    def check(self, problem) -> None:
        """`ValueError` before any work when the estimator cannot run on `problem` (a window
        that is not a whole number of the controller's samples, one estimator per gain that
        does not match the space)."""

    def resolve(self, loss, z, key, members, *, names=None, noise=None):
        """`(estimator, report)`: the estimator to run from `z` on members `members` of `key`
        (the validation members) and the report it was chosen by (None: chosen by no check).
        Runs outside any trace."""
        return self, None


def noise_key(key, noise):
    """The key of an estimator's own draws: `noise`, or one derived from the members' key."""
    import jax

    return jax.random.fold_in(key, 0x5304) if noise is None else noise
