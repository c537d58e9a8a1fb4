"""The quarter-car plant against its documented equations
(`docs/models/quarter_car.md#1-quarter-car-dynamics-and-the-lq-outer-loop`,
`docs/models/quarter_car.md#2-actuator` and `docs/models/quarter_car.md#12-numeric-checks`).

Measured (default parameters, float64):

- passive A1 eigenvalues -9.944 +- 58.154j, -0.617 +- 7.326j; ideal-force LQ (A1 - B1[:, F_a] K)
  -16.467 +- 34.073j, -23.371, -4.664 (documented: -9.94 +- 58.15j, -0.617 +- 7.33j; -16.47 +-
  34.07j, -23.37, -4.66).
- full 6-state linearisation at rest, k2 = 0: -9.950 +- 172.515j, -0.611 +- 20.005j, 0 (1.6e-17),
  -217.391. With the default leakage (theta1 k2 = 1 1/s): the integrator moves to -0.01573, and the
  two oscillatory pairs move to -10.397 +- 172.540j and -0.656 +- 20.001j. They are not quite
  the pairs without leakage: the leakage adds -theta1 k2 = -1 1/s to the trace,
  and only 0.016 of it goes to the integrator. The test checks that trace identity.
"""

import control
import diffrax
import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.integrate

import jarc


def documented_matrices(ms, mus, cs, cus, ks, kus):
    """A1, B1 of Eq. (2.3)
    (`docs/models/quarter_car.md#1-quarter-car-dynamics-and-the-lq-outer-loop`), X = [x_w - x_r,
    xw_dot, x_c - x_w, xc_dot], u = [F_a, xr_dot]. Written out from the docs, independently of
    `plant.passive_matrices`."""
    a1 = np.array(
        [
            [0.0, 1.0, 0.0, 0.0],
            [-kus / mus, -(cs + cus) / mus, ks / mus, cs / mus],
            [0.0, -1.0, 0.0, 1.0],
            [0.0, cs / ms, -ks / ms, -cs / ms],
        ]
    )
    b1 = np.array([[0.0, -1.0], [-1.0 / mus, cus / mus], [0.0, 0.0], [1.0 / ms, 0.0]])
    return a1, b1


# Table 1 values, typed in again (not read from the plant's defaults)
TABLE1 = dict(ms=243.0, mus=40.0, cs=370.0, cus=414.0, ks=14671.0, kus=124660.0)


def _sorted(eigs):
    eigs = np.asarray(eigs)
    return eigs[np.lexsort((eigs.imag, eigs.real))]


def _assert_eigs(actual, expected, atol):
    actual, expected = _sorted(actual), _sorted(np.asarray(expected, dtype=complex))
    assert actual.shape == expected.shape
    np.testing.assert_allclose(actual.real, expected.real, atol=atol, rtol=0)
    np.testing.assert_allclose(actual.imag, expected.imag, atol=atol, rtol=0)


@pytest.fixture(scope="module")
def plant():
    return jarc.QuarterCar()


@pytest.fixture(scope="module")
def linearised(plant):
    return plant.linearize(jnp.zeros(6), jnp.zeros(3))


def test_linearisation_equals_documented_a1_b1(plant, linearised):
    a, b = (np.asarray(m) for m in linearised)
    a1, b1 = documented_matrices(**TABLE1)
    # mechanical rows; columns X and F_a of A; road velocity column of B
    np.testing.assert_allclose(a[:4, :4], a1, rtol=1e-14, atol=1e-12)
    np.testing.assert_allclose(a[:4, 4], b1[:, 0], rtol=1e-14, atol=1e-16)
    np.testing.assert_allclose(b[:4, 2], b1[:, 1], rtol=1e-14, atol=1e-16)
    # the spool and the current do not act on the mechanics directly, nor does road displacement
    np.testing.assert_array_equal(a[:4, 5], 0.0)
    np.testing.assert_array_equal(b[:, 1], 0.0)
    np.testing.assert_array_equal(b[:4, 0], 0.0)
    # passive_matrices (used by other code) agrees with the documented matrices too
    pa, pb = plant.passive_matrices()
    np.testing.assert_allclose(np.asarray(pa), a1, rtol=1e-14)
    np.testing.assert_allclose(np.asarray(pb), b1, rtol=1e-14)


def test_passive_and_ideal_force_lq_eigenvalues():
    a1, b1 = documented_matrices(**TABLE1)
    eig_passive = np.linalg.eigvals(a1)
    print(f"\npassive A1 eigenvalues: {_sorted(eig_passive)}")
    _assert_eigs(
        eig_passive, [-9.94 + 58.15j, -9.94 - 58.15j, -0.617 + 7.33j, -0.617 - 7.33j], 0.01
    )
    k = np.array(jarc.control.PAPER_LQ_GAIN)
    eig_lq = np.linalg.eigvals(a1 - np.outer(b1[:, 0], k))
    print(f"ideal-force LQ eigenvalues: {_sorted(eig_lq)}")
    _assert_eigs(eig_lq, [-16.47 + 34.07j, -16.47 - 34.07j, -23.37, -4.66], 0.01)
    # F_d = +KX is the unstable sign
    # (docs/models/quarter_car.md#1-quarter-car-dynamics-and-the-lq-outer-loop)
    eig_wrong = np.linalg.eigvals(a1 + np.outer(b1[:, 0], k))
    _assert_eigs(eig_wrong, [5.78 + 67.0j, 5.78 - 67.0j, 3.59 + 5.99j, 3.59 - 5.99j], 0.01)


def test_full_linearisation_eigenvalues_without_and_with_leakage(plant, linearised):
    expected = [-9.95 + 172.5j, -9.95 - 172.5j, -0.611 + 20.0j, -0.611 - 20.0j, 0.0, -217.4]
    a0, _ = jarc.QuarterCar(leakage_coefficient=0.0).linearize(jnp.zeros(6), jnp.zeros(3))
    eig0 = np.linalg.eigvals(np.asarray(a0))
    print(f"\n6-state eigenvalues, k2 = 0: {_sorted(eig0)}")
    _assert_eigs(eig0, expected, 0.06)
    assert np.min(np.abs(eig0)) < 1e-9  # the pure integrator

    a, _ = linearised
    eig = np.linalg.eigvals(np.asarray(a))
    print(f"6-state eigenvalues, default leakage: {_sorted(eig)}")
    integrator = eig[np.argmin(np.abs(eig))]
    assert abs(integrator.imag) == 0.0
    np.testing.assert_allclose(integrator.real, -0.0157, atol=5e-5)
    # the leakage pole of the force equation is theta1 k2 = 1 1/s: the trace drops by exactly it
    leak = float(plant.theta1 * plant.leakage_coefficient)
    np.testing.assert_allclose(leak, 1.0, rtol=1e-12)
    np.testing.assert_allclose(np.sum(eig).real - np.sum(eig0).real, -leak, rtol=1e-9)
    # the valve pole -1/tau is untouched
    np.testing.assert_allclose(np.min(eig.real), -1.0 / 0.0046, rtol=1e-9)


def test_passive_road_response_linear_model_vs_solve_ivp(plant):
    """Ramp road (road velocity step of 0.1 m/s at t = 0), passive car (F_a = 0, spool at 0):
    `control.forced_response` of the documented (A1, B1[:, road velocity], I, 0) against
    `solve_ivp` of the mechanical rows of `plant.numpy_vector_field`."""
    road_velocity = 0.1
    a1, b1 = documented_matrices(**TABLE1)
    sys = control.ss(a1, b1[:, 1:2], np.eye(4), np.zeros((4, 1)))
    t = np.linspace(0.0, 3.0, 3001)
    linear = control.forced_response(sys, T=t, U=np.full_like(t, road_velocity), X0=np.zeros(4))
    x_linear = np.asarray(linear.outputs).T

    field = plant.numpy_vector_field(jnp.array([0.0, 0.0, road_velocity]))

    def mechanical(t, x):
        # F_a and x_sp held at 0: the passive car
        return field(t, np.concatenate([x, [0.0, 0.0]]))[:4]

    sol = scipy.integrate.solve_ivp(
        mechanical,
        (t[0], t[-1]),
        np.zeros(4),
        method="DOP853",
        t_eval=t,
        rtol=1e-12,
        atol=1e-15,
    )
    assert sol.success
    x_ivp = sol.y.T
    scale = np.max(np.abs(x_linear), axis=0)
    err = np.max(np.abs(x_ivp - x_linear), axis=0) / scale
    print(f"\nramp-road response, forced_response vs solve_ivp, relative: {err}")
    assert np.all(err < 1e-8), err
    # and the response is not trivial: the suspension deflects by millimetres
    assert scale[2] > 1e-3


def _finite_jacobians(plant, y, u):
    fy_fwd = jax.jacfwd(lambda y: plant.vector_field(0.0, y, u))(y)
    fy_rev = jax.jacrev(lambda y: plant.vector_field(0.0, y, u))(y)
    fu = jax.jacrev(lambda u: plant.vector_field(0.0, y, u))(u)
    fp = jax.grad(lambda p: jnp.sum(p.vector_field(0.0, y, u)))(plant)
    for j in (fy_fwd, fy_rev, fu, *jax.tree_util.tree_leaves(fp)):
        assert np.all(np.isfinite(np.asarray(j))), j
    np.testing.assert_allclose(np.asarray(fy_fwd), np.asarray(fy_rev), rtol=1e-12)
    return np.asarray(fy_fwd)


@pytest.mark.parametrize("force", [0.0, 500.0, -500.0])
def test_gradients_finite_at_closed_spool(plant, force):
    y = jnp.array([0.0, 0.1, 0.0, -0.1, force, 0.0])
    u = jnp.array([0.01, 0.0, 0.2])
    jac = _finite_jacobians(plant, y, u)
    # at x_sp = 0 the flow variable's slope is sqrt(P_s - sgn(0) F_a/A_p) = sqrt(P_s)
    expected = float(plant.theta1 * plant.k3 * np.sqrt(plant.supply_pressure))
    np.testing.assert_allclose(jac[4, 5], expected, rtol=1e-12)


@pytest.mark.parametrize("spool_sign", [1.0, -1.0])
def test_gradients_finite_at_zero_pressure_drop(plant, spool_sign):
    """P_s - sgn(x_sp) F_a / A_p = 0: the spool opens towards the loaded chamber at F_a = +-A_p P_s
    (the root's derivative is infinite there; the plant's safe root keeps it finite)."""
    force = spool_sign * float(plant.supply_pressure) * float(plant.piston_area)
    spool = spool_sign * 1e-4
    drop = plant.supply_pressure - np.sign(spool) * force / plant.piston_area
    assert abs(drop) <= 1e-9 * plant.supply_pressure
    for f in (force, np.nextafter(force, 0.0), np.nextafter(force, 2 * force)):
        y = jnp.array([0.0, 0.0, 0.0, 0.0, f, spool])
        _finite_jacobians(plant, y, jnp.array([0.01, 0.0, 0.0]))
    # both at once: closed spool and the force at the envelope
    _finite_jacobians(plant, jnp.array([0.0, 0.0, 0.0, 0.0, force, 0.0]), jnp.zeros(3))


def test_vector_field_as_diffrax_term(plant):
    """The documented contract: `diffrax.ODETerm(lambda t, y, u: plant.vector_field(t, y, u))`
    works in `diffeqsolve` (here a 5 mA step from rest for 0.1 s, Tsit5), and agrees with
    scipy's DOP853 on `plant.numpy_vector_field`."""
    u = jnp.array([0.005, 0.0, 0.0])
    term = diffrax.ODETerm(lambda t, y, u: plant.vector_field(t, y, u))
    ts = jnp.linspace(0.0, 0.1, 11)
    sol = diffrax.diffeqsolve(
        term,
        diffrax.Tsit5(),
        0.0,
        0.1,
        dt0=1e-5,
        y0=jnp.zeros(6),
        args=u,
        saveat=diffrax.SaveAt(ts=ts),
        stepsize_controller=diffrax.PIDController(rtol=1e-10, atol=1e-14),
        max_steps=100_000,
    )
    assert sol.result == diffrax.RESULTS.successful
    ref = scipy.integrate.solve_ivp(
        plant.numpy_vector_field(u),
        (0.0, 0.1),
        np.zeros(6),
        method="DOP853",
        t_eval=np.asarray(ts),
        rtol=1e-12,
        atol=1e-16,
    )
    ys = np.asarray(sol.ys)
    scale = np.max(np.abs(ref.y.T), axis=0)
    err = np.max(np.abs(ys - ref.y.T), axis=0) / scale
    print(f"\ndiffrax Tsit5 vs scipy DOP853, relative: {err}")
    assert np.all(err < 1e-7), err
    # the step did something physical: the valve opened, the force rose
    assert ys[-1, 5] > 0.9 * float(plant.servo_valve_gain) * 0.005
    assert abs(ys[-1, 4]) > 10.0
