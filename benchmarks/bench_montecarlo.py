"""Throughput of `jarc.montecarlo` (a script, not a test).

Usage: `.venv/bin/python benchmarks/bench_montecarlo.py [--quick]`.

Every configuration runs in a fresh subprocess (the CPU device count is fixed when JAX starts,
and peak RSS is per process); wall times include compilation. Quarter car, LQ + one-state ARC
at 2 kHz, 3 s horizons, 10 RK4 substeps, the seed-1 default uncertainty
(`jarc.studies.quarter_car.default_uncertainty()`: random spectral ISO 8608 roads per member) or the
same without the road parameters (the sine road of the study). Sections:

0. A member against a bare rollout of the same member at the same width (target: <= 1.3x),
   compiled first, then timed (the best of three): `jarc.extend.montecarlo_member` (draw,
   perturbed scenario, `Scenario.evaluate`: rollout and metrics) over `--width` members in one
   `jarc.batch_map` call, against the same members' draw, scenario and `Scenario.rollout`
   alone (the rollout's outputs reduced to one number each, so nothing the metrics read is
   kept); where the rest goes: the draw and the scenario alone, the instability indicator
   (`jarc.metrics.instability_indicator`) over the recorded rollouts alone, and the
   chunking and statistics of `jarc.montecarlo` (its wall against the member's).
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


BREAKDOWN = r"""
import json, sys, time
import jax
import jarc
args = json.loads(sys.argv[1])
jarc.use_cpu_devices(None)
jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp
from jarc.studies import quarter_car
scenario, gains = quarter_car.make_scenario("one_state", horizon=args["horizon"])
if args.get("substeps"):  # the substep bound, where the study's check chose fewer
    setup = quarter_car.QuarterCarSetup(checked_substeps=False)
    scenario = quarter_car.make_scenario("one_state", horizon=args["horizon"], setup=setup)[0]
u = quarter_car.default_uncertainty()
W = args["width"]
key = jax.random.key(0)
member = jarc.extend.montecarlo_member(scenario, u, key)
idx = jnp.arange(W)

def first(f, *a):
    t0 = time.perf_counter()
    jax.block_until_ready(f(*a))
    return time.perf_counter() - t0


def interleaved(calls, reps):
    # each call once per round, `reps` rounds: a loaded machine's slow spells hit every call
    # of a round alike, so ratios within a round are what to compare
    rounds = []
    for _ in range(reps):
        row = {}
        for name, (f, a) in calls.items():
            t0 = time.perf_counter()
            jax.block_until_ready(f(*a))
            row[name] = time.perf_counter() - t0
        rounds.append(row)
    return rounds


def scenario_of(i):
    k = jax.random.fold_in(key, i)
    return u.apply(scenario, u.draw(k, scenario), k), k

def bare_member(g, i):
    s, k = scenario_of(i)
    r = s.rollout(g, k)
    return {"ok": r.ok, "y": r.final_state[0]}

def draw_member(g, i):
    s, k = scenario_of(i)
    leaves = jax.tree_util.tree_leaves(s, is_leaf=lambda x: isinstance(x, jax.Array))
    return sum(jnp.sum(x) for x in leaves if isinstance(x, jax.Array) and jnp.issubdtype(x.dtype, jnp.floating))

def signals_member(g, i):
    s, k = scenario_of(i)
    r = s.rollout(g, k)
    return r.signals["force_error"]

full = jax.jit(lambda g, i: jarc.batch_map(member, g, i)[1])
bare = jax.jit(lambda g, i: jarc.batch_map(bare_member, g, i))
draw = jax.jit(lambda g, i: jarc.batch_map(draw_member, g, i))
sample_rate = 1.0 / scenario.controller.sample_period
class _R:  # the indicator reads the rollout's force error and sample rate only
    def __init__(self, e): self.signals, self.sample_rate = {"force_error": e}, sample_rate
ind = jax.jit(lambda e: jarc.batch_map(lambda _, x: jarc.metrics.instability_indicator(_R(x)), None, e))
out = {"substeps": scenario.integrator.substeps, "width": W, "devices": len(jax.local_devices())}
e = jax.jit(lambda g, i: jarc.batch_map(signals_member, g, i))(gains, idx)
mc = lambda g, n: jarc.montecarlo(scenario, u, g, n=n, key=0, chunk=W, progress=False).ok  # noqa: E731
calls = {
    "member": (full, (gains, idx)),
    "bare": (bare, (gains, idx)),
    "draw": (draw, (gains, idx)),
    "indicator": (ind, (e,)),
    "montecarlo": (mc, (gains, W)),
}
out["first"] = {name: first(f, *a) for name, (f, a) in calls.items()}
out["rounds"] = interleaved(calls, args["reps"])
print(json.dumps(out))
"""


def breakdown(width=256, horizon=3.0, substeps=False, reps=5):
    """Section 0 in a fresh process: seconds per `width` members (the best of three)."""
    out = subprocess.run(
        [
            sys.executable,
            "-c",
            BREAKDOWN,
            json.dumps(dict(width=width, horizon=horizon, substeps=substeps, reps=reps)),
        ],
        capture_output=True,
        text=True,
        timeout=3600,
    )
    if out.returncode != 0:
        raise RuntimeError(out.stderr[-3000:])
    return json.loads(out.stdout.strip().splitlines()[-1])


def _median(values):
    values = sorted(values)
    mid = len(values) // 2
    return values[mid] if len(values) % 2 else 0.5 * (values[mid - 1] + values[mid])


def _print_breakdown(r):
    w, rounds = r["width"], r["rounds"]
    ratio = {k: [row[k] / row["bare"] for row in rounds] for k in rounds[0]}
    best = {k: min(row[k] for row in rounds) / w * 1e3 for k in rounds[0]}  # ms per member

    def text(k):
        return f"{_median(ratio[k]):.3f} ({min(ratio[k]):.3f}-{max(ratio[k]):.3f})"

    print(
        f"   {r['substeps']} substeps, width {w} over {r['devices']} device(s), "
        f"{len(rounds)} interleaved rounds; per member (best round): bare rollout "
        f"{best['bare']:.3f} ms, member {best['member']:.3f} ms, jarc.montecarlo "
        f"{best['montecarlo']:.3f} ms"
    )
    print(
        f"   against the bare rollout, median (range) of the rounds: member {text('member')}, "
        f"jarc.montecarlo {text('montecarlo')} (target <= 1.3); draw + scenario alone "
        f"{text('draw')}, the indicator alone {text('indicator')}"
    )
    first = r["first"]
    print("   compilation + first call (s): " + ", ".join(f"{k} {v:.1f}" for k, v in first.items()))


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
    parser.add_argument("--section", type=int, default=None, help="run only this section (0-4)")
    parser.add_argument("--width", type=int, default=256, help="section 0's members per call")
    args = parser.parse_args()
    scale = 10 if args.quick else 1
    big, mid = 10000 // scale, 2048 // scale
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    print(f"{cores} cores, quarter car 3 s at 2 kHz; every wall includes compilation\n")
    rows = []

    if args.section in (None, 0):
        print("0. a member against a bare rollout of the same member, same width")
        _print_breakdown(breakdown(args.width))
        print("   the same at the substep bound (10 per sample, QuarterCarSetup.substep):")
        _print_breakdown(breakdown(args.width, substeps=True))
    if args.section == 0:
        return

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
