"""Cost of random roads in a quarter-car Monte Carlo batch (a script, not a test).

    .venv/bin/python benchmarks/bench_roads.py [--batch 64] [--horizon 1.0] [--repeats 9]

Scenario: `QuarterCar()`, `OneStateARC.from_plant(plant)` (2 kHz), default sensors and driver,
10 RK4 substeps, float64; a batch is `jax.vmap` over PRNG keys, each member drawing its own
road inside the vmap from its own key (split from the member's key) and its own sensor noise.
Roads: `SineRoad()` with a random phase per member (the reference rollout: its road costs next
to nothing), the sum-of-sines `ISO8608Road.from_class("C", speed=20.0)` (400 waves) and the
spectral `iso8608_road(roughness=ISO8608_CLASSES["C"], speed=20.0)` (a `TabulatedRoad`).
"Synthesis" is what the road costs a rollout, alone and batched the same way: drawing it and
evaluating `road.inputs` where the engine does, at $t_k + T_s/2$ (held over each sample) and,
when the program keeps `Rollout.exogenous`, at $t_k$ too (a program returning only metrics, as
here, drops that one). Each time is the best of `--repeats` calls of the compiled program after
its first call (the programs that take over 0.5 s: 3 calls), the programs taken round-robin so
that load drift hits all alike; every ratio is between times of the same run.

Measured on the 2-core CPU (no GPU) shared with other jobs (load average 4.6-4.9), float64,
batch 64 x 1 s, two back-to-back runs of `--repeats 15`:

| program | best wall (ms) | / rollout with SineRoad |
|---|---:|---:|
| rollout, SineRoad (reference) | 71.9; 74.9 | 1 |
| rollout, sum-of-sines ISO8608Road | 2057; 2597 | 28.6; 34.7 |
| rollout, spectral iso8608_road | 77.2; 79.7 | 1.07; 1.06 |
| synthesis, sum-of-sines: draw + inputs at t_k + T_s/2 | 1970; 2177 | 27.4; 29.1 |
| synthesis, spectral: draw + inputs at t_k + T_s/2 | 6.7; 7.3 | 0.093; 0.098 |
| synthesis, spectral: draw + inputs at t_k + T_s/2 and t_k | 7.6; 8.0 | 0.106; 0.106 |
| synthesis, spectral: draw only (the table) | 5.5; 5.2 | 0.076; 0.069 |

Road synthesis / rollout (draw + the inputs a metrics-only rollout evaluates): sum of sines
27-29x, spectral 0.093-0.098 (target <= 0.10: met, narrowly). In the rollout itself the
spectral road adds 6-7% to the sine road's time, the sum of sines 28-34x. The spectral draw is
about 2.3 ms of inverse FFTs (two of 4096 points), 1.3 ms of random phases, the rest the
low band and its interpolation; each lookup grid about 1 ms (batch 64).
"""

import argparse
import time

import jax


jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402

import jarc  # noqa: E402


SPEED = 20.0  # m/s
ROUGHNESS = jarc.signals.ISO8608_CLASSES["C"]  # m^3


def build(horizon):
    plant = jarc.QuarterCar()
    controller = jarc.OneStateARC.from_plant(plant)
    gains = controller.default_gains()
    sample_period = controller.sample_period
    n = jarc.extend.num_samples(horizon, 1.0 / sample_period)
    ts = jnp.arange(n) * sample_period

    def sine(key):  # a phase per member, so that the road is batched like the random ones
        return jarc.SineRoad(phase=jax.random.uniform(key, maxval=2 * jnp.pi))

    def sum_of_sines(key):
        return jarc.ISO8608Road.from_class("C", speed=SPEED, key=key)

    def spectral(key):
        return jarc.signals.iso8608_road(
            key, roughness=ROUGHNESS, speed=SPEED, horizon=horizon, sample_period=sample_period
        )

    jarc.validate(plant, controller, gains, spectral(jax.random.key(0)))

    def rollout(make_road):
        def member(key):
            road_key, key = jax.random.split(key)
            r = jarc.simulate(
                plant,
                controller,
                gains,
                make_road(road_key),
                horizon=horizon,
                key=key,
                validate=False,
            )
            return jarc.quarter_car_metrics(r)["suspension_travel_rms"], r.ok

        return jax.jit(jax.vmap(member))

    def synthesis(make_road, grids):
        def member(key):
            road_key, _ = jax.random.split(key)
            road = make_road(road_key)
            return road if grids is None else tuple(road.inputs(t) for t in grids)

        return jax.jit(jax.vmap(member))

    # The engine evaluates the road at t_k + T_s/2 (held over each sample) and at t_k (kept in
    # Rollout.exogenous); a program that returns only metrics drops the second.
    held, both = (ts + 0.5 * sample_period,), (ts + 0.5 * sample_period, ts)
    return {
        "rollout, SineRoad (reference)": rollout(sine),
        "rollout, sum-of-sines ISO8608Road": rollout(sum_of_sines),
        "rollout, spectral iso8608_road": rollout(spectral),
        "synthesis, sum-of-sines: draw + inputs at t_k + T_s/2": synthesis(sum_of_sines, held),
        "synthesis, spectral: draw + inputs at t_k + T_s/2": synthesis(spectral, held),
        "synthesis, spectral: draw + inputs at t_k + T_s/2 and t_k": synthesis(spectral, both),
        "synthesis, spectral: draw only (the table)": synthesis(spectral, None),
    }


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--batch", type=int, default=64)
    parser.add_argument("--horizon", type=float, default=1.0)
    parser.add_argument("--repeats", type=int, default=9)
    args = parser.parse_args()
    keys = jax.random.split(jax.random.key(0), args.batch)
    programs = build(args.horizon)

    compile_s = {}
    for name, program in programs.items():
        start = time.perf_counter()
        out = jax.block_until_ready(program(keys))
        compile_s[name] = time.perf_counter() - start
        if name.startswith("rollout"):
            rms, ok = out
            print(
                f"{name}: ok {int(jnp.sum(ok))}/{args.batch}, travel RMS mean {float(jnp.mean(rms)):.3e} m"
            )
    best = dict.fromkeys(programs, float("inf"))
    for repeat in range(args.repeats):  # round-robin; the slow programs 3 times
        for name, program in programs.items():
            if repeat >= 3 and best[name] > 0.5:
                continue
            start = time.perf_counter()
            jax.block_until_ready(program(keys))
            best[name] = min(best[name], time.perf_counter() - start)

    reference = best["rollout, SineRoad (reference)"]
    print(f"\nbatch {args.batch} x {args.horizon} s, best of {args.repeats} (slow ones: 3)\n")
    print("| program | best wall (ms) | first call (s) | / rollout with SineRoad |")
    print("|---|---:|---:|---:|")
    for name, wall in best.items():
        print(f"| {name} | {1e3 * wall:.1f} | {compile_s[name]:.2f} | {wall / reference:.3g} |")
    for kind, road in (("sum-of-sines", "ISO8608Road"), ("spectral", "iso8608_road")):
        synthesis = best[f"synthesis, {kind}: draw + inputs at t_k + T_s/2"] / reference
        extra = best[f"rollout, {kind} {road}"] / reference - 1.0
        print(f"{kind}: road synthesis / rollout {synthesis:.3f}; rollout time added {extra:+.3f}")
    print("(target for the spectral road: synthesis / rollout <= 0.10)")


if __name__ == "__main__":
    main()
