"""The inverse-variance blend of two gradient estimates, per coordinate (Suh, Simchowitz,
Zhang, Tedrake 2022, "Do Differentiable Simulators Give Better Policy Gradients?": the
alpha-order estimator), with the variances measured on the same members."""

import dataclasses

import jax.numpy as jnp

from .._core import check_positive
from ._base import AbstractEstimator, Estimate, noise_key
from ._pathwise import Pathwise, member_pathwise
from ._smoothed import Smoothed, smoothed_parts


def blend(pathwise, pathwise_variance, smoothed, smoothed_variance, *, confidence: float = 3.0):
    """The per-coordinate blend $\\bar g_j = \\alpha_j g^p_j + (1 - \\alpha_j) g^s_j$ of a
    pathwise estimate $g^p$ and a smoothed one $g^s$ with variances $v^p$, $v^s$:

    $$\\alpha_j = \\frac{v^s_j}{v^p_j + v^s_j},$$

    the weights proportional to $1/v$ (the minimum-variance combination of two independent
    unbiased estimates), cut to $\\alpha_j = 0$ where the two disagree by more than
    `confidence` standard deviations of their difference, $|g^p_j - g^s_j| >$ `confidence`
    $\\sqrt{v^p_j + v^s_j}$: the smoothed estimate is unbiased for the smoothed loss, so such a
    gap is the pathwise estimate's bias (a kink, a failure edge, an exploding tangent), and the
    pathwise estimate gets no weight (Suh et al.'s confidence test). A pathwise estimate or
    variance that is not finite gets $\\alpha_j = 0$; with both variances zero, $\\alpha_j = 1$
    if the estimates agree.

    **Arguments:** arrays of one shape (per coordinate): `pathwise`, `pathwise_variance`,
    `smoothed`, `smoothed_variance` (variances >= 0 of the estimates themselves, not of one
    sample); `confidence` (> 0, standard deviations).

    **Returns:** `(grad, alpha)`, both of that shape. Traceable; the gradient of $\\bar g$ is
    never needed, but no NaN enters it (the double where).
    """
    check_positive("confidence", confidence, "standard deviations of the estimates' difference")
    gp, vp = jnp.asarray(pathwise), jnp.asarray(pathwise_variance)
    gs, vs = jnp.asarray(smoothed), jnp.asarray(smoothed_variance)
    finite = jnp.isfinite(gp) & jnp.isfinite(vp)
    gp_safe = jnp.where(finite, gp, 0.0)
    vp_safe = jnp.where(finite, vp, 0.0)
    total = vp_safe + vs
    positive = total > 0.0
    alpha = jnp.where(positive, vs / jnp.where(positive, total, 1.0), 1.0)
    agree = jnp.abs(gp_safe - gs) <= confidence * jnp.sqrt(total)
    alpha = jnp.where(finite & agree, alpha, 0.0)
    return alpha * gp_safe + (1.0 - alpha) * gs, alpha


@dataclasses.dataclass(frozen=True)
class Blend(AbstractEstimator):
    """The inverse-variance blend per coordinate (`blend`) of a pathwise estimate `first`
    (`Pathwise`, optionally windowed: the truncated gradient) and a smoothed one `second`
    (`Smoothed`, `pairs` >= 2 for a finite variance), each with its variance measured at
    every estimate on its members: the pathwise estimate's weight is $v^s / (v^p + v^s)$, cut
    to 0 where the two differ by more than `confidence` (> 0) standard deviations.

    - The pathwise variance is from the members' own contributions (member $i$ runs its own
      copy of $z$; $\\mathrm{Var} \\approx n\\,\\mathrm{var}_i(c_i)$). A certification's members
      are fixed by the key and count as no variance. For a CVaR the members outside the tail
      contribute 0, and the variance is that of the current tail's weights, held.
    - The smoothed variance is over its `pairs` per-pair estimates.

    **Cost:** one reverse pass plus 2 `pairs` forward rollouts per member. `Estimate.parts`:
    `alpha` (the pathwise weight), `pathwise`, `pathwise_variance`, `smoothed`,
    `smoothed_variance`.
    """

    first: Pathwise = Pathwise()
    second: Smoothed = Smoothed()
    confidence: float = 3.0

    def __post_init__(self):
        if not isinstance(self.first, Pathwise):
            raise ValueError(f"Blend.first must be a Pathwise estimator, got {self.first!r}")
        if not isinstance(self.second, Smoothed):
            raise ValueError(f"Blend.second must be a Smoothed estimator, got {self.second!r}")
        if self.second.pairs < 2:
            raise ValueError(
                f"Blend.second.pairs must be an integer >= 2 (the smoothed estimate's variance "
                f"needs two pairs), got {self.second.pairs!r}"
            )
        check_positive("confidence", self.confidence, "standard deviations", "Blend")

    def __call__(self, loss, z, key, members, *, noise=None, variance: bool = False) -> Estimate:
        sigma = jnp.asarray(self.second.sigma, z.dtype)
        return self.parts(loss, z, key, members, sigma, noise_key(key, noise))

    def parts(self, loss, z, key, members, sigma, draws) -> Estimate:
        """The estimate with the smoothing scale `sigma` given as an array (the check's
        compiled blend takes it as an argument) and the perturbations' key `draws`."""
        first = self.first.loss_of(loss).problem
        value, gp, vp = member_pathwise(first, z, key, members)
        gs, vs = smoothed_parts(loss, z, key, members, sigma, draws, self.second.pairs)
        grad, alpha = blend(gp, vp, gs, vs, confidence=self.confidence)
        parts = {
            "alpha": alpha,
            "pathwise": gp,
            "pathwise_variance": vp,
            "smoothed": gs,
            "smoothed_variance": vs,
        }
        return Estimate(value, grad, None, parts)

    def rollouts_per_member(self) -> int:
        return self.first.rollouts_per_member() + 2 * self.second.pairs

    def labels(self, size: int) -> tuple[str, ...]:
        return ("blend",) * size

    def check(self, problem) -> None:
        self.first.check(problem)

    def fingerprint(self) -> dict:
        return {
            **self.second.fingerprint(),
            "window": self.first.window,
            "confidence": self.confidence,
        }
