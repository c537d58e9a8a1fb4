"""Short-window (truncated) pathwise gradients: the problem's rollouts with the derivative's
carried tangent cut at window boundaries (the adjoint's `window`, `jarc.DiscreteAdjoint`)."""

import dataclasses
import math

import jax
import jax.numpy as jnp

import jarc

from ._estimators import _member_indices, make_loss


def _window_samples(window: float, sample_period: float, owner: str) -> int:
    """`window` (s) as a whole number of controller samples (>= 1)."""
    if not (isinstance(window, (int, float)) and not isinstance(window, bool)):
        raise ValueError(f"{owner}: window must be a number of seconds, got {window!r}")
    if not (math.isfinite(window) and window > 0):
        raise ValueError(f"{owner}: window must be finite and > 0 (s), got {window!r}")
    samples = window / sample_period
    whole = round(samples)
    if whole < 1 or abs(samples - whole) > 1e-6 * max(1.0, samples):
        raise ValueError(
            f"{owner}: window must be a whole number >= 1 of controller samples "
            f"({sample_period:g} s each), got {window!r} s = {samples:.6g} samples"
        )
    return whole


def _windowed_scenario(scenario, window: float, owner: str):
    """`scenario` with its adjoint's `window` set to `window` seconds of samples (its own
    adjoint, or the default rule's: `jarc.DiscreteAdjoint` for `jarc.FixedStep` with
    `jarc.extend.FusedRK4`, else `jarc.AutodiffAdjoint`)."""
    samples = _window_samples(window, scenario.controller.sample_period, owner)
    adjoint = scenario.adjoint
    if adjoint is None:
        integrator = scenario.integrator
        discrete = isinstance(integrator, jarc.FixedStep) and isinstance(
            integrator.solver, jarc.extend.FusedRK4
        )
        adjoint = jarc.DiscreteAdjoint() if discrete else jarc.AutodiffAdjoint()
    return dataclasses.replace(scenario, adjoint=dataclasses.replace(adjoint, window=samples))


def truncate(problem, window: float):
    """`problem` whose rollouts (the training members' and every certification's) carry the
    adjoint's `window`: their derivative's carried tangent (plant, sensor lags, controller
    state) is cut every `window` seconds, so `jax.grad` of `make_loss(truncate(problem, W))` is
    the short-window (truncated) pathwise gradient: the sum over windows of the loss's
    derivative with each window's initial state held. The loss's values are those of
    `problem` exactly.

    **Bias and variance:** the truncated gradient drops every path by which a change of the
    gains at one window acts on a later window through the carried state; it is biased by
    those paths (small when the loop forgets its state within a window: a stable loop with a
    time constant below `window`) and, in exchange, no tangent grows for longer than `window`:
    where the linearised loop expands like $e^{\\lambda t}$ its size is bounded by
    $e^{\\lambda W}$ instead of $e^{\\lambda H}$ over the horizon $H$.

    **Arguments:** `problem` (a `tuning.Problem`), `window` (s, > 0, a whole number of the
    controller's samples; a window at least the horizon is the full pathwise gradient).

    **Raises:** `ValueError` for a window that is not a whole number >= 1 of samples.
    """
    owner = "truncated gradient"
    scenario = _windowed_scenario(problem.scenario, window, owner)
    objective = problem.objective
    tests = objective.certifications
    if tests:
        windowed = tuple(
            dataclasses.replace(t, scenario=_windowed_scenario(t.scenario, window, owner))
            for t in tests
        )
        single = not isinstance(objective.certification, tuple)
        objective = dataclasses.replace(
            objective, certification=windowed[0] if single else windowed
        )
    return problem.replace(scenario=scenario, objective=objective)


def truncated_loss_and_grad(problem, key, members, *, window: float, z=None):
    """The loss and its short-window pathwise gradient (`truncate`) with respect to $z$, as
    `tuning.loss_and_grad` (same arguments, plus `window` in s): the value is the exact loss,
    the gradient `jax.grad` through `truncate(problem, window)`'s rollouts."""
    key = jax.random.key(key) if isinstance(key, int) else key
    loss = make_loss(truncate(problem, window))
    z = problem.start if z is None else jnp.asarray(z)
    value_and_grad = jax.jit(jax.value_and_grad(lambda z, k, m: loss(z, k, m)[0]))
    return value_and_grad(z, key, _member_indices(members))
