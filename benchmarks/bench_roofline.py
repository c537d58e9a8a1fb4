"""The distance to the machine's limit (a script, not a test).

Usage: `.venv/bin/python benchmarks/bench_roofline.py [--n 512]`.

In one run, on this machine's CPU devices (one per core):

1. The machine's measured peak: the flop rate of a large matmul (`jnp.dot`, 2048 x 2048, 2 N^3
   flops), float64 and float32, on one device and split over every device.
2. XLA's own cost analysis of one control period of the quarter car (LQ + one-state ARC at
   2 kHz, the study's substeps): `jax.jit(f).lower(...).compile().cost_analysis()` of one
   member's `jarc.Scenario.rollout` over one sample (flops, bytes accessed, their ratio); the
   same over two samples shows whether XLA counts a loop's body once (it does: the scan is a
   while loop, so the one-sample program is one period plus the rollout's set-up).
3. The achieved rate: `jarc.montecarlo` of `--n` members x 3 s (compiled first, then timed),
   against the matmul's peak.
4. float32 against float64: the same Monte Carlo in a process with `jax_enable_x64` off
   (speed and the change of every metric's mean, against the sampling error of that mean).
"""

import argparse
import json
import subprocess
import sys


CHILD = r"""
import json, sys, time
import jax
import jarc
args = json.loads(sys.argv[1])
jarc.use_cpu_devices(None)
jax.config.update("jax_enable_x64", args["x64"])
import jax.numpy as jnp
import numpy as np
from jarc.studies import quarter_car

out = {"devices": len(jax.local_devices())}

# 1. peak: a large matmul on one device, and split over every device (one matmul each)
N = 2048
for dtype in ("float64", "float32") if args["x64"] else ("float32",):
    a = jnp.ones((N, N), dtype) * 0.5
    f = jax.jit(lambda x: x @ x)
    f(a).block_until_ready()
    best = min(_t for _t in [(lambda t0: (f(a).block_until_ready(), time.perf_counter() - t0)[1])(time.perf_counter()) for _ in range(3)])
    out[f"peak_one_{dtype}"] = 2 * N**3 / best
    devs = jax.local_devices()
    parts = [jax.device_put(a, d) for d in devs]
    [f(p).block_until_ready() for p in parts]
    times = []
    for _ in range(3):
        t0 = time.perf_counter()
        jax.block_until_ready([f(p) for p in parts])
        times.append(time.perf_counter() - t0)
    out[f"peak_all_{dtype}"] = len(devs) * 2 * N**3 / min(times)

# 2. XLA's cost analysis of one control period (and of two, to see how loops are counted)
scenario, gains = quarter_car.make_scenario("one_state", horizon=args["horizon"])
u = quarter_car.default_uncertainty()
period = scenario.controller.sample_period
key = jax.random.key(0)
costs = {}
for samples in (1, 2):
    s = quarter_car.make_scenario("one_state", horizon=samples * period)[0]
    f = jax.jit(lambda g, k, s=s: s.rollout(g, k))
    c = f.lower(gains, key).compile().cost_analysis()
    c = c[0] if isinstance(c, list) else c
    costs[samples] = {"flops": float(c.get("flops", 0.0)),
                      "bytes": float(c.get("bytes accessed", 0.0))}
out["cost"] = costs
out["substeps"] = scenario.integrator.substeps
out["samples_per_member"] = round(args["horizon"] / period)

# 3. the achieved rate in the Monte Carlo (compiled by a first call of the same block width)
run = lambda n: jarc.montecarlo(scenario, u, gains, n=n, key=0, chunk=256, progress=False)
t0 = time.perf_counter()
run(256)
out["first_call_s"] = time.perf_counter() - t0
t0 = time.perf_counter()
r = run(args["n"])
out["mc_s"] = time.perf_counter() - t0
out["n"] = args["n"]
out["means"] = {m: float(np.nanmean(v)) for m, v in r.metrics.items()}
out["sds"] = {m: float(np.nanstd(v)) for m, v in r.metrics.items()}
out["failures"] = int((~r.ok).sum())
out["dtype"] = str(np.asarray(r.metrics["force_error_std"]).dtype)
print(json.dumps(out))
"""


def _child(**args):
    proc = subprocess.run(
        [sys.executable, "-c", CHILD, json.dumps(args)],
        capture_output=True,
        text=True,
        timeout=3600,
    )
    if proc.returncode != 0:
        raise RuntimeError(proc.stderr[-3000:])
    return json.loads(proc.stdout.strip().splitlines()[-1])


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=512, help="members of the timed Monte Carlo")
    parser.add_argument("--horizon", type=float, default=3.0, help="s")
    args = parser.parse_args()
    f64 = _child(x64=True, n=args.n, horizon=args.horizon)
    f32 = _child(x64=False, n=args.n, horizon=args.horizon)
    d = f64["devices"]
    print(
        f"{d} CPU devices; quarter car one-state ARC, {f64['substeps']} RK4 substeps per sample\n"
    )
    print("1. measured peak (2048 x 2048 matmul)")
    for dtype in ("float64", "float32"):
        src = f64 if f"peak_one_{dtype}" in f64 else f32
        print(
            f"   {dtype}: {src[f'peak_one_{dtype}'] / 1e9:.2f} GFLOP/s on one device, "
            f"{src[f'peak_all_{dtype}'] / 1e9:.2f} GFLOP/s over {d}"
        )
    one, two = f64["cost"]["1"], f64["cost"]["2"]
    print("2. XLA cost analysis of one member's rollout (float64)")
    print(
        f"   one sample: {one['flops']:.4g} flops, {one['bytes']:.4g} bytes accessed "
        f"({one['flops'] / max(one['bytes'], 1):.3f} flop/byte); two samples: "
        f"{two['flops']:.4g} flops, {two['bytes']:.4g} bytes"
    )
    flops = one["flops"] * f64["samples_per_member"] * f64["n"]
    bytes_ = one["bytes"] * f64["samples_per_member"] * f64["n"]
    rate = flops / f64["mc_s"]
    peak = f64["peak_all_float64"]
    print("3. achieved in jarc.montecarlo (float64, compiled, chunks of 256)")
    print(
        f"   {f64['n']} members x {f64['samples_per_member']} samples in {f64['mc_s']:.2f} s: "
        f"{rate / 1e9:.3f} GFLOP/s = {rate / peak:.2%} of the float64 matmul peak, "
        f"{bytes_ / f64['mc_s'] / 1e9:.2f} GB/s by XLA's byte count; "
        f"{f64['mc_s'] / (f64['n'] * f64['samples_per_member']) * 1e9:.0f} ns per member-period"
    )
    print("4. float32 against float64 (same members)")
    print(
        f"   float32 {f32['mc_s']:.2f} s vs float64 {f64['mc_s']:.2f} s: "
        f"{f64['mc_s'] / f32['mc_s']:.2f}x; failures {f32['failures']} vs {f64['failures']}; "
        f"float32 metrics are {f32['dtype']}"
    )
    for m, mean in f64["means"].items():
        sampling = f64["sds"][m] / (10000**0.5)
        change = f32["means"][m] - mean
        print(
            f"   {m:<24} mean {mean:.6g}: float32 moves it by {change:+.3g} "
            f"({change / mean if mean else float('nan'):+.2e} relative, "
            f"{abs(change) / sampling if sampling else float('nan'):.3f} x the sampling error "
            "of a 10,000-member mean)"
        )


if __name__ == "__main__":
    main()
