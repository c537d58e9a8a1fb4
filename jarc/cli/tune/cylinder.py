"""`jarc tune cylinder`: seed 2's ARC gains and trigger thresholds tuned
(`tuning.papers.cylinder.Config`) against the paper's design and the baselines, or with
`--pareto` the tracking-communication front."""

from .._common import (
    check_out,
    enable_x64,
    lock_out,
    parse_network,
    print_designs,
    save_figure,
    start_runtime,
    writable_out,
)
from . import add_flags, check_work, compare, make_config, print_all_paired


def register(systems) -> None:
    from tuning.papers import cylinder

    parser = systems.add_parser(
        "cylinder",
        help="seed 2 cylinder: tune the ARC's gains and the trigger's thresholds "
        "(tuning.compare_designs, or tuning.pareto_sweep with --pareto)",
    )
    add_flags(parser, cylinder.Config, out="out/tune-cylinder")
    parser.set_defaults(run=run)


def run(args) -> dict:
    """Tune seed 2's ARC gains and its trigger's thresholds, or with `--pareto` the front:
    gains.json, history.jsonl, summary.json, samples.npz, loss.png, heldout_ecdf.png and
    checkpoints/ (or pareto.json and pareto.png) in `--out`. Every flag, the problem and every
    held-out set are checked before `--out` is created or anything is compiled."""
    from jarc.studies import cylinder as study
    from tuning.papers import cylinder

    if args.pareto and (args.coordinator or (args.num_processes or 1) > 1):
        raise ValueError(
            "--pareto runs in one process: drop --coordinator / --num-processes (a single "
            "jarc tune cylinder run can use several)"
        )
    check_out(args.out, resume=args.resume, overwrite=args.overwrite)
    network = parse_network(args.network, study.CylinderSetup().sample_period)
    config = make_config(cylinder.Config, args, network=network)
    start_runtime(args)
    enable_x64()
    import jax

    import tuning

    tuning_key, heldout_key = tuning.experiments.experiment_keys(config.seed)
    heldout = config.heldout_sets(heldout_key)
    training, paper, draws = config.training()
    check_work(config, training, draws, paper, heldout[:1] if config.pareto else heldout)
    out = writable_out(args.out)
    lock = lock_out(out)
    try:
        if config.pareto:
            return _front(config, tuning_key, heldout[0], args, out)
        # the budget probes run the paper's design (over several processes through
        # --out/probes): after the checks, inside the lock
        probes = None if jax.process_count() == 1 else out / "probes"
        problem = config.problem(key=tuning_key, probe_dir=probes)
        return _run(config, problem, heldout, args, out)
    finally:
        if lock is not None:
            lock.release()


def _budget_text(config, info) -> str:
    rate_limit, certified = info["rate_limit_per_s"], info["certified_rate_per_s"]
    text = "none" if rate_limit is None else f"{rate_limit:.4g}/s"
    if info["rate_limit_from_paper"]:
        text += " (the paper design's mean on the training draws)"
    if certified is not None:
        text += f", and {certified:.4g}/s on {config.certify} Exp. 2 S-curve members"
    if info["drop_limit"] is not None:
        text += f", drop fraction limit {info['drop_limit']:.4g}"
    if info.get("stress_members"):
        limits = ", ".join(f"{v:.4g}" for v in info["stress_l2sq_limit_mm2_s"].values())
        text += (
            f"; stress {info['stress_members']} members x {info['stress_horizon_s']:g} s per "
            f"network ({', '.join(info['stress_l2sq_limit_mm2_s'])}), int z1^2 at most the "
            f"paper design's {limits} mm^2 s"
        )
    return text


def _run(config, problem, heldout, args, out) -> dict:
    import jax

    import tuning
    from tuning.papers import cylinder

    processes, lead = jax.process_count(), jax.process_index() == 0
    if lead:
        print(
            f"tuning {', '.join(problem.space.names)} of cylinder {config.trigger} over "
            f"{args.network} ({config.gamma} Gamma): {config.steps} steps x {config.members} "
            f"members x {config.horizon:g} s ({config.estimator} gradient), validation "
            f"{config.validation_members}, risk {config.risk}, rate limit "
            f"{_budget_text(config, problem.info)}, rate weight {config.rate_weight:g}, "
            f"{len(jax.local_devices())} device(s) x {processes} process(es)",
            flush=True,
        )
    comparison = compare(config, problem, heldout, args, out, lead)
    if not lead:  # process 0 holds every member and writes the files
        return {"system": "cylinder", "process": jax.process_index()}
    extra = {**config.record(problem.info), "network": args.network}
    payload = {**extra, **comparison.to_json()}
    print_designs(
        comparison.summaries,
        f"\nheld-out: {config.heldout} members x {config.heldout_horizon:g} s: "
        + "; ".join(s.description for s in heldout)
        + "; rollouts and seconds include each design's search",
        cylinder.rows(heldout),
    )
    print_all_paired(comparison, cylinder.UNITS, {s.name: s.description for s in heldout})
    print("wall time: " + ", ".join(f"{k[:-2]} {v:.0f} s" for k, v in comparison.timing.items()))
    tuning.io.save_comparison(out, comparison, metric="l2sq_mm2_s", unit="mm^2 s", extra=extra)
    print(
        f"wrote gains.json, history.jsonl, summary.json, samples.npz, loss.png, anytime.png "
        f"and heldout_ecdf.png to {out}"
    )
    return payload


def _front(config, tuning_key, heldout, args, out) -> dict:
    """`--pareto W1,W2,...`: the front (`Config.front`); writes pareto.json and pareto.png."""
    import jarc
    import tuning
    from tuning.papers import cylinder

    problem = config.problem(key=tuning_key)
    front = config.front(
        problem,
        heldout,
        checkpoints_dir=out / "checkpoints",
        resume=args.resume,
        log=lambda line: print(line, flush=True),
    )
    payload = {
        "system": "cylinder",
        "trigger": config.trigger,
        "network": args.network,
        "gamma": config.gamma,
        "weights": list(config.pareto),
        "relaxation_temperature_V": config.relaxation,
        "estimator": config.estimator,
        "steps": config.steps,
        "patience": config.patience,
        "learning_rate": config.learning_rate,
        "warm_start_rate": cylinder.WARM_START_RATE,
        "rate_scale_per_s": cylinder.RATE_SCALE,
        "heldout": {
            "members": config.heldout,
            "horizon_s": config.heldout_horizon,
            "reference": "the Exp. 2 S-curve",
            "uncertainty": heldout.uncertainty.to_json(),
        },
        **front.to_json(),
    }
    jarc.io.write_json(out / "pareto.json", payload)
    compared = {t: f"paper {t}" for t in front.compared}
    fig, _ = tuning.plots.plot_front(
        front,
        title=f"cylinder {config.trigger}: tracking vs communication",
        labels={"paper": f"paper {config.trigger}", **compared},
    )
    save_figure(fig, out / "pareto.png")
    x_name, y_name = front.axes
    for label, row in {
        "paper design": front.baseline,
        **{f"{t} (paper design)": r for t, r in front.compared.items()},
    }.items():
        print(
            f"{label}: {x_name} {row[f'{x_name}_mean']:.4g}, {y_name} {row[f'{y_name}_mean']:.4g}"
        )
    weights = [p["weight"] for p in front.points]
    print(
        f"non-dominated: weights {[weights[i] for i in front.non_dominated]} "
        f"({front.distinct_front_points} distinct); dominating the paper's design beyond the "
        f"paired intervals: {[weights[i] for i in front.dominating_the_paper_beyond_intervals]}"
    )
    hv = front.hypervolume
    if front.grid["points"]:
        ratio = f", ratio {hv['tuned_over_grid']:.3g}" if hv["tuned_over_grid"] else ""
        print(
            f"hypervolume against {cylinder.HYPERVOLUME_REFERENCE:g}x the paper design: tuned "
            f"{hv['tuned']:.4g}, {config.grid}x{config.grid} grid {hv['grid']:.4g} (mm^2 s x "
            "1/s)" + ratio
        )
    print("wall time: " + ", ".join(f"{k[:-2]} {v:.0f} s" for k, v in front.timing.items()))
    print(f"wrote pareto.json and pareto.png to {out}")
    return payload
