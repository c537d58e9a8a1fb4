"""Two independent implementations of jarc's default quarter-car closed loop, for the benchmark.

Both compute exactly what `jarc.simulate(QuarterCar(), OneStateARC.from_plant(...), gains,
SineRoad(), ...)` computes with the default `SensorChain.quarter_car()` and `CurrentDriver()`,
but without the engine's abstractions (no diffrax term, no solver object, no controller or
sensor modules, no per-sample dictionaries of signals):

- `fused_force_error`: flat `jax.numpy` code, one `lax.scan` over control samples whose body
  runs `substeps` hand-written RK4 steps of the 6 plant states and the 5 sensor lags; the plant,
  sensor, LQ, desired-force filter, one-state ARC, Eq. (3.9), DAC/saturation and the divergence
  guard are written out as scalar expressions. Written for one rollout; batch it with `jax.vmap`.
- `numpy_force_error`: the same closed loop vectorised over the batch with NumPy arrays of shape
  `(batch, state)` and a Python loop over time (samples and substeps).

Both return the force error $e_1 = F_a - F_d'$ (true actuator force) at every sample, which is
what `jarc.force_error(rollout)` gives. The plant, controller model and sensor/driver constants
are read from the jarc objects once, as Python floats (they are compile-time constants in the
jarc run too, since the benchmark closes over them); the gains are traced.
"""

from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np
import scipy.linalg


@dataclass(frozen=True)
class LoopConstants:
    """Every non-tunable number of the default closed loop, as Python floats/tuples."""

    # plant
    ms: float
    mus: float
    cs: float
    cus: float
    ks: float
    kus: float
    tau: float
    ap: float
    ksv: float
    ps: float
    k2: float
    d: float
    theta1: float
    k1: float
    k3: float
    # controller model
    k1c: float
    k2c: float
    k3c: float
    th_min: float
    th_max: float
    d_m: float
    # sensor / driver
    lag_w: float
    noise_std: tuple
    full_scale: tuple
    adc_bits: int
    dac_limit: float
    dac_bits: int
    sample_period: float

    @classmethod
    def from_jarc(cls, plant, controller, sensor, driver):
        f = float
        m = controller.model
        return cls(
            ms=f(plant.sprung_mass),
            mus=f(plant.unsprung_mass),
            cs=f(plant.suspension_damping),
            cus=f(plant.tyre_damping),
            ks=f(plant.suspension_stiffness),
            kus=f(plant.tyre_stiffness),
            tau=f(plant.servo_valve_time_constant),
            ap=f(plant.piston_area),
            ksv=f(plant.servo_valve_gain),
            ps=f(plant.supply_pressure),
            k2=f(plant.leakage_coefficient),
            d=f(plant.force_rate_disturbance),
            theta1=f(plant.theta1),
            k1=f(plant.k1),
            k3=f(plant.k3),
            k1c=f(m.k1),
            k2c=f(m.k2),
            k3c=f(m.k3),
            th_min=f(m.theta1_min),
            th_max=f(m.theta1_max),
            d_m=f(m.disturbance_bound),
            lag_w=2.0 * np.pi * f(sensor.lag_frequency),
            noise_std=tuple(float(v) for v in np.asarray(sensor.noise_std)),
            full_scale=tuple(float(v) for v in np.asarray(sensor.full_scale)),
            adc_bits=int(sensor.bits),
            dac_limit=f(driver.limit),
            dac_bits=int(driver.bits),
            sample_period=f(controller.sample_period),
        )


# ------------------------------------------------------------------------------------------------
# JAX, hand-fused
# ------------------------------------------------------------------------------------------------


@jax.custom_jvp
def _straight_through(hard, soft):
    return hard


@_straight_through.defjvp
def _straight_through_jvp(primals, tangents):
    return primals[0], tangents[1]


def _jnp_quantize(x, full_scale, bits):
    """Uniform quantiser over [-fs, fs], straight-through gradient inside the range (as jarc's)."""
    step = 2.0 * full_scale / (2**bits - 1)
    clipped = jnp.clip(x, -full_scale, full_scale)
    hard = -full_scale + jnp.round((clipped + full_scale) / step) * step
    return _straight_through(hard, clipped)


def _jnp_safe_sqrt(x):
    pos = x > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, x, 1.0)), 0.0)


def _filter_matrices_jnp(gains, sample_period):
    """Exact ZOH of the 2nd-order desired-force filter, once per rollout (gains are constant
    over a rollout)."""
    w = 2.0 * jnp.pi * gains.filter_frequency
    zeta = gains.filter_damping
    aug = (
        jnp.array([[0.0, 1.0, 0.0], [-(w**2), -2.0 * zeta * w, w**2], [0.0, 0.0, 0.0]])
        * sample_period
    )
    phi = jax.scipy.linalg.expm(aug)
    return phi[:2, :2], phi[:2, 2]


def fused_force_error(
    c: LoopConstants,
    gains,
    key,
    road_amplitude,
    road_frequency,
    *,
    num_samples: int,
    substeps: int = 10,
    noise: bool = True,
    quantize: bool = True,
    checkpoint: bool = False,
    unroll_substeps: int = 1,
):
    """Force error $e_1$ at each of `num_samples` samples for one rollout (hand-fused RK4).

    `noise` switches the sensor noise; `quantize` the 12-bit ADC and DAC together (off:
    saturation only, as `CurrentDriver(dac=False)`). `checkpoint` rematerialises each sample in
    the backward pass (as jarc's default); `unroll_substeps` is passed to the substep
    `fori_loop`."""
    ts_ = c.sample_period
    dt = ts_ / substeps
    half = 0.5 * dt
    h6 = dt / 6.0
    ts = jnp.arange(num_samples) * ts_
    tm = ts + 0.5 * ts_
    wr = 2 * jnp.pi * road_frequency
    vr_mid = road_amplitude * wr * jnp.cos(wr * tm)  # road velocity at the interval midpoint
    noise_key, _ = jax.random.split(key)
    if noise:
        nz = jax.random.normal(noise_key, (num_samples, 5)) * jnp.array(c.noise_std)
    else:
        nz = jnp.zeros((num_samples, 5))
    ad, bd = _filter_matrices_jnp(gains, ts_)
    k_lq = jnp.asarray(gains.lq_gain)
    fs = c.full_scale
    # The expressions below keep jarc's operation order (no algebraic pre-simplification), so
    # that with noise and quantisation off the three implementations agree to rounding.

    def vf(yp, z, cur, vr, n):
        x1, x2, x3, x4, f, sp = (yp[i] for i in range(6))
        spring = c.ks * x3
        damper = c.cs * (x4 - x2)
        tyre = c.kus * x1 + c.cus * (x2 - vr)
        wheel_acc = (spring + damper - tyre - f) / c.mus
        body_acc = (-spring - damper + f) / c.ms
        drop = c.ps - jnp.sign(sp) * f / c.ap
        flow = sp * _jnp_safe_sqrt(drop)
        f_rate = c.theta1 * (-c.k1 * (x4 - x2) - c.k2 * f + c.k3 * flow) + c.d
        sp_rate = (c.ksv * cur - sp) / c.tau
        dyp = jnp.stack([x2 - vr, wheel_acc, x4 - x2, body_acc, f_rate, sp_rate])
        # The 5 sensor lags are one vector expression (channels = plant states 0..4).
        return dyp, c.lag_w * ((yp[:5] + n) - z)

    def rk4(y, cur, vr, n):
        # y = (plant (6,), lags (5,)): whole-array stage updates, few wide XLA kernels.
        def add(a, k, h):
            return (a[0] + h * k[0], a[1] + h * k[1])

        k1 = vf(*y, cur, vr, n)
        k2 = vf(*add(y, k1, half), cur, vr, n)
        k3 = vf(*add(y, k2, half), cur, vr, n)
        k4 = vf(*add(y, k3, dt), cur, vr, n)
        return tuple(y[i] + h6 * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i]) for i in range(2))

    def measure(z):
        if quantize:
            return tuple(_jnp_quantize(z[i], fs[i], c.adc_bits) for i in range(5))
        return z

    def lq(m):
        return -(k_lq[0] * m[0] + k_lq[1] * m[1] + k_lq[2] * m[2] + k_lq[3] * m[3])

    def body(carry, inp):
        y, filt0, filt1, theta, alive = carry
        n, vr = inp
        m = measure(tuple(y[1][i] for i in range(5)))
        fd = lq(m)
        force = m[4]
        e1c = force - filt0
        phi1 = (filt1 - gains.p1 * e1c) / theta
        u1a = (c.k1c * (m[3] - m[1]) + c.k2c * force) / c.k3c + phi1 / c.k3c
        h1_sq = ((c.th_max - c.th_min) * phi1) ** 2
        eps11 = jnp.maximum(gains.eps11, 1e-9)
        eps12 = jnp.maximum(gains.eps12, 1e-9)
        rgain = (h1_sq / (4 * eps11) + c.d_m**2 / (4 * eps12)) / (c.k3c * c.th_min)
        u_d = u1a - rgain * e1c
        drop = c.ps - jnp.sign(u_d) * force / c.ap
        cur = u_d / (c.ksv * _jnp_safe_sqrt(jnp.maximum(drop, 0.01 * c.ps)))
        if quantize:  # 12-bit DAC over +-30 mA (includes the saturation)
            cur = _jnp_quantize(cur, c.dac_limit, c.dac_bits)
        else:  # saturation only
            cur = jnp.clip(cur, -c.dac_limit, c.dac_limit)
        nf0 = ad[0, 0] * filt0 + ad[0, 1] * filt1 + bd[0] * fd
        nf1 = ad[1, 0] * filt0 + ad[1, 1] * filt1 + bd[1] * fd
        ntheta = jnp.clip(theta + ts_ * (gains.adaptation_rate * phi1 * e1c), c.th_min, c.th_max)
        yn = jax.lax.fori_loop(
            0, substeps, lambda _, yy: rk4(yy, cur, vr, n), y, unroll=unroll_substeps
        )
        yp = yn[0]
        ok = (
            alive
            & jnp.isfinite(yp).all()
            & jnp.isfinite(yn[1]).all()
            & jnp.isfinite(jnp.stack([nf0, nf1, ntheta, cur])).all()
            & (jnp.abs(yp[4]) <= 2.0 * c.ap * c.ps)
            & (jnp.abs(yp[5]) <= 100.0 * c.ksv)
            & (jnp.abs(yp[2]) <= 10.0)
            & (jnp.abs(yp[0]) <= 10.0)
        )
        sel = lambda a, b: jnp.where(ok, a, b)  # noqa: E731
        new = (
            (sel(yn[0], y[0]), sel(yn[1], y[1])),
            sel(nf0, filt0),
            sel(nf1, filt1),
            sel(ntheta, theta),
            ok,
        )
        return new, y[0][4] - filt0

    zero = jnp.zeros(())
    y0 = (jnp.zeros(6), jnp.zeros(5))
    m0 = measure(tuple(y0[1][i] for i in range(5)))
    carry0 = (y0, lq(m0), zero, jnp.asarray(gains.theta1_hat0, dtype=zero.dtype), jnp.array(True))
    step = jax.checkpoint(body) if checkpoint else body
    _, e1 = jax.lax.scan(step, carry0, (nz, vr_mid))
    return e1


# ------------------------------------------------------------------------------------------------
# NumPy, vectorised over the batch
# ------------------------------------------------------------------------------------------------


def _np_quantize(x, full_scale, bits):
    step = 2.0 * full_scale / (2**bits - 1)
    clipped = np.clip(x, -full_scale, full_scale)
    return -full_scale + np.round((clipped + full_scale) / step) * step


def _np_safe_sqrt(x):
    return np.sqrt(np.maximum(x, 0.0))


def numpy_force_error(
    c: LoopConstants,
    gains,
    noise_samples,
    road_amplitude,
    road_frequency,
    *,
    num_samples: int,
    substeps: int = 10,
    quantize: bool = True,
):
    """Force error, shape `(batch, num_samples)`. `noise_samples`: `(batch, num_samples, 5)`
    (already scaled by the noise std; pass zeros for no noise)."""
    noise_samples = np.asarray(noise_samples, dtype=np.float64)
    batch = noise_samples.shape[0]
    ts_ = c.sample_period
    dt = ts_ / substeps
    half = 0.5 * dt
    h6 = dt / 6.0
    wr = 2 * np.pi * road_frequency
    tm = np.arange(num_samples) * ts_ + 0.5 * ts_
    vr_mid = road_amplitude * wr * np.cos(wr * tm)
    w = 2.0 * np.pi * float(gains.filter_frequency)
    zeta = float(gains.filter_damping)
    aug = np.array([[0.0, 1.0, 0.0], [-(w**2), -2.0 * zeta * w, w**2], [0.0, 0.0, 0.0]]) * ts_
    phi = scipy.linalg.expm(aug)
    ad, bd = phi[:2, :2], phi[:2, 2]
    k_lq = np.asarray(gains.lq_gain, dtype=np.float64)
    fs = np.array(c.full_scale)
    p1, gamma = float(gains.p1), float(gains.adaptation_rate)
    eps11, eps12 = max(float(gains.eps11), 1e-9), max(float(gains.eps12), 1e-9)
    rg_const = c.d_m**2 / (4 * eps12)
    rg_den = c.k3c * c.th_min

    def vf(y, cur, vr, n):
        x1, x2, x3, x4, f, sp = (y[:, i] for i in range(6))
        out = np.empty_like(y)
        spring = c.ks * x3
        damper = c.cs * (x4 - x2)
        tyre = c.kus * x1 + c.cus * (x2 - vr)
        out[:, 0] = x2 - vr
        out[:, 1] = (spring + damper - tyre - f) / c.mus
        out[:, 2] = x4 - x2
        out[:, 3] = (-spring - damper + f) / c.ms
        flow = sp * _np_safe_sqrt(c.ps - np.sign(sp) * f / c.ap)
        out[:, 4] = c.theta1 * (-c.k1 * (x4 - x2) - c.k2 * f + c.k3 * flow) + c.d
        out[:, 5] = (c.ksv * cur - sp) / c.tau
        out[:, 6:] = c.lag_w * ((y[:, :5] + n) - y[:, 6:])
        return out

    y = np.zeros((batch, 11))
    alive = np.ones(batch, dtype=bool)
    m = _np_quantize(y[:, 6:], fs, c.adc_bits) if quantize else y[:, 6:].copy()
    filt = np.zeros((batch, 2))
    filt[:, 0] = -(m[:, :4] @ k_lq)
    theta = np.full(batch, float(gains.theta1_hat0))
    e1_out = np.empty((batch, num_samples))
    for k in range(num_samples):
        n = noise_samples[:, k, :]
        vr = vr_mid[k]
        m = _np_quantize(y[:, 6:], fs, c.adc_bits) if quantize else y[:, 6:]
        fd = -(m[:, :4] @ k_lq)
        force = m[:, 4]
        e1c = force - filt[:, 0]
        phi1 = (filt[:, 1] - p1 * e1c) / theta
        u1a = (c.k1c * (m[:, 3] - m[:, 1]) + c.k2c * force) / c.k3c + phi1 / c.k3c
        h1_sq = ((c.th_max - c.th_min) * phi1) ** 2
        u_d = u1a - ((h1_sq / (4 * eps11) + rg_const) / rg_den) * e1c
        drop = c.ps - np.sign(u_d) * force / c.ap
        cur = u_d / (c.ksv * np.sqrt(np.maximum(drop, 0.01 * c.ps)))
        if quantize:
            cur = _np_quantize(cur, c.dac_limit, c.dac_bits)
        else:
            cur = np.clip(cur, -c.dac_limit, c.dac_limit)
        nfilt = filt @ ad.T + np.outer(fd, bd)
        ntheta = np.clip(theta + ts_ * (gamma * phi1 * e1c), c.th_min, c.th_max)
        e1_out[:, k] = y[:, 4] - filt[:, 0]
        yn = y
        for _ in range(substeps):
            k1 = vf(yn, cur, vr, n)
            k2 = vf(yn + half * k1, cur, vr, n)
            k3 = vf(yn + half * k2, cur, vr, n)
            k4 = vf(yn + dt * k3, cur, vr, n)
            yn = yn + h6 * (k1 + 2.0 * (k2 + k3) + k4)
        ok = (
            alive
            & np.isfinite(yn).all(axis=1)
            & np.isfinite(nfilt).all(axis=1)
            & np.isfinite(ntheta)
            & np.isfinite(cur)
            & (np.abs(yn[:, 4]) <= 2.0 * c.ap * c.ps)
            & (np.abs(yn[:, 5]) <= 100.0 * c.ksv)
            & (np.abs(yn[:, 2]) <= 10.0)
            & (np.abs(yn[:, 0]) <= 10.0)
        )
        y = np.where(ok[:, None], yn, y)
        filt = np.where(ok[:, None], nfilt, filt)
        theta = np.where(ok, ntheta, theta)
        alive = ok
    return e1_out
