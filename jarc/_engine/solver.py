"""A fused fixed-step Runge-Kutta solver that implements diffrax's solver interface."""

from collections.abc import Callable
from typing import ClassVar

import diffrax
import jax
import jax.tree_util as jtu


class FusedRK4(diffrax.AbstractSolver):
    """The classical 4-stage, 4th-order Runge-Kutta method with its stages written out.

    diffrax's generic explicit RK solvers run their stages through a Butcher-tableau loop built
    for large states; on jarc's small states (6-11 entries) that loop costs 3-14x a hand-fused
    step (measured, see `benchmarks/`). This solver is a drop-in `diffrax.AbstractSolver`: it
    works with `diffrax.diffeqsolve(..., stepsize_controller=diffrax.ConstantStepSize())` and
    with `solver.step(...)` as jarc's engine uses it, where the held input lives in `args`.

    Fixed step only (no error estimate). Dense output is linear between step ends.
    """

    term_structure: ClassVar = diffrax.AbstractTerm
    interpolation_cls: ClassVar[Callable[..., diffrax.LocalLinearInterpolation]] = (
        diffrax.LocalLinearInterpolation
    )

    def order(self, terms):
        return 4

    def init(self, terms, t0, t1, y0, args):
        return None

    def step(self, terms, t0, t1, y0, args, solver_state, made_jump):
        del solver_state, made_jump
        h = t1 - t0
        half = 0.5 * h

        def add(y, k, c):
            return jtu.tree_map(lambda a, b: a + c * b, y, k)

        k1 = terms.vf(t0, y0, args)
        k2 = terms.vf(t0 + half, add(y0, k1, half), args)
        k3 = terms.vf(t0 + half, add(y0, k2, half), args)
        k4 = terms.vf(t1, add(y0, k3, h), args)
        y1 = jtu.tree_map(
            lambda y, a, b, c, d: y + (h / 6.0) * (a + 2.0 * (b + c) + d), y0, k1, k2, k3, k4
        )
        dense_info = dict(y0=y0, y1=y1)
        return y1, None, dense_info, None, diffrax.RESULTS.successful

    def func(self, terms, t0, y0, args):
        return terms.vf(t0, y0, args)


def integrate_fixed(solver, term, t0, dt, y0, args, substeps: int, unroll: int | bool = 1):
    """Advance `y0` over `[t0, t0 + substeps * dt]` with `substeps` equal steps of `solver`.

    Used between controller samples, so the held input in `args` is exact on every step.

    The solver steps in local time `s = t - t0` in `[0, substeps * dt]` (the vector field still
    sees `t0 + s`): a solver's step is `h = t1 - t0`, and on absolute times
    `(t0 + i dt + dt) - (t0 + i dt)` is `dt` rounded to ulps of `t0`. In float32 at `t0 >= 1` s
    (ulp 1.2e-7 s) that biased every 50 us step by up to 0.2% and the 3 s default rollout's
    states by 0.35% (measured, `tests/test_precision.py`).
    """
    local = diffrax.ODETerm(lambda s, y, a: term.vf(t0 + s, y, a))
    state0 = solver.init(local, 0.0, dt, y0, args)

    def body(i, carry):
        y, state = carry
        sa = i * dt
        y, _, _, state, _ = solver.step(local, sa, sa + dt, y, args, state, False)
        return y, state

    y, _ = jax.lax.fori_loop(0, substeps, body, (y0, state0), unroll=unroll)
    return y
