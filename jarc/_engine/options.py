"""The options of `jarc.simulate`: how the plant is integrated between samples (`integrator=`)
and how reverse mode goes back through that integration (`adjoint=`).

Small objects instead of interacting strings and flags, as diffrax takes
`stepsize_controller=PIDController(rtol, atol)` and `adjoint=RecursiveCheckpointAdjoint()`.
Their settings are static fields (structure: a change recompiles, as a change of shapes does),
so an option object is hashable and may sit in a static field or a `static_argnames` argument.
"""

import abc
import numbers

import diffrax
import equinox as eqx
import jax.tree_util as jtu
import numpy as np

from .._core.validation import check_nonnegative, check_positive
from .adjoint import rk4_adjoint_integrate
from .solver import FusedRK4, integrate_fixed


def _as_python(value):
    """A numpy scalar as the Python number it holds (a static field holds plain Python values);
    anything else unchanged, for the checks to judge."""
    return value.item() if isinstance(value, np.generic) else value


def _check_count(name: str, value, unit: str) -> None:
    """Raise unless `value` is an integer >= 1 (a bool is not a count)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < 1:
        raise ValueError(f"{name} must be an integer >= 1, got {value} {unit}")


# --- integrators --------------------------------------------------------------------------------


class AbstractIntegrator(eqx.Module):
    """How `jarc.simulate` integrates the plant and the sensor lags over one sample interval
    $[t_k, t_k + T_s]$, with the command and the exogenous input held.

    The concrete integrators are `jarc.FixedStep` (the fast path) and `jarc.Adaptive` (the
    tight-tolerance path that validates it).
    """

    @abc.abstractmethod
    def integrate(self, term: diffrax.AbstractTerm, t0, sample_period: float, y0, args):
        """The state at $t_0 + T_s$.

        **Arguments:**

        - `term`: the closed loop's vector field `term.vf(t, y, args)`.
        - `t0`: the sample instant $t_k$, s.
        - `sample_period`: $T_s$, s.
        - `y0`: the state at $t_k$ (a pytree: plant state and sensor-lag state).
        - `args`: the held inputs, passed to the vector field unchanged.

        **Returns:** the state at $t_k + T_s$, with the structure of `y0`.
        """


class FixedStep(AbstractIntegrator):
    """Equal steps aligned to the samples: the fast path, and the default.

    Every sample interval is integrated with `substeps` equal steps $h = T_s / \\text{substeps}$
    of `solver` (`jarc.extend.integrate_fixed`), so the held command is exact on every step and the
    vector field never looks an input up by time. This is the path that Monte Carlo runs and
    tuning use; with `jarc.extend.FusedRK4` (the default) it is the path `jarc.DiscreteAdjoint`
    differentiates.

    Measured on the quarter car (float64, 2 kHz, sensor lags on,
    `tests/test_integration_accuracy.py`): with the default 10 substeps ($h$ = 50 us) the
    largest error, relative to each state's range, is 1.0e-7 against a Radau solve at rtol
    1e-10 and the same against `jarc.Adaptive()` (target 1e-6).

    **Arguments:**

    - `solver`: a fixed-step `diffrax.AbstractSolver`, called through `solver.step`; default
      `jarc.extend.FusedRK4()` (classical RK4 with its stages written out: diffrax's built-in
      Runge-Kutta stage loop is 3-14x slower on jarc's 6-11 states, see `benchmarks/`).
    - `substeps`: steps per sample interval, an integer >= 1.
    - `unroll`: the `unroll` of the substep loop's `jax.lax.fori_loop` (an integer >= 1 or a
      bool). The loops of `jarc.DiscreteAdjoint` are its own and do not use it.
    """

    solver: diffrax.AbstractSolver = FusedRK4()
    substeps: int = eqx.field(static=True, default=10, converter=_as_python)
    unroll: int | bool = eqx.field(static=True, default=1, converter=_as_python)

    def __check_init__(self):
        if not isinstance(self.solver, diffrax.AbstractSolver):
            raise TypeError(
                "FixedStep.solver must be a diffrax.AbstractSolver (default jarc.extend.FusedRK4()), "
                f"got {type(self.solver).__name__}"
            )
        _check_count("FixedStep.substeps", self.substeps, "substeps per sample")
        if not isinstance(self.unroll, bool):
            _check_count("FixedStep.unroll", self.unroll, "substeps per loop iteration")

    def integrate(self, term: diffrax.AbstractTerm, t0, sample_period: float, y0, args):
        dt = sample_period / self.substeps
        return integrate_fixed(self.solver, term, t0, dt, y0, args, self.substeps, self.unroll)


class Adaptive(AbstractIntegrator):
    """An adaptive `diffrax.diffeqsolve` on every sample interval: the tight-tolerance path.

    Each interval $[t_k, t_k + T_s]$ is one solve with a `diffrax.PIDController(rtol, atol)`,
    starting from a trial step of $T_s / 10$, so the held command is still exact (the solve
    ends on the sample instant). It exists to validate `jarc.FixedStep`: measured on the
    quarter car (`tests/test_integration_accuracy.py`), the default tolerances are within
    7e-10 of a Radau solve at rtol 1e-10, relative to each state's range. It is many times
    slower than the fixed path; its gradient is JAX autodiff through diffrax's solve
    (`jarc.AutodiffAdjoint`, with diffrax's default `RecursiveCheckpointAdjoint`: reverse mode
    only).

    A solve that runs out of `max_steps` does not raise (`throw=False`, so one member cannot
    kill a batch): its state becomes non-finite and the rollout flags it (`ok`).

    **Arguments:**

    - `rtol`: relative tolerance of the step-size controller, > 0 (dimensionless).
    - `atol`: absolute tolerance, >= 0, in the units of each state (see the plant's
      `state_names`).
    - `solver`: a `diffrax.AbstractAdaptiveSolver` (one with an error estimate); default
      `diffrax.Dopri8()`.
    - `max_steps`: the most steps of one sample interval's solve, an integer >= 1.
    """

    rtol: float = eqx.field(static=True, default=1e-10, converter=_as_python)
    atol: float = eqx.field(static=True, default=1e-12, converter=_as_python)
    solver: diffrax.AbstractAdaptiveSolver = diffrax.Dopri8()
    max_steps: int = eqx.field(static=True, default=4096, converter=_as_python)

    def __check_init__(self):
        check_positive("Adaptive.rtol", self.rtol, "(relative tolerance, dimensionless)")
        check_nonnegative("Adaptive.atol", self.atol, "(absolute tolerance, state units)")
        if not isinstance(self.solver, diffrax.AbstractAdaptiveSolver):
            raise TypeError(
                "Adaptive.solver must be a diffrax.AbstractAdaptiveSolver (one with an error "
                f"estimate, default diffrax.Dopri8()), got {type(self.solver).__name__}"
            )
        _check_count("Adaptive.max_steps", self.max_steps, "steps per sample interval")

    def integrate(self, term: diffrax.AbstractTerm, t0, sample_period: float, y0, args):
        sol = diffrax.diffeqsolve(
            term,
            self.solver,
            t0,
            t0 + sample_period,
            dt0=sample_period / 10,
            y0=y0,
            args=args,
            stepsize_controller=diffrax.PIDController(rtol=self.rtol, atol=self.atol),
            saveat=diffrax.SaveAt(t1=True),
            max_steps=self.max_steps,
            throw=False,
        )
        return jtu.tree_map(lambda a: a[-1], sol.ys)


# --- adjoints -----------------------------------------------------------------------------------


def _check_checkpoint(owner: str, checkpoint) -> None:
    # isinstance, not `in (True, False, "controller")`: 1 == True would pass as a checkpoint
    if not (
        isinstance(checkpoint, bool) or (isinstance(checkpoint, str) and checkpoint == "controller")
    ):
        raise ValueError(
            f"{owner}.checkpoint must be True, False or 'controller', got {checkpoint!r}"
        )


class AbstractAdjoint(eqx.Module):
    """How reverse mode goes back through the integration between samples, and what the
    backward pass rematerialises.

    The concrete adjoints are `jarc.DiscreteAdjoint` (the hand-written adjoint of
    `jarc.extend.FusedRK4`) and `jarc.AutodiffAdjoint` (JAX autodiff through the integrator).

    `checkpoint` says what the backward pass recomputes instead of storing
    (`jax.checkpoint`): `True`, each whole sample, so only the per-sample carries are kept;
    `"controller"`, the sensor sampling, controller step and driver only; `False`, nothing.

    `window` (samples, or None) truncates the derivative: at samples $W$, $2W$, ... the
    tangent of the carried loop state (plant, sensor lags, controller state) is cut
    (`jax.lax.stop_gradient`), so a derivative with respect to the gains is the sum over the
    windows of the derivative with each window's initial state held, and no tangent grows for
    longer than $W$ samples (truncated backpropagation through time, in reverse and in
    forward mode). The rollout's values are unchanged. None (the default): the full
    derivative.
    """

    checkpoint: eqx.AbstractVar[bool | str]
    window: eqx.AbstractVar[int | None]

    def __check_init__(self):
        _check_checkpoint(type(self).__name__, self.checkpoint)
        if self.window is not None:
            _check_count(f"{type(self).__name__}.window", self.window, "samples (or None)")

    @abc.abstractmethod
    def check(self, integrator: AbstractIntegrator) -> None:
        """Raise `ValueError` naming both objects unless this adjoint can differentiate
        `integrator`."""

    @abc.abstractmethod
    def integrate(
        self, integrator: AbstractIntegrator, term, vjp_parts, t0, sample_period: float, y0, args
    ):
        """`integrator.integrate(term, t0, sample_period, y0, args)`, with this adjoint's
        reverse mode. `vjp_parts` is `(params, vf, vf_vjp)` of the same vector field for
        `jarc.extend.rk4_adjoint_integrate`."""


class DiscreteAdjoint(AbstractAdjoint):
    """The hand-written discrete adjoint of `jarc.extend.FusedRK4`: the default where it applies.

    The backward pass recomputes each sample interval's substep states from its start and runs
    the exact adjoint of every RK4 step (`jarc.extend.rk4_adjoint_integrate`), calling the plant's
    `vector_field_vjp` at the four stage points. The gradient is that of autodiff through the
    same steps, to round-off (not an approximation of a continuous adjoint). Measured on the
    quarter car at batch 256 (`benchmarks/`): with the plant's VJP written out (both jarc
    plants) the gradient is 1.5-1.7x faster than `jarc.AutodiffAdjoint`; for a plant without
    one, autodiff of its vector field at the stage points, the forward is 13-15 % faster and
    the gradient 0.84-1.05x the time.

    Only for `jarc.FixedStep` with `solver=jarc.extend.FusedRK4()`. Reverse mode only (a
    `jax.custom_vjp`): `jax.jvp` and `jax.jacfwd` need `jarc.AutodiffAdjoint`. Its forward
    steps exactly $h$, where `FusedRK4` inside `jarc.extend.integrate_fixed` takes
    $(s + h) - s$, so the two adjoints' rollouts agree to round-off, not bit for bit.

    **Arguments:**

    - `checkpoint`: what the backward pass rematerialises (see `jarc.extend.AbstractAdjoint`);
      default `"controller"`. The adjoint keeps one state per sample itself, so only the
      controller's many small intermediates are worth recomputing: measured in `benchmarks/`,
      `"controller"` is as fast as `False` (which needs 3.5 GB of XLA temp at batch
      1024 x 3 s, against 2.1 GB) and faster than `True`.
    - `window`: cut the derivative's carried tangent every `window` samples (an integer >= 1),
      or None (default): the full derivative (see `jarc.extend.AbstractAdjoint`).
    """

    checkpoint: bool | str = eqx.field(static=True, default="controller", converter=_as_python)
    window: int | None = eqx.field(static=True, default=None, converter=_as_python)

    def check(self, integrator: AbstractIntegrator) -> None:
        if not (isinstance(integrator, FixedStep) and isinstance(integrator.solver, FusedRK4)):
            raise ValueError(
                f"adjoint={self!r} is the adjoint of integrator=FixedStep(solver=FusedRK4()) "
                f"only, got integrator={integrator!r}; pass adjoint=jarc.AutodiffAdjoint() (or "
                "adjoint=None, which picks it) for this integrator"
            )

    def integrate(
        self, integrator: AbstractIntegrator, term, vjp_parts, t0, sample_period: float, y0, args
    ):
        params, vf, vf_vjp = vjp_parts
        dt = sample_period / integrator.substeps
        return rk4_adjoint_integrate(vf, vf_vjp, dt, integrator.substeps, params, t0, y0, args)


class AutodiffAdjoint(AbstractAdjoint):
    """JAX autodiff through the integrator's stages: any integrator, and forward mode.

    The reverse pass stores (or, under `checkpoint`, recomputes) the vector field's
    intermediates at every stage of every step, O(samples x substeps x stages). Needed for
    `jax.jvp` and `jax.jacfwd` through `jarc.simulate` with `jarc.FixedStep`
    (`jarc.DiscreteAdjoint` is reverse mode only), and for `jarc.Adaptive` or a fixed-step
    solver other than `jarc.extend.FusedRK4`. Through `jarc.Adaptive` it is reverse mode only, as
    diffrax's default `RecursiveCheckpointAdjoint` is.

    **Arguments:**

    - `checkpoint`: what the backward pass rematerialises (see `jarc.extend.AbstractAdjoint`);
      default `True` (each whole sample), which bounds the residuals by the per-sample carries.
    - `window`: cut the derivative's carried tangent every `window` samples (an integer >= 1),
      or None (default): the full derivative (see `jarc.extend.AbstractAdjoint`).
    """

    checkpoint: bool | str = eqx.field(static=True, default=True, converter=_as_python)
    window: int | None = eqx.field(static=True, default=None, converter=_as_python)

    def check(self, integrator: AbstractIntegrator) -> None:
        pass

    def integrate(
        self, integrator: AbstractIntegrator, term, vjp_parts, t0, sample_period: float, y0, args
    ):
        del vjp_parts
        return integrator.integrate(term, t0, sample_period, y0, args)


def resolve_adjoint(
    integrator: AbstractIntegrator, adjoint: AbstractAdjoint | None
) -> AbstractAdjoint:
    """The adjoint `jarc.simulate` runs: `adjoint`, checked against `integrator`; for `None`,
    `DiscreteAdjoint()` where `integrator` is `FixedStep` with `FusedRK4`, else
    `AutodiffAdjoint()`. Raises `TypeError` for an option that is not an option object (the
    strings of earlier versions included)."""
    if not isinstance(integrator, AbstractIntegrator):
        raise TypeError(
            "integrator must be a jarc.extend.AbstractIntegrator: jarc.FixedStep(substeps=...) or "
            f"jarc.Adaptive(rtol=..., atol=...), got {integrator!r}"
        )
    if adjoint is None:
        discrete = isinstance(integrator, FixedStep) and isinstance(integrator.solver, FusedRK4)
        return DiscreteAdjoint() if discrete else AutodiffAdjoint()
    if not isinstance(adjoint, AbstractAdjoint):
        raise TypeError(
            "adjoint must be a jarc.extend.AbstractAdjoint: jarc.DiscreteAdjoint(), "
            f"jarc.AutodiffAdjoint() or None (the default rule), got {adjoint!r}"
        )
    adjoint.check(integrator)
    return adjoint
