"""Throughput of `jarc.montecarlo` (a script, not a test).

Usage: `.venv/bin/python benchmarks/bench_montecarlo.py [--quick]`.

Every configuration runs in a fresh subprocess (the CPU device count is fixed when JAX starts,
and peak RSS is per process); wall times include compilation. Quarter car, LQ + one-state ARC
at 2 kHz, 3 s horizons, 10 RK4 substeps, the seed-1 default uncertainty
(`jarc.studies.quarter_car.default_uncertainty()`: random spectral ISO 8608 roads per member) or the
same without the road parameters (the sine road of the study). Sections:

1. 10,000 members with random roads and with sine roads, one CPU device per core (target:
   <= 30 s wall on 2 cores, compile included).
2. `jarc.montecarlo` against one `jarc.batch_map` call over the same members and member function
   (target: montecarlo's throughput >= 0.9x): chunking, the fixed-width blocks, padding and the
   disk writes are what it costs.
3. Peak RSS at two chunk sizes.
4. One CPU device against two, and two processes (`jax.distributed` on localhost, one device
   each) against one, in the same run.
"""

import argparse
import json
import os
import socket
import subprocess
import sys
import tempfile
import time


CHILD = r"""
import json, os, resource, sys, time
import jax
import jarc
args = json.loads(sys.argv[1])
jarc.use_cpu_devices(args["devices"])
if args.get("coordinator"):
    jax.config.update("jax_cpu_collectives_implementation", "gloo")
    jax.distributed.initialize(args["coordinator"], args["processes"], args["process"])
jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp
import numpy as np
from jarc.studies import quarter_car
scenario, gains = quarter_car.make_scenario("one_state", horizon=args["horizon"])
u = quarter_car.default_uncertainty()
if not args["roads"]:
    u = jarc.Uncertainty({k: v for k, v in u.parameters.items() if not k.startswith("road.")},
                         label="default without roads")
start = time.perf_counter()
if args["mode"] == "montecarlo":
    r = jarc.montecarlo(scenario, u, gains, n=args["n"], key=0, chunk=args["chunk"],
                        block=args["block"], out=args.get("out"), progress=False)
    value = float(np.nanmean(r.metrics["force_error_std"]))
    failures = int((~r.ok).sum())
else:  # one batch_map call over the same members, the same member function
    member = jarc.extend.montecarlo_member(scenario, u, 0)
    run = jax.jit(lambda g, idx: jarc.batch_map(member, g, idx)[1])
    out = run(gains, jnp.arange(args["n"]))
    std = np.asarray(out["force_error_std"])
    value = float(np.mean(std[np.asarray(out["ok"])]))
    failures = int((~np.asarray(out["ok"])).sum())
wall = time.perf_counter() - start
rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
print(json.dumps({"wall": wall, "rss_mb": rss, "value": value, "failures": failures,
                  "devices": len(jax.local_devices()), "processes": jax.process_count()}))
"""


def _run(**args):
    defaults = dict(devices=None, horizon=3.0, roads=True, chunk=1024, block=128, mode="montecarlo")
    args = {**defaults, **args}
    out = subprocess.run(
        [sys.executable, "-c", CHILD, json.dumps(args)],
        capture_output=True,
        text=True,
        timeout=3600,
        check=True,
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def _run_processes(n, horizon, processes=2):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    out = tempfile.mkdtemp(prefix="jarc_mc_")
    procs = []
    start = time.perf_counter()
    for p in range(processes):
        args = dict(
            devices=1,
            horizon=horizon,
            roads=True,
            chunk=256,
            block=128,
            n=n,
            mode="montecarlo",
            coordinator=f"127.0.0.1:{port}",
            processes=processes,
            process=p,
            out=out,
        )
        procs.append(
            subprocess.Popen(
                [sys.executable, "-c", CHILD, json.dumps(args)], stdout=subprocess.PIPE, text=True
            )
        )
    results = [json.loads(proc.communicate()[0].strip().splitlines()[-1]) for proc in procs]
    return time.perf_counter() - start, results


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="members / 10")
    args = parser.parse_args()
    scale = 10 if args.quick else 1
    big, mid = 10000 // scale, 2048 // scale
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    print(f"{cores} cores, quarter car 3 s at 2 kHz; every wall includes compilation\n")
    rows = []

    print("1. members with random roads / sine roads, one device per core")
    for roads in (True, False):
        r = _run(n=big, roads=roads)
        rows.append((f"{big} members, {'random ISO' if roads else 'sine'} roads", r))
        print(
            f"   {rows[-1][0]}: {r['wall']:.1f} s, {big / r['wall']:.0f} rollouts/s, "
            f"{r['failures']} failures, RSS {r['rss_mb']:.0f} MB"
        )

    print("2. montecarlo against one batch_map call over the same members")
    ref = _run(n=mid, mode="batch_map")
    mc = _run(n=mid, chunk=256)
    ratio = ref["wall"] / mc["wall"]
    print(
        f"   batch_map {ref['wall']:.1f} s, montecarlo {mc['wall']:.1f} s: montecarlo throughput "
        f"{ratio:.2f}x the single call (mean std {mc['value']:.6g} vs {ref['value']:.6g} N)"
    )

    print("3. peak RSS at two chunk sizes")
    for chunk in (256, 2048 // scale):
        r = _run(n=2 * mid, chunk=chunk)
        print(f"   chunk {chunk}: RSS {r['rss_mb']:.0f} MB, {r['wall']:.1f} s")

    print("4. devices and processes")
    one = _run(n=mid, devices=1, chunk=256)
    two = _run(n=mid, devices=2, chunk=256)
    wall, procs = _run_processes(mid, 3.0)
    print(
        f"   1 device {one['wall']:.1f} s, 2 devices {two['wall']:.1f} s "
        f"({one['wall'] / two['wall']:.2f}x); 2 processes x 1 device {wall:.1f} s "
        f"({one['wall'] / wall:.2f}x the 1-process 1-device run); same mean std: "
        f"{one['value'] == two['value'] == procs[0]['value']}"
    )


if __name__ == "__main__":
    main()
