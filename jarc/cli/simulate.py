"""`jarc simulate quarter-car`: one closed-loop rollout of seed 1's LQ + one-state ARC, its
metrics table, `metrics.json` and `force_tracking.png` (`jarc.simulate`)."""

import dataclasses
import time

from ._common import (
    MAX_SEED,
    RolloutDiverged,
    check_memory,
    check_seed,
    check_writable,
    enable_x64,
    positive_float,
    print_metrics,
    save_figure,
    shape_bytes,
    writable_out,
)


def register(subparsers, summary: str) -> None:
    sim = subparsers.add_parser("simulate", help=summary, description=__doc__)
    systems = sim.add_subparsers(dest="system", required=True)
    qc = systems.add_parser("quarter-car", help="seed 1: LQ + one-state ARC active suspension")
    qc.add_argument("--road", choices=["sine", "bump", "iso"], default="sine")
    qc.add_argument(
        "--amplitude",
        type=float,
        default=0.01,
        help="sine amplitude / bump height, m (literal paper: 0.1)",
    )
    qc.add_argument("--frequency", type=float, default=5.0, help="sine road frequency, Hz")
    qc.add_argument("--bump-start", type=float, default=0.5, help="s")
    qc.add_argument("--bump-duration", type=float, default=0.1, help="s")
    qc.add_argument("--road-class", default="C", help="ISO 8608 class A-H")
    qc.add_argument("--speed", type=float, default=20.0, help="vehicle speed on an ISO road, m/s")
    qc.add_argument("--eps", type=float, default=15000.0, help="eps11 = eps12, N^2/s")
    qc.add_argument("--p1", type=float, default=140.0, help="1/s")
    qc.add_argument("--filter-frequency", type=float, default=30.0, help="F_d' filter corner, Hz")
    qc.add_argument("--fs", type=float, default=2000.0, help="controller sample rate, Hz")
    qc.add_argument("--horizon", type=float, default=3.0, help="s")
    qc.add_argument("--substeps", type=int, default=10, help="integrator steps per sample")
    qc.add_argument("--seed", type=int, default=0)
    qc.add_argument("--no-noise", action="store_true")
    qc.add_argument("--no-lag", action="store_true")
    qc.add_argument("--no-quantize", action="store_true")
    qc.add_argument("--no-dac", action="store_true")
    qc.add_argument("--no-saturation", action="store_true")
    qc.add_argument("--out", default="out", help="output directory")
    qc.set_defaults(run=run)


def _road(args):
    import jax

    import jarc

    if args.road == "sine":
        return jarc.SineRoad(amplitude=args.amplitude, frequency=args.frequency)
    if args.road == "bump":
        return jarc.signals.BumpRoad(
            height=args.amplitude, start=args.bump_start, duration=args.bump_duration
        )
    return jarc.ISO8608Road.from_class(
        args.road_class, speed=args.speed, key=jax.random.key(args.seed + 1)
    )


def run(args) -> dict:
    """One rollout, metrics table, metrics.json, force_tracking.png.

    A diverged rollout (`ok` False) has no results: instead of the table it prints when it
    failed, stores `ok: false`, `failure_time_s` and the metrics as null (`ok` and
    `failure_time` excepted) in metrics.json, still draws the figure (the failure time marked)
    and raises `RolloutDiverged` (exit status 1). Every flag is checked before `--out` is
    created or anything is compiled."""
    check_writable(args.out)
    check_seed(args.seed)
    if args.road == "iso" and args.seed >= MAX_SEED:  # the road's key is --seed + 1
        raise ValueError(f"--seed with --road iso must be at most {MAX_SEED - 1}, got {args.seed}")
    if args.road == "iso" and args.road_class not in tuple("ABCDEFGH"):
        raise ValueError(f"--road-class must be an ISO 8608 class A-H, got {args.road_class!r}")
    positive_float(args.fs, "--fs", "Hz")
    positive_float(args.horizon, "--horizon", "s")
    enable_x64()
    import jax

    import jarc

    try:
        jarc.extend.num_samples(args.horizon, args.fs)
    except ValueError as err:
        raise ValueError(f"--horizon {args.horizon:g} s at --fs {args.fs:g} Hz: {err}") from None

    plant = jarc.QuarterCar()
    controller = jarc.OneStateARC.from_plant(plant, sample_rate=args.fs)
    gains = dataclasses.replace(
        controller.default_gains(),
        p1=args.p1,
        eps11=args.eps,
        eps12=args.eps,
        filter_frequency=args.filter_frequency,
    )
    road = _road(args)
    sensor = jarc.SensorChain.quarter_car(
        lag=not args.no_lag, noise=not args.no_noise, quantize=not args.no_quantize
    )
    driver = jarc.CurrentDriver(
        saturate=not args.no_saturation, dac=not (args.no_saturation or args.no_dac)
    )
    # Inside `jax.jit` the leaves are tracers and `simulate` cannot check them: check here.
    jarc.validate(plant, controller, gains, road, sensor=sensor, driver=driver)
    integrator = jarc.FixedStep(substeps=args.substeps)

    def rollout(g, key):
        return jarc.simulate(
            plant,
            controller,
            g,
            road,
            horizon=args.horizon,
            key=key,
            sensor=sensor,
            driver=driver,
            integrator=integrator,
        )

    check_memory(
        f"--horizon {args.horizon:g} at --fs {args.fs:g}",
        "the rollout",
        shape_bytes(rollout, gains, jax.random.key(args.seed)),
    )
    out = writable_out(args.out)
    simulate = jax.jit(rollout)
    start = time.perf_counter()
    rollout = jax.block_until_ready(simulate(gains, jax.random.key(args.seed)))
    wall = time.perf_counter() - start
    ok = bool(rollout.ok)
    failure_time = None if ok else float(rollout.failure_time)
    metrics = {k: float(v) for k, v in jarc.quarter_car_metrics(rollout).items()}
    title = (
        f"jarc simulate quarter-car ({args.road} road, f_s = {args.fs:g} Hz, {args.horizon:g} s)"
    )
    if ok:
        print_metrics(metrics, title)
    else:
        # the trajectory is frozen from the failing sample on: its statistics are not results
        metrics = {k: v if k in ("ok", "failure_time") else None for k, v in metrics.items()}
        print(title)
        print(f"the rollout diverged at t = {failure_time:g} s (failure_time): no metrics")
    print(f"(compile + run {wall:.2f} s)")
    payload = {
        "scenario": {
            "plant": "QuarterCar (seed 1 Table 1)",
            "controller": "LQ + one-state ARC",
            "road": args.road,
            "amplitude_m": args.amplitude,
            "frequency_hz": args.frequency,
            "eps": args.eps,
            "p1": args.p1,
            "sample_rate_hz": args.fs,
            "horizon_s": args.horizon,
            "substeps": args.substeps,
            "seed": args.seed,
        },
        "ok": ok,
        "failure_time_s": failure_time,
        "metrics": metrics,
    }
    if not ok:
        payload["note"] = "the rollout diverged at failure_time_s: its metrics are null"
    jarc.io.write_json(out / "metrics.json", payload)
    title = "LQ + one-state ARC force tracking"
    if not ok:
        title += f" (diverged at t = {failure_time:g} s)"
    fig, _ = jarc.plots.plot_force_tracking(rollout, title=title)
    save_figure(fig, out / "force_tracking.png", dpi=120)
    print(f"wrote {out / 'metrics.json'} and {out / 'force_tracking.png'}")
    if not ok:
        raise RolloutDiverged(
            f"the rollout diverged at t = {failure_time:g} s; "
            f"{out / 'metrics.json'} has ok: false and null metrics"
        )
    return payload
