"""A gradient estimator that needs no derivative of the simulator: antithetic Gaussian smoothing
of the exact loss."""

import dataclasses

import jax
import jax.numpy as jnp

from .._core import as_key, check_int, check_positive, member_indices
from ._base import AbstractEstimator, Estimate, noise_key


def perturbed_losses(loss, points, key, members):
    """The exact loss at every row of `points` (shape `(count, size)`) on the same members: one
    `jax.vmap` over the rows."""
    return jax.vmap(lambda z, k, m: loss(z, k, m)[0], in_axes=(0, None, None))(points, key, members)


def smoothed(loss, z, key, members, sigma, smoothing_key, pairs):
    """The exact loss at $z$ and the antithetic estimate (`smoothed_loss_and_grad`): one batch
    of 2 `pairs` + 1 rollouts per member (the pairs' + and - points and $z$ itself)."""
    eps = jax.random.normal(smoothing_key, (pairs, z.shape[0]), dtype=z.dtype)
    points = jnp.concatenate([z[None, :] + sigma * eps, z[None, :] - sigma * eps, z[None, :]])
    values = perturbed_losses(loss, points, key, members)
    up, down = values[:pairs], values[pairs : 2 * pairs]
    grad = jnp.sum((up - down)[:, None] * eps, axis=0) / (2.0 * sigma * pairs)
    return values[-1], grad


def smoothed_parts(loss, z, key, indices, sigma, smoothing_key, pairs):
    """The antithetic smoothed estimate on the same draws and its variance: the sample variance
    of the `pairs` per-pair estimates over `pairs` (2 `pairs` rollouts per member; no value)."""
    eps = jax.random.normal(smoothing_key, (pairs, z.shape[0]), dtype=z.dtype)
    points = jnp.concatenate([z[None, :] + sigma * eps, z[None, :] - sigma * eps])
    values = perturbed_losses(loss, points, key, indices)
    per_pair = ((values[:pairs] - values[pairs:]) / (2.0 * sigma))[:, None] * eps
    grad = jnp.mean(per_pair, axis=0)
    variance = jnp.var(per_pair, axis=0, ddof=1) / pairs if pairs > 1 else jnp.full_like(z, jnp.inf)
    return grad, variance


_smoothed_jit = jax.jit(smoothed, static_argnames=("loss", "pairs"))


def smoothed_loss_and_grad(
    loss, z, key, members, *, pairs: int = 8, sigma: float = 0.05, smoothing_key
):
    """The loss at $z$ and `Smoothed`'s estimate of its gradient, compiled once per `loss`
    object and `pairs` (the check's smoothed estimate). Returns `(loss, grad)`."""
    check_int("pairs", pairs, 1, "antithetic pairs")
    check_positive("sigma", sigma, "units of z: log gain for a gain in log coordinates")
    z = jnp.asarray(z)
    if z.ndim != 1:
        raise ValueError(f"z must be a 1-D tuning vector, got shape {z.shape}")
    return _smoothed_jit(
        loss,
        z,
        as_key(key),
        member_indices(members),
        jnp.asarray(sigma, dtype=z.dtype),
        as_key(smoothing_key),
        pairs=pairs,
    )


@dataclasses.dataclass(frozen=True)
class Smoothed(AbstractEstimator):
    """Antithetic Gaussian smoothing of the exact loss, from forward rollouts only:

    $$\\hat g = \\frac{1}{2 \\sigma K} \\sum_{k=1}^{K} \\big(L(z + \\sigma \\epsilon_k) -
    L(z - \\sigma \\epsilon_k)\\big)\\, \\epsilon_k, \\qquad \\epsilon_k \\sim N(0, I),$$

    $K$ = `pairs` (>= 1) at scale $\\sigma$ = `sigma` (> 0, units of $z$: log gain for a gain
    in log coordinates, so 0.05 perturbs a gain by ~5 %), the $\\epsilon_k$ drawn from the
    estimate's `noise` key (a run draws each step's from its own). Every evaluation uses the
    same members (common random numbers), so the members' noise cancels in each difference.

    **Bias:** $\\hat g$ is an unbiased estimate of the gradient of the *smoothed* loss
    $L_\\sigma(z) = E[L(z + \\sigma \\epsilon)]$, not of $L$: for a quadratic the two agree, in
    general they differ by $O(\\sigma^2)$. It averages over kinks, quantisation steps and
    failure edges of width below ~$\\sigma$, where the pathwise gradient is biased or
    meaningless. Its variance falls as $1/K$; a constant loss gives exactly zero.

    **Cost:** 2 `pairs` + 1 forward rollouts per member (the pairs and $z$ itself) in one
    batch; no reverse pass. With `variance=True` the variance over the pairs (>= 2 for a finite
    one) from 2 `pairs` rollouts per member (the estimate a blend takes).
    """

    pairs: int = 8
    sigma: float = 0.05

    def __post_init__(self):
        check_int("pairs", self.pairs, 1, "antithetic pairs", "Smoothed")
        check_positive(
            "sigma",
            self.sigma,
            "smoothing scale in units of z: log gain for a log gain",
            "Smoothed",
        )

    def __call__(self, loss, z, key, members, *, noise=None, variance: bool = False) -> Estimate:
        sigma = jnp.asarray(self.sigma, z.dtype)
        draws = noise_key(key, noise)
        if variance:
            grad, var = smoothed_parts(loss, z, key, members, sigma, draws, self.pairs)
            return Estimate(None, grad, var)
        value, grad = smoothed(loss, z, key, members, sigma, draws, self.pairs)
        return Estimate(value, grad)

    def rollouts_per_member(self) -> int:
        return 2 * self.pairs + 1

    def labels(self, size: int) -> tuple[str, ...]:
        return ("smoothed",) * size

    def fingerprint(self) -> dict:
        return {"pairs": self.pairs, "sigma": self.sigma}
