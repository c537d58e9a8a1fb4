"""The pathwise gradient: reverse mode through the rollouts' discrete adjoint, over the whole
horizon or in short windows (the truncated gradient)."""

import dataclasses

import jax
import jax.numpy as jnp

import jarc

from .._core import check_positive, is_number
from ._base import AbstractEstimator, Estimate


def member_pathwise(problem, z, key, indices):
    """The loss at $z$, the pathwise gradient $g^p$ and its variance: member $i$ runs its own
    copy $z_i = z$ of the point, so $\\partial L / \\partial z_i = c_i$ is its contribution
    ($g^p = \\sum_i c_i + c_{\\mathrm{cert}}$, the last the certification's, whose members
    are fixed by the key) and $\\mathrm{Var}\\,g^p \\approx n\\, \\mathrm{var}_i(c_i)$ (for
    the mean, $c_i = \\nabla \\ell_i / n$: the sample variance of the members' gradients over
    $n$). One reverse pass, as `jax.grad` of the loss."""
    objective = problem.objective
    member = jarc.extend.montecarlo_member(problem.scenario, problem.uncertainty, key)
    n = indices.shape[0]

    def total(Z, zc):
        values = jax.vmap(lambda zi, i: member(problem.gains(zi), i)[1])(Z, indices)
        if objective.certification is None:
            return objective(values)
        return objective(values, objective.certification_values(problem.gains(zc), key))

    Z = jnp.broadcast_to(z, (n, z.shape[0]))
    value, (c, c_cert) = jax.value_and_grad(total, argnums=(0, 1))(Z, z)
    grad = jnp.sum(c, axis=0) + c_cert
    variance = n * jnp.var(c, axis=0, ddof=1) if n > 1 else jnp.full_like(z, jnp.inf)
    return value, grad, variance


@dataclasses.dataclass(frozen=True)
class Pathwise(AbstractEstimator):
    """The pathwise gradient: `jax.grad` of the loss through the rollouts' discrete adjoint,
    one reverse pass per member. Exact for the batch where the loss is smooth; biased at
    kinks, quantisation steps and failure edges.

    With `window` (s, > 0, a whole number of the controller's samples), the short-window
    (truncated) pathwise gradient: the rollouts' adjoint cuts the carried state's tangent
    (plant, sensor lags, controller state) every `window` seconds (`Problem.windowed`), so
    the gradient is the sum over windows of the loss's derivative with each window's initial
    state held. It drops every path by which a change of the gains at one window acts on a
    later window through the carried state: biased by those paths (small when the loop
    forgets its state within a window), and in exchange no tangent grows for longer than
    `window`: where the linearised loop expands like $e^{\\lambda t}$ its size is bounded by
    $e^{\\lambda W}$ instead of $e^{\\lambda H}$ over the horizon $H$. A window at least the
    horizon is the full pathwise gradient.

    With `variance=True` every member runs its own copy of $z$, so the one reverse pass gives
    each member's contribution and the estimate's variance ($n$ times the members' sample
    variance; `Estimate.variance`).
    """

    window: float | None = None

    def __post_init__(self):
        if self.window is not None:
            if not is_number(self.window):
                raise ValueError(
                    f"Pathwise.window must be a number of seconds, got {self.window!r}"
                )
            check_positive(
                "window", self.window, "s, a whole number of controller samples", "Pathwise"
            )

    def loss_of(self, loss):
        """The loss whose reverse pass this estimator takes (`loss` itself, or windowed)."""
        return loss if self.window is None else loss.windowed(self.window)

    def __call__(self, loss, z, key, members, *, noise=None, variance: bool = False) -> Estimate:
        first = self.loss_of(loss)
        if variance:
            value, grad, var = member_pathwise(first.problem, z, key, members)
            return Estimate(value, grad, var)
        value, grad = jax.value_and_grad(lambda z: first(z, key, members)[0])(z)
        return Estimate(value, grad)

    def rollouts_per_member(self) -> int:
        return 1

    def check(self, problem) -> None:
        if self.window is not None:
            problem.windowed(self.window)

    def labels(self, size: int) -> tuple[str, ...]:
        return ("pathwise" if self.window is None else "truncated",) * size

    def fingerprint(self) -> dict:
        return {} if self.window is None else {"window": self.window}
