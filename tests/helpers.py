"""Helpers shared by the tests (imported as `from helpers import ...`; pytest puts `tests/` on
the path)."""

import numpy as np

from jarc.studies import quarter_car


def max_relative_error(a, b) -> float:
    """max |a - b| / max |b|: the worst entry's error relative to the reference's scale."""
    a, b = np.asarray(a), np.asarray(b)
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300))


def high_frequency_force(rollout, settle: float = 0.1) -> float:
    """RMS of the true actuator force in the 70-150 Hz band (N), after `settle` s."""
    return float(quarter_car.high_frequency_content(rollout, band=(70.0, 150.0), settle=settle))


class AnalyticPrograms:
    """Validation programs of a cheap analytic loss for `tuning.search.run(..., programs=)`:
    a black-box search scores its candidates with `loss(z)` (a Python function of one point)
    instead of the problem's rollouts, so a search's own logic (its candidates, its budget,
    its bounds, its seeds) is tested in milliseconds. `calls` records the width of every
    batched call."""

    def __init__(self, loss):
        self.loss = loss
        self.calls: list[int] = []

    def one(self):
        return lambda z: float(self.loss(np.asarray(z, dtype=float)))

    def jitted(self):
        return self.one()

    def batched(self, batch: int):
        def val_losses(Z):
            Z = np.atleast_2d(np.asarray(Z, dtype=float))
            self.calls.append(len(Z))
            return np.array([float(self.loss(z)) for z in Z])

        return val_losses


def pathwise(problem, key, members, *, z=None, window=None):
    """`(loss, gradient)` of `tuning.estimators.Pathwise(window)` on `problem` at `z` (default
    its start), members `members` (a count or indices) of `key` (a key or a seed), compiled."""
    import jax
    import jax.numpy as jnp

    import tuning
    from tuning._core import as_key, member_indices

    loss = tuning.make_loss(problem)
    estimator = tuning.estimators.Pathwise(window=window)
    key, indices = as_key(key), member_indices(members)
    z = problem.start if z is None else jnp.asarray(z)
    estimate = jax.jit(lambda z: estimator(loss, z, key, indices))(z)
    return estimate.value, estimate.grad
