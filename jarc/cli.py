"""`jarc` command line: thin wrappers that parse, call the library, print a table, write files.

The application layer: it imports the seed studies (and later `tuning`) lazily, in the
handlers that need them.

Exit status: 0 done; 1 the simulated rollout diverged (`jarc simulate`: the figure and
metrics.json are written, with `ok: false`, `failure_time_s` and null metrics); 2 bad input
(a parameter, or an `--out` that cannot be written: checked before anything runs)."""

import argparse
import dataclasses
import json
import os
import pathlib
import sys
import time


EXIT_DIVERGED = 1
EXIT_BAD_INPUT = 2


class RolloutDiverged(Exception):
    """The simulated closed loop diverged: its files are written, its metrics withheld."""


def _enable_x64():
    import jax

    jax.config.update("jax_enable_x64", True)


def _jsonable(x):
    from .seeds._report import jsonable

    return jsonable(x)


def _writable_out(path: str) -> pathlib.Path:
    """Create the `--out` directory and write (then remove) a probe file in it, so that an
    unwritable place is a clear error before anything is simulated."""
    out = pathlib.Path(path)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {path}: exists and is not a directory")
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / f".jarc-write-probe-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as err:
        raise ValueError(f"--out {path}: cannot write there ({err.strerror or err})") from err
    return out


def _close(fig) -> None:
    import matplotlib.pyplot as plt

    plt.close(fig)


def _print_table(rows: dict[str, float], title: str) -> None:
    width = max(len(k) for k in rows)
    print(title)
    print("-" * (width + 16))
    for name, value in rows.items():
        print(f"{name:<{width}}  {value:>13.6g}")


def _build_road(args):
    import jax

    import jarc

    if args.road == "sine":
        return jarc.SineRoad(amplitude=args.amplitude, frequency=args.frequency)
    if args.road == "bump":
        return jarc.BumpRoad(
            height=args.amplitude, start=args.bump_start, duration=args.bump_duration
        )
    return jarc.ISO8608Road.from_class(
        args.road_class, speed=args.speed, key=jax.random.key(args.seed + 1)
    )


def simulate_quarter_car(args) -> dict:
    """`jarc simulate quarter-car`: one rollout, metrics table, metrics.json, force_tracking.png.

    A diverged rollout (`ok` False) has no results: instead of the table it prints when it
    failed, stores `ok: false`, `failure_time_s` and the metrics as null (`ok` and
    `failure_time` excepted) in metrics.json, still draws the figure (the failure time marked)
    and raises `RolloutDiverged` (exit status 1)."""
    out = _writable_out(args.out)
    _enable_x64()
    import jax

    import jarc

    plant = jarc.QuarterCar()
    controller = jarc.OneStateARC.from_plant(plant, sample_rate=args.fs)
    gains = dataclasses.replace(
        controller.default_gains(),
        p1=args.p1,
        eps11=args.eps,
        eps12=args.eps,
        filter_frequency=args.filter_frequency,
    )
    road = _build_road(args)
    sensor = jarc.SensorChain.quarter_car(
        lag=not args.no_lag, noise=not args.no_noise, quantize=not args.no_quantize
    )
    driver = jarc.CurrentDriver(
        saturate=not args.no_saturation, dac=not (args.no_saturation or args.no_dac)
    )
    # Inside `jax.jit` the leaves are tracers and `simulate` cannot check them: check here.
    jarc.validate(plant, controller, gains, road, sensor=sensor, driver=driver)
    run = jax.jit(
        lambda g, key: jarc.simulate(
            plant,
            controller,
            g,
            road,
            horizon=args.horizon,
            key=key,
            sensor=sensor,
            driver=driver,
            substeps=args.substeps,
        )
    )
    start = time.perf_counter()
    rollout = jax.block_until_ready(run(gains, jax.random.key(args.seed)))
    wall = time.perf_counter() - start
    ok = bool(rollout.ok)
    failure_time = None if ok else float(rollout.failure_time)
    metrics = {k: float(v) for k, v in jarc.quarter_car_metrics(rollout).items()}
    title = (
        f"jarc simulate quarter-car ({args.road} road, f_s = {args.fs:g} Hz, {args.horizon:g} s)"
    )
    if ok:
        _print_table(metrics, title)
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
        "metrics": _jsonable(metrics),
    }
    if not ok:
        payload["note"] = "the rollout diverged at failure_time_s: its metrics are null"
    (out / "metrics.json").write_text(json.dumps(payload, indent=2))
    title = "LQ + one-state ARC force tracking"
    if not ok:
        title += f" (diverged at t = {failure_time:g} s)"
    fig, _ = jarc.plot_force_tracking(rollout, title=title)
    fig.savefig(out / "force_tracking.png", dpi=120)
    _close(fig)
    print(f"wrote {out / 'metrics.json'} and {out / 'force_tracking.png'}")
    if not ok:
        raise RolloutDiverged(
            f"the rollout diverged at t = {failure_time:g} s; "
            f"{out / 'metrics.json'} has ok: false and null metrics"
        )
    return payload


def reproduce_seed1(args) -> dict:
    """`jarc reproduce seed1`: the whole seed 1 study (figures, report.md, metrics.json)."""
    _writable_out(args.out)
    _enable_x64()

    from .seeds import seed1

    return seed1.reproduce(args.out, quick=args.quick)


def reproduce_seed2(args) -> dict:
    """`jarc reproduce seed2`: Exp. 1, Exp. 2 (Table I), Zeno run (figures, report.md,
    metrics.json)."""
    _writable_out(args.out)
    _enable_x64()

    from .seeds import seed2

    return seed2.reproduce(args.out, quick=args.quick)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="jarc",
        description=__doc__.split("\n\n")[0],
        epilog="exit status: 0 done; 1 the simulated rollout diverged (files written, metrics "
        "null); 2 bad input, an unwritable --out included (checked before anything runs)",
    )
    parser.add_argument(
        "--cpu-cores",
        type=int,
        default=None,
        metavar="N",
        help="run XLA's CPU runtime on N cores (default: all the process may use); on a "
        "2-core machine 1 is faster for gradients, see jarc.use_cpu_cores",
    )
    sub = parser.add_subparsers(dest="command", required=True)

    sim = sub.add_parser("simulate", help="run one closed-loop rollout")
    sim_sub = sim.add_subparsers(dest="system", required=True)
    qc = sim_sub.add_parser("quarter-car", help="seed 1: LQ + one-state ARC active suspension")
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
    qc.set_defaults(func=simulate_quarter_car)

    rep = sub.add_parser("reproduce", help="reproduce a seed paper's figures and claims")
    rep_sub = rep.add_subparsers(dest="paper", required=True)
    s1 = rep_sub.add_parser("seed1", help="seed 1: Figs. 4-16, claims, calibration")
    s1.add_argument("--out", default="out/seed1", help="output directory")
    s1.add_argument("--quick", action="store_true", help="shortened smoke run")
    s1.set_defaults(func=reproduce_seed1)
    s2 = rep_sub.add_parser("seed2", help="seed 2: Table I, Figs. 4-10, claims, Zeno run")
    s2.add_argument("--out", default="out/seed2", help="output directory")
    s2.add_argument("--quick", action="store_true", help="shortened smoke run (6 s)")
    s2.set_defaults(func=reproduce_seed2)
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        if args.cpu_cores is not None:
            from ._engine import use_cpu_cores

            try:
                use_cpu_cores(args.cpu_cores)
            except RuntimeError as err:
                raise ValueError(f"--cpu-cores: {err}") from err
        args.func(args)
    except ValueError as err:
        print(f"jarc: error: {err}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except RolloutDiverged as err:
        print(f"jarc: error: {err}", file=sys.stderr)
        return EXIT_DIVERGED
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
