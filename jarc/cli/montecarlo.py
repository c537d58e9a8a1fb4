"""`jarc montecarlo quarter-car|cylinder`: per controller, a Monte Carlo over the seed's
uncertainty (`jarc.montecarlo`): a table, `summary.json`, `samples.npz` and figures."""

import pathlib

from ._common import (
    add_runtime_flags,
    check_memory,
    check_out,
    check_runtime,
    check_seed,
    enable_x64,
    lock_out,
    parse_network,
    physical_memory,
    positive_float,
    positive_int,
    record_bytes,
    save_figure,
    start_runtime,
    whole_samples,
    writable_out,
)


#: The defaults per system: controllers, horizon (s), members.
DEFAULTS = {
    "quarter-car": {"controller": "one-state", "horizon": 3.0, "n": 1000},
    "cylinder": {"controller": "etarc", "horizon": 30.0, "n": 200},
}


def register(subparsers, summary: str) -> None:
    mc = subparsers.add_parser("montecarlo", help=summary, description=__doc__)
    systems = mc.add_subparsers(dest="system", required=True)
    for system, text in (("quarter-car", "seed 1 quarter car"), ("cylinder", "seed 2 cylinder")):
        d = DEFAULTS[system]
        m = systems.add_parser(system, help=f"{text}: robustness over the default uncertainty")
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
        m.add_argument(
            "--substeps",
            default="auto",
            help="RK4 substeps per controller sample: auto (the study's choice, checked against "
            "the accuracy budget), check (run jarc.check_substeps for this run's n first and "
            "use its choice) or an integer",
        )
        m.add_argument("--resume", action="store_true", help="skip chunks already in --out")
        m.add_argument(
            "--overwrite",
            action="store_true",
            help="replace the run in a non-empty --out (without it, or --resume, a used --out "
            "is refused)",
        )
        m.add_argument("--out", default=f"out/montecarlo-{system}", help="output directory")
        add_runtime_flags(m)
        if system == "cylinder":
            m.add_argument(
                "--network",
                default="ideal",
                help="ideal, ratecap:RATE (updates/s) or congestion, optionally @PERIOD (s, "
                "must be the controller's 0.001)",
            )
        m.set_defaults(run=run)


def _uncertainty(spec: str, study):
    import jarc

    if spec == "default":
        return study.default_uncertainty()
    if spec == "nominal":
        return jarc.Uncertainty.nominal()
    path = pathlib.Path(spec)
    if not path.is_file():
        raise ValueError(
            f"--uncertainty must be 'default', 'nominal' or a JSON file, got {spec!r} (no such file)"
        )
    try:
        return jarc.Uncertainty.from_json(str(path))
    except ValueError as err:
        raise ValueError(f"--uncertainty {err}") from None


def _substeps_flag(value: str):
    """`--substeps` as "auto", "check" or an integer >= 1."""
    if value in ("auto", "check"):
        return value
    try:
        count = int(value)
    except ValueError:
        count = 0
    if count < 1 or str(count) != value.strip():
        raise ValueError(
            f"--substeps must be auto, check or an integer >= 1, got {value!r} substeps per sample"
        )
    return count


def _integrator(scenario, gains, uncertainty, study, name, n, seed, substeps):
    """The scenario with the substeps of `--substeps`, and what `summary.json` records of the
    choice: `substeps`, `step_s`, `source`, and the check (`--substeps check`) or the study's
    record of its own check (`auto`)."""
    import equinox as eqx

    import jarc

    period = scenario.controller.sample_period
    own = scenario.integrator.substeps
    if substeps == "auto":
        kind = getattr(study, "MONTECARLO_CONTROLLERS", {})
        kind = kind.get(name, name) if isinstance(kind, dict) else name
        record = {"source": "the study's choice", **study.substeps_record(kind, 1.0 / period)}
        checked_for = record.get("checked_for_n")
        if checked_for is not None and n > checked_for:
            record["note"] = (
                f"the default substeps were checked for runs of up to {checked_for} members; "
                f"a run of {n} has a smaller sampling error: --substeps check checks this one"
            )
        count = own
    elif substeps == "check":
        check = jarc.check_substeps(scenario, uncertainty, gains, n=n, key=seed)
        record = {"source": "jarc.check_substeps for this run", "check": check.to_json()}
        if check.substeps is None:
            record["note"] = (
                f"no candidate held the budget; the scenario's own {own} substeps are used"
            )
            count = own
        else:
            count = check.substeps
    else:
        record = {"source": "--substeps"}
        count = substeps
    scenario = eqx.tree_at(
        lambda s: s.integrator,
        scenario,
        jarc.FixedStep(solver=scenario.integrator.solver, substeps=count),
    )
    return scenario, {"substeps": count, "step_s": period / count, **record}


def _check(args):
    """Every flag that needs no JAX work, before anything is created: `(n, horizon,
    controllers, network)`."""
    check_out(args.out, resume=args.resume, overwrite=args.overwrite)
    defaults = DEFAULTS[args.system]
    n = defaults["n"] if args.n is None else args.n
    positive_int(n, "--n", "members")
    positive_int(args.chunk, "--chunk", "members", minimum=2)
    positive_int(args.block, "--block", "members per device", minimum=2)
    horizon = positive_float(
        defaults["horizon"] if args.horizon is None else args.horizon, "--horizon", "s"
    )
    check_seed(args.seed)
    check_runtime(args)
    _substeps_flag(args.substeps)
    controllers = [c.strip() for c in (args.controller or defaults["controller"]).split(",")]
    from jarc.studies import cylinder, quarter_car

    study = quarter_car if args.system == "quarter-car" else cylinder
    known = tuple(study.MONTECARLO_CONTROLLERS)
    unknown = [c for c in controllers if c not in known]
    if unknown:
        raise ValueError(f"--controller: unknown {unknown} for {args.system}; choose from {known}")
    if len(set(controllers)) != len(controllers):
        raise ValueError(f"--controller: a controller is named twice in {args.controller!r}")
    network = None
    if args.system == "cylinder":
        period = cylinder.CylinderSetup().sample_period
        network = parse_network(args.network, period)
        whole_samples(horizon, "--horizon", period)
    else:
        setup = quarter_car.QuarterCarSetup()
        for c in controllers:
            rate = setup.adaptation_sample_rate if c == "eps-adaptive" else setup.sample_rate
            whole_samples(horizon, "--horizon", 1.0 / rate)
    return n, horizon, controllers, network


def run(args) -> dict:
    """Per controller, a Monte Carlo over the uncertainty; a table, summary.json, samples.npz
    and figures in `--out`. Every flag, the uncertainty file and the scenarios it perturbs are
    checked before `--out` is created or anything is compiled."""
    n, horizon, controllers, network = _check(args)
    from jarc.studies import cylinder, quarter_car

    study = quarter_car if args.system == "quarter-car" else cylinder
    uncertainty = _uncertainty(args.uncertainty, study)
    start_runtime(args)
    enable_x64()
    import jax

    cases = {}
    for name in controllers:
        if args.system == "quarter-car":
            scenario, gains = quarter_car.make_scenario(name, horizon=horizon)
        else:
            scenario, gains = cylinder.make_scenario(name, network=network, horizon=horizon)
        scenario.validate(gains)
        try:
            uncertainty.validate(scenario)
        except ValueError as err:
            raise ValueError(f"--uncertainty {args.uncertainty}: {err}") from None
        devices = len(jax.local_devices())
        check_memory(
            f"--horizon {horizon:g} --block {args.block}",
            f"a call of {args.block} members x {devices} device(s) x {horizon:g} s",
            record_bytes(scenario, gains) * args.block * devices,
        )
        cases[name] = scenario, gains
    per_member = 8 * (len(uncertainty.names) + 16)  # the merged rows: draws, metrics, flags
    total = physical_memory()
    if total is not None and n * per_member * len(controllers) > total:
        raise ValueError(
            f"--n {n}: the merged members need about {n * per_member * len(controllers) / 1e9:.3g}"
            f" GB, more than this machine's {total / 1e9:.3g} GB of memory"
        )
    out = writable_out(args.out)
    lock = lock_out(out)
    try:
        return _run(args, study, cases, uncertainty, n, horizon, out)
    finally:
        if lock is not None:
            lock.release()


def _run(args, study, cases, uncertainty, n, horizon, out) -> dict:
    import jax
    import numpy as np

    import jarc

    results, summaries = {}, {}
    for name, (scenario, gains) in cases.items():
        scenario, integrator = _integrator(
            scenario, gains, uncertainty, study, name, n, args.seed, _substeps_flag(args.substeps)
        )
        if jax.process_index() == 0:
            print(
                f"{args.system} {name}: {n} members x {horizon:g} s, "
                f"{uncertainty.label or 'custom'} uncertainty, "
                f"{len(jax.local_devices())} device(s) x {jax.process_count()} process(es), "
                f"{integrator['substeps']} RK4 substeps per sample ({integrator['source']})"
            )
            if integrator.get("note"):
                print(f"note: {integrator['note']}")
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
            overwrite=args.overwrite,
            progress=not args.no_progress,
        )
        results[name] = result
        summaries[name] = {
            **result.summary,
            "seconds": result.seconds,
            "devices": result.devices,
            "processes": result.processes,
            "spec": result.spec,
            "integrator": integrator,
        }
    if jax.process_index() != 0:
        return summaries
    for name, result in results.items():
        _print_table(name, result)
    payload = {
        "system": args.system,
        "uncertainty": uncertainty.to_json(),
        "perturbs": "the true plant only" if not uncertainty.perturb_model else "plant and model",
        "controllers": summaries,
    }
    jarc.io.write_json(out / "summary.json", payload)
    samples = {f"{c}/{k}": v for c, r in results.items() for k, v in r.samples().items()}
    jarc.io.atomic_write(out / "samples.npz", lambda f: np.savez(f, **samples))
    figures = _figures(results, out)
    print(f"wrote {out / 'summary.json'}, {out / 'samples.npz'} and {len(figures)} figures")
    return payload


def _print_table(name, result) -> None:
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


def _figures(results, out: pathlib.Path) -> list:
    import jarc

    # the ISO 8608 class of a drawn road roughness, by name on a categorical axis
    categories = {"road.roughness": {value: c for c, value in jarc.signals.ISO8608_CLASSES.items()}}
    written = []
    first = next(iter(results.values()))
    for metric in first.metrics:
        fig, _ = jarc.plots.plot_ecdf(
            {c: {"ok": r.ok, **r.metrics} for c, r in results.items()}, metric
        )
        written.append(out / f"ecdf_{metric}.png")
        save_figure(fig, written[-1])
    for name, r in results.items():
        if not r.draws:
            continue
        primary = next(iter(r.metrics))
        fig, _ = jarc.plots.plot_metric_vs_parameters(
            r.metrics[primary], r.ok, r.draws, primary, categories=categories
        )
        written.append(out / f"{name}_{primary}_vs_parameters.png")
        save_figure(fig, written[-1])
        ranked = [p for p, _ in jarc.stats.parameter_importance(r.metrics[primary], r.ok, r.draws)]
        if len(ranked) >= 2:
            fig, _ = jarc.plots.plot_failure_map(
                r.ok,
                r.draws,
                ranked[0],
                ranked[1],
                metric=r.metrics[primary],
                metric_name=primary,
                categories=categories,
            )
            written.append(out / f"{name}_failure_map.png")
            save_figure(fig, written[-1])
    return written
