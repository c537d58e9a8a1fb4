"""The inverse-variance blend of a pathwise and a smoothed gradient estimate, per coordinate
(Suh, Simchowitz, Zhang, Tedrake 2022, "Do Differentiable Simulators Give Better Policy
Gradients?": the alpha-order estimator), with the variances measured on the same members."""

import jax
import jax.numpy as jnp

import jarc

from ._estimators import _member_indices
from ._smoothing import _as_key, _check_positive, _perturbed_losses
from ._truncated import truncate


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
    _check_positive("confidence", confidence, "standard deviations of the estimates' difference")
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


def _member_pathwise(problem, z, key, indices):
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


def _smoothed_parts(loss, z, key, indices, sigma, smoothing_key, pairs):
    """The antithetic smoothed estimate (`smoothed_loss_and_grad`, the same draws) and its
    variance: the sample variance of the `pairs` per-pair estimates over `pairs`."""
    eps = jax.random.normal(smoothing_key, (pairs, z.shape[0]), dtype=z.dtype)
    points = jnp.concatenate([z[None, :] + sigma * eps, z[None, :] - sigma * eps])
    values = _perturbed_losses(loss, points, key, indices)
    per_pair = ((values[:pairs] - values[pairs:]) / (2.0 * sigma))[:, None] * eps
    grad = jnp.mean(per_pair, axis=0)
    variance = jnp.var(per_pair, axis=0, ddof=1) / pairs if pairs > 1 else jnp.full_like(z, jnp.inf)
    return grad, variance


def _blend_parts(problem, loss, z, key, indices, sigma, smoothing_key, pairs, window, confidence):
    first = problem if window is None else truncate(problem, window)
    value, gp, vp = _member_pathwise(first, z, key, indices)
    gs, vs = _smoothed_parts(loss, z, key, indices, sigma, smoothing_key, pairs)
    grad, alpha = blend(gp, vp, gs, vs, confidence=confidence)
    return (
        value,
        grad,
        {
            "alpha": alpha,
            "pathwise": gp,
            "pathwise_variance": vp,
            "smoothed": gs,
            "smoothed_variance": vs,
        },
    )


def blend_loss_and_grad(
    problem,
    z,
    key,
    members,
    *,
    pairs: int = 8,
    sigma: float = 0.05,
    smoothing_key,
    window: float | None = None,
    confidence: float = 3.0,
):
    """The loss at $z$ and the inverse-variance blend (`blend`) of its pathwise gradient and
    its antithetic smoothed gradient (`smoothed_loss_and_grad`, the same draws for the same
    `smoothing_key`), each with its variance measured on the same members:

    - the pathwise gradient's, from the members' own contributions to it (member $i$ runs its
      own copy of $z$; $\\mathrm{Var} \\approx n\\,\\mathrm{var}_i(c_i)$); with `window` (s),
      the truncated gradient's (`truncate`). A certification's members are fixed by the key
      and count as no variance. For a CVaR the members outside the tail contribute 0, and the
      variance is that of the current tail's weights, held;
    - the smoothed gradient's, from its `pairs` per-pair estimates (variance over `pairs`;
      `pairs` >= 2 for a finite one).

    **Cost:** one reverse pass plus 2 `pairs` forward rollouts per member (the members' batch
    is one `jax.vmap`, on one device).

    **Returns:** `(loss, grad, parts)`, `parts` a dict of per-coordinate arrays: `alpha` (the
    pathwise weight), `pathwise`, `pathwise_variance`, `smoothed`, `smoothed_variance`.
    """
    if isinstance(pairs, bool) or not isinstance(pairs, int) or pairs < 2:
        raise ValueError(
            f"pairs must be an integer >= 2 (antithetic pairs; the blend needs their variance), "
            f"got {pairs!r}"
        )
    _check_positive("sigma", sigma, "units of z: log gain for a gain in log coordinates")
    _check_positive("confidence", confidence, "standard deviations of the estimates' difference")
    from ._estimators import make_loss

    z = jnp.asarray(z)
    loss = make_loss(problem)
    if window is not None:
        truncate(problem, window)  # its checks, before any work
    run = jax.jit(
        lambda z, key, indices, sigma, smoothing_key: _blend_parts(
            problem, loss, z, key, indices, sigma, smoothing_key, pairs, window, confidence
        )
    )
    return run(
        z,
        _as_key(key),
        _member_indices(members),
        jnp.asarray(sigma, dtype=z.dtype),
        _as_key(smoothing_key),
    )
