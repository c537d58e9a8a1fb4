"""Lyapunov rate of the one-state ARC with servo-valve lag (seed 1, Section 4.1, Figs. 4-6)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg

import jarc


jax.config.update("jax_enable_x64", True)


@pytest.fixture(scope="module")
def model():
    return jarc.control.ForceModel.from_plant(jarc.QuarterCar())


def test_linearisation_is_hurwitz(model):
    for eps in (15000.0, 60000.0):
        a, k_eff = jarc.control.error_system_matrix(jarc.ARCGains(eps11=eps, eps12=eps), model)
        assert np.all(np.linalg.eigvals(np.asarray(a)).real < 0)
        assert float(jnp.trace(a)) == pytest.approx(-1 / 0.0046)
        assert float(k_eff) > 140.0


def test_grid_values(model):
    g = jarc.ARCGains()
    e1, z2, vdot = jarc.control.lyapunov_rate_grid(g, model, n=41)
    assert e1.shape == (41,) and z2.shape == (41,) and vdot.shape == (41, 41)
    assert float(vdot[20, 20]) == pytest.approx(2 * (15000.0 + 15000.0))  # origin: 2 p11 eps
    assert float(jnp.min(vdot)) < 0 < float(jnp.max(vdot))


def test_kept_robust_term_is_quadratic_form_plus_eps(model):
    g = jarc.ARCGains()
    q = jnp.diag(jnp.array([1.0, 1e6]))
    a, _ = jarc.control.error_system_matrix(g, model)
    # A^T P + P A + Q = 0, solved by scipy (an independent reference)
    p = scipy.linalg.solve_continuous_lyapunov(np.asarray(a).T, -np.asarray(q))
    e1, z2, vdot = jarc.control.lyapunov_rate_grid(g, model, n=11, robust_term="kept")
    ee, zz = jnp.meshgrid(e1, z2)
    quad = q[0, 0] * ee**2 + q[1, 1] * zz**2
    np.testing.assert_allclose(vdot, (-quad + 2 * p[0, 0] * 30000.0) / p[0, 0], rtol=1e-9)


def test_smaller_eps_has_larger_positive_region(model):
    frac = {}
    for eps in (15000.0, 60000.0):
        _, _, vdot = jarc.control.lyapunov_rate_grid(
            jarc.ARCGains(eps11=eps, eps12=eps), model, n=101
        )
        frac[eps] = float(jnp.mean(vdot > 0))
    print("fraction of grid with Vdot > 0:", frac)
    assert frac[15000.0] > frac[60000.0]


def test_grad_finite(model):
    def f(eps):
        _, _, vdot = jarc.control.lyapunov_rate_grid(
            jarc.ARCGains(eps11=eps, eps12=eps), model, n=11
        )
        return jnp.mean(vdot)

    assert np.isfinite(float(jax.grad(f)(jnp.array(15000.0))))


def test_bad_input(model):
    with pytest.raises(ValueError, match="n must"):
        jarc.control.lyapunov_rate_grid(jarc.ARCGains(), model, n=1)
    with pytest.raises(ValueError, match="e1_range"):
        jarc.control.lyapunov_rate_grid(jarc.ARCGains(), model, e1_range=(5.0, -5.0))


def test_plot(model):
    fig, ax = jarc.plots.plot_lyapunov_rate(jarc.ARCGains(), model, n=41)
    assert ax.get_xlabel().startswith("$e_1$")
    import matplotlib.pyplot as plt

    plt.close(fig)
