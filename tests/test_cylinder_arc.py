import jax


jax.config.update("jax_enable_x64", True)

import math  # noqa: E402

import equinox as eqx  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from jarc import (  # noqa: E402
    AbsoluteThresholdTrigger,
    AdjustableTrigger,
    CylinderARC,
    CylinderARCGains,
    SCurveReference,
    SingleRodCylinder,
    TimeTrigger,
    TriggerGains,
)
from jarc._control.cylinder_arc import (  # noqa: E402
    alpha2,
    alpha2_derivatives,
    alpha2_parts,
    project_rate,
    projected_update,
    valve_gain_branches,
)
from jarc._control.triggers import (  # noqa: E402
    epsilon_from_occupation,
    event_triggered,
    nussbaum,
    resolve_valve_branch,
    trigger_thresholds,
)
from jarc._plants.cylinder import smooth_sign  # noqa: E402
from jarc.control import TAMED_GAMMA, SigmoidRelaxation  # noqa: E402
from jarc.extend import TriggerState, ValveDemand  # noqa: E402


GAINS = CylinderARCGains.exp2()
TRIGGER = GAINS.trigger  # the triggers' own gains (sigma, m, xi0, static_epsilon)
THETA = jnp.array([0.0131, 0.9, 1.2, -0.4, 1.1e9, 10.0, -5.0])
POINTS = [
    # x1, x2, x3, (xd, xd1, xd2, xd3)
    (0.010, 0.120, 150.0, (0.0102, 0.118, 0.8, 10.0)),
    (-0.100, -0.0004, -20.0, (-0.1, 0.0, 0.0, 0.0)),
    (0.140, 0.250, 40.0, (0.1395, 0.249, -0.2, -10.0)),
]


def closed_form(gains, x1, x2, x3, th, ref):
    """`docs/models/cylinder.md#23-partial-derivatives`, pragmatic alpha2s."""
    xd, xd1, xd2, xd3 = ref
    k1, K2, t1min = gains.k1, gains.K2, gains.theta_min[0]
    dS = (2000 / math.pi) / (1 + (1000 * x2) ** 2)
    S = 2 / math.pi * math.atan(1000 * x2)
    d_dx1 = -K2 * k1 / t1min
    d_dx2 = (th[1] + th[2] * dS - k1) / th[0] - K2 / t1min
    d_dt = (xd3 + k1 * xd2) / th[0] + K2 * (xd2 + k1 * xd1) / t1min
    x2hat_dot = th[0] * x3 - th[1] * x2 - th[2] * S + th[3]
    xeq_ddot = xd2 - k1 * (x2 - xd1)
    a2a = (th[1] * x2 + th[2] * S - th[3] + xeq_ddot) / th[0]
    d_dth = [-a2a / th[0], x2 / th[0], S / th[0], -1 / th[0], 0, 0, 0]
    return dict(
        dalpha2_dx1=d_dx1,
        dalpha2_dx2=d_dx2,
        dalpha2_dt=d_dt,
        alpha2c_dot=d_dx1 * x2 + d_dx2 * x2hat_dot + d_dt,
        dalpha2_dtheta=np.array(d_dth, dtype=float),
    )


@pytest.mark.parametrize("point", POINTS)
def test_alpha2_derivatives_vs_closed_form(point):
    x1, x2, x3, ref = point
    ours = alpha2_derivatives(GAINS, x1, x2, x3, THETA, ref)
    expected = closed_form(GAINS, x1, x2, x3, np.asarray(THETA), ref)
    for key, value in expected.items():
        np.testing.assert_allclose(ours[key], value, rtol=1e-12, atol=1e-9, err_msg=key)
    assert float(ours["alpha2"]) == pytest.approx(float(alpha2(GAINS, x1, x2, THETA, ref)))


@pytest.mark.parametrize("robust", ["pragmatic", "full"])
@pytest.mark.parametrize("point", POINTS)
def test_alpha2_derivatives_vs_finite_differences(point, robust):
    """jvp/grad against central differences, in both robust forms (the full one has
    x2- and theta-dependent gains, so no simple closed form)."""
    x1, x2, x3, ref = point
    ours = alpha2_derivatives(GAINS, x1, x2, x3, THETA, ref, robust=robust)
    fn = lambda a, b, th, r: float(alpha2(GAINS, a, b, th, r, robust=robust))
    xd, xd1, xd2, xd3 = ref
    h1, h2, ht = 1e-7, 1e-8, 1e-6
    fd_x1 = (fn(x1 + h1, x2, THETA, ref) - fn(x1 - h1, x2, THETA, ref)) / (2 * h1)
    fd_x2 = (fn(x1, x2 + h2, THETA, ref) - fn(x1, x2 - h2, THETA, ref)) / (2 * h2)

    def shifted(s):  # the reference moved along its own derivatives
        return (xd + s * xd1, xd1 + s * xd2, xd2 + s * xd3)

    fd_t = (fn(x1, x2, THETA, shifted(ht)) - fn(x1, x2, THETA, shifted(-ht))) / (2 * ht)
    for value, fd in [
        (ours["dalpha2_dx1"], fd_x1),
        (ours["dalpha2_dx2"], fd_x2),
        (ours["dalpha2_dt"], fd_t),
    ]:
        assert float(value) == pytest.approx(fd, rel=2e-5, abs=1e-3 * (1 + abs(fd)) * 1e-3)
    for i in range(7):
        step = 1e-7 * abs(float(THETA[i])) + 1e-9
        e = jnp.zeros(7).at[i].set(step)
        fd = (fn(x1, x2, THETA + e, ref) - fn(x1, x2, THETA - e, ref)) / (2 * step)
        assert float(ours["dalpha2_dtheta"][i]) == pytest.approx(fd, rel=1e-4, abs=1e-6)


def test_full_robust_terms_are_dissipative():
    """(P2) of Eqs. (16): z2 * alpha2s <= 0 in both forms, and the full form is at least
    as strong as its linear part."""
    rng = np.random.default_rng(1)
    for _ in range(20):
        x1, x2 = rng.uniform(-0.2, 0.2), rng.uniform(-0.3, 0.3)
        ref = (x1 + rng.normal() * 1e-3, x2 + rng.normal() * 1e-2, rng.normal(), 0.0)
        z2 = x2 - (ref[1] - GAINS.k1 * (x1 - ref[0]))
        for robust in ("pragmatic", "full"):
            _, a2s = alpha2_parts(GAINS, x1, x2, THETA, ref, robust=robust)
            assert float(z2 * a2s) <= 0.0
        _, full = alpha2_parts(GAINS, x1, x2, THETA, ref, robust="full")
        _, prag = alpha2_parts(GAINS, x1, x2, THETA, ref, robust="pragmatic")
        assert abs(float(full)) >= abs(float(prag))


def test_projection_keeps_theta_in_bounds():
    low, high = GAINS.theta_min, GAINS.theta_max
    rng = np.random.default_rng(2)
    theta = GAINS.theta_hat0
    for _ in range(200):
        rate = jnp.asarray(rng.normal(size=7)) * (high - low) * 1e4
        theta = projected_update(theta, rate, low, high, 1e-3)
        assert np.all(theta >= low) and np.all(theta <= high)
    # at the upper bound an outward rate is blocked, an inward one passes
    at_max = high
    out = project_rate(at_max, jnp.ones(7), low, high)
    inward = project_rate(at_max, -jnp.ones(7), low, high)
    np.testing.assert_array_equal(out, 0.0)
    np.testing.assert_array_equal(inward, -1.0)
    np.testing.assert_array_equal(project_rate(low, -jnp.ones(7), low, high), 0.0)
    mid = 0.5 * (low + high)
    np.testing.assert_array_equal(project_rate(mid, jnp.ones(7), low, high), 1.0)


def test_nussbaum_and_thresholds():
    assert float(nussbaum(1.86)) == pytest.approx(1.86**2 * math.cos(1.86))
    assert float(nussbaum(1.86)) == pytest.approx(-0.986, abs=1e-3)
    # Eq. (37): p/100 on [10, 100], else 0.1
    p = jnp.array([0.0, 5.0, 9.99, 10.0, 20.0, 80.0, 100.0])
    np.testing.assert_allclose(
        epsilon_from_occupation(p), [0.1, 0.1, 0.1, 0.1, 0.2, 0.8, 1.0], atol=1e-15
    )
    sigma_j, m_j = trigger_thresholds(0.8, 0.02, 0.02)
    assert float(sigma_j) == pytest.approx(0.016) and float(m_j) == pytest.approx(0.016)
    # Eq. (33): |u - mu| > sigma_j |u| + m_j
    assert not bool(event_triggered(1.0, 1.02, 0.01, 0.015))  # 0.02 <= 0.025
    assert bool(event_triggered(1.0, 1.03, 0.01, 0.015))  # 0.03 > 0.025
    assert bool(event_triggered(0.0, -0.011, 0.0, 0.01))


def test_valve_branch_resolution():
    plant = SingleRodCylinder()
    gp, gm, s1, s2 = valve_gain_branches(plant, 0.0, 1.5e6, 2.5e6)
    assert float(s1) == pytest.approx(plant.piston_area / 4.14e-4)
    kqv = 2.7e-8
    expected_plus = s1 * kqv * math.sqrt(2.5e6) + s2 * kqv * math.sqrt(2.5e6)
    expected_minus = s1 * kqv * math.sqrt(1.5e6) + s2 * kqv * math.sqrt(1.5e6)
    assert float(gp) == pytest.approx(float(expected_plus))
    assert float(gm) == pytest.approx(float(expected_minus))
    # docs/models/cylinder.md#13-derived-quantities
    assert 1.5e-4 < float(gp) < 2.6e-4 and 1.5e-4 < float(gm) < 2.6e-4
    # continuous: u = D/g_sign(D)
    for bracket in (3e-4, -3e-4, 0.0):
        u, g = resolve_valve_branch(jnp.asarray(bracket), 0.0, gp, gm)
        assert float(g) == float(gp if bracket >= 0 else gm)
        assert float(u) == pytest.approx(bracket / float(g))
    # with an offset the chosen branch is self-consistent where possible
    for bracket, offset in [(1e-6, -0.02), (1e-6, 0.02), (-1e-6, 0.02), (-1e-6, -0.02)]:
        u, g = resolve_valve_branch(jnp.asarray(bracket), offset, gp, gm)
        assert (float(u) >= 0) == (float(g) == float(gp))
    # a chamber at a rail: g stays finite (floored)
    gp, gm, _, _ = valve_gain_branches(plant, 0.0, 4e6, 0.0)
    assert float(gp) > 0 and np.isfinite(1 / float(gp))


# --- the trigger family (Eqs. 33-37), against hand-made numbers and a NumPy re-derivation ----


def _demand(adaptive_flow, robust_flow, z3, g_plus=2e-4, g_minus=2e-4):
    return ValveDemand(
        *(jnp.asarray(v, dtype=float) for v in (adaptive_flow, robust_flow, z3, g_plus, g_minus))
    )


def _state(sent, epsilon, xi=1.86, count=3):
    return TriggerState(
        sent_command=jnp.asarray(sent),
        held_command=jnp.asarray(sent),
        epsilon=jnp.asarray(epsilon),
        xi=jnp.asarray(xi),
        num_transmissions=jnp.asarray(count, dtype=jnp.int32),
    )


def test_nussbaum_value_at_the_papers_xi0():
    # Eq. (34): N(1.86) = 1.86^2 cos(1.86) = -3.4596 sin(1.86 - pi/2) = -3.4596 * 0.28519
    assert float(nussbaum(1.86)) == pytest.approx(-0.98664, abs=5e-5)  # ~ -0.986
    assert float(nussbaum(0.0)) == 0.0
    assert float(nussbaum(math.pi)) == pytest.approx(-(math.pi**2))


@pytest.mark.parametrize("target_mu, fires", [(1.015, False), (1.025, True)])
def test_adjustable_trigger_eq33_on_hand_made_numbers(target_mu, fires):
    """u = 1 V held, eps_j = 0.5 latched: sigma_j = m_j = 0.01, threshold 0.02 V. Fa is chosen
    so that mu(eps = 0.5) = target_mu; an event re-latches eps = 0.2 (p = 20 %)."""
    n_xi = 1.86**2 * math.cos(1.86)
    g, z3 = 2e-4, 100.0
    fa = (target_mu + 0.01) * g / -n_xi  # -N Fa / g - sign(z3) m_j = target_mu
    decision, new = AdjustableTrigger().decide(
        TRIGGER, _state(1.0, 0.5), _demand(fa, 0.0, z3), 20.0, 1e-3
    )
    assert float(decision.threshold) == pytest.approx(0.01 * 1.0 + 0.01, rel=1e-12)
    assert float(decision.trigger_error) == pytest.approx(1.0 - target_mu, rel=1e-9)
    assert bool(decision.transmit) is fires
    assert float(decision.transmit_weight) == (1.0 if fires else 0.0)
    assert float(decision.nussbaum_gain) == pytest.approx(n_xi, rel=1e-12)
    assert float(new.xi) == pytest.approx(1.86 - 1e-3 * fa * z3, rel=1e-12)  # Eq. (35)
    assert int(new.num_transmissions) == 3 + fires
    if fires:  # eps_j = 0.2: sigma_j = m_j = 0.004, mu = -N Fa/g - 0.004
        assert float(new.epsilon) == pytest.approx(0.2)
        assert float(decision.m_j) == pytest.approx(0.004)
        assert float(decision.sigma_j) == pytest.approx(0.004)
        assert float(new.sent_command) == pytest.approx(target_mu + 0.01 - 0.004, rel=1e-12)
    else:
        assert float(new.epsilon) == 0.5 and float(new.sent_command) == 1.0
        assert float(decision.mu) == pytest.approx(target_mu, rel=1e-12)


def test_absolute_threshold_triggers_c1_c2():
    """C1/C2: sigma = 0 and N = -1, mu = (Fa + Fr)/g - sign(z3) m_j, event |u - mu| > m_j."""
    g = 2e-4
    fa, fr, z3 = 1.0 * g, 0.2 * g, -30.0  # mu = 1.2 + m_j (z3 < 0)
    # C1, latched eps = 0.5 (m_j = 0.01 V): u = 1.205 is within 0.01 V of mu = 1.21
    decision, new = AbsoluteThresholdTrigger.c1().decide(
        TRIGGER, _state(1.205, 0.5), _demand(fa, fr, z3), 80.0, 1e-3
    )
    assert not bool(decision.transmit)
    assert float(decision.mu) == pytest.approx(1.21, rel=1e-12)
    assert float(decision.threshold) == pytest.approx(0.01)  # sigma = 0: no |u| part
    assert float(decision.nussbaum_gain) == -1.0 and float(new.xi) == 1.86
    # u = 1.195: |e| = 0.015 > 0.01, fires and latches eps = 0.8 from p = 80 %
    decision, new = AbsoluteThresholdTrigger.c1().decide(
        TRIGGER, _state(1.195, 0.5), _demand(fa, fr, z3), 80.0, 1e-3
    )
    assert bool(decision.transmit) and float(new.epsilon) == pytest.approx(0.8)
    assert float(new.sent_command) == pytest.approx(1.2 + 0.8 * 0.02, rel=1e-12)
    # C2: static eps = gains.static_epsilon whatever the occupation, from the first sample on
    gains = eqx.tree_at(lambda x: x.static_epsilon, TRIGGER, 0.4)
    c2 = AbsoluteThresholdTrigger.c2()
    state = c2.init(gains)
    for p in (0.0, 20.0, 95.0):
        decision, state = c2.decide(gains, state, _demand(fa, fr, z3), p, 1e-3)
        assert float(state.epsilon) == pytest.approx(0.4)
        assert float(decision.m_j) == pytest.approx(0.4 * 0.02)


def test_first_sample_always_transmits():
    """t_0 = 0 is an event even when mu equals the (zero) held command; later it is not."""
    rest = _demand(0.0, 0.0, 0.0)  # mu = 0 V exactly
    for trigger in (
        TimeTrigger(),
        AbsoluteThresholdTrigger.c1(),
        AbsoluteThresholdTrigger.c2(),
        AdjustableTrigger(),
    ):
        state = trigger.init(TRIGGER)
        assert int(state.num_transmissions) == 0 and float(state.sent_command) == 0.0
        decision, state = trigger.decide(TRIGGER, state, rest, 50.0, 1e-3)
        assert bool(decision.transmit) and float(decision.trigger_error) == 0.0
        decision, state = trigger.decide(TRIGGER, state, rest, 50.0, 1e-3)
        assert bool(decision.transmit) is isinstance(trigger, TimeTrigger)


def test_time_trigger_is_the_continuous_law():
    """u = (Fa + Fr)/g_sign: the branch of g follows the sign of the demand
    (`docs/models/cylinder.md#24-valve-command-and-the-sign-of-g`)."""
    gp, gm = 2.4e-4, 1.6e-4
    for fa, fr in [(3e-4, -1e-4), (-3e-4, 1e-4)]:
        d = fa + fr
        decision, new = TimeTrigger().decide(
            TRIGGER, _state(0.3, 0.1), _demand(fa, fr, 10.0, gp, gm), 0.0, 1e-3
        )
        expected = d / (gp if d >= 0 else gm)
        assert bool(decision.transmit) and float(new.sent_command) == pytest.approx(expected)
        assert float(decision.valve_gain) == (gp if d >= 0 else gm)
        assert float(new.xi) == 1.86 and float(new.epsilon) == 0.1


N_SYNTHETIC = 600


def _synthetic_demands():
    """A smooth demand of a few volts, with z3 changing sign, p = 20 % then 80 %."""
    t = np.arange(N_SYNTHETIC) * 1e-3
    g_plus = 2.2e-4 + 0.2e-4 * np.sin(2 * np.pi * 1.3 * t)
    g_minus = 1.9e-4 + 0.2e-4 * np.cos(2 * np.pi * 0.7 * t)
    fa = 4e-4 * np.sin(2 * np.pi * 3.0 * t) + 1e-4
    fr = 3e-5 * np.cos(2 * np.pi * 7.0 * t)
    z3 = 80.0 * np.sin(2 * np.pi * 5.0 * t + 0.3)
    occupation = np.where(t < 0.3, 20.0, 80.0)
    return (fa, fr, z3, g_plus, g_minus), occupation


def _numpy_adjustable(sigma, m, xi0, demands, occupation, dt=1e-3):
    """Eqs. (33)-(37) and `docs/models/cylinder.md#24-valve-command-and-the-sign-of-g` written out
    in plain Python floats."""
    sent, eps, xi, events = 0.0, 0.1, xi0, 0
    flags, sents = [], []
    columns = [np.asarray(v).tolist() for v in demands]
    for (fa, fr, z3, gp, gm), p in zip(zip(*columns), np.asarray(occupation).tolist()):
        n_xi = xi**2 * math.cos(xi)
        sign = (z3 > 0) - (z3 < 0)

        def law(e):
            bracket = -n_xi * fa + (1 + e * sigma) * fr
            up, um = bracket / gp - sign * e * m, bracket / gm - sign * e * m
            plus = (up >= 0) if (up >= 0) != (um < 0) else bracket >= 0
            return up if plus else um

        mu = law(eps)
        fire = abs(sent - mu) > eps * sigma * abs(sent) + eps * m or events == 0
        if fire:
            eps = p / 100 if 10 <= p <= 100 else 0.1
            sent, events = law(eps), events + 1
        xi += dt * (-fa * z3)
        flags.append(fire)
        sents.append(sent)
    return np.array(flags), np.array(sents)


def _run_trigger(trigger, gains, demands, occupation, dt=1e-3):
    demand = ValveDemand(*(jnp.asarray(v) for v in demands))

    def body(state, x):
        decision, state = trigger.decide(gains, state, x[0], x[1], dt)
        return state, (decision, state.sent_command)

    _, (decisions, sent) = jax.lax.scan(
        body, trigger.init(gains), (demand, jnp.asarray(occupation))
    )
    return decisions, sent


def test_adjustable_trigger_matches_a_numpy_rederivation():
    demands, occupation = _synthetic_demands()
    flags, sents = _numpy_adjustable(0.02, 0.02, 1.86, demands, occupation)
    decisions, sent = _run_trigger(AdjustableTrigger(), TRIGGER, demands, occupation)
    assert 30 < flags.sum() < N_SYNTHETIC - 30  # the trigger is doing something
    np.testing.assert_array_equal(np.asarray(decisions.transmit), flags)
    np.testing.assert_allclose(np.asarray(sent), sents, rtol=1e-12, atol=1e-15)


def test_relaxed_decision_off_is_the_hard_decision():
    demands, occupation = _synthetic_demands()
    flags, sents = _numpy_adjustable(0.02, 0.02, 1.86, demands, occupation)
    assert AdjustableTrigger().relaxation is None
    assert AbsoluteThresholdTrigger.c1().relaxation is None
    hard, hard_sent = _run_trigger(AdjustableTrigger(), TRIGGER, demands, occupation)
    np.testing.assert_array_equal(np.asarray(hard.transmit_weight), flags.astype(float))
    # straight-through: the forward pass is exactly the hard one
    st = AdjustableTrigger(relaxation=SigmoidRelaxation(5e-3, straight_through=True))
    st_dec, st_sent = _run_trigger(st, TRIGGER, demands, occupation)
    np.testing.assert_array_equal(np.asarray(st_dec.transmit), np.asarray(hard.transmit))
    np.testing.assert_array_equal(np.asarray(st_dec.transmit_weight), flags.astype(float))
    np.testing.assert_array_equal(np.asarray(st_sent), np.asarray(hard_sent))
    # soft: weights strictly inside (0, 1) after t_0, their sum near the hard count
    soft = AdjustableTrigger(relaxation=SigmoidRelaxation(5e-3))
    soft_dec, _ = _run_trigger(soft, TRIGGER, demands, occupation)
    w = np.asarray(soft_dec.transmit_weight)
    assert w[0] == 1.0 and np.all((w[1:] > 0) & (w[1:] < 1))
    assert abs(w.sum() - flags.sum()) < 0.5 * flags.sum()


@pytest.mark.parametrize("straight_through", [False, True])
def test_relaxed_count_has_a_gradient_in_sigma_and_m(straight_through):
    demands, _ = _synthetic_demands()
    occupation = np.full(N_SYNTHETIC, 80.0)
    trigger = AdjustableTrigger(relaxation=SigmoidRelaxation(5e-3, straight_through))

    def count(sigma, m):
        gains = eqx.tree_at(lambda g: (g.sigma, g.m), TRIGGER, (sigma, m))
        return _run_trigger(trigger, gains, demands, occupation)[0].transmit_weight.sum()

    grads = jax.jit(jax.grad(count, argnums=(0, 1)))(0.02, 0.02)
    for g in grads:
        assert np.isfinite(float(g)) and float(g) < 0.0  # larger thresholds, fewer events
    hard = eqx.tree_at(lambda c: c.relaxation, trigger, None)
    hard_grads = jax.grad(
        lambda s, m: _run_trigger(
            hard, eqx.tree_at(lambda g: (g.sigma, g.m), TRIGGER, (s, m)), demands, occupation
        )[0].transmit_weight.sum(),
        argnums=(0, 1),
    )(0.02, 0.02)
    assert all(float(g) == 0.0 for g in hard_grads)  # what the relaxation is for
    if not straight_through:  # the soft count is smooth here: central differences agree
        f = jax.jit(count)
        for i, h in enumerate((1e-6, 1e-6)):
            args_p, args_m = [0.02, 0.02], [0.02, 0.02]
            args_p[i] += h
            args_m[i] -= h
            fd = (float(f(*args_p)) - float(f(*args_m))) / (2 * h)
            assert float(grads[i]) == pytest.approx(fd, rel=1e-3)


def test_relaxation_swaps_into_a_built_controller():
    """A tuner sets the relaxation with `eqx.tree_at` on a built controller: the closed loop's
    soft transmission count then has a nonzero gradient with respect to sigma and m."""
    plant, ref = SingleRodCylinder(), SCurveReference.exp2()
    base = CylinderARC(trigger=AdjustableTrigger())
    ctrl = eqx.tree_at(
        lambda c: c.trigger.relaxation, base, SigmoidRelaxation(5e-3), is_leaf=lambda x: x is None
    )
    y0 = plant.equilibrium_state(ref(0.0)[0])

    def count(sigma, m):
        gains = eqx.tree_at(lambda g: (g.trigger.sigma, g.trigger.m), GAINS, (sigma, m))
        _, out = _closed_loop_weights(plant, ctrl, gains, ref, y0, 60)
        return out.sum()

    grads = jax.jit(jax.grad(count, argnums=(0, 1)))(0.02, 0.02)
    assert all(np.isfinite(float(g)) and float(g) != 0.0 for g in grads)


def _closed_loop_weights(plant, ctrl, gains, ref, y0, n, substeps=2):
    """`n` samples of `ctrl` on `plant` (Euler-free RK4 substeps); returns the transmit weights."""
    ts = ctrl.sample_period
    h = ts / substeps
    state0 = ctrl.init(gains, y0[:4], ref(0.0))

    def sample(carry, k):
        y, state = carry
        t = k * ts
        command, state, sig = ctrl.step(gains, state, y[:4], ref(t), None, occupation=80.0)
        inp = jnp.concatenate([command, jnp.zeros(1)])
        for i in range(substeps):
            f = lambda yy: plant.vector_field(t + i * h, yy, inp)
            k1 = f(y)
            k2 = f(y + h / 2 * k1)
            k3 = f(y + h / 2 * k2)
            k4 = f(y + h * k3)
            y = y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        return (y, state), sig["transmit_weight"]

    return jax.lax.scan(sample, (y0, state0), jnp.arange(n))


def _measure(plant, y):
    return y[:4]


def test_step_time_trigger_and_signals():
    ctrl = CylinderARC()
    plant = SingleRodCylinder()
    ref = SCurveReference.exp2()
    y = plant.equilibrium_state(-0.15)
    state = ctrl.init(GAINS, y, ref(0.0))
    u, state2, sig = ctrl.step(GAINS, state, y, ref(0.0), None)
    assert bool(sig["transmit"]) and int(state2.trigger.num_transmissions) == 1
    assert float(sig["transmit_weight"]) == 1.0
    # z3(0) = 0 at rest (docs/models/cylinder.md#12-parameters)
    assert float(sig["z3"]) == pytest.approx(0.0, abs=1e-6)
    # the jerk is already on at t = 0 (xd3 = 10 m/s^3): a small feed-forward through
    # d(alpha2)/dt; with a reference at rest the command is zero
    assert u.shape == (1,) and 0.0 < float(u[0]) < 0.01
    u_rest, _, _ = ctrl.step(GAINS, state, y, (-0.15, 0.0, 0.0, 0.0), None)
    assert float(u_rest[0]) == pytest.approx(0.0, abs=1e-9)
    y_moved = y.at[1].set(0.01)
    u, state3, sig = ctrl.step(GAINS, state2, y_moved, ref(0.001), None)
    assert bool(sig["transmit"]) and int(state3.sample_index) == 2
    assert float(sig["alpha3a"] + sig["alpha3s"]) == pytest.approx(float(u[0]))
    assert not np.array_equal(state3.theta_hat, state2.theta_hat)  # adaptation runs
    rc = CylinderARC(adaptation=False)
    _, s_rc, _ = rc.step(GAINS, state2, y_moved, ref(0.001), None)
    np.testing.assert_array_equal(s_rc.theta_hat, state2.theta_hat)


EVENT_TRIGGERS = {
    "c1": AbsoluteThresholdTrigger.c1(),
    "c2": AbsoluteThresholdTrigger.c2(),
    "etarc": AdjustableTrigger(),
}


@pytest.mark.parametrize("trigger", sorted(EVENT_TRIGGERS))
def test_event_triggers(trigger):
    ctrl = CylinderARC(trigger=EVENT_TRIGGERS[trigger])
    plant = SingleRodCylinder()
    y = plant.equilibrium_state(0.0)
    ref = (0.0, 0.0, 0.0, 0.0)
    state = ctrl.init(GAINS, y, ref)
    _, state, sig = ctrl.step(GAINS, state, y, ref, None, occupation=80.0)
    assert bool(sig["transmit"])  # t0 = 0 is always an event
    eps = {"c1": 0.8, "c2": 0.5, "etarc": 0.8}[trigger]
    assert float(state.trigger.epsilon) == pytest.approx(eps)
    assert float(sig["m_j"]) == pytest.approx(eps * 0.02)
    assert float(sig["sigma_j"]) == pytest.approx(eps * 0.02 if trigger == "etarc" else 0.0)
    # at rest on the reference: z3 = 0, mu ~ 0, nothing to send
    _, state, sig = ctrl.step(GAINS, state, y, ref, None, occupation=20.0)
    assert not bool(sig["transmit"])
    assert float(state.trigger.epsilon) == pytest.approx(eps)  # latched until the next event
    # a position error: mu moves beyond the threshold, an event fires, epsilon re-latched
    y_off = y.at[0].set(-1e-3)
    _, state, sig = ctrl.step(GAINS, state, y_off, ref, None, occupation=20.0)
    assert bool(sig["transmit"]) and int(state.trigger.num_transmissions) == 2
    assert float(state.trigger.epsilon) == pytest.approx(0.5 if trigger == "c2" else 0.2)
    assert float(sig["command"]) == pytest.approx(float(sig["mu"]))
    assert abs(float(sig["trigger_error"])) > float(sig["threshold"])
    nuss = float(sig["nussbaum"])
    assert nuss == pytest.approx(float(nussbaum(1.86)) if trigger == "etarc" else -1.0, rel=1e-3)
    # the occupation is its own input, no longer a fifth reference entry
    with pytest.raises(ValueError, match="occupation"):
        ctrl.step(GAINS, state, y_off, (*ref, 90.0), None)
    # an acknowledgement replaces the controller's own record in the trigger
    _, state_ack, sig_ack = ctrl.step(
        GAINS, state, y_off, ref, None, occupation=20.0, actuator_command=0.0
    )
    assert bool(sig_ack["transmit"]) == bool(
        abs(float(sig_ack["mu"])) > float(sig_ack["threshold"])
    )


def test_bad_inputs():
    ctrl = CylinderARC(trigger=AdjustableTrigger())
    y = SingleRodCylinder().equilibrium_state(0.0)
    ref = (0.0, 0.0, 0.0, 0.0)
    bad_min = GAINS.theta_min.at[2].set(3.0)
    message = r"theta_min.*entry 2.*theta_min\[2\] = 3.0 m/s\^2 > theta_max"
    with pytest.raises(ValueError, match=message):
        ctrl.init(eqx.tree_at(lambda g: g.theta_min, GAINS, bad_min), y, ref)
    bad_hat = GAINS.theta_hat0.at[4].set(5e9)
    with pytest.raises(ValueError, match=r"theta_hat0.*entry 4.*= 5000000000.0 Pa not in"):
        ctrl.init(eqx.tree_at(lambda g: g.theta_hat0, GAINS, bad_hat), y, ref)
    for sigma in (0.0, 1.0, -0.1):
        with pytest.raises(ValueError, match="sigma must lie in"):
            ctrl.init(CylinderARCGains.exp2(sigma=sigma), y, ref)
    # sigma = 0 is fine for C1 and C2
    CylinderARC(trigger=AbsoluteThresholdTrigger.c1()).init(CylinderARCGains.exp1(), y, ref)
    CylinderARC(trigger=AbsoluteThresholdTrigger.c2()).init(CylinderARCGains.exp1(), y, ref)
    with pytest.raises(ValueError, match=r"m must be > 0, got 0.0 V"):
        ctrl.init(CylinderARCGains.exp2(m=0.0), y, ref)
    bad_gamma = GAINS.Gamma.at[1].set(-1e-3)
    with pytest.raises(ValueError, match="Gamma must be >= 0"):
        ctrl.init(eqx.tree_at(lambda g: g.Gamma, GAINS, bad_gamma), y, ref)
    with pytest.raises(ValueError, match="K3 must be > 0"):
        ctrl.init(CylinderARCGains.exp2(K3=-1.0), y, ref)
    state = ctrl.init(GAINS, y, ref)
    for p in (-1.0, 150.0):
        with pytest.raises(ValueError, match=r"occupation must lie in \[0.0, 100.0\] %"):
            ctrl.step(GAINS, state, y, ref, None, occupation=p)
    with pytest.raises(TypeError, match="trigger must be a jarc.extend.AbstractTrigger"):
        CylinderARC(trigger="etarc")
    with pytest.raises(ValueError, match="gamma must be"):
        CylinderARCGains.exp2(gamma="wild")
    np.testing.assert_array_equal(CylinderARCGains.exp2("tamed").Gamma, TAMED_GAMMA)
    # Exp. 1 gains for C1/C2, Exp. 2 otherwise
    for trigger, k1 in [
        (AbsoluteThresholdTrigger.c1(), 50.0),
        (AbsoluteThresholdTrigger.c2(), 50.0),
        (AdjustableTrigger(), 60.0),
        (TimeTrigger(), 60.0),
    ]:
        assert float(CylinderARC(trigger=trigger).default_gains().k1) == k1
    assert float(CylinderARC().default_gains().k1) == 60.0
    with pytest.raises(ValueError, match="SigmoidRelaxation.temperature must be > 0"):
        SigmoidRelaxation(temperature=0.0)


def test_the_trigger_gains_nest_in_the_arc_gains():
    """sigma, m, xi0 and static_epsilon are the trigger's own gains (`gains.trigger`); the
    experiments' constructors route a trigger field given by name into them."""
    assert isinstance(GAINS.trigger, TriggerGains)
    assert TriggerGains() == CylinderARCGains().trigger  # the paper's Exp. 2 thresholds
    exp1 = CylinderARCGains.exp1()
    assert (float(exp1.trigger.sigma), float(exp1.trigger.m)) == (0.0, 0.02)
    assert (float(GAINS.trigger.sigma), float(GAINS.trigger.xi0)) == (0.02, 1.86)
    routed = CylinderARCGains.exp2(K3=80.0, sigma=0.05, static_epsilon=0.3)
    assert float(routed.K3) == 80.0 and float(routed.trigger.sigma) == 0.05
    assert float(routed.trigger.static_epsilon) == 0.3 and float(routed.trigger.m) == 0.02
    whole = CylinderARCGains.exp1(trigger=TriggerGains(m=0.1))
    assert float(whole.trigger.m) == 0.1 and float(whole.trigger.sigma) == 0.02
    with pytest.raises(ValueError, match=r"either trigger=TriggerGains\(...\) or .*\['m'\]"):
        CylinderARCGains.exp2(trigger=TriggerGains(), m=0.1)
    # the flattened leaves keep the order they had when the thresholds were fields of the gains
    names = [jax.tree_util.keystr(p) for p, _ in jax.tree_util.tree_leaves_with_path(GAINS)]
    assert names[8:14] == [
        ".theta_hat0",
        ".trigger.sigma",
        ".trigger.m",
        ".trigger.xi0",
        ".trigger.static_epsilon",
        ".eps1",
    ]
    with pytest.raises(ValueError, match=r"CylinderARCGains.trigger.m must be > 0, got 0.0 V"):
        CylinderARCGains.exp2(m=0.0).validate()
    with pytest.raises(ValueError, match=r"TriggerGains.sigma must lie in \[0, 1\)"):
        TriggerGains(sigma=1.0).validate()


def test_the_triggers_do_not_import_the_controller():
    # the trigger family sits below the cylinder ARC: it annotates its own TriggerGains
    import ast
    import pathlib

    import jarc

    source = pathlib.Path(jarc.__file__).parent / "_control" / "triggers.py"
    imported = [
        node.module or ""
        for node in ast.walk(ast.parse(source.read_text()))
        if isinstance(node, ast.ImportFrom)
    ]
    assert not [m for m in imported if "cylinder_arc" in m], imported


def test_no_retrace_and_vmap_over_gains():
    ctrl = CylinderARC(trigger=AdjustableTrigger())
    y = SingleRodCylinder().equilibrium_state(0.0).at[0].set(1e-3)
    ref = (0.0, 0.0, 0.0, 0.0)
    state = ctrl.init(GAINS, y, ref)

    @jax.jit
    @eqx.debug.assert_max_traces(max_traces=1)
    def step(gains, state, occupation):
        return ctrl.step(gains, state, y, ref, None, occupation=occupation)

    u1, _, _ = step(GAINS, state, 20.0)
    u2, _, _ = step(CylinderARCGains.exp2(K3=80.0, m=0.03), state, 70.0)  # new numbers only
    assert float(u1[0]) != float(u2[0])
    k3 = jnp.array([40.0, 60.0, 80.0])
    batch = jax.vmap(lambda k: CylinderARCGains.exp2(K3=k))(k3)
    us = jax.jit(jax.vmap(lambda g: ctrl.step(g, state, y, ref, None)[0]))(batch)
    assert us.shape == (3, 1) and np.all(np.diff(np.asarray(us[:, 0])) != 0)
    # gradient of the command w.r.t. the gains pytree is finite
    grads = jax.jit(jax.grad(lambda g: ctrl.step(g, state, y, ref, None)[0][0]))(GAINS)
    assert all(np.all(np.isfinite(leaf)) for leaf in jax.tree_util.tree_leaves(grads))


# --- closed-loop smoke run ---------------------------------------------------------------


def closed_loop(plant, ctrl, gains, ref, horizon, substeps=10):
    """Controller at 1/Ts, plant RK4 at Ts/substeps, ideal network (sent = applied)."""
    ts = ctrl.sample_period
    h = ts / substeps
    n = int(round(horizon / ts))
    y0 = plant.equilibrium_state(ref(0.0)[0])
    state0 = ctrl.init(gains, y0[:4], ref(0.0))

    def rk4(y, u, t):
        f = lambda tt, yy: plant.vector_field(tt, yy, u)
        k1 = f(t, y)
        k2 = f(t + h / 2, y + h / 2 * k1)
        k3 = f(t + h / 2, y + h / 2 * k2)
        k4 = f(t + h, y + h * k3)
        return y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)

    def sample(carry, k):
        y, state = carry
        t = k * ts
        command, state, sig = ctrl.step(gains, state, y[:4], ref(t), None)
        inp = jnp.concatenate([command, jnp.zeros(1)])
        y, _ = jax.lax.scan(lambda yy, i: (rk4(yy, inp, t + i * h), None), y, jnp.arange(substeps))
        theta = jnp.stack([sig[f"theta_hat_{i}"] for i in range(1, 8)])
        out = dict(z1=sig["z1"], u=command[0], transmit=sig["transmit"], theta=theta)
        return (y, state), out

    return jax.jit(lambda: jax.lax.scan(sample, (y0, state0), jnp.arange(n)))()


@pytest.mark.parametrize(
    "label, ctrl, gains, bound_mm",
    [
        # docs/models/cylinder.md#5-ideal-plant-check (30 s, nominal plant, Exp 2): RC max |z1| 0.042 mm,
        # ARC 0.041 mm.
        # Measured here over the first 2 s: RC 0.0412 mm, ARC (paper Gamma) 0.0415 mm,
        # ET-ARC (paper Gamma) 0.049 mm with 1464 of 2000 samples sent.
        ("RC", CylinderARC(adaptation=False), CylinderARCGains.exp2(), 0.1),
        ("ARC", CylinderARC(), CylinderARCGains.exp2(), 0.1),
        ("ET-ARC", CylinderARC(trigger=AdjustableTrigger()), CylinderARCGains.exp2(), 0.2),
    ],
)
def test_closed_loop_smoke_exp2(label, ctrl, gains, bound_mm):
    plant = SingleRodCylinder()
    ref = SCurveReference.exp2()
    (y_end, state), out = closed_loop(plant, ctrl, gains, ref, 2.0)
    z1 = np.asarray(out["z1"])
    max_mm = 1e3 * np.abs(z1).max()
    l1 = 1e3 * np.abs(z1).sum() * ctrl.sample_period
    sent = int(np.asarray(out["transmit"]).sum())
    print(
        f"{label}: max|z1| = {max_mm:.4f} mm, int|z1| = {l1:.4f} mm s, sent {sent}/2000, "
        f"max|u| = {np.abs(np.asarray(out['u'])).max():.2f} V"
    )
    assert np.all(np.isfinite(z1)) and bool(plant.envelope_ok(y_end))
    assert max_mm < bound_mm
    # the reference moved 0.3 m and was tracked to the end
    assert float(y_end[0]) == pytest.approx(0.15, abs=1e-4)
    theta = np.asarray(out["theta"])
    assert np.all(theta >= np.asarray(gains.theta_min)) and np.all(
        theta <= np.asarray(gains.theta_max)
    )
    if label == "ET-ARC":
        assert 10 < sent < 2000
    else:
        assert sent == 2000


def test_smooth_sign_shared():
    # the controller's friction shape is the plant's (same function, same sharpness)
    assert float(smooth_sign(0.001)) == pytest.approx(2 / math.pi * math.atan(1.0))
