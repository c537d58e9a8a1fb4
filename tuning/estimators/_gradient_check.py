"""The pathwise gradient against central finite differences of the same exact loss."""

import jax
import jax.numpy as jnp
import numpy as np

from .._core import as_key, make_loss, member_indices


def pathwise_loss_and_grad(problem, key, members, *, z=None):
    """The loss and its pathwise gradient with respect to $z$ (default `problem.start`) on
    members `members` of `key`, compiled: `(loss, grad)`."""
    loss = make_loss(problem)
    z = problem.start if z is None else jnp.asarray(z)
    value_and_grad = jax.jit(jax.value_and_grad(lambda z, k, m: loss(z, k, m)[0]))
    return value_and_grad(z, as_key(key), member_indices(members))


def check_gradient(problem, key, members, *, z=None, step: float = 0.1) -> dict:
    """Compare the pathwise gradient with a central finite difference of the same (exact) loss,
    coordinate by coordinate, on the same members: $(L(z + h e_j) - L(z - h e_j)) / 2h$ with
    $h$ = `step` in the space's coordinates (default 0.1: a 10 % change of a gain in log
    coordinates). Smaller steps measure the sensor's quantisation rather than the slope: on
    seed 1's quarter car (0.25 s, 4 members) the difference quotient in p1 was -0.371, -0.371,
    -0.408, -0.337, -0.574 at h = 0.1, 0.03, 0.01, 1e-3, 1e-4 against a pathwise -0.369.

    **Arguments:** `problem` (a `tuning.Problem`), `key` (a PRNG key or an integer seed),
    `members` (a batch size n, meaning members 0..n-1, or a 1-D array of member indices), `z`
    (the point; default `problem.start`), `step` (units of $z$).

    **Returns:** a dict with `loss` (float), `pathwise` and `finite_difference` (lists of
    floats, one per gain, per unit of $z$), `relative_error` (per gain, $|g - d| / \\max(|d|,
    10^{-12})$) and `names`.
    """
    key = as_key(key)
    indices = member_indices(members)
    z = problem.start if z is None else jnp.asarray(z)
    value, grad = pathwise_loss_and_grad(problem, key, indices, z=z)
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
