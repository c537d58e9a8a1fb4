"""The discrete adjoint of `FusedRK4` over one sample interval, with a hand-written VJP.

Reverse-mode autodiff through the RK4 stages saves every intermediate of the vector field per
stage and per substep, and XLA's CPU backend fuses the transposed program far worse than the
forward one (measured on the quarter car, batch 256: the plant + lag integration's backward was
7-14x its forward). Here the backward pass is written out instead: the forward saves only the
interval's start (state, held input, time, parameters), the backward recomputes the interval's substep
states, then runs the exact adjoint of each RK4 step backwards, calling the plant's hand-written
`vector_field_vjp` at the four stage points. The result is the same gradient as autodiff of the
same discrete scheme (tested to round-off), not an approximation of a continuous adjoint.

Under `jax.vmap` both the primal loop and the backward sweep run with the batch axis last
(`jax.custom_batching.custom_vmap`, see `_batch_last`): each state component is then one
contiguous row, which saves XLA's CPU backend a layout transpose per RK4 stage (forward 17 %,
gradient 20-25 % faster for the quarter car's integration at batch 256, measured).

Reverse mode only (a `jax.custom_vjp`): forward mode (`jax.jvp`, `jax.jacfwd`) raises, as it does
through diffrax's default `RecursiveCheckpointAdjoint`; `jarc.simulate(...,
adjoint=jarc.AutodiffAdjoint())` keeps the autodiff path for it. `jarc.simulate` runs this
adjoint through `jarc.DiscreteAdjoint`.
"""

from collections.abc import Callable
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import jax.tree_util as jtu
from jax.custom_derivatives import CustomVJPPrimal, SymbolicZero


def _axpy(c, x, y):
    """`y + c x` over matching pytrees."""
    return jtu.tree_map(lambda a, b: b + c * a, x, y)


def _substep(t0, i, dt):
    """Stage times and step of substep `i`: the times in local time as `integrate_fixed` sums
    them (`t0 + s`, `s = i dt`), the step exactly `dt`. (`FusedRK4` inside `integrate_fixed`
    takes `h = (s + dt) - s`, which differs from `dt` by an ulp of `s`; a traced `h` like that
    made this adjoint's gradient ~15 % slower, measured, so the two paths agree to round-off
    rather than bit for bit.)"""
    s = i * dt
    mid = t0 + (s + 0.5 * dt)
    return (t0 + s, mid, mid, t0 + (s + dt)), dt


def _rk4_stages(vf, params, times, h, y, args):
    """One RK4 step: `(y_next, (Y_1, Y_2, Y_3, Y_4))`, the stage points with it."""
    k1 = vf(params, times[0], y, args)
    y2 = _axpy(0.5 * h, k1, y)
    k2 = vf(params, times[1], y2, args)
    y3 = _axpy(0.5 * h, k2, y)
    k3 = vf(params, times[2], y3, args)
    y4 = _axpy(h, k3, y)
    k4 = vf(params, times[3], y4, args)
    y_next = jtu.tree_map(
        lambda y, a, b, c, d: y + (h / 6.0) * (a + 2.0 * (b + c) + d), y, k1, k2, k3, k4
    )
    return y_next, (y, y2, y3, y4)


def _rk4_step_adjoint(vf_vjp, param_vjp, params, times, h, stages, args, g):
    """Cotangents `(y_bar, args_bar, params_bar)` of one RK4 step for the output cotangent `g`,
    given its stage points `stages` (from `_rk4_stages`).

    With $Y_1 = y$, $Y_2 = y + \\tfrac h2 k_1$, $Y_3 = y + \\tfrac h2 k_2$, $Y_4 = y + h k_3$,
    $k_i = f(Y_i)$ and $y' = y + \\tfrac h6(k_1 + 2k_2 + 2k_3 + k_4)$, the stage cotangents are
    $a_4 = \\tfrac h6 g$, $a_3 = \\tfrac h3 g + h\\lambda_4$, $a_2 = \\tfrac h3 g + \\tfrac h2\\lambda_3$,
    $a_1 = \\tfrac h6 g + \\tfrac h2\\lambda_2$ with $\\lambda_i = a_i^\\top\\partial f/\\partial y(Y_i)$,
    and $\\bar y = g + \\sum_i \\lambda_i$.
    """
    half = 0.5 * h

    def stage(i, a):
        lam, a_args = vf_vjp(params, times[i], stages[i], args, a)
        a_params = None if param_vjp is None else param_vjp(params, times[i], stages[i], args, a)
        return lam, a_args, a_params

    scale = lambda c, x: jtu.tree_map(lambda v: c * v, x)  # noqa: E731
    lam4, args4, p4 = stage(3, scale(h / 6.0, g))
    lam3, args3, p3 = stage(2, _axpy(h, lam4, scale(h / 3.0, g)))
    lam2, args2, p2 = stage(1, _axpy(half, lam3, scale(h / 3.0, g)))
    lam1, args1, p1 = stage(0, _axpy(half, lam2, scale(h / 6.0, g)))
    total = lambda *xs: jtu.tree_map(lambda *v: sum(v[1:], v[0]), *xs)  # noqa: E731
    y_bar = total(g, lam1, lam2, lam3, lam4)
    args_bar = total(args1, args2, args3, args4)
    params_bar = None if param_vjp is None else total(p1, p2, p3, p4)
    return y_bar, args_bar, params_bar


class _Fields(NamedTuple):
    """The per-member functions the loops call: the vector field, its VJP in `(y, args)`, its
    VJP in the parameters (`None`: parameters not differentiated) and the zero parameter
    cotangent, each batch-last under `vmap` (see `_batch_last`)."""

    vf: Callable
    vf_vjp: Callable | None
    param_vjp: Callable | None
    param_zeros: Callable


def _param_vjp(vf):
    def param_vjp(params, t, y, args, cotangent):
        _, pullback = jax.vjp(lambda p: vf(p, t, y, args), params)
        return pullback(cotangent)[0]

    return param_vjp


def _zeros(tree):
    return jtu.tree_map(jnp.zeros_like, tree)


def _all_batched(tree):
    """`batched_out` flags for a pytree every leaf of which comes back batched."""
    return jtu.tree_map(lambda _: True, tree)


def _batch_last(impl, fields: _Fields, batched_out):
    """`impl(fields, params, t0, y0, args, *states)` with a `vmap` rule that runs it on
    batch-last arrays.

    Under `jax.vmap` every batched operand arrives as `(batch, ...)`, and a state built with
    `jnp.stack` inside the vector field is a `(batch, n)` array whose components are strided
    columns: XLA's CPU backend then computes each stage's `stack` as `(n, batch)` and copies it
    back into the carried layout, three extra kernels per RK4 substep. The rule instead moves
    the batch axis last (broadcasting `y0`, `args` and the state-shaped `states` to batched),
    `vmap`s the fields over that axis and runs `impl` on the result, so each component is one
    contiguous `(batch,)` row. Measured on the quarter car at batch 256: plant + lag
    integration forward 17 % and gradient 20-25 % faster. Unbatched `params` are not broadcast
    (the vector field's constants stay constants); their cotangent comes back per member, as a
    `vmap` of a gradient needs it (JAX sums it where the batch is inside the differentiation).

    `batched_out(params_batched)` gives the output's batched flags (a pytree of bools); every
    output leaf flagged batched comes back as `(batch, ...)`.
    """

    @jax.custom_batching.custom_vmap
    def run(params, t0, y0, args, *states):
        return impl(fields, params, t0, y0, args, *states)

    @run.def_vmap
    def _rule(axis_size, in_batched, params, t0, y0, args, *states):
        p_in, t_in = in_batched[0], in_batched[1]

        def last(x, batched):
            if batched:
                return jnp.moveaxis(x, 0, -1)
            return jnp.broadcast_to(jnp.asarray(x)[..., None], jnp.shape(x) + (axis_size,))

        params = jtu.tree_map(lambda x, b: jnp.moveaxis(x, 0, -1) if b else x, params, p_in)
        t0 = jnp.moveaxis(t0, 0, -1) if t_in else t0
        y0, args, *states = (
            jtu.tree_map(last, x, b) for x, b in zip((y0, args, *states), in_batched[2:])
        )
        p_axes = jtu.tree_map(lambda b: -1 if b else None, p_in)
        axes = (p_axes, -1 if t_in else None, -1, -1)
        vmapped = lambda f, *extra: jax.vmap(f, in_axes=axes + extra, out_axes=-1)  # noqa: E731
        batched_fields = _Fields(
            vf=vmapped(fields.vf),
            vf_vjp=None if fields.vf_vjp is None else vmapped(fields.vf_vjp, -1),
            param_vjp=None if fields.param_vjp is None else vmapped(fields.param_vjp, -1),
            param_zeros=lambda p: jtu.tree_map(
                lambda x, b: jnp.zeros_like(x) if b else jnp.zeros(jnp.shape(x) + (axis_size,)),
                p,
                p_in,
            ),
        )
        out = impl(batched_fields, params, t0, y0, args, *states)
        flags = batched_out(p_in)
        out = jtu.tree_map(lambda x, b: jnp.moveaxis(x, -1, 0) if b else x, out, flags)
        return out, flags

    return run


def _loop_impl(dt, substeps, fields, params, t0, y0, args):
    return jax.lax.fori_loop(
        0,
        substeps,
        lambda i, y: _rk4_stages(fields.vf, params, *_substep(t0, i, dt), y, args)[0],
        y0,
    )


def _loop(vf, params, t0, dt, substeps, y0, args):
    run = _batch_last(
        partial(_loop_impl, dt, substeps),
        _Fields(vf, None, None, _zeros),
        lambda p_in: _all_batched(y0),
    )
    return run(params, t0, y0, args)


@partial(jax.custom_vjp, nondiff_argnums=(0, 1, 2, 3))
def rk4_adjoint_integrate(
    vf: Callable, vf_vjp: Callable, dt: float, substeps: int, params, t0, y0, args
):
    """`substeps` classical RK4 steps of size `dt` from `(t0, y0)` with `args` held, in local time
    as `integrate_fixed` (the vector field sees `t0 + s`; the step is exactly `dt`), so the
    forward values equal `integrate_fixed` with `FusedRK4` to round-off.

    - `vf(params, t, y, args) -> dy/dt` and `vf_vjp(params, t, y, args, cotangent) ->
      (y_bar, args_bar)` (the VJP in the state and the held arguments only).
    - `params`: a pytree of arrays the vector field reads. Its cotangent is computed only when
      it is differentiated (by autodiff of `vf` at the stage points: correct, not fast).

    The time `t0` gets a zero cotangent (sample instants are not differentiated). Under
    `jax.vmap` the loops run with the batch axis last (`_batch_last`); unbatched `params` are
    not broadcast. Units are those of `vf` (`dt` in the unit of `t`).
    """
    return _loop(vf, params, t0, dt, substeps, y0, args)


def _value(x):
    return jtu.tree_map(lambda p: p.value, x, is_leaf=lambda p: isinstance(p, CustomVJPPrimal))


def _perturbed(x):
    leaves = jtu.tree_leaves(x, is_leaf=lambda p: isinstance(p, CustomVJPPrimal))
    return any(p.perturbed for p in leaves)


def _fwd(vf, vf_vjp, dt, substeps, params, t0, y0, args):
    with_params = _perturbed(params)
    params, t0, y0, args = _value(params), _value(t0), _value(y0), _value(args)
    y1 = _loop(vf, params, t0, dt, substeps, y0, args)
    # `()` / `None` carries the static "parameters differentiated" flag through the residuals.
    return y1, (params, t0, y0, args, () if with_params else None)


def _instantiate(ct, like):
    return jtu.tree_map(
        lambda c, x: (
            jnp.zeros(jnp.shape(x), jnp.result_type(x)) if isinstance(c, SymbolicZero) else c
        ),
        ct,
        like,
        is_leaf=lambda c: isinstance(c, SymbolicZero),
    )


def _sweep_impl(dt, substeps, fields, params, t0, y0, args, g):
    """`(params_bar, y_bar, args_bar)` of the interval for the output cotangent `g`."""

    # Recompute the interval's substep states; each adjoint step recomputes its stage points.
    # (Keeping the stage points from this pass instead measured the same within noise, with 4x
    # the transient memory.)
    def forward(y, i):
        return _rk4_stages(fields.vf, params, *_substep(t0, i, dt), y, args)[0], y

    steps = jnp.arange(substeps)
    _, ys = jax.lax.scan(forward, y0, steps)
    with_params = fields.param_vjp is not None

    def backward(carry, inputs):
        g, args_bar, params_bar = carry
        i, y = inputs
        times, h = _substep(t0, i, dt)
        stage_points = _rk4_stages(fields.vf, params, times, h, y, args)[1]
        y_bar, a_bar, p_bar = _rk4_step_adjoint(
            fields.vf_vjp, fields.param_vjp, params, times, h, stage_points, args, g
        )
        args_bar = jtu.tree_map(jnp.add, args_bar, a_bar)
        if with_params:
            params_bar = jtu.tree_map(jnp.add, params_bar, p_bar)
        return (y_bar, args_bar, params_bar), None

    carry0 = (g, _zeros(args), fields.param_zeros(params) if with_params else None)
    (y_bar, args_bar, params_bar), _ = jax.lax.scan(backward, carry0, (steps, ys), reverse=True)
    if not with_params:
        params_bar = fields.param_zeros(params)
    return params_bar, y_bar, args_bar


def _bwd(vf, vf_vjp, dt, substeps, res, g):
    params, t0, y0, args, flag = res
    g = _instantiate(g, y0)
    sweep = _batch_last(
        partial(_sweep_impl, dt, substeps),
        _Fields(vf, vf_vjp, None if flag is None else _param_vjp(vf), _zeros),
        lambda p_in: (_all_batched(p_in), _all_batched(y0), _all_batched(args)),
    )
    params_bar, y_bar, args_bar = sweep(params, t0, y0, args, g)
    return params_bar, jnp.zeros_like(t0), y_bar, args_bar


rk4_adjoint_integrate.defvjp(_fwd, _bwd, symbolic_zeros=True)
