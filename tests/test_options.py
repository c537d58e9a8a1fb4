"""The options of `jarc.simulate`: `integrator=` (`jarc.FixedStep`, `jarc.Adaptive`) and
`adjoint=` (`jarc.DiscreteAdjoint`, `jarc.AutodiffAdjoint`, or `None` for the default rule).

Each option checks itself when it is built (a `ValueError` naming the field, the value and the
unit); an adjoint that cannot differentiate the integrator is a `ValueError` naming both; the
defaults are `FixedStep(substeps=10)` with `DiscreteAdjoint()`, bit for bit; the options are
hashable, so equal options share one compiled program.
"""

import re
import warnings

import diffrax
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jarc


PLANT = jarc.QuarterCar()
CTRL = jarc.OneStateARC.from_plant(PLANT)
GAINS = CTRL.default_gains()
ROAD = jarc.SineRoad()
KEY = jax.random.key(5)


def _rollout(gains=GAINS, horizon=0.02, **options):
    return jarc.simulate(PLANT, CTRL, gains, ROAD, horizon=horizon, key=KEY, **options)


# --- construction -------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "build, field, value, unit",
    [
        (lambda: jarc.FixedStep(substeps=0), "FixedStep.substeps", "0", "substeps per sample"),
        (lambda: jarc.FixedStep(substeps=2.5), "FixedStep.substeps", "2.5", "substeps per sample"),
        (lambda: jarc.FixedStep(substeps=True), "FixedStep.substeps", "True", "substeps per"),
        (lambda: jarc.FixedStep(unroll=0), "FixedStep.unroll", "0", "substeps per loop iteration"),
        (lambda: jarc.Adaptive(rtol=0.0), "Adaptive.rtol", "0.0", "dimensionless"),
        (lambda: jarc.Adaptive(rtol=-1e-8), "Adaptive.rtol", "-1e-08", "dimensionless"),
        (lambda: jarc.Adaptive(rtol=float("nan")), "Adaptive.rtol", "nan", "dimensionless"),
        (lambda: jarc.Adaptive(atol=-1e-12), "Adaptive.atol", "-1e-12", "state units"),
        (lambda: jarc.Adaptive(max_steps=0), "Adaptive.max_steps", "0", "steps per sample"),
        (
            lambda: jarc.DiscreteAdjoint(checkpoint="stages"),
            "DiscreteAdjoint.checkpoint",
            "'stages'",
            "",
        ),
        (lambda: jarc.DiscreteAdjoint(checkpoint=None), "DiscreteAdjoint.checkpoint", "None", ""),
        (lambda: jarc.AutodiffAdjoint(checkpoint=1), "AutodiffAdjoint.checkpoint", "1", ""),
    ],
)
def test_a_bad_option_raises_when_built(build, field, value, unit):
    with pytest.raises(ValueError) as err:
        build()
    msg = str(err.value)
    assert msg.startswith(field + " must be"), msg
    assert re.search(r"got " + re.escape(value) + r"(?![\w.])", msg), msg
    assert unit in msg, msg


@pytest.mark.parametrize(
    "build, message",
    [
        (
            lambda: jarc.FixedStep(solver="rk4"),
            r"FixedStep.solver must be a diffrax.AbstractSolver",
        ),
        (
            lambda: jarc.Adaptive(solver=jarc.extend.FusedRK4()),
            r"Adaptive.solver must be a diffrax.AbstractAdaptiveSolver .*got FusedRK4",
        ),
    ],
)
def test_a_solver_of_the_wrong_kind_raises_when_built(build, message):
    with pytest.raises(TypeError, match=message):
        build()


def test_the_good_options_build():
    """Numpy scalars become the Python numbers they hold (no "JAX array set as static")."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        built = (
            jarc.FixedStep(),
            jarc.FixedStep(solver=diffrax.Euler(), substeps=np.int64(3), unroll=np.bool_(True)),
            jarc.Adaptive(rtol=np.float64(1e-6), atol=0.0, solver=diffrax.Tsit5(), max_steps=100),
            jarc.DiscreteAdjoint(checkpoint=False),
            jarc.AutodiffAdjoint(checkpoint="controller"),
        )
    for option in built:
        assert isinstance(option, jarc.extend.AbstractIntegrator | jarc.extend.AbstractAdjoint)
    assert type(built[1].substeps) is int and built[1].unroll is True
    assert type(built[2].rtol) is float


# --- the adjoint against the integrator ---------------------------------------------------------


@pytest.mark.parametrize(
    "integrator",
    [
        jarc.Adaptive(),
        jarc.FixedStep(solver=diffrax.Euler()),
        jarc.FixedStep(solver=diffrax.Tsit5()),
    ],
)
def test_the_discrete_adjoint_needs_fixed_steps_of_fused_rk4(integrator):
    with pytest.raises(ValueError) as err:
        _rollout(horizon=0.005, integrator=integrator, adjoint=jarc.DiscreteAdjoint())
    msg = str(err.value)
    assert "DiscreteAdjoint" in msg and type(integrator).__name__ in msg, msg
    assert "FusedRK4" in msg and "AutodiffAdjoint" in msg, msg  # the fix


@pytest.mark.parametrize("options", [dict(integrator="adaptive"), dict(adjoint="autodiff")])
def test_a_string_is_not_an_option(options):
    name = next(iter(options))
    with pytest.raises(TypeError, match=f"{name} must be a jarc.extend.Abstract"):
        _rollout(horizon=0.005, **options)


def _forward_mode(**options):
    """Lower (no compile) `jax.jvp` of a short rollout's cost with these options (the discrete
    adjoint's `custom_vjp` refuses forward mode when it is lowered). Quantisation and DAC off:
    their straight-through derivatives are reverse mode only too."""
    sensor = jarc.SensorChain.quarter_car(quantize=False)
    driver = jarc.CurrentDriver(dac=False)

    def cost(g):
        r = _rollout(g, horizon=0.002, sensor=sensor, driver=driver, **options)
        return jnp.mean(jarc.force_error(r) ** 2)

    tangent = jax.tree_util.tree_map(jnp.zeros_like, GAINS)
    return jax.jit(lambda g, t: jax.jvp(cost, (g,), (t,))).lower(GAINS, tangent)


def test_the_default_adjoint_rule():
    """`adjoint=None` is the discrete adjoint (reverse mode only) for `FixedStep` with
    `FusedRK4`, autodiff (forward mode too) for another fixed-step solver. (`Adaptive` takes
    autodiff as well, in reverse mode only: diffrax's `RecursiveCheckpointAdjoint`.)"""
    with pytest.raises(TypeError, match="custom_vjp"):
        _forward_mode()
    with pytest.raises(TypeError, match="custom_vjp"):
        _forward_mode(integrator=jarc.FixedStep(substeps=3))
    _forward_mode(integrator=jarc.FixedStep(solver=diffrax.Euler()))
    _forward_mode(adjoint=jarc.AutodiffAdjoint())


# --- the defaults, bit for bit ------------------------------------------------------------------


def test_the_defaults_are_ten_fused_rk4_substeps_with_the_discrete_adjoint():
    """The default options give the rollout and the gradient of explicit
    `FixedStep(substeps=10)` + `DiscreteAdjoint(checkpoint="controller")` bit for bit. (That
    gradient equals `AutodiffAdjoint()`'s to round-off: `test_adjoint.py`, for the quarter car
    and for a plant without a written VJP.)"""
    explicit = dict(
        integrator=jarc.FixedStep(solver=jarc.extend.FusedRK4(), substeps=10, unroll=1),
        adjoint=jarc.DiscreteAdjoint(checkpoint="controller"),
    )

    def run(options):
        def cost(g):
            r = _rollout(g, **options)
            return jnp.mean(jarc.force_error(r) ** 2), r.states

        return jax.value_and_grad(cost, has_aux=True)(GAINS)

    # one program: the two are traced to the same operations, which is the point
    ((v_default, states_default), g_default), ((v_explicit, states_explicit), g_explicit) = jax.jit(
        lambda: (run({}), run(explicit))
    )()
    assert np.array_equal(np.asarray(states_default), np.asarray(states_explicit))
    assert float(v_default) == float(v_explicit)
    leaves = jax.tree_util.tree_leaves(g_default)
    assert sum(bool(np.any(np.asarray(g) != 0)) for g in leaves) >= 5
    pairs = zip(leaves, jax.tree_util.tree_leaves(g_explicit))
    assert all(np.array_equal(np.asarray(a), np.asarray(b)) for a, b in pairs)


# --- static under jit ---------------------------------------------------------------------------


def test_equal_options_are_equal_hashable_and_share_a_compiled_program():
    assert jarc.FixedStep() == jarc.FixedStep(substeps=10)
    assert hash(jarc.FixedStep()) == hash(
        jarc.FixedStep(solver=jarc.extend.FusedRK4(), substeps=10)
    )
    assert jarc.FixedStep(substeps=5) != jarc.FixedStep()
    assert hash(jarc.Adaptive()) == hash(jarc.Adaptive(rtol=1e-10, atol=1e-12))
    assert jarc.Adaptive(rtol=1e-8) != jarc.Adaptive()
    assert jarc.DiscreteAdjoint() != jarc.DiscreteAdjoint(checkpoint=True)
    # the settings are structure: an option object carries no array leaves
    for option in (jarc.FixedStep(), jarc.Adaptive(), jarc.DiscreteAdjoint()):
        assert jax.tree_util.tree_leaves(option) == []

    traces = []

    @jax.jit
    def substeps_times(integrator, x):
        traces.append(integrator)
        return x * integrator.substeps

    assert float(substeps_times(jarc.FixedStep(substeps=3), 2.0)) == 6.0
    assert float(substeps_times(jarc.FixedStep(substeps=3), 4.0)) == 12.0
    assert len(traces) == 1
    assert float(substeps_times(jarc.FixedStep(substeps=4), 1.0)) == 4.0
    assert len(traces) == 2
    static = jax.jit(lambda x, integrator: x * integrator.substeps, static_argnums=1)
    assert float(static(1.0, jarc.FixedStep(substeps=7))) == 7.0


# --- the Scenario's integrator ------------------------------------------------------------------


def test_a_scenario_runs_its_integrator():
    scenario = jarc.Scenario(
        plant=PLANT,
        controller=CTRL,
        exogenous=ROAD,
        horizon=0.01,
        settle=0.0,
        integrator=jarc.FixedStep(substeps=4),
    )
    assert jarc.Scenario(PLANT, CTRL, ROAD, horizon=0.01, settle=0.0).integrator == jarc.FixedStep()
    direct = lambda g: _rollout(g, horizon=0.01, integrator=jarc.FixedStep(substeps=4))  # noqa: E731
    states, direct_states = jax.jit(lambda g: (scenario.rollout(g, KEY).states, direct(g).states))(
        GAINS
    )
    assert np.array_equal(np.asarray(states), np.asarray(direct_states))
    with pytest.raises(
        TypeError, match=r"Scenario.integrator must be a jarc.extend.AbstractIntegrator"
    ):
        jarc.Scenario(PLANT, CTRL, ROAD, horizon=0.01, settle=0.0, integrator=10)
