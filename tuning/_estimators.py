"""Gradient estimators of the tuning loss: the pathwise gradient (reverse mode through
`jarc.simulate`'s discrete adjoint) and its check against finite differences."""

import jax
import jax.numpy as jnp
import numpy as np

import jarc


def _member_indices(members):
    if isinstance(members, int) and not isinstance(members, bool):
        if members < 1:
            raise ValueError(f"members must be >= 1 (a batch size), got {members}")
        return jnp.arange(members)
    indices = jnp.asarray(members)
    if indices.ndim != 1 or indices.shape[0] < 1:
        raise ValueError(
            f"members must be a batch size or a 1-D array of member indices, got shape "
            f"{indices.shape}"
        )
    return indices


def make_loss(problem):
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
    objective = problem.objective

    def loss(z, key, members):
        gains = problem.gains(z)
        member = jarc.extend.montecarlo_member(problem.scenario, problem.uncertainty, key)
        _, values = jarc.batch_map(member, gains, members)
        if objective.certification is None:
            return objective(values), values
        certified = objective.certification_values(gains, key)
        return objective(values, certified), {**values, "certification": certified}

    return loss


def loss_and_grad(problem, key, members, *, z=None):
    """The loss and its pathwise gradient with respect to the tuning vector $z$:
    `jax.value_and_grad` of `objective` over members `members` of `key`'s Monte Carlo, through
    the rollouts' discrete adjoint. Unbiased for the batch's loss where the loss is smooth in
    $z$; biased where it is not (hard saturation, a member on the edge of failing).

    **Arguments:** `problem` (a `tuning.Problem`), `key` (a PRNG key or an integer seed),
    `members` (a batch size n, meaning members 0..n-1, or a 1-D array of member indices), `z`
    (the point, shape `(space.size,)`; default `problem.start`, the base gains).

    **Returns:** `(loss, grad)`: a scalar and an array of shape `(space.size,)` (per unit of
    $z$: per unit of log gain for a gain in log coordinates).
    """
    key = jax.random.key(key) if isinstance(key, int) else key
    loss = make_loss(problem)
    z = problem.start if z is None else jnp.asarray(z)
    value_and_grad = jax.jit(jax.value_and_grad(lambda z, k, m: loss(z, k, m)[0]))
    return value_and_grad(z, key, _member_indices(members))


def check_gradient(
    problem,
    key,
    members,
    *,
    z=None,
    step: float = 0.1,
) -> dict:
    """Compare the pathwise gradient with a central finite difference of the same (exact) loss,
    coordinate by coordinate, on the same members: $(L(z + h e_j) - L(z - h e_j)) / 2h$ with
    $h$ = `step` in the space's coordinates (default 0.1: a 10 % change of a gain in log
    coordinates). Smaller steps measure the sensor's quantisation rather than the slope: on
    seed 1's quarter car (0.25 s, 4 members) the difference quotient in p1 was -0.371, -0.371,
    -0.408, -0.337, -0.574 at h = 0.1, 0.03, 0.01, 1e-3, 1e-4 against a pathwise -0.369.

    **Returns:** a dict with `loss` (float), `pathwise` and `finite_difference` (lists of
    floats, one per gain, per unit of $z$), `relative_error` (per gain, $|g - d| / \\max(|d|,
    10^{-12})$) and `names`.
    """
    key = jax.random.key(key) if isinstance(key, int) else key
    indices = _member_indices(members)
    z = problem.start if z is None else jnp.asarray(z)
    value, grad = loss_and_grad(problem, key, indices, z=z)
    loss = make_loss(problem)
    forward = jax.jit(lambda z, k, m: loss(z, k, m)[0])
    differences = []
    for j in range(problem.space.size):
        offset = jnp.zeros_like(z).at[j].set(step)
        up = forward(z + offset, key, indices)
        down = forward(z - offset, key, indices)
        differences.append(float((up - down) / (2.0 * step)))
    pathwise = [float(g) for g in np.asarray(grad)]
    errors = [abs(g - d) / max(abs(d), 1e-12) for g, d in zip(pathwise, differences)]
    return {
        "names": list(problem.space.names),
        "loss": float(value),
        "pathwise": pathwise,
        "finite_difference": differences,
        "relative_error": errors,
    }
