"""Benchmark of jarc's default quarter-car closed loop against two hand-written references.

    .venv/bin/python benchmarks/bench_quarter_car.py [--quick]

Default scenario: `QuarterCar()`, `OneStateARC.from_plant(plant)` (2 kHz), `SineRoad()`
(0.01 m, 5 Hz), 3 s, 10 RK4 substeps per sample, `SensorChain.quarter_car()` (500 Hz lags,
noise, 12-bit ADC) and `CurrentDriver()` (30 mA, 12-bit DAC); float64 unless stated. A batch is
a `jax.vmap` over PRNG keys (sensor noise) with shared gains; the gains are a traced argument.

The references (`_references.py`) are a hand-fused RK4 `lax.scan` ("fused") and a NumPy
implementation vectorised over the batch ("numpy"); they are checked against jarc first (noise and
quantisation off in all three, std(e1) to 1e-6 relative; also with noise and quantisation on for
jarc vs fused, which share the noise draw). See README.md for the meaning of each column.
Every timing is the best of several repeats after compilation; ratios are between timings taken
in the same run; NumPy against jarc in back-to-back pairs. Peak memory, float32, and the
runtime on all cores, on one core (`jarc.use_cpu_cores(1)`) and with the batch split over one
CPU device per core (`jarc.use_cpu_devices`, `jarc.batch_map`) are measured in fresh
subprocesses.
"""

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from functools import partial


HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

HORIZON = 3.0
SUBSTEPS = 10
ROAD_AMPLITUDE, ROAD_FREQUENCY = 0.01, 5.0


def _setup(x64=True):
    import jax

    jax.config.update("jax_enable_x64", x64)
    import _references as R

    import jarc

    plant = jarc.QuarterCar()
    ctrl = jarc.OneStateARC.from_plant(plant)
    gains = ctrl.default_gains()
    road = jarc.SineRoad(amplitude=ROAD_AMPLITUDE, frequency=ROAD_FREQUENCY)
    return jax, jarc, R, plant, ctrl, gains, road


def _jarc_e1(
    jarc,
    plant,
    ctrl,
    road,
    horizon=HORIZON,
    sensor=None,
    driver=None,
    adjoint=None,
):
    def f(gains, key):
        r = jarc.simulate(
            plant,
            ctrl,
            gains,
            road,
            horizon=horizon,
            key=key,
            sensor=sensor,
            driver=driver,
            integrator=jarc.FixedStep(substeps=SUBSTEPS),
            adjoint=adjoint,
        )
        return jarc.force_error(r)

    return f


def _fused_e1(R, consts, horizon=HORIZON, checkpoint=False, noise=True, quantize=True):
    n = int(round(horizon * 2000))

    def f(gains, key):
        return R.fused_force_error(
            consts,
            gains,
            key,
            ROAD_AMPLITUDE,
            ROAD_FREQUENCY,
            num_samples=n,
            substeps=SUBSTEPS,
            noise=noise,
            quantize=quantize,
            checkpoint=checkpoint,
        )

    return f


def _programs(jax, e1_fn, split=False):
    """Forward (std(e1) per member) and gradient (mean-squared e1 w.r.t. the gains), jitted.

    `split`: the batch through `jarc.batch_map` (split over the devices JAX has, the gains
    broadcast per member) instead of a plain `jax.vmap` with shared gains."""
    import jax.numpy as jnp

    import jarc

    if split:
        batched = partial(jarc.batch_map, e1_fn)
    else:
        batched = jax.vmap(e1_fn, in_axes=(None, 0))
    fwd = jax.jit(lambda g, k: jnp.std(batched(g, k), axis=1))
    return fwd, jax.jit(jax.grad(lambda g, k: jnp.mean(batched(g, k) ** 2)))


def _time(jax, f, args, repeats):
    """(first call incl. compile, best steady call) in seconds."""
    t = time.perf_counter()
    jax.block_until_ready(f(*args))
    first = time.perf_counter() - t
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        jax.block_until_ready(f(*args))
        best = min(best, time.perf_counter() - t)
    return first, best


def _pairs(jax, fwd, grad, args, pairs):
    """`pairs` back-to-back (forward, gradient) calls: `(forward walls, gradient walls)`, s."""
    walls = ([], [])
    for _ in range(pairs):
        for f, w in zip((fwd, grad), walls):
            t = time.perf_counter()
            jax.block_until_ready(f(*args))
            w.append(time.perf_counter() - t)
    return walls


def _median_range(values):
    """`(median, min, max)` of `values` (the upper median for an even count)."""
    ordered = sorted(values)
    return ordered[len(ordered) // 2], ordered[0], ordered[-1]


def _paired_ratio(jax, fwd, grad, args, pairs):
    """Median, min and max over `pairs` back-to-back (forward, gradient) calls of gradient wall /
    forward wall. This VM's speed drifts by 15-25 % over minutes, so best-of timings taken
    minutes apart can pair a fast gradient with a slow forward; adjacent pairs cannot."""
    return _median_range(g / f for f, g in zip(*_pairs(jax, fwd, grad, args, pairs)))


def _numpy_rate(R, consts, gains, batch, horizon, repeats=2):
    """(control steps/s, best wall) of the NumPy reference over `horizon` seconds."""
    import numpy as np

    n_np = int(round(horizon * 2000))
    rng = np.random.default_rng(0)
    noise_np = rng.standard_normal((batch, n_np, 5)) * np.array(consts.noise_std)
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        R.numpy_force_error(
            consts,
            gains,
            noise_np,
            ROAD_AMPLITUDE,
            ROAD_FREQUENCY,
            num_samples=n_np,
            substeps=SUBSTEPS,
        )
        best = min(best, time.perf_counter() - t)
    return batch * n_np / best, best


def _numpy_paired(jax, R, consts, fwd, gains, keys, horizon_np, pairs):
    """jarc forward (`fwd`, over `HORIZON`) against NumPy in `pairs` back-to-back (NumPy, jarc)
    calls at the same batch: the median throughput ratio, its range, and the median throughput
    of each. NumPy's speed on this VM varies by 25 % between minutes; adjacent calls see the
    same machine."""
    n = keys.shape[0] * int(round(HORIZON * 2000))
    rates = []
    for _ in range(pairs):
        numpy_rate = _numpy_rate(R, consts, gains, keys.shape[0], horizon_np, repeats=1)[0]
        t = time.perf_counter()
        jax.block_until_ready(fwd(gains, keys))
        rates.append((n / (time.perf_counter() - t), numpy_rate))
    ratio, low, high = _median_range(j / p for j, p in rates)
    return {
        "ratio": ratio,
        "ratio_range": (low, high),
        "jarc_steps_per_s": _median_range(j for j, _ in rates)[0],
        "numpy_steps_per_s": _median_range(p for _, p in rates)[0],
    }


# ------------------------------------------------------------------------------------------------
# subprocess workers
# ------------------------------------------------------------------------------------------------


def _peak_rss_gb():
    """This process's peak resident set, GB: `VmHWM` (Linux), whose high-water mark starts at
    exec. `ru_maxrss` is not used where `VmHWM` exists: Linux carries it over from the parent
    at fork, so a worker spawned by a big benchmark process would report the parent's peak."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024**2
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024**2


def _adjoint_option(jarc, cfg):
    """A memory configuration's `adjoint=` option (the subprocess gets JSON, so the option by
    name: `"default"` for `None`, else `"discrete"` / `"autodiff"` with its `checkpoint`)."""
    if cfg["adjoint"] == "default":
        return None
    option = {"discrete": jarc.DiscreteAdjoint, "autodiff": jarc.AutodiffAdjoint}[cfg["adjoint"]]
    return option(checkpoint=cfg["checkpoint"])


def worker_memory(cfg):
    """Gradient at `batch` in a fresh process: XLA memory analysis, then (if `run`) one call
    and the process peak RSS."""
    jax, jarc, R, plant, ctrl, gains, road = _setup(True)
    if cfg["impl"] == "jarc":
        e1 = _jarc_e1(jarc, plant, ctrl, road, adjoint=_adjoint_option(jarc, cfg))
    else:
        consts = R.LoopConstants.from_jarc(
            plant, ctrl, jarc.SensorChain.quarter_car(), jarc.CurrentDriver()
        )
        e1 = _fused_e1(R, consts, checkpoint=cfg["checkpoint"])
    keys = jax.random.split(jax.random.PRNGKey(0), cfg["batch"])
    _, grad = _programs(jax, e1)
    rss0 = _peak_rss_gb()
    compiled = grad.lower(gains, keys).compile()
    ma = compiled.memory_analysis()
    out = {
        "temp_gb": ma.temp_size_in_bytes / 1e9,
        "args_gb": ma.argument_size_in_bytes / 1e9,
        "out_gb": ma.output_size_in_bytes / 1e9,
        "rss_before_gb": rss0,
    }
    if cfg["run"]:
        t = time.perf_counter()
        jax.block_until_ready(compiled(gains, keys))
        out["wall_s"] = time.perf_counter() - t
        out["peak_rss_gb"] = _peak_rss_gb()
    return out


def worker_float(cfg):
    """Forward throughput and std(e1) in float32 (x64 off) or float64, default scenario."""
    import numpy as np

    jax, jarc, R, plant, ctrl, gains, road = _setup(cfg["x64"])
    keys = jax.random.split(jax.random.PRNGKey(0), cfg["batch"])
    fwd, _ = _programs(jax, _jarc_e1(jarc, plant, ctrl, road))
    first, best = _time(jax, fwd, (gains, keys), cfg["repeats"])
    std = np.asarray(fwd(gains, keys), dtype=np.float64)
    # the same closed loop without noise and quantisation: a deterministic comparison
    ideal = _jarc_e1(
        jarc,
        plant,
        ctrl,
        road,
        sensor=jarc.SensorChain.quarter_car(noise=False, quantize=False),
        driver=jarc.CurrentDriver(dac=False),
    )
    std_ideal = float(jax.jit(lambda g, k: jax.numpy.std(ideal(g, k)))(gains, keys[0]))
    return {
        "dtype": str(jax.numpy.zeros(()).dtype),
        "steps_per_s": cfg["batch"] * HORIZON * 2000 / best,
        "best_s": best,
        "compile_s": first - best,
        "std_e1_mean": float(std.mean()),
        "std_e1_ideal": std_ideal,
    }


def worker_cores(cfg):
    """Forward and gradient of the default scenario with XLA's CPU runtime on `cores` cores
    (`jarc.use_cpu_cores`, called before the backend starts; `None`: every core, XLA's
    default), and with the batch split over `devices` CPU devices (`jarc.use_cpu_devices` and
    `jarc.batch_map`; default 1, a plain `vmap`): per batch, `pairs` back-to-back (forward,
    gradient) calls after a warm-up; with `numpy_pairs`, the forward against NumPy in
    back-to-back pairs at `numpy_batch`."""
    import jarc

    devices = cfg.get("devices", 1)
    if devices > 1:
        jarc.use_cpu_devices(devices)
    if cfg["cores"] is not None:
        jarc.use_cpu_cores(cfg["cores"])
    jax, jarc, R, plant, ctrl, gains, road = _setup(True)
    fwd, grad = _programs(jax, _jarc_e1(jarc, plant, ctrl, road), split=devices > 1)
    out = {"cpus": len(os.sched_getaffinity(0)), "devices": len(jax.devices())}
    for b, pairs in cfg["batches"]:
        args = (gains, jax.random.split(jax.random.PRNGKey(0), b))
        _pairs(jax, fwd, grad, args, 1)  # compile and warm up
        f_walls, g_walls = _pairs(jax, fwd, grad, args, pairs)
        ratio, low, high = _median_range(g / f for f, g in zip(f_walls, g_walls))
        out[str(b)] = {
            "forward_s": min(f_walls),
            "gradient_s": min(g_walls),
            "ratio": ratio,
            "ratio_range": (low, high),
        }
    if cfg.get("numpy_pairs"):
        consts = R.LoopConstants.from_jarc(
            plant, ctrl, jarc.SensorChain.quarter_car(), jarc.CurrentDriver()
        )
        keys = jax.random.split(jax.random.PRNGKey(0), cfg["numpy_batch"])
        jax.block_until_ready(fwd(gains, keys))
        out["numpy"] = _numpy_paired(
            jax, R, consts, fwd, gains, keys, cfg["numpy_horizon"], cfg["numpy_pairs"]
        )
    return out


def _spawn(kind, cfg, timeout=400):
    env = dict(os.environ)
    env.pop("JAX_ENABLE_X64", None)
    cmd = [sys.executable, os.path.abspath(__file__), "--worker", kind, json.dumps(cfg)]
    try:
        p = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env)
    except subprocess.TimeoutExpired:
        return {"error": f"timeout after {timeout} s"}
    if p.returncode != 0:
        return {"error": (p.stderr or p.stdout).strip().splitlines()[-1:]}
    return json.loads(p.stdout.strip().splitlines()[-1])


# ------------------------------------------------------------------------------------------------
# main
# ------------------------------------------------------------------------------------------------


def main(quick: bool):
    import numpy as np

    t_start = time.perf_counter()
    jax, jarc, R, plant, ctrl, gains, road = _setup(True)
    import jax.numpy as jnp

    consts = R.LoopConstants.from_jarc(
        plant, ctrl, jarc.SensorChain.quarter_car(), jarc.CurrentDriver()
    )
    fwd_batches = (1, 256) if quick else (1, 256, 1024)
    grad_batches = (64,) if quick else (256, 1024)
    ref_batch = 256
    reps_f = 2 if quick else 3
    reps_g = 1 if quick else 2
    np_horizon = 0.05 if quick else 0.25  # the NumPy loop is slow; throughput needs no 3 s
    numpy_pairs = 3 if quick else 5
    mem_batch = 256 if quick else 1024
    rows = []
    notes = []

    def say(msg):
        print(msg, flush=True)

    say(
        f"jarc quarter-car benchmark ({'quick' if quick else 'full'}), {os.cpu_count()} CPUs, "
        f"jax {jax.__version__}, backend {jax.default_backend()}, float64"
    )

    # --- 1. agreement ----------------------------------------------------------------------------
    v_h = 0.5 if quick else HORIZON
    key = jax.random.PRNGKey(7)
    ideal_sensor = jarc.SensorChain.quarter_car(noise=False, quantize=False)
    ideal_driver = jarc.CurrentDriver(dac=False)
    c_ideal = R.LoopConstants.from_jarc(plant, ctrl, ideal_sensor, ideal_driver)
    e_j = jax.jit(_jarc_e1(jarc, plant, ctrl, road, v_h, sensor=ideal_sensor, driver=ideal_driver))(
        gains, key
    )
    e_f = jax.jit(_fused_e1(R, c_ideal, v_h, noise=False, quantize=False))(gains, key)
    e_n = R.numpy_force_error(
        c_ideal,
        gains,
        np.zeros((1, int(round(v_h * 2000)), 5)),
        ROAD_AMPLITUDE,
        ROAD_FREQUENCY,
        num_samples=int(round(v_h * 2000)),
        substeps=SUBSTEPS,
        quantize=False,
    )[0]
    s_j, s_f, s_n = float(jnp.std(e_j)), float(jnp.std(e_f)), float(np.std(e_n))
    e_jd = jax.jit(_jarc_e1(jarc, plant, ctrl, road, v_h))(gains, key)
    e_fd = jax.jit(_fused_e1(R, consts, v_h))(gains, key)
    s_jd, s_fd = float(jnp.std(e_jd)), float(jnp.std(e_fd))
    agree = {
        "std_e1_jarc": s_j,
        "rel_fused": s_f / s_j - 1,
        "rel_numpy": s_n / s_j - 1,
        "std_e1_jarc_default": s_jd,
        "rel_fused_default": s_fd / s_jd - 1,
    }
    ok_agree = abs(agree["rel_fused"]) < 1e-6 and abs(agree["rel_numpy"]) < 1e-6
    say(
        f"\n[agreement, {v_h} s, noise+quantisation off] std(e1): jarc {s_j:.9g} N, "
        f"fused {s_f:.9g} (rel {agree['rel_fused']:+.1e}), numpy {s_n:.9g} "
        f"(rel {agree['rel_numpy']:+.1e})  -> {'OK' if ok_agree else 'MISMATCH'}"
    )
    say(
        f"[agreement, default scenario incl. noise+quantisation] jarc {s_jd:.9g} N, fused "
        f"{s_fd:.9g} (rel {agree['rel_fused_default']:+.1e})"
    )

    # --- 2. forward throughput -------------------------------------------------------------------
    say("\n[forward] control steps/s = batch x samples / best wall time")
    fwd_j, grad_j = _programs(jax, _jarc_e1(jarc, plant, ctrl, road))
    _, grad_ja = _programs(jax, _jarc_e1(jarc, plant, ctrl, road, adjoint=jarc.AutodiffAdjoint()))
    fwd_f, _ = _programs(jax, _fused_e1(R, consts))
    _, grad_fc = _programs(jax, _fused_e1(R, consts, checkpoint=True))
    n_samples = int(round(HORIZON * 2000))
    fwd_res = {}
    for b in fwd_batches:
        keys = jax.random.split(jax.random.PRNGKey(0), b)
        for name, f in (("jarc", fwd_j), ("fused", fwd_f)):
            first, best = _time(jax, f, (gains, keys), reps_f)
            fwd_res[(name, b)] = (first, best)
            rows.append((f"forward {name}", b, b * n_samples / best, best, first - best))
            say(
                f"  {name:6s} batch {b:5d}: {b * n_samples / best:10.4g} steps/s  "
                f"(best {best:.3f} s, compile {first - best:.2f} s)"
            )
    # NumPy at the reference batch (shorter horizon), in back-to-back pairs with jarc's forward
    np_pair = _numpy_paired(
        jax,
        R,
        consts,
        fwd_j,
        gains,
        jax.random.split(jax.random.PRNGKey(0), ref_batch),
        np_horizon,
        numpy_pairs,
    )
    np_rate = np_pair["numpy_steps_per_s"]
    np_wall = ref_batch * int(round(np_horizon * 2000)) / np_rate
    rows.append(("forward numpy", ref_batch, np_rate, np_wall, 0.0))
    say(
        f"  numpy  batch {ref_batch:5d}: {np_rate:10.4g} steps/s  (median of {numpy_pairs} "
        f"calls, {np_wall:.3f} s for {np_horizon} s horizon); jarc / numpy in back-to-back "
        "pairs: median {:.1f}x (range {:.1f}-{:.1f})".format(
            np_pair["ratio"], *np_pair["ratio_range"]
        )
    )
    rb = ref_batch if ("jarc", ref_batch) in fwd_res else fwd_batches[-1]
    jarc_rate = rb * n_samples / fwd_res[("jarc", rb)][1]
    fused_rate = rb * n_samples / fwd_res[("fused", rb)][1]

    # --- 3. gradient -----------------------------------------------------------------------------
    say(
        "\n[gradient] grad of mean(e1^2) w.r.t. ARCGains; ratio = grad wall / forward wall; "
        "jarc = default (DiscreteAdjoint, controller-only checkpoint), jarc-autodiff = "
        "AutodiffAdjoint() (per-sample checkpoint)"
    )
    grad_res, paired = {}, {}
    for b in grad_batches:
        keys = jax.random.split(jax.random.PRNGKey(0), b)
        if ("jarc", b) not in fwd_res:
            for name, f in (("jarc", fwd_j), ("fused", fwd_f)):
                fwd_res[(name, b)] = _time(jax, f, (gains, keys), reps_f)
        # the references' gradients only at the reference batch (time budget)
        grads = (
            (("jarc", grad_j, "jarc"),)
            if quick or b != ref_batch
            else (
                ("jarc", grad_j, "jarc"),
                ("jarc-autodiff", grad_ja, "jarc"),
                ("fused+ckpt", grad_fc, "fused"),
            )
        )
        for name, g, fname in grads:
            first, best = _time(jax, g, (gains, keys), reps_g if b <= ref_batch else 1)
            ratio = best / fwd_res[(fname, b)][1]
            grad_res[(name, b)] = (first, best, ratio)
            rows.append((f"grad {name}", b, b * n_samples / best, best, first - best))
            say(
                f"  {name:13s} batch {b:5d}: {best:.3f} s, {ratio:.2f} x forward, "
                f"compile {first - best:.2f} s"
            )
        paired[b] = _paired_ratio(jax, fwd_j, grad_j, (gains, keys), 5 if b <= ref_batch else 2)
        say(
            "  jarc          batch {:5d}: gradient/forward in back-to-back pairs: median "
            "{:.2f}x (range {:.2f}-{:.2f})".format(b, *paired[b])
        )

    # --- 3b. a plant without a written-out VJP (a user's plant) -----------------------------------
    nb = 64 if quick else ref_batch
    say(
        f"\n[plant without vector_field_vjp] QuarterCar with the autodiff VJP, batch {nb}: "
        "default (DiscreteAdjoint, autodiff VJP at the stage points) vs AutodiffAdjoint()"
    )

    class QuarterCarWithoutVJP(jarc.QuarterCar):
        vector_field_vjp = jarc.extend.AbstractPlant.vector_field_vjp

    user_plant = QuarterCarWithoutVJP()
    keys = jax.random.split(jax.random.PRNGKey(0), nb)
    user = {}
    for name, adjoint in (("default", None), ("autodiff", jarc.AutodiffAdjoint())):
        f, g = _programs(jax, _jarc_e1(jarc, user_plant, ctrl, road, adjoint=adjoint))
        user[name] = (
            _time(jax, f, (gains, keys), reps_f)[1],
            _time(jax, g, (gains, keys), reps_g)[1],
        )
        say(
            f"  {name:8s}: forward {user[name][0]:.3f} s, gradient {user[name][1]:.3f} s "
            f"({user[name][1] / user[name][0]:.2f}x)"
        )
    say(
        f"  default / autodiff wall: forward {user['default'][0] / user['autodiff'][0]:.2f}, "
        f"gradient {user['default'][1] / user['autodiff'][1]:.2f}"
    )

    # --- 4. memory (fresh subprocesses) ----------------------------------------------------------
    say(f"\n[memory] gradient, batch {mem_batch} x {HORIZON} s, fresh subprocess each")
    jarc_mem = dict(impl="jarc", batch=mem_batch)
    mem_cfgs = [
        ("jarc default", dict(jarc_mem, adjoint="default", run=True)),
        ("jarc autodiff, ckpt", dict(jarc_mem, adjoint="autodiff", checkpoint=True, run=True)),
        ("jarc discrete, no ckpt", dict(jarc_mem, adjoint="discrete", checkpoint=False, run=False)),
    ]
    if not quick:
        mem_cfgs.append(
            (
                "fused checkpoint=True",
                dict(impl="fused", checkpoint=True, batch=mem_batch, run=True),
            )
        )
    mem_res = {}
    for label, cfg in mem_cfgs:
        r = _spawn("memory", cfg)
        mem_res[label] = r
        if "error" in r:
            say(f"  {label:24s}: error {r['error']}")
            continue
        peak = (
            f"peak RSS {r['peak_rss_gb']:.2f} GB (run {r['wall_s']:.1f} s)"
            if "peak_rss_gb" in r
            else "not run (XLA analysis only)"
        )
        say(
            f"  {label:24s}: XLA temp {r['temp_gb']:.3f} GB + args {r['args_gb']:.4f} GB + out "
            f"{r['out_gb']:.6f} GB; {peak}"
        )

    # --- 5. float32 vs float64 -------------------------------------------------------------------
    fb = 64 if quick else 256
    say(f"\n[float32 vs float64] jarc forward, batch {fb}, fresh subprocess each")
    f64 = _spawn("float", dict(x64=True, batch=fb, repeats=reps_f))
    f32 = _spawn("float", dict(x64=False, batch=fb, repeats=reps_f))
    if "error" in f64 or "error" in f32:
        say(f"  error: {f64.get('error')} {f32.get('error')}")
        fl = None
    else:
        fl = {
            "speedup": f32["steps_per_s"] / f64["steps_per_s"],
            "rel_std": f32["std_e1_mean"] / f64["std_e1_mean"] - 1,
            "rel_std_ideal": f32["std_e1_ideal"] / f64["std_e1_ideal"] - 1,
        }
        for r in (f64, f32):
            say(
                f"  {r['dtype']}: {r['steps_per_s']:.4g} steps/s, compile {r['compile_s']:.2f} s, "
                f"mean std(e1) {r['std_e1_mean']:.6g} N, std(e1) ideal sensors "
                f"{r['std_e1_ideal']:.6g} N"
            )
        say(
            f"  float32/float64 throughput {fl['speedup']:.2f}x; std(e1) rel. difference "
            f"{fl['rel_std']:+.2e} (default), {fl['rel_std_ideal']:+.2e} (no noise/quantisation)"
        )

    # --- 6. runtime threads (fresh subprocesses) -------------------------------------------------
    core_batches = [(1, 3), (64, 3)] if quick else [(1, 3), (256, 3), (1024, 1)]
    n_cpu = len(os.sched_getaffinity(0))
    say(
        "\n[XLA runtime threads] jarc forward and gradient: all cores (XLA's default), one "
        f"core (jarc.use_cpu_cores(1)), and the batch split over {n_cpu} CPU devices "
        "(jarc.use_cpu_devices + jarc.batch_map); fresh subprocess each, back-to-back pairs"
    )
    configs = [("all cores", dict(cores=None)), ("one core", dict(cores=1))]
    if n_cpu > 1:
        configs.append(
            (
                f"{n_cpu} devices",
                dict(
                    cores=None,
                    devices=n_cpu,
                    numpy_batch=ref_batch,
                    numpy_horizon=np_horizon,
                    numpy_pairs=numpy_pairs,
                ),
            )
        )
    cores_res = {}
    for label, cfg in configs:
        batches = [(b, p) for b, p in core_batches if b % cfg.get("devices", 1) == 0]
        r = _spawn("cores", dict(cfg, batches=batches), timeout=900)
        cores_res[label] = r
        if "error" in r:
            say(f"  {label}: error {r['error']}")
            continue
        for b, _ in batches:
            m = r[str(b)]
            say(
                f"  {label:9s} ({r['cpus']} CPU, {r['devices']} device) batch {b:5d}: forward "
                f"{m['forward_s']:.3f} s ({b * n_samples / m['forward_s']:.3g} steps/s, "
                f"{b * n_samples / m['forward_s'] / np_rate:.1f}x the main process's "
                f"NumPy), gradient {m['gradient_s']:.3f} s, paired ratio {m['ratio']:.2f}x "
                f"({m['ratio_range'][0]:.2f}-{m['ratio_range'][1]:.2f})"
            )
    base = cores_res["all cores"]
    for label, r in cores_res.items():
        if label == "all cores" or "error" in r or "error" in base:
            continue
        for b, _ in core_batches:
            if str(b) in r:
                a, o = base[str(b)], r[str(b)]
                say(
                    f"  batch {b:5d}, {label} / all cores wall: forward "
                    f"{o['forward_s'] / a['forward_s']:.2f}, gradient "
                    f"{o['gradient_s'] / a['gradient_s']:.2f}"
                )

    # --- summary table ---------------------------------------------------------------------------
    say("\n| measurement | batch | control steps/s | best wall (s) | compile (s) |")
    say("|---|---:|---:|---:|---:|")
    for name, b, rate, best, comp in rows:
        say(f"| {name} | {b} | {rate:.3g} | {best:.3f} | {comp:.2f} |")

    say("\n| target | measured | met |")
    say("|---|---|---|")

    def target(label, value, ok):
        say(f"| {label} | {value} | {'yes' if ok else 'NO'} |")

    target(
        "agreement jarc/fused/numpy std(e1) <= 1e-6 rel",
        f"{agree['rel_fused']:+.1e}, {agree['rel_numpy']:+.1e}",
        ok_agree,
    )
    target(
        f"jarc >= 70% of hand-fused (batch {rb})",
        f"{jarc_rate / fused_rate:.0%}",
        jarc_rate >= 0.7 * fused_rate,
    )
    target(
        f"jarc >= 20x NumPy (batch {ref_batch}, one device, median of back-to-back pairs)",
        "{:.1f}x ({:.1f}-{:.1f})".format(np_pair["ratio"], *np_pair["ratio_range"]),
        np_pair["ratio"] >= 20,
    )
    for b, (median, low, high) in paired.items():
        target(
            f"jarc gradient <= 4x forward (batch {b}, median of paired runs, all cores)",
            f"{median:.2f}x ({low:.2f}-{high:.2f})",
            median <= 4,
        )
    for label, r in cores_res.items():
        if "numpy" in r:
            p = r["numpy"]
            target(
                f"jarc >= 20x NumPy (batch {ref_batch}, split over {label} by jarc.batch_map; "
                "median of back-to-back pairs)",
                "{:.1f}x ({:.1f}-{:.1f}; {:.3g} vs {:.3g} steps/s)".format(
                    p["ratio"],
                    *p["ratio_range"],
                    p["jarc_steps_per_s"],
                    p["numpy_steps_per_s"],
                ),
                p["ratio"] >= 20,
            )
    for label, r in cores_res.items():
        for b, _ in core_batches:
            m = r.get(str(b), {})
            if label != "all cores" and m and b > 1:
                target(
                    f"jarc gradient <= 4x forward (batch {b}, paired, {label})",
                    f"{m['ratio']:.2f}x ({m['ratio_range'][0]:.2f}-{m['ratio_range'][1]:.2f})",
                    m["ratio"] <= 4,
                )
    comp_f = fwd_res[("jarc", rb)][0] - fwd_res[("jarc", rb)][1]
    gb = grad_batches[0]
    comp_g = grad_res[("jarc", gb)][0] - grad_res[("jarc", gb)][1]
    target(
        f"jarc compile <= 10 s (forward b{rb} / gradient b{gb})",
        f"{comp_f:.1f} s / {comp_g:.1f} s",
        max(comp_f, comp_g) <= 10,
    )
    m = mem_res.get("jarc default", {})
    if "peak_rss_gb" in m:
        target(
            f"gradient batch {mem_batch} x 3 s within 4 GB",
            f"peak RSS {m['peak_rss_gb']:.2f} GB, XLA temp {m['temp_gb']:.2f} GB",
            m["peak_rss_gb"] <= 4.0,
        )
    if fl is not None:
        say(
            f"| float32 vs float64 (info) | {fl['speedup']:.2f}x throughput, std(e1) "
            f"{fl['rel_std']:+.1e} rel | - |"
        )
    say(f"\ntotal wall time {time.perf_counter() - t_start:.0f} s")
    del notes


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "--worker":
        kind, cfg = sys.argv[2], json.loads(sys.argv[3])
        workers = {"memory": worker_memory, "float": worker_float, "cores": worker_cores}
        res = workers[kind](cfg)
        print(json.dumps(res))
        sys.exit(0)
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="smaller batches, fewer repeats (~4 min)")
    main(ap.parse_args().quick)
