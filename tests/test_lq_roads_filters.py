"""LQR gain, road models, discrete filters and the hardware blocks against scipy / python-control.

ISO 8608 PSD check: class C, 20 m/s, 400 waves over 0.01-10 cycles/m (the defaults); a 4 km
profile sampled every 0.025 m; Welch (Hann, 400 m segments, 0.0025 cycles/m resolution, 10x finer
than the 0.025 cycles/m wave spacing). Band-averaged PSD in the octave bands [0.2, 0.4], [0.4, 0.8],
[0.8, 1.6], [1.6, 3.2], [3.2, 6.4] cycles/m against the band average of
G_d(n) = G_d(n0)(n/n0)^-2: measured ratios 0.956, 0.975, 0.985, 0.992, 0.996 (target within 10%).
The low band reads low because its 8 waves' cells span [0.21, 0.41], not [0.2, 0.4].
"""

import control
import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg
import scipy.signal

import jarc


# --- LQR --------------------------------------------------------------------------------------


def _passive_a_b():
    a, b = jarc.QuarterCar().passive_matrices()
    return np.asarray(a), np.asarray(b)[:, :1]  # F_a column of B1


def _random_spd(n, seed):
    m = np.random.default_rng(seed).normal(size=(n, n))
    return m @ m.T + n * np.eye(n)


@pytest.mark.parametrize(
    "q, r",
    [
        (np.diag([1e6, 1e2, 1e6, 1e3]), np.array([[1e-4]])),
        (np.diag([1e8, 1.0, 1e4, 1e5]), np.array([[1e-2]])),
        (_random_spd(4, 0) * 1e3, np.array([[1e-5]])),
    ],
)
def test_lqr_gain_matches_control_and_scipy(q, r):
    a, b = _passive_a_b()
    k, p = jarc.control.lqr_gain(jnp.asarray(a), jnp.asarray(b), jnp.asarray(q), jnp.asarray(r))
    k, p = np.asarray(k), np.asarray(p)
    k_ctrl, p_ctrl, _ = control.lqr(a, b, q, r)
    p_are = scipy.linalg.solve_continuous_are(a, b, q, r)
    k_are = np.linalg.solve(r, b.T @ p_are)
    np.testing.assert_allclose(k, np.asarray(k_ctrl), rtol=1e-8)
    np.testing.assert_allclose(k, k_are, rtol=1e-8)
    np.testing.assert_allclose(p, p_are, rtol=1e-8, atol=1e-8 * np.max(np.abs(p_are)))
    assert np.all(np.linalg.eigvals(a - b @ k).real < 0)


# --- roads ------------------------------------------------------------------------------------


G0_C = jarc.signals.ISO8608_CLASSES["C"]  # m^3 at n0 = 0.1 cycles/m


def _band_average_class(lo, hi, g0=G0_C, n0=0.1):
    """(1/(hi-lo)) * integral_lo^hi g0 (n/n0)^-2 dn."""
    return g0 * n0**2 * (1.0 / lo - 1.0 / hi) / (hi - lo)


def test_iso8608_psd_matches_class():
    speed, dx, length = 20.0, 0.025, 4000.0
    road = jarc.ISO8608Road.from_class("C", speed=speed, key=jax.random.key(0))
    distance = np.arange(0.0, length, dx)
    profile = jax.jit(lambda t: jax.lax.map(road.displacement, t.reshape(-1, 2000)).reshape(-1))
    disp = np.asarray(profile(jnp.asarray(distance / speed)))
    n, psd = scipy.signal.welch(
        disp, fs=1.0 / dx, window="hann", nperseg=int(400.0 / dx), detrend=False
    )
    dn = n[1] - n[0]
    ratios = {}
    for lo in (0.2, 0.4, 0.8, 1.6, 3.2):
        hi = 2 * lo
        band = (n >= lo) & (n < hi)
        estimate = np.sum(psd[band]) * dn / (hi - lo)
        ratios[(lo, hi)] = estimate / _band_average_class(lo, hi)
    print(f"\nISO 8608 C, band-averaged PSD / class: {ratios}")
    for band, ratio in ratios.items():
        assert abs(ratio - 1.0) <= 0.10, (band, ratio)


def test_iso8608_keys():
    t = jnp.linspace(0.0, 2.0, 501)
    a = jarc.ISO8608Road.from_class("C", key=jax.random.key(1))
    b = jarc.ISO8608Road.from_class("C", key=jax.random.key(1))
    c = jarc.ISO8608Road.from_class("C", key=jax.random.key(2))
    assert np.array_equal(np.asarray(a.displacement(t)), np.asarray(b.displacement(t)))
    assert not np.allclose(np.asarray(a.displacement(t)), np.asarray(c.displacement(t)))
    # a rougher class scales the amplitudes by 2 per class (PSD x 4)
    d = jarc.ISO8608Road.from_class("D", key=jax.random.key(1))
    np.testing.assert_allclose(np.asarray(d.amplitudes), 2 * np.asarray(a.amplitudes), rtol=1e-12)


@pytest.mark.parametrize(
    "road, t",
    [
        (jarc.SineRoad(), np.linspace(0.0, 1.0, 97)),
        (jarc.SineRoad(amplitude=0.03, frequency=2.3, phase=0.7), np.linspace(0.0, 1.0, 97)),
        # inside the bump and on the flat road either side (edges excluded: acceleration jumps)
        (
            jarc.signals.BumpRoad(),
            np.concatenate([np.linspace(0.505, 0.595, 37), [0.2, 0.45, 0.7]]),
        ),
        (jarc.ISO8608Road.from_class("C", key=jax.random.key(0)), np.linspace(0.0, 1.0, 53)),
    ],
)
def test_road_velocity_is_derivative_of_displacement(road, t):
    h = 1e-6
    t = jnp.asarray(t)
    fd = (road.displacement(t + h) - road.displacement(t - h)) / (2 * h)
    v = road.velocity(t)
    scale = float(jnp.max(jnp.abs(v)))
    assert scale > 0
    np.testing.assert_allclose(np.asarray(v), np.asarray(fd), rtol=0, atol=1e-6 * scale)


# --- filters ----------------------------------------------------------------------------------


@pytest.mark.parametrize("order", [1, 2, 3])
def test_sos_filter_equals_scipy_sosfilt(order):
    sos = jarc.control.design_bandpass(70.0, 150.0, 1000.0, order=order)
    np.testing.assert_allclose(
        sos, scipy.signal.butter(order, [70, 150], "bandpass", fs=1000, output="sos")
    )
    x = np.random.default_rng(order).normal(size=2000)
    y = np.asarray(jarc.control.sos_filter(jnp.asarray(sos), jnp.asarray(x)))
    np.testing.assert_allclose(y, scipy.signal.sosfilt(sos, x), rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize(
    "low, high, fs, words",
    [
        (150.0, 70.0, 1000.0, ["low", "high", "150.0", "70.0", "Hz"]),
        (100.0, 100.0, 1000.0, ["low", "high", "100.0", "Hz"]),
        (70.0, 600.0, 1000.0, ["high", "600.0", "Hz", "Nyquist"]),
        (70.0, 500.0, 1000.0, ["high", "500.0", "Hz", "Nyquist"]),
    ],
)
def test_design_bandpass_rejects_bad_bands(low, high, fs, words):
    with pytest.raises(ValueError) as err:
        jarc.control.design_bandpass(low, high, fs)
    for w in words:
        assert w in str(err.value), str(err.value)


@pytest.mark.parametrize("window", [2, 5, 20])
def test_rolling_std_equals_numpy_population_std(window):
    x = np.random.default_rng(window).normal(size=300) * 3.0 + 1.0
    got = np.asarray(jarc.control.rolling_std(jnp.asarray(x), window))
    want = np.array([np.std(x[max(0, k - window + 1) : k + 1]) for k in range(len(x))])
    np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize(
    "corner, damping, sample_period",
    [(30.0, 2**-0.5, 5e-4), (30.0, 2**-0.5, 1e-3), (12.0, 0.3, 2e-4)],
)
def test_desired_force_filter_is_zoh_of_second_order_low_pass(corner, damping, sample_period):
    w = 2 * np.pi * corner
    a = np.array([[0.0, 1.0], [-(w**2), -2 * damping * w]])
    b = np.array([[0.0], [w**2]])
    ad_ref, bd_ref, *_ = scipy.signal.cont2discrete(
        (a, b, np.eye(2), np.zeros((2, 1))), sample_period, method="zoh"
    )
    filt = jarc.control.DesiredForceFilter(sample_period)
    ad, bd = filt.matrices(corner, damping)
    np.testing.assert_allclose(np.asarray(ad), ad_ref, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(np.asarray(bd), bd_ref, rtol=1e-12, atol=1e-14)
    state = jnp.array([120.0, -3e3])
    new = filt.update(state, 500.0, corner, damping)
    np.testing.assert_allclose(
        np.asarray(new), ad_ref @ np.asarray(state) + bd_ref[:, 0] * 500.0, rtol=1e-12
    )
    # unit DC gain: a held input is reached with zero rate
    s = jax.lax.fori_loop(
        0, int(2.0 / sample_period), lambda i, s: filt.update(s, 1.0, corner, damping), jnp.zeros(2)
    )
    np.testing.assert_allclose(np.asarray(s), [1.0, 0.0], atol=1e-9)


# --- hardware ---------------------------------------------------------------------------------


@pytest.mark.parametrize("dac", [True, False])
def test_current_driver_saturates_at_30_ma(dac):
    driver = jarc.CurrentDriver(dac=dac)
    assert float(driver.limit) == 0.030
    out = np.asarray(driver(jnp.array([0.1, -0.1, 0.03, -0.5, 1e9, 0.0123])))
    np.testing.assert_allclose(out[:5], [0.03, -0.03, 0.03, -0.03, 0.03], rtol=1e-12)
    step = 2 * 0.03 / 4095
    assert abs(out[5] - 0.0123) <= (0.5 * step * (1 + 1e-9) if dac else 0.0)
    if dac:
        k = (out - (-0.03)) / step
        np.testing.assert_allclose(k, np.round(k), atol=1e-6)
    # gradient: straight-through (1) inside the range, zero when saturated
    grad = jax.vmap(jax.grad(lambda i: driver(i[None])[0]))(jnp.array([0.01, -0.02, 0.05, -0.05]))
    np.testing.assert_allclose(np.asarray(grad), [1.0, 1.0, 0.0, 0.0])
    # unlimited driver passes everything
    free = jarc.CurrentDriver(saturate=False, dac=False)
    assert float(free(jnp.array([5.0]))[0]) == 5.0


def test_sensor_chain_quantisation_step():
    sensor = jarc.SensorChain.quarter_car(lag=False, noise=False)
    full_scale = np.asarray(sensor.full_scale)
    step = 2 * full_scale / (2**12 - 1)
    np.testing.assert_allclose(step[4], 2.442, atol=5e-4)  # F_a LSB: 10 kN / 4095
    rng = np.random.default_rng(0)
    for _ in range(50):
        y = np.concatenate(
            [rng.uniform(-1.2, 1.2, 4) * full_scale[:4], [rng.uniform(-6e3, 6e3)], [0.0]]
        )
        m = np.asarray(sensor.sample(jnp.asarray(y), jnp.zeros(0), jnp.zeros(5)))
        clipped = np.clip(y[:5], -full_scale, full_scale)
        assert np.all(np.abs(m - clipped) <= 0.5 * step * (1 + 1e-9))
        k = (m + full_scale) / step
        np.testing.assert_allclose(k, np.round(k), atol=1e-6)
        assert np.all(np.abs(m) <= full_scale * (1 + 1e-12))
    # two forces one LSB apart map to adjacent codes
    a = sensor.sample(jnp.array([0, 0, 0, 0, 100.0, 0]), jnp.zeros(0), jnp.zeros(5))[4]
    b = sensor.sample(jnp.array([0, 0, 0, 0, 100.0 + step[4], 0]), jnp.zeros(0), jnp.zeros(5))[4]
    np.testing.assert_allclose(float(b - a), step[4], rtol=1e-9)
    # quantisation off: exact
    exact = jarc.SensorChain.quarter_car(lag=False, noise=False, quantize=False)
    y = jnp.array([0.0123, -0.456, 0.00789, 1.23, 1234.567, 0.0])
    np.testing.assert_array_equal(np.asarray(exact.sample(y, jnp.zeros(0), jnp.zeros(5))), y[:5])


@pytest.mark.parametrize("n", [1, 63, 64, 65, 1000])
@pytest.mark.parametrize("block", [1, 7, 64])
def test_sos_filter_blocks_equal_scipy_sosfilt_at_any_length(n, block):
    sos = jarc.control.design_bandpass(70.0, 150.0, 2000.0, order=2)
    x = np.random.default_rng(n).normal(size=(3, n))  # a batch axis before time
    y = np.asarray(jarc.control.sos_filter(jnp.asarray(sos), jnp.asarray(x), block=block))
    want = scipy.signal.sosfilt(sos, x, axis=-1)
    np.testing.assert_allclose(y, want, rtol=1e-10, atol=1e-12 * np.max(np.abs(want)))
    batched = jax.vmap(lambda row: jarc.control.sos_filter(jnp.asarray(sos), row, block=block))
    np.testing.assert_allclose(np.asarray(batched(jnp.asarray(x))), y, rtol=1e-12, atol=1e-14)


def test_sos_filter_rejects_a_bad_block():
    sos = jarc.control.design_bandpass(70.0, 150.0, 2000.0)
    with pytest.raises(ValueError, match="block must be an integer >= 1, got 0 samples"):
        jarc.control.sos_filter(jnp.asarray(sos), jnp.zeros(10), block=0)


def test_sos_filter_with_traced_coefficients_equals_scipy():
    sos = jarc.control.design_bandpass(70.0, 150.0, 1000.0, order=2)
    x = np.random.default_rng(5).normal(size=500)
    y = jax.jit(lambda s, v: jarc.control.sos_filter(s, v, block=16))(jnp.asarray(sos), x)
    np.testing.assert_allclose(np.asarray(y), scipy.signal.sosfilt(sos, x), rtol=1e-10, atol=1e-12)
