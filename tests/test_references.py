import jax


jax.config.update("jax_enable_x64", True)

import equinox as eqx  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

import jarc  # noqa: E402
from jarc import SCurveReference  # noqa: E402
from jarc.signals import SineReference  # noqa: E402


_derivatives = jax.jit(lambda ref, t: ref.derivatives(t))

CASES = {
    "exp1": SCurveReference.exp1(),
    "exp2": SCurveReference.exp2(),
    # too short to reach v_max (cruise segment vanishes) and a_max (triangular acceleration)
    "short": SCurveReference(0.004, 0.25, 1.0, 10.0, 1.0, start=0.05),
    # reaches v_max without a constant-acceleration segment (v*j < a^2)
    "jerk_bound": SCurveReference(0.3, 0.05, 1.0, 10.0, 8.0),
}


@pytest.mark.parametrize("name", list(CASES))
def test_limits_travel_and_rest(name):
    ref = CASES[name]
    ref.validate()
    period = 2 * float(ref.half_period)
    t = jnp.linspace(0.0, 2 * period, 400_001)
    xd, xd1, xd2, xd3 = np.asarray(_derivatives(ref, t))
    tol = 1e-12
    assert np.abs(xd1).max() <= float(ref.max_velocity) * (1 + tol)
    assert np.abs(xd2).max() <= float(ref.max_acceleration) * (1 + tol)
    assert np.abs(xd3).max() <= float(ref.max_jerk) * (1 + tol)
    start = float(ref.start_position)
    assert xd.min() == pytest.approx(start, abs=1e-14)
    assert xd.max() == pytest.approx(start + float(ref.travel), abs=1e-14)
    v_peak, a_peak, _ = ref.timing()
    assert np.abs(xd1).max() == pytest.approx(float(v_peak), rel=1e-6)
    assert np.abs(xd2).max() == pytest.approx(float(a_peak), rel=1e-3)
    # at rest (exactly) at both ends, during the dwells and before t = 0; a move starts
    # with its jerk already on (piecewise constant, right-continuous)
    at = lambda s: np.asarray(_derivatives(ref, jnp.asarray(s, dtype=float)))
    np.testing.assert_array_equal(at(ref.half_period)[1:3], 0.0)
    assert at(ref.half_period)[3] == -float(ref.max_jerk)
    np.testing.assert_allclose(at(ref.half_period)[0], start + float(ref.travel), atol=1e-15)
    np.testing.assert_allclose(at(period)[0], start, atol=1e-15)
    dwell = float(ref.move_duration) + 0.5 * (float(ref.half_period) - float(ref.move_duration))
    np.testing.assert_array_equal(at(dwell)[1:], 0.0)
    np.testing.assert_array_equal(at(-0.3), [start, 0.0, 0.0, 0.0])
    # the second half period is the mirror image of the first
    s = jnp.linspace(0.0, ref.half_period, 101)
    np.testing.assert_allclose(
        np.asarray(_derivatives(ref, s + ref.half_period))[0],
        2 * start + float(ref.travel) - np.asarray(_derivatives(ref, s))[0],
        atol=1e-14,
    )


def test_paper_timings():
    """`docs/models/cylinder.md#28-reference-trajectories`: Exp 1 move 3.1 s (t_j 0.1, t_a 0.9, t_v 0.9); Exp 2
    move 1.55 s."""
    ref1, ref2 = SCurveReference.exp1(), SCurveReference.exp2()
    assert float(ref1.move_duration) == pytest.approx(3.1, abs=1e-12)
    assert float(ref2.move_duration) == pytest.approx(1.55, abs=1e-12)
    _, _, (tj, ta, tv) = ref1.timing()
    np.testing.assert_allclose([tj, ta, tv], [0.1, 0.9, 0.9], atol=1e-12)
    _, _, (tj, ta, tv) = ref2.timing()
    np.testing.assert_allclose([tj, ta, tv], [0.1, 0.15, 0.85], atol=1e-12)
    # 30 s of Exp 2 = 12 moves
    t = jnp.arange(0.0, 30.0, 1e-3)
    moving = np.asarray(_derivatives(ref2, t)[1]) != 0
    starts = np.count_nonzero(moving[1:] & ~moving[:-1]) + int(moving[0])
    assert starts == 12


@pytest.mark.parametrize("name", list(CASES))
def test_derivatives_by_finite_differences(name):
    """Central differences of x_d, x_d' and x_d'' against the returned derivatives, at
    random points away from the jerk discontinuities; and jvp in t (exact)."""
    ref = CASES[name]
    period = 2 * float(ref.half_period)
    t = jnp.asarray(np.random.default_rng(0).uniform(0, 2 * period, 2000))
    h = 1e-5
    lo, mid, hi = _derivatives(ref, t - h), _derivatives(ref, t), _derivatives(ref, t + h)
    same_segment = np.asarray((lo[3] == mid[3]) & (mid[3] == hi[3]))
    assert same_segment.mean() > 0.95
    fd = (np.asarray(hi) - np.asarray(lo)) / (2 * h)
    scale = np.array([ref.max_velocity, ref.max_acceleration, ref.max_jerk])
    err = np.abs(fd[:3] - np.asarray(mid)[1:]) / scale[:, None]
    assert err[:, same_segment].max() < 1e-6
    # even across a jerk step, position/velocity/acceleration stay continuous
    jump = np.abs(np.asarray(hi)[:3] - np.asarray(lo)[:3]) / scale[:, None]
    assert jump.max() < 1e-4
    # forward-mode derivative of the position function w.r.t. time
    xdot = jax.jit(jax.vmap(lambda s: jax.jvp(lambda u: ref(u)[0], (s,), (jnp.ones(()),))[1]))(t)
    np.testing.assert_allclose(xdot, mid[1], atol=1e-12)


def test_jit_vmap_and_no_retrace():
    t = jnp.linspace(0, 5, 11)

    # jax.jit traces every leaf (Python-float fields included; eqx.filter_jit would treat
    # those as static and retrace per value)
    @jax.jit
    @eqx.debug.assert_max_traces(max_traces=1)
    def evaluate(ref, t):
        return ref.derivatives(t)

    a = evaluate(SCurveReference.exp2(), t)
    b = evaluate(SCurveReference(0.2, 0.25, 1.0, 10.0, 2.5), t)  # new numbers, no retrace
    assert a.shape == (4, 11) and not np.allclose(a, b)
    travels = jnp.array([0.1, 0.2, 0.3])
    batch = jax.jit(jax.vmap(lambda L: SCurveReference(L, 0.25, 1.0, 10.0, 2.5)(2.5)[0]))(travels)
    np.testing.assert_allclose(batch, travels / 2, atol=1e-14)
    # gradient of the position w.r.t. the travel is finite
    g = jax.jit(jax.grad(lambda L: SCurveReference(L, 0.25, 1.0, 10.0, 2.5)(1.0)[0]))(0.3)
    assert np.isfinite(g)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(half_period=1.0), "half_period must be >= the move duration 1.55"),
        (dict(max_velocity=0.0), "max_velocity must be > 0"),
        (dict(max_jerk=-1.0), "max_jerk must be > 0"),
        (dict(travel=0.0), "travel must be > 0"),
        (dict(max_acceleration=float("nan")), "max_acceleration must be finite"),
    ],
)
def test_validation(kwargs, match):
    values = dict(travel=0.3, max_velocity=0.25, max_acceleration=1.0, max_jerk=10.0)
    values.update(half_period=2.5)
    values.update(kwargs)
    with pytest.raises(ValueError, match=match):
        SCurveReference(**values).validate()


def test_sine_reference():
    ref = SineReference(amplitude=0.05, frequency=0.7, offset=0.01, phase=0.3)
    ref.validate()
    t = jnp.linspace(0, 3, 301)
    h = 1e-5
    lo, mid, hi = ref.derivatives(t - h), ref.derivatives(t), ref.derivatives(t + h)
    np.testing.assert_allclose((hi - lo)[:3] / (2 * h), mid[1:], rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(mid[0], 0.01 + 0.05 * np.sin(2 * np.pi * 0.7 * t + 0.3))
    with pytest.raises(ValueError, match="frequency must be > 0"):
        SineReference(0.05, 0.0).validate()


def test_reference_family_selects_and_scales_its_members():
    t = jnp.linspace(0.0, 12.0, 1201)
    for family, paper in (
        (jarc.signals.ReferenceFamily.exp1(), jarc.SCurveReference.exp1()),
        (jarc.signals.ReferenceFamily.exp2(), jarc.SCurveReference.exp2()),
    ):
        np.testing.assert_allclose(family.derivatives(t), paper.derivatives(t), atol=1e-12)
    # amplitude scales the travel and keeps the move's timing; speed s divides it by s
    curve = jarc.signals.ReferenceFamily.exp2(amplitude=0.5, speed=0.8, dwell=2.0).s_curve()
    assert float(curve.travel) == pytest.approx(0.15)
    assert float(curve.move_duration) == pytest.approx(1.55 / 0.8)
    assert float(curve.half_period) == pytest.approx(1.55 / 0.8 + 2.0 * 0.95)
    # the sinusoid starts at rest at -L/2, like the S-curves
    xd, xd1, _, _ = jarc.signals.ReferenceFamily.sine(amplitude=1.1)(jnp.zeros(()))
    assert float(xd) == pytest.approx(-0.165) and abs(float(xd1)) < 1e-12
    # the shape is a leaf: one vmap evaluates members of every shape
    shapes = jnp.array([0.0, 1.0, 2.0])
    xs = jax.vmap(lambda s: jarc.signals.ReferenceFamily(shape=s)(t)[0])(shapes)
    np.testing.assert_allclose(xs[0], jarc.SCurveReference.exp1()(t)[0], atol=1e-12)
    np.testing.assert_allclose(xs[2], jarc.signals.ReferenceFamily.sine()(t)[0], atol=1e-12)
    with pytest.raises(ValueError, match=r"ReferenceFamily.speed must be > 0"):
        jarc.signals.ReferenceFamily(speed=0.0).validate()
    with pytest.raises(ValueError, match=r"ReferenceFamily.dwell must be >= 0"):
        jarc.signals.ReferenceFamily(dwell=-1.0).validate()
