"""LQ outer loop of the quarter car: desired force $F_d = -KX$ (seed 1, Section 3)."""

import jax
import jax.numpy as jnp

from .._core.custom_types import Array, Float


#: The paper's LQ gain for $X = [x_w - x_r, \dot x_w, x_c - x_w, \dot x_c]$ (N/m, N s/m, N/m, N s/m).
PAPER_LQ_GAIN = (4.6e4, -1.1e3, -2.5e3, 3e3)


def lq_force_demand(gain: Float[Array, " 4"], x: Float[Array, " 4"]):
    """$F_d = -KX$, N. With the paper's $K$ the ideal-force loop has poles
    $-16.47 \\pm 34.07j$, $-23.37$, $-4.66$
    (`docs/models/quarter_car.md#1-quarter-car-dynamics-and-the-lq-outer-loop`)."""
    return -jnp.dot(gain, x)


def _lyapunov(a, q):
    """Solve $A^TP + PA + Q = 0$ by the Kronecker form (small n only)."""
    n = a.shape[0]
    eye = jnp.eye(n)
    m = jnp.kron(eye, a.T) + jnp.kron(a.T, eye)
    p = jnp.linalg.solve(m, -q.reshape(-1)).reshape(n, n)
    return 0.5 * (p + p.T)


def lqr_gain(
    a: Float[Array, "n n"],
    b: Float[Array, "n m"],
    q: Float[Array, "n n"],
    r: Float[Array, "m m"],
    initial_gain: Float[Array, "m n"] | None = None,
    iterations: int = 40,
) -> tuple[Float[Array, "m n"], Float[Array, "n n"]]:
    """Continuous-time LQR gain $K = R^{-1}B^TP$ for $\\dot x = Ax + Bu$, $u = -Kx$, minimising
    $\\int x^TQx + u^TRu\\,dt$.

    Solved by Newton-Kleinman iteration on the Riccati equation, pure JAX, so the gain is
    differentiable in `q` and `r` (and the plant). `initial_gain` must make $A - BK_0$ Hurwitz;
    the default $K_0 = 0$ suits open-loop stable plants such as the passive quarter car.

    **Returns:** `(K, P)`.
    """
    n, m = b.shape
    k0 = jnp.zeros((m, n)) if initial_gain is None else jnp.asarray(initial_gain, dtype=float)
    r_inv = jnp.linalg.inv(r)

    def body(_, k):
        acl = a - b @ k
        p = _lyapunov(acl, q + k.T @ r @ k)
        return r_inv @ b.T @ p

    k = jax.lax.fori_loop(0, iterations, body, k0)
    p = _lyapunov(a - b @ k, q + k.T @ r @ k)
    return k, p
