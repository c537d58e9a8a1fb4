"""`jarc` command line: thin wrappers that parse, call the library, print a table, write files.

The application layer: it imports the seed studies and `tuning` lazily, in the handlers that
need them.

Exit status: 0 done; 1 the simulated rollout diverged (`jarc simulate`: the figure and
metrics.json are written, with `ok: false`, `failure_time_s` and null metrics); 2 bad input
(a parameter, or an `--out` that cannot be written: checked before anything runs); 130
interrupted (`jarc tune` has written a checkpoint: run it again with `--resume`)."""

import argparse
import dataclasses
import json
import os
import pathlib
import sys
import time


EXIT_DIVERGED = 1
EXIT_BAD_INPUT = 2
EXIT_INTERRUPTED = 130


class RolloutDiverged(Exception):
    """The simulated closed loop diverged: its files are written, its metrics withheld."""


def _enable_x64():
    import jax

    jax.config.update("jax_enable_x64", True)


def _jsonable(x):
    from .studies._report import jsonable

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
    integrator = jarc.FixedStep(substeps=args.substeps)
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
            integrator=integrator,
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

    from .studies import quarter_car

    return quarter_car.reproduce(args.out, quick=args.quick)


def reproduce_seed2(args) -> dict:
    """`jarc reproduce seed2`: Exp. 1, Exp. 2 (Table I), Zeno run (figures, report.md,
    metrics.json)."""
    _writable_out(args.out)
    _enable_x64()

    from .studies import cylinder

    return cylinder.reproduce(args.out, quick=args.quick)


#: `jarc montecarlo` defaults per system: controllers, horizon (s), members.
_MC_DEFAULTS = {
    "quarter-car": {"controller": "one-state", "horizon": 3.0, "n": 1000},
    "cylinder": {"controller": "etarc", "horizon": 30.0, "n": 200},
}


def _add_search_flags(parser, *, risk: str, screen: int, learning_rate: float, out: str) -> None:
    """The flags both `jarc tune` commands share (`jarc._cli_tune._search`): the batch sizes,
    the risk, the smoothed estimator's pairs, the screen, the Adam rate, the baselines' budget,
    the seed, the output and the checkpoints; the defaults that differ are arguments."""
    parser.add_argument("--members", type=int, default=8, help="training members per step")
    parser.add_argument("--validation-members", type=int, default=16, help="validation members")
    parser.add_argument(
        "--risk", default=risk, help="mean, cvar:ALPHA or blend:WEIGHT:ALPHA over the members"
    )
    parser.add_argument(
        "--pairs", type=int, default=8, help="antithetic pairs (smoothed estimator)"
    )
    parser.add_argument(
        "--screen",
        type=int,
        default=screen,
        help="random candidates screened on the validation set; the best (or "
        "the paper's design) starts the gradient (0: start at the paper's)",
    )
    parser.add_argument(
        "--learning-rate",
        type=float,
        default=learning_rate,
        help="Adam rate on log gains (relative change per step)",
    )
    parser.add_argument(
        "--baseline-evaluations",
        type=int,
        default=None,
        help="evaluations per baseline (default: the tuner's wall time instead)",
    )
    parser.add_argument(
        "--seed", type=int, default=0, help="root key of training, validation, held-out"
    )
    parser.add_argument("--out", default=out, help="output directory")
    parser.add_argument("--resume", action="store_true", help="continue from --out/checkpoints")
    parser.add_argument("--checkpoint-every", type=int, default=5, help="steps between checkpoints")


def _add_runtime_flags(parser) -> None:
    """The flags of a batch command's runtime (`_start_runtime`): CPU devices, the
    `jax.distributed` coordinator, process count and number, and the progress bar."""
    parser.add_argument(
        "--devices",
        type=int,
        default=None,
        help="CPU devices to split each batch over (default: one per core)",
    )
    parser.add_argument(
        "--coordinator",
        default=None,
        help="host:port of process 0 for a multi-process run (jax.distributed)",
    )
    parser.add_argument("--num-processes", type=int, default=None, help="processes in the run")
    parser.add_argument("--process-id", type=int, default=None, help="this process's number")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def _start_runtime(args) -> None:
    """The process's JAX runtime for batch work, before any JAX computation: one CPU device
    per core (or `--devices`), and `jax.distributed.initialize` when a coordinator is given (by
    flag or by JAX's own environment variables)."""
    import os

    from ._engine import use_cpu_devices

    coordinator = args.coordinator or os.environ.get("JAX_COORDINATOR_ADDRESS")
    try:
        use_cpu_devices(args.devices)
    except RuntimeError as err:
        raise ValueError(f"--devices: {err}") from err
    if coordinator:
        import jax

        jax.config.update("jax_cpu_collectives_implementation", "gloo")
        jax.distributed.initialize(
            coordinator_address=coordinator,
            num_processes=args.num_processes,
            process_id=args.process_id,
        )


def _uncertainty(spec: str, seed_module):
    import jarc

    if spec == "default":
        return seed_module.default_uncertainty()
    if spec == "nominal":
        return jarc.Uncertainty.nominal()
    path = pathlib.Path(spec)
    if not path.is_file():
        raise ValueError(
            f"--uncertainty must be 'default', 'nominal' or a JSON file, got {spec!r} (no such file)"
        )
    return jarc.Uncertainty.from_json(str(path))


def montecarlo_command(args) -> dict:
    """`jarc montecarlo quarter-car|cylinder`: per controller, a Monte Carlo over the
    uncertainty; a table, summary.json, samples.npz and figures in `--out`."""
    out = _writable_out(args.out)
    if args.n is not None and (args.n < 1):
        raise ValueError(f"--n must be an integer >= 1, got {args.n} members")
    defaults = _MC_DEFAULTS[args.system]
    n = defaults["n"] if args.n is None else args.n
    horizon = defaults["horizon"] if args.horizon is None else args.horizon
    controllers = [c.strip() for c in (args.controller or defaults["controller"]).split(",")]
    from .studies import cylinder, quarter_car

    seed_module = quarter_car if args.system == "quarter-car" else cylinder
    known = (
        tuple(quarter_car.MONTECARLO_CONTROLLERS)
        if args.system == "quarter-car"
        else cylinder.MONTECARLO_CONTROLLERS
    )
    unknown = [c for c in controllers if c not in known]
    if unknown:
        raise ValueError(f"--controller: unknown {unknown} for {args.system}; choose from {known}")
    uncertainty = _uncertainty(args.uncertainty, seed_module)
    _start_runtime(args)
    _enable_x64()
    import jax
    import numpy as np

    import jarc

    results, summaries = {}, {}
    for name in controllers:
        if args.system == "quarter-car":
            scenario, gains = quarter_car.make_scenario(name, horizon=horizon)
        else:
            scenario, gains = cylinder.make_scenario(name, network=args.network, horizon=horizon)
        if jax.process_index() == 0:
            print(
                f"{args.system} {name}: {n} members x {horizon:g} s, {uncertainty.label or 'custom'} uncertainty, "
                f"{len(jax.local_devices())} device(s) x {jax.process_count()} process(es)"
            )
        result = jarc.montecarlo(
            scenario,
            uncertainty,
            gains,
            n=n,
            key=args.seed,
            chunk=args.chunk,
            block=args.block,
            out=out / name,
            resume=args.resume,
            progress=not args.no_progress,
        )
        results[name] = result
        summaries[name] = {
            **result.summary,
            "seconds": result.seconds,
            "devices": result.devices,
            "processes": result.processes,
            "spec": result.spec,
        }
    if jax.process_index() != 0:
        return summaries
    for name, result in results.items():
        _print_montecarlo_table(name, result)
    payload = {
        "system": args.system,
        "uncertainty": uncertainty.to_json(),
        "perturbs": "the true plant only" if not uncertainty.perturb_model else "plant and model",
        "controllers": summaries,
    }
    (out / "summary.json").write_text(json.dumps(_jsonable(payload), indent=2))
    np.savez(
        out / "samples.npz",
        **{f"{c}/{k}": v for c, r in results.items() for k, v in r.samples().items()},
    )
    figures = _montecarlo_figures(results, out)
    print(f"wrote {out / 'summary.json'}, {out / 'samples.npz'} and {len(figures)} figures")
    return payload


def _print_montecarlo_table(name, result) -> None:
    s = result.summary
    bound = "upper bound" if s.get("failure_upper_bound_only") else "95% CI"
    print(
        f"\n{name}: failures {s['failures']}/{s['n']} = {s['failure_fraction']:.4g} "
        f"({bound} [{s['failure_ci_low']:.3g}, {s['failure_ci_high']:.3g}]), "
        f"{result.seconds:.1f} s"
    )
    width = max(len(m) for m in result.metrics)
    print(f"{'metric':<{width}}  {'p50':>11} {'p90':>11} {'p99':>11} {'CVaR0.9':>11} {'max':>11}")
    for metric in result.metrics:
        cells = [s.get(f"{metric}_{k}") for k in ("p50", "p90", "p99", "cvar90", "max")]
        text = " ".join(f"{c:>11.4g}" if c is not None else f"{'-':>11}" for c in cells)
        print(f"{metric:<{width}}  {text}")
    primary = next(iter(result.metrics))
    for w in s["worst"][primary][:3]:
        draws = ", ".join(f"{k}={v:.4g}" for k, v in w["draws"].items())
        what = f"failed at {w['failure_time']:.3g} s" if not w["ok"] else f"{w['value']:.4g}"
        print(f"  worst {primary}: member {w['index']}, {what} ({draws})")


def _montecarlo_figures(results, out: pathlib.Path) -> list:
    import jarc

    written = []
    first = next(iter(results.values()))
    for metric in first.metrics:
        fig, _ = jarc.plot_ecdf({c: {"ok": r.ok, **r.metrics} for c, r in results.items()}, metric)
        written.append(out / f"ecdf_{metric}.png")
        fig.savefig(written[-1], dpi=110)
        _close(fig)
    for name, r in results.items():
        if not r.draws:
            continue
        primary = next(iter(r.metrics))
        fig, _ = jarc.plot_metric_vs_parameters(r.metrics[primary], r.ok, r.draws, primary)
        written.append(out / f"{name}_{primary}_vs_parameters.png")
        fig.savefig(written[-1], dpi=110)
        _close(fig)
        ranked = [p for p, _ in jarc.parameter_importance(r.metrics[primary], r.ok, r.draws)]
        if len(ranked) >= 2:
            fig, _ = jarc.plot_failure_map(r.ok, r.draws, ranked[0], ranked[1])
            written.append(out / f"{name}_failure_map.png")
            fig.savefig(written[-1], dpi=110)
            _close(fig)
    return written


def tune_command(args) -> dict:
    """`jarc tune quarter-car` (`jarc._cli_tune`, imported when the command runs)."""
    from ._cli_tune import tune_command as run

    return run(args)


def tune_cylinder_command(args) -> dict:
    """`jarc tune cylinder` (`jarc._cli_tune_cylinder`, imported when the command runs)."""
    from ._cli_tune_cylinder import tune_cylinder_command as run

    return run(args)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="jarc",
        description=__doc__.split("\n\n")[0],
        epilog="exit status: 0 done; 1 the simulated rollout diverged (files written, metrics "
        "null); 2 bad input, an unwritable --out included (checked before anything runs); "
        "130 interrupted (jarc tune: rerun with --resume)",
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
    mc = sub.add_parser("montecarlo", help="batched Monte Carlo robustness run")
    mc_sub = mc.add_subparsers(dest="system", required=True)
    for system, text in (("quarter-car", "seed 1 quarter car"), ("cylinder", "seed 2 cylinder")):
        d = _MC_DEFAULTS[system]
        m = mc_sub.add_parser(system, help=f"{text}: robustness over the default uncertainty")
        m.add_argument("--n", type=int, default=None, help=f"members (default {d['n']})")
        m.add_argument("--chunk", type=int, default=256, help="members per chunk file (>= 2)")
        m.add_argument("--block", type=int, default=128, help="members per device per call")
        m.add_argument(
            "--controller",
            default=None,
            help=f"comma-separated controllers (default {d['controller']})",
        )
        m.add_argument("--horizon", type=float, default=None, help=f"s (default {d['horizon']:g})")
        m.add_argument("--uncertainty", default="default", help="default, nominal or FILE.json")
        m.add_argument("--seed", type=int, default=0, help="key of the draws and the noise")
        m.add_argument("--resume", action="store_true", help="skip chunks already in --out")
        m.add_argument("--out", default=f"out/montecarlo-{system}", help="output directory")
        _add_runtime_flags(m)
        if system == "cylinder":
            m.add_argument(
                "--network", default="ideal", help="ideal, ratecap:RATE (updates/s) or congestion"
            )
        m.set_defaults(func=montecarlo_command)
    tune = sub.add_parser("tune", help="robust gradient tuning of controller gains")
    tune_sub = tune.add_subparsers(dest="system", required=True)
    t = tune_sub.add_parser("quarter-car", help="seed 1 quarter car: tune the ARC's gains")
    t.add_argument("--controller", default="one-state", help="one-state, two-state or eps-adaptive")
    t.add_argument(
        "--gains",
        default=None,
        help="comma-separated gains to tune (default: the controller's space)",
    )
    t.add_argument("--steps", type=int, default=40, help="optimiser steps")
    t.add_argument("--heldout", type=int, default=512, help="held-out members (random roads)")
    t.add_argument(
        "--test-members",
        type=int,
        default=32,
        help="held-out members of the paper's sine-road test",
    )
    t.add_argument("--horizon", type=float, default=1.0, help="training horizon, s")
    t.add_argument("--heldout-horizon", type=float, default=3.0, help="held-out horizon, s")
    t.add_argument(
        "--estimator",
        default=None,
        help="pathwise, smoothed or auto (default: pathwise for one-state, whose "
        "gradient check passes; auto for the others)",
    )
    t.add_argument(
        "--baselines",
        default="random,cma",
        help="comma-separated searches on the same validation set: random, cma, "
        "grid (2 gains), or none",
    )
    _add_search_flags(t, risk="cvar:0.75", screen=32, learning_rate=0.2, out="out/tune")
    _add_runtime_flags(t)
    t.set_defaults(func=tune_command)
    c = tune_sub.add_parser(
        "cylinder", help="seed 2 cylinder: tune the ARC's gains and the trigger's thresholds"
    )
    c.add_argument(
        "--trigger",
        default="etarc",
        help="etarc (k1, K2, K3, sigma, m), c1 or c2 (k1, K2, K3, m), arc or rc (k1, K2, K3)",
    )
    c.add_argument(
        "--network",
        default="ideal",
        help="ideal, ratecap:RATE (updates/s) or congestion, optionally @PERIOD (s, "
        "must be the controller's 0.001)",
    )
    c.add_argument("--gamma", default="tamed", help="tamed (default) or paper (the printed Gamma)")
    c.add_argument(
        "--relaxation",
        type=float,
        default=None,
        metavar="T",
        help="experiment: train on a straight-through trigger of temperature T (V; "
        "hard forward, sigmoid backward), the estimator still per gain by "
        "check_estimators; every reported number from the hard trigger",
    )
    c.add_argument(
        "--bounds",
        default=None,
        help="NAME=LOW:HIGH,... replacing the space's default bounds (gain units)",
    )
    c.add_argument(
        "--rate-limit",
        default="paper",
        help="mean transmissions/s allowed (a constraint); paper (default: the paper "
        "design's mean rate on training draws) or none",
    )
    c.add_argument(
        "--drop-limit",
        default="none",
        help="mean drop fraction allowed (a constraint, in (0, 1]) over a network that "
        "drops (ratecap:R, congestion); paper (the paper design's on training draws) "
        "or none (default)",
    )
    c.add_argument(
        "--certify",
        type=int,
        default=4,
        help="Exp. 2 S-curve members per evaluation that must also meet the rate "
        "budget (the paper design's rate there under --rate-limit paper; 0: none)",
    )
    c.add_argument(
        "--rate-weight",
        type=float,
        default=0.0,
        help="weight of transmissions_per_s / 150 in the loss (>= 0)",
    )
    c.add_argument(
        "--pareto",
        default=None,
        metavar="W1,W2,...",
        help="the tracking-communication front instead of one run: one tuning per "
        "communication weight (no rate budget), warm-started from its neighbour; "
        "writes pareto.json and pareto.png",
    )
    c.add_argument(
        "--grid",
        type=int,
        default=8,
        help="with --pareto: the (sigma, m) grid's values per threshold at the paper's "
        "k, scored beside the front (0: none)",
    )
    c.add_argument(
        "--steps",
        type=int,
        default=None,
        help="optimiser steps per run (default 50, 80 per weight of --pareto; a run "
        "stops after --patience without a better validation)",
    )
    c.add_argument(
        "--patience",
        type=int,
        default=None,
        help="validations without improvement before a run stops (default 10, 25 "
        "per weight of --pareto)",
    )
    c.add_argument(
        "--heldout",
        type=int,
        default=256,
        help="held-out members of each held-out set (the Exp. 2 S-curve, the unseen "
        "sinusoid, the S-curve over RateCap(250), the other Gamma)",
    )
    c.add_argument("--horizon", type=float, default=2.0, help="training horizon, s")
    c.add_argument(
        "--heldout-horizon",
        type=float,
        default=30.0,
        help="held-out horizon, s (default: the full Exp. 2 S-curve)",
    )
    c.add_argument(
        "--estimator",
        default=None,
        help="pathwise, smoothed or auto (default auto: check_estimators per gain)",
    )
    c.add_argument(
        "--baselines",
        default="random,cma",
        help="comma-separated searches on the same validation set: random, cma, or none",
    )
    _add_search_flags(c, risk="mean", screen=16, learning_rate=0.3, out="out/tune-cylinder")
    _add_runtime_flags(c)
    c.set_defaults(func=tune_cylinder_command)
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
    except KeyboardInterrupt:
        print("jarc: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
