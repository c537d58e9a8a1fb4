"""The tabulated road and the spectral ISO 8608 road (`jarc.signals.iso8608_road`).

PSD check: class C at 20 m/s, 4 km of road (200 s) on a 1.25 ms grid (`sample_period=2.5e-3`,
so 0.025 m apart, as the sum-of-sines check in test_lq_roads_filters.py); Welch (Hann, 400 m
segments, no detrending), band-averaged PSD in the octave bands from 0.2 to 6.4 cycles/m
against the class's analytic band average. Measured ratios 1.020, 1.002, 1.007, 0.999, 1.000
(key 0; keys 1-4: 0.98-1.04; target within 10%).
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.signal

import jarc


G0_C = jarc.signals.ISO8608_CLASSES["C"]  # m^3 at n0 = 0.1 cycles/m


def _road(key=jax.random.key(0), roughness=G0_C, speed=20.0, horizon=1.0, sample_period=5e-4):
    return jarc.signals.iso8608_road(
        key, roughness=roughness, speed=speed, horizon=horizon, sample_period=sample_period
    )


def _band_average_class(lo, hi, g0=G0_C, n0=0.1):
    """(1/(hi-lo)) * integral_lo^hi g0 (n/n0)^-2 dn."""
    return g0 * n0**2 * (1.0 / lo - 1.0 / hi) / (hi - lo)


# --- (a) the PSD --------------------------------------------------------------------------------


def test_spectral_psd_matches_class():
    speed, sample_period, length = 20.0, 2.5e-3, 4000.0
    road = jax.jit(
        lambda key: _road(key, speed=speed, horizon=length / speed, sample_period=sample_period)
    )(jax.random.key(0))
    dx = speed * float(road.step)  # m between table points
    assert dx == pytest.approx(0.025)
    n, psd = scipy.signal.welch(
        np.asarray(road.displacements),
        fs=1.0 / dx,
        window="hann",
        nperseg=int(round(400.0 / dx)),
        detrend=False,
    )
    dn = n[1] - n[0]
    ratios = {}
    for lo in (0.2, 0.4, 0.8, 1.6, 3.2):
        hi = 2 * lo
        band = (n >= lo) & (n < hi)
        ratios[(lo, hi)] = np.sum(psd[band]) * dn / (hi - lo) / _band_average_class(lo, hi)
    print(f"\nspectral ISO 8608 C, band-averaged PSD / class: {ratios}")
    for band, ratio in ratios.items():
        assert abs(ratio - 1.0) <= 0.10, (band, ratio)


def test_spectral_variances_match_band_on_a_short_horizon():
    """On a 1 s horizon most of the displacement variance lies below the fine FFT's bins (the
    long-period low band): the ensemble variances of displacement and velocity are the band's,
    G_d(n0) n0^2 (1/n_min - 1/n_max) and (2 pi v)^2 G_d(n0) n0^2 (n_max - n_min). 1024 members:
    the displacement's standard error is 2.5%; measured 0.996 and 1.000 (0.3-2.7% off over four
    seeds of 2048 members)."""
    speed = 20.0
    keys = jax.random.split(jax.random.key(3), 1024)
    roads = jax.jit(jax.vmap(lambda k: _road(k, speed=speed)))(keys)
    variance_x = G0_C * 0.1**2 * (1 / 0.01 - 1 / 10.0)
    variance_v = (2 * np.pi * speed) ** 2 * G0_C * 0.1**2 * (10.0 - 0.01)
    ratio_x = float(jnp.mean(roads.displacements**2)) / variance_x
    ratio_v = float(jnp.mean(roads.velocities**2)) / variance_v
    print(f"\nensemble variance / band: displacement {ratio_x:.4f}, velocity {ratio_v:.4f}")
    assert abs(ratio_x - 1.0) <= 0.10
    assert abs(ratio_v - 1.0) <= 0.02


# --- (b) velocity is the displacement's derivative ---------------------------------------------


def test_spectral_velocity_is_derivative_of_displacement():
    """Fourth-order central differences of the table on a 50 us grid (`sample_period=1e-4`):
    error ~ (2 pi f h)^4 / 30 = 5e-7 of the top (200 Hz) component; measured 1.4e-7 of max |v|
    (keys 1-3: 1.4-1.9e-7), tolerance 1e-6."""
    road = _road(jax.random.key(1), sample_period=1e-4)
    x, v, h = np.asarray(road.displacements), np.asarray(road.velocities), float(road.step)
    fd = (-x[4:] + 8 * x[3:-1] - 8 * x[1:-3] + x[:-4]) / (12 * h)
    error = np.max(np.abs(fd - v[2:-2])) / np.max(np.abs(v))
    print(f"\nmax |FD - v| / max |v| = {error:.2e}")
    assert error <= 1e-6


# --- (c) batching, scaling, no retracing --------------------------------------------------------


def test_spectral_vmap_over_roughness_speed_key():
    keys = jax.random.split(jax.random.key(2), 3)
    roughness = jnp.array([jarc.signals.ISO8608_CLASSES[c] for c in "BCD"])
    speeds = jnp.array([10.0, 20.0, 30.0])
    batch = jax.jit(jax.vmap(lambda k, g, s: _road(k, roughness=g, speed=s)))(
        keys, roughness, speeds
    )
    assert batch.displacements.shape == (3, 2001 * 2 - 1)
    for i in range(3):
        one = _road(keys[i], roughness=roughness[i], speed=speeds[i])
        scale = float(jnp.max(jnp.abs(one.displacements)))
        np.testing.assert_allclose(batch.displacements[i], one.displacements, atol=1e-12 * scale)
        scale = float(jnp.max(jnp.abs(one.velocities)))
        np.testing.assert_allclose(batch.velocities[i], one.velocities, atol=1e-12 * scale)


def test_spectral_roughness_scales_amplitude_and_does_not_retrace():
    @jax.jit
    @eqx.debug.assert_max_traces(max_traces=1)
    def draw(roughness, speed):
        return _road(jax.random.key(4), roughness=roughness, speed=speed)

    c = draw(G0_C, 20.0)
    d = draw(4 * G0_C, 20.0)  # roughness x4 (one class up): displacement x2
    scale = float(jnp.max(jnp.abs(c.displacements)))
    np.testing.assert_allclose(d.displacements, 2 * c.displacements, rtol=0, atol=1e-13 * scale)
    draw(G0_C, 25.0)  # a new speed: same program
    grads = jax.grad(lambda g, s: jnp.mean(draw(g, s).displacements ** 2), argnums=(0, 1))(
        G0_C, 20.0
    )
    assert all(np.isfinite(float(g)) for g in grads)


# --- (d) keys -----------------------------------------------------------------------------------


def test_spectral_same_key_same_bits():
    a, b = _road(jax.random.key(5)), _road(jax.random.key(5))
    c = _road(jax.random.key(6))
    assert np.array_equal(a.displacements, b.displacements)
    assert np.array_equal(a.velocities, b.velocities)
    assert not np.allclose(a.displacements, c.displacements)
    assert not np.allclose(a.velocities, c.velocities)


# --- (e) the tabulated road ---------------------------------------------------------------------


def _table():
    rng = np.random.default_rng(0)
    return jarc.signals.TabulatedRoad(
        start=0.5, step=0.25, displacements=rng.normal(size=9), velocities=rng.normal(size=9)
    )


def test_tabulated_road_exact_on_grid_linear_between():
    road = _table()
    grid = 0.5 + 0.25 * np.arange(9)  # exact binary fractions
    assert np.array_equal(road.displacement(jnp.asarray(grid)), road.displacements)
    assert np.array_equal(road.velocity(jnp.asarray(grid)), road.velocities)
    t = np.random.default_rng(1).uniform(0.5, 2.5, size=101)
    for method, table in (
        (road.displacement, road.displacements),
        (road.velocity, road.velocities),
    ):
        np.testing.assert_allclose(method(jnp.asarray(t)), np.interp(t, grid, table), rtol=1e-13)
    midpoints = 0.5 * (grid[1:] + grid[:-1])
    np.testing.assert_allclose(
        road.displacement(jnp.asarray(midpoints)),
        0.5 * (road.displacements[1:] + road.displacements[:-1]),
        rtol=1e-14,
    )
    # outside the table: the end entries
    ends = road.inputs(jnp.array([0.0, 3.0]))
    np.testing.assert_array_equal(ends[0], [road.displacements[0], road.velocities[0]])
    np.testing.assert_array_equal(ends[1], [road.displacements[-1], road.velocities[-1]])
    # shape contract: any leading axes of t, the [x_r, v_r] pair last
    assert road.inputs(jnp.zeros((2, 3))).shape == (2, 3, 2)


def test_tabulated_road_vmaps_over_tables():
    roads = jax.vmap(
        lambda s: eqx.tree_at(lambda r: r.displacements, _table(), s * _table().displacements)
    )(jnp.array([1.0, 2.0]))
    t = jnp.array([0.6, 1.3])
    out = jax.vmap(lambda r: r.displacement(t))(roads)
    np.testing.assert_allclose(out[1], 2 * out[0], rtol=1e-14)


# --- (f) in the engine --------------------------------------------------------------------------


def test_engine_spectral_road_agrees_with_sum_of_sines_statistically():
    """Suspension travel RMS over 16 members of each road kind (class C, 20 m/s, 1 s): different
    realisations, so equal only statistically; measured ratio 0.94 (within a factor 1.5)."""
    plant = jarc.QuarterCar()
    controller = jarc.OneStateARC.from_plant(plant)
    gains = controller.default_gains()
    horizon, speed = 1.0, 20.0

    def travel(road, key):
        rollout = jarc.simulate(plant, controller, gains, road, horizon=horizon, key=key)
        return jarc.quarter_car_metrics(rollout)["suspension_travel_rms"], rollout.ok, rollout

    jarc.validate(plant, controller, gains, _road(horizon=horizon))

    @jax.jit
    @jax.vmap
    def spectral(key):
        road_key, key = jax.random.split(key)
        road = jarc.signals.iso8608_road(
            road_key,
            roughness=G0_C,
            speed=speed,
            horizon=horizon,
            sample_period=controller.sample_period,
        )
        rms, ok, rollout = travel(road, key)
        # the engine reads table entries: t_k is grid point 2k
        return rms, ok, jnp.max(jnp.abs(rollout.exogenous[:, 0] - road.displacements[:-1:2]))

    @jax.jit
    @jax.vmap
    def sum_of_sines(key):
        road_key, key = jax.random.split(key)
        road = jarc.ISO8608Road.from_class("C", speed=speed, key=road_key)
        rms, ok, _ = travel(road, key)
        return rms, ok

    keys = jax.random.split(jax.random.key(7), 16)
    rms_spectral, ok_spectral, lookup_error = spectral(keys)
    rms_sines, ok_sines = sum_of_sines(keys)
    assert bool(jnp.all(ok_spectral)) and bool(jnp.all(ok_sines))
    assert float(jnp.max(lookup_error)) <= 1e-15
    ratio = float(jnp.sqrt(jnp.mean(rms_spectral**2) / jnp.mean(rms_sines**2)))
    print(f"\nsuspension travel RMS, spectral / sum of sines = {ratio:.3f}")
    assert 1 / 1.5 <= ratio <= 1.5


# --- (g) bad input ------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "override, words",
    [
        ({"roughness": -1e-6}, ["iso8608_road.roughness", "-1e-06", "m^3"]),
        ({"roughness": 0.0}, ["iso8608_road.roughness", "0.0", "m^3"]),
        ({"speed": 0.0}, ["iso8608_road.speed", "0.0", "m/s"]),
        ({"speed": -20.0}, ["iso8608_road.speed", "-20.0", "m/s"]),
        ({"horizon": 0.0}, ["iso8608_road.horizon", "0.0", "s"]),
        ({"sample_period": -5e-4}, ["iso8608_road.sample_period", "-0.0005", "s"]),
        ({"speed": float("nan")}, ["iso8608_road.speed", "nan", "m/s"]),
    ],
)
def test_spectral_bad_input_names_field_value_unit(override, words):
    kwargs = dict(roughness=G0_C, speed=20.0, horizon=1.0, sample_period=5e-4) | override
    with pytest.raises(ValueError) as info:
        jarc.signals.iso8608_road(jax.random.key(0), **kwargs)
    for word in words:
        assert word in str(info.value), (word, str(info.value))


@pytest.mark.parametrize(
    "override, words",
    [
        ({"step": 0.0}, ["TabulatedRoad.step", "0.0", "s"]),
        ({"start": float("inf")}, ["TabulatedRoad.start", "inf", "s"]),
        ({"displacements": np.array([0.0, np.nan])}, ["TabulatedRoad.displacements", "nan", "m"]),
        ({"velocities": np.array([0.0, np.inf])}, ["TabulatedRoad.velocities", "inf", "m/s"]),
        ({"velocities": np.zeros(3)}, ["TabulatedRoad.velocities", "(2,)", "(3,)"]),
    ],
)
def test_tabulated_bad_input_names_field_value_unit(override, words):
    fields = dict(start=0.0, step=0.25, displacements=np.zeros(2), velocities=np.zeros(2))
    road = jarc.signals.TabulatedRoad(**(fields | override))
    with pytest.raises(ValueError) as info:
        road.validate()
    for word in words:
        assert word in str(info.value), (word, str(info.value))
