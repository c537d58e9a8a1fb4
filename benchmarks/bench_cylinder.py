"""Cylinder closed-loop throughput: `jarc.simulate` against a hand-fused RK4 `lax.scan` (a script).

Usage: `.venv/bin/python benchmarks/bench_cylinder.py [--horizon 1.0] [--batches 1 64 256]
[--cpu-cores N]`.

Both run the same closed loop: the true plant with the load F(t) (`docs/models/cylinder.md#12-parameters`), the time-triggered
cylinder ARC (Exp. 2 gains, tamed Gamma) at 1 kHz, ideal sensors, +-10 V saturation, RK4 at
0.1 ms. The reference loop inlines RK4 on `plant.vector_field` and calls `CylinderARC.step`
directly (no engine, no sensor chain, no failure flags, no checkpoint). It first checks that
both compute the same tracking error, then prints control steps per second at each batch size
(vmapped over the gain K3) and the ratio, measured in the same run; then the gradient of the
mean squared tracking error with `jarc.DiscreteAdjoint()` (the default) and
`jarc.AutodiffAdjoint()`.
"""

import argparse
import time

import jax


jax.config.update("jax_enable_x64", True)

import equinox as eqx  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import jarc  # noqa: E402
from jarc.signals import LoadForce  # noqa: E402
from jarc.studies.cylinder import initial_state, make_driver, make_reference  # noqa: E402


def build(horizon):
    plant = jarc.SingleRodCylinder.true_plant()
    ref, load = make_reference(2), LoadForce()
    ctrl = jarc.CylinderARC()
    gains = jarc.CylinderARCGains.exp2("tamed")
    y0 = initial_state(plant, ref, load)
    n, substeps = int(round(horizon / ctrl.sample_period)), 10
    ts = ctrl.sample_period
    h = ts / substeps

    def engine(k3, adjoint=None):
        g = eqx.tree_at(lambda x: x.K3, gains, k3)
        r = jarc.simulate(
            plant,
            ctrl,
            g,
            load,
            horizon=horizon,
            key=jax.random.key(0),
            sensor=jarc.SensorChain.ideal((0, 1, 2, 3)),
            driver=make_driver(),
            reference=ref,
            y0=y0,
            integrator=jarc.FixedStep(substeps=substeps),
            validate=False,
            adjoint=adjoint,
        )
        return r.states[:, 0] - ref(r.ts)[0]

    def fused(k3):
        g = eqx.tree_at(lambda x: x.K3, gains, k3)
        times = jnp.arange(n) * ts
        refs = ref(times)
        force = load.inputs(times + 0.5 * ts)
        state0 = ctrl.init(g, y0, tuple(r[0] for r in refs))

        def sample(carry, x):
            y, state = carry
            r_k, f_k, t_k = x
            command, state, _ = ctrl.step(g, state, y, r_k, None)
            u = jnp.concatenate([jnp.clip(command, -10.0, 10.0), f_k])

            # the plant's leakage ripple is time-varying: keep t exact per substep
            def sub(yy, i):
                t = t_k + i * h
                fv = lambda z, tt: plant.vector_field(tt, z, u)
                a = fv(yy, t)
                b = fv(yy + 0.5 * h * a, t + 0.5 * h)
                c = fv(yy + 0.5 * h * b, t + 0.5 * h)
                d = fv(yy + h * c, t + h)
                return yy + h / 6.0 * (a + 2 * b + 2 * c + d), None

            y_new, _ = jax.lax.scan(sub, y, jnp.arange(substeps))
            return (y_new, state), y[0] - r_k[0]

        _, z1 = jax.lax.scan(sample, (y0, state0), (refs, force, times))
        return z1

    return engine, fused, n


def timed(fn, arg, repeats=3):
    jax.block_until_ready(fn(arg))  # compile
    best = np.inf
    for _ in range(repeats):
        start = time.perf_counter()
        jax.block_until_ready(fn(arg))
        best = min(best, time.perf_counter() - start)
    return best


def main():
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--horizon", type=float, default=1.0)
    parser.add_argument("--batches", type=int, nargs="+", default=[1, 64, 256])
    parser.add_argument("--grad-batch", type=int, default=64)
    parser.add_argument(
        "--cpu-cores", type=int, default=None, help="jarc.use_cpu_cores(N) before anything runs"
    )
    args = parser.parse_args()
    if args.cpu_cores is not None:
        jarc.use_cpu_cores(args.cpu_cores)
    engine, fused, n = build(args.horizon)
    z_engine = np.asarray(jax.jit(engine)(60.0))
    z_fused = np.asarray(jax.jit(fused)(60.0))
    diff = np.max(np.abs(z_engine - z_fused))
    print(
        f"same tracking error: max |z1_engine - z1_fused| = {diff:.3e} m "
        f"(max |z1| = {np.max(np.abs(z_engine)):.3e} m)"
    )
    assert diff < 1e-9, "the two loops disagree"
    print(f"{'batch':>6} {'jarc steps/s':>14} {'fused steps/s':>14} {'jarc/fused':>11}")
    for b in args.batches:
        k3 = jnp.linspace(50.0, 70.0, b)
        t_e = timed(jax.jit(jax.vmap(engine)), k3)
        t_f = timed(jax.jit(jax.vmap(fused)), k3)
        se, sf = b * n / t_e, b * n / t_f
        print(f"{b:>6} {se:>14.4g} {sf:>14.4g} {se / sf:>11.3f}")
    # gradient of the mean squared tracking error w.r.t. the batch's K3 values, both adjoints
    b = args.grad_batch
    k3 = jnp.linspace(50.0, 70.0, b)
    t_fwd = timed(jax.jit(lambda k: jnp.mean(jax.vmap(engine)(k) ** 2)), k3)
    print(f"\ngradient, batch {b}: forward {t_fwd:.3f} s")
    for adjoint in (jarc.DiscreteAdjoint(), jarc.AutodiffAdjoint()):

        def cost(k, a=adjoint):
            return jnp.mean(jax.vmap(lambda q: engine(q, a))(k) ** 2)

        grad = jax.jit(jax.grad(cost))
        t_g = timed(grad, k3)
        print(f"  {type(adjoint).__name__:15s}: {t_g:.3f} s, {t_g / t_fwd:.2f} x forward")


if __name__ == "__main__":
    main()
