"""`jarc tune quarter-car`: the tuning package's run from the command line (imported by
`jarc.cli` only when the command runs; it imports `tuning` and the seed studies)."""

import json
import math
import pathlib
import time

from .cli import _close, _enable_x64, _jsonable, _start_runtime, _writable_out


#: Baseline searches `--baselines` may name.
BASELINES = ("random", "cma", "grid")
#: The per-design statistics of the held-out table and of `summary.json`, with their format.
_ROWS = (
    ("force_error_std mean (N)", "force_error_std_mean", "{:.4g}"),
    ("force_error_std p90 (N)", "force_error_std_p90", "{:.4g}"),
    ("force_error_std CVaR0.9 (N)", "force_error_std_cvar90", "{:.4g}"),
    ("force_error_std max (N)", "force_error_std_max", "{:.4g}"),
    ("failure fraction", "failure_fraction", "{:.4g}"),
    ("saturation <= 1% (members)", "constraint_satisfaction", "{:.4g}"),
    ("sine test: indicator mean (N)", "test_indicator_mean", "{:.3g}"),
    ("sine test: Ind < 2.5 N (members)", "test_pass_fraction", "{:.3g}"),
    ("shifted: force_error_std mean (N)", "shifted_force_error_std_mean", "{:.4g}"),
    ("shifted: CVaR0.9 (N)", "shifted_force_error_std_cvar90", "{:.4g}"),
    ("shifted: failure fraction", "shifted_failure_fraction", "{:.4g}"),
    ("validation loss", "validation_loss", "{:.4g}"),
    ("rollouts", "rollouts", "{:d}"),
    ("wall seconds", "seconds", "{:.1f}"),
)


def _positive_int(value, flag: str, unit: str) -> int:
    if value < 1:
        raise ValueError(f"{flag} must be an integer >= 1, got {value} {unit}")
    return value


def _positive_float(value, flag: str, unit: str) -> float:
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"{flag} must be finite and > 0, got {value} {unit}")
    return value


def check_args(args):
    """Everything `jarc tune` can check before any JAX work: the controller, the gains, the
    sizes, the risk, the estimator, the baselines. Returns `(space, names, baselines)`."""
    import tuning

    from .studies import quarter_car

    if args.controller not in quarter_car.MONTECARLO_CONTROLLERS:
        raise ValueError(
            f"--controller: unknown {args.controller!r}; choose from "
            f"{', '.join(quarter_car.MONTECARLO_CONTROLLERS)}"
        )
    try:
        full = tuning.quarter_car_space(args.controller)
    except ValueError as err:
        raise ValueError(
            f"--controller {args.controller}: not supported for tuning ({err})"
        ) from err
    names = (
        full.names
        if args.gains is None
        else [n.strip() for n in args.gains.split(",") if n.strip()]
    )
    unknown = [n for n in names if n not in full.names]
    if not names or unknown:
        raise ValueError(
            f"--gains: unknown gain(s) {unknown or [args.gains]} for {args.controller}; choose "
            f"from {', '.join(full.names)} (comma-separated)"
        )
    if len(set(names)) != len(names):
        raise ValueError(f"--gains: a gain is named twice in {args.gains!r}")
    space = tuning.GainSpace.from_bounds(
        {n: (full.lows[full.names.index(n)], full.highs[full.names.index(n)]) for n in names}
    )
    if args.estimator is None:
        args.estimator = "pathwise" if args.controller == "one-state" else "auto"
    baselines = check_common(
        args, space, names, (("--heldout", args.heldout), ("--test-members", args.test_members))
    )
    return space, list(names), baselines


def check_common(args, space, names, held_sets=None) -> list:
    """The checks `jarc tune quarter-car` and `jarc tune cylinder` share: the sizes, the
    screen, the checkpoints, the learning rate, the horizons, the estimator, the baselines,
    the processes and the risk. `held_sets`: the held-out sets' `(flag, members)` (default
    `--heldout` alone). Returns the baselines' names."""
    import tuning

    held_sets = held_sets or (("--heldout", args.heldout),)
    _positive_int(args.steps, "--steps", "optimiser steps")
    _positive_int(args.members, "--members", "members")
    _positive_int(args.validation_members, "--validation-members", "members")
    for flag, n in held_sets:
        _positive_int(n, flag, "members")
    _positive_int(args.pairs, "--pairs", "antithetic pairs")
    if args.screen < 0:
        raise ValueError(f"--screen must be an integer >= 0, got {args.screen} candidates")
    _positive_int(args.checkpoint_every, "--checkpoint-every", "steps")
    if args.baseline_evaluations is not None:
        _positive_int(args.baseline_evaluations, "--baseline-evaluations", "evaluations")
    _positive_float(args.learning_rate, "--learning-rate", "(relative change per step)")
    _positive_float(args.horizon, "--horizon", "s")
    _positive_float(args.heldout_horizon, "--heldout-horizon", "s")
    if args.estimator not in ("pathwise", "smoothed", "auto"):
        raise ValueError(f"--estimator must be pathwise, smoothed or auto, got {args.estimator!r}")
    baselines = [b.strip() for b in args.baselines.split(",") if b.strip()]
    baselines = [] if baselines == ["none"] else baselines
    wrong = [b for b in baselines if b not in BASELINES]
    if wrong:
        raise ValueError(
            f"--baselines: unknown {wrong}; choose from {', '.join(BASELINES)} (comma-separated) "
            "or none"
        )
    if "grid" in baselines and space.size != 2:
        raise ValueError(
            f"--baselines grid needs exactly 2 tuned gains (a plane, as seed 1's Fig. 16), got "
            f"{space.size} ({', '.join(names)}); use random or cma"
        )
    processes = getattr(args, "num_processes", None)
    if processes is not None:
        _positive_int(processes, "--num-processes", "processes")
        for flag, n in held_sets:
            _heldout_chunk(n, processes, flag)
    try:
        weight, alpha = tuning.parse_risk(args.risk)
    except ValueError as err:
        raise ValueError(f"--risk: {err}") from err
    if alpha is not None and weight > 0:
        for flag, n in (
            ("--members", args.members),
            ("--validation-members", args.validation_members),
        ):
            if (1.0 - alpha) * n < 1.0 - 1e-9:
                raise ValueError(
                    f"--risk {args.risk}: the CVaR tail (1 - {alpha:g}) x {flag} {n} holds less "
                    f"than one member; give {flag} >= {math.ceil(1.0 / (1.0 - alpha) - 1e-9)} or a "
                    "lower level"
                )
    return baselines


def _heldout_chunk(n: int, processes: int, flag: str = "--heldout") -> int:
    """The chunk size of `jarc tune`'s held-out runs: `jarc.montecarlo`'s default (256) in one
    process; over several, a chunk for every process (a member's numbers do not depend on it).

    **Raises:** `ValueError` when `n` members cannot give every process a chunk of >= 2."""
    if processes == 1:
        return 256
    chunk = max(2, math.ceil(n / processes))
    while chunk > 2 and math.ceil(n / chunk) < processes:
        chunk -= 1
    if math.ceil(n / chunk) < processes:
        raise ValueError(
            f"{flag} {n} members cannot give each of --num-processes {processes} processes a "
            f"chunk of at least 2 members; give {flag} >= {2 * processes - 1}"
        )
    return chunk


def _progress_bar(total: int, show: bool):
    if not show:
        return None
    from tqdm.auto import tqdm

    return tqdm(total=total, unit="step", desc="tune", dynamic_ncols=True)


def _design_summary(gains, names, runs, *, seconds, rollouts, val_loss, evaluations):
    """One design's row of the held-out table: the same keys for every design."""
    import numpy as np

    import tuning

    main, test, shifted = runs["heldout"], runs["test"], runs["shifted"]
    s, t, h = main.summary, test.summary, shifted.summary
    ok = np.asarray(main.ok)
    saturation = np.where(ok, main.metrics["current_saturation_fraction"], np.inf)
    test_ok = np.asarray(test.ok)
    indicator = np.where(test_ok, test.metrics["indicator_mean"], np.inf)
    return {
        "gains": {n: float(tuning.get_gain(gains, n)) for n in names},
        **{
            f"force_error_std_{k}": s[f"force_error_std_{k}"]
            for k in ("mean", "p90", "cvar90", "max")
        },
        "failure_fraction": s["failure_fraction"],
        "failure_ci_low": s["failure_ci_low"],
        "failure_ci_high": s["failure_ci_high"],
        "failures": int(s["failures"]),
        "indicator_mean_mean": s["indicator_mean_mean"],
        "current_saturation_fraction_mean": s["current_saturation_fraction_mean"],
        "constraint_satisfaction": float(np.mean(ok & (saturation <= tuning.SATURATION_LIMIT))),
        "test_indicator_mean": t["indicator_mean_mean"],
        "test_pass_fraction": float(np.mean(test_ok & (indicator < tuning.INDICATOR_LIMIT))),
        "test_failures": int(t["failures"]),
        "shifted_force_error_std_mean": h["force_error_std_mean"],
        "shifted_force_error_std_cvar90": h["force_error_std_cvar90"],
        "shifted_failure_fraction": h["failure_fraction"],
        "validation_loss": val_loss,
        "evaluations": int(evaluations),
        "heldout_members": int(s["n"]),
        "rollouts": int(rollouts),
        "seconds": float(seconds),
    }


def _print_table(summaries: dict, title: str, rows=_ROWS) -> None:
    labels = list(summaries)
    width = max(len(r[0]) for r in rows)
    print(title)
    print(f"{'':<{width}}  " + " ".join(f"{label:>13}" for label in labels))
    for label, key, fmt in rows:
        cells = []
        for d in summaries.values():
            value = d.get(key)
            cells.append("-" if value is None else fmt.format(value))
        print(f"{label:<{width}}  " + " ".join(f"{c:>13}" for c in cells))
    for label, d in summaries.items():
        print(f"{label} gains: " + ", ".join(f"{k}={v:.5g}" for k, v in d["gains"].items()))


def _print_paired(paired: dict, unit: str = "N") -> None:
    print("paired on the held-out members (negative: the first design is better), 95% bootstrap:")
    for name, p in paired.items():
        if p["mean_difference"] is None:
            print(f"  {name}: no member shared")
            continue
        tail = (
            "no tail"
            if p["cvar_difference"] is None
            else (
                f"{p['cvar_difference']:+.3g} {unit} [{p['cvar_ci_low']:+.3g}, {p['cvar_ci_high']:+.3g}]"
            )
        )
        print(
            f"  {name}: mean {p['mean_difference']:+.3g} {unit} [{p['mean_ci_low']:+.3g}, "
            f"{p['mean_ci_high']:+.3g}], CVaR0.9 {tail} ({p['pairs']} pairs)"
        )


def _search(
    args,
    space,
    names,
    objective,
    scenario,
    uncertainty,
    paper_gains,
    baselines,
    *,
    out,
    tune_key,
    per_evaluation=0,
    lead=True,
    processes=1,
):
    """The shared search of `jarc tune`: the screen on the validation set (`--screen`), the
    gradient run (`tuning.tune`, checkpointed in `out`/checkpoints), then each baseline search
    on the same validation set for the tuner's wall time (or `--baseline-evaluations`).
    `per_evaluation`: the members an evaluation adds to the validation set's (a certification's).

    Returns `(result, designs, searches, val_loss, tuning_rollouts, screen)`: `designs` maps
    "paper", "tuned" and each baseline to `(gains, rollouts, seconds, evaluations)`."""
    import numpy as np

    import tuning

    bar = _progress_bar(args.steps, lead and not args.no_progress)

    def progress(record):
        if bar is not None:
            val = "skip" if record["val_loss"] is None else f"{record['val_loss']:.4g}"
            skipped = sum(1 for r in [record] if r["skipped"])
            bar.set_postfix(
                loss=f"{record['loss']:.4g}",
                grad=f"{record['grad_norm']:.3g}",
                val=val,
                skipped=progress.skipped + skipped,
            )
            progress.skipped += skipped
            bar.update(1)

    progress.skipped = 0
    val_loss = tuning.validation_loss(
        space,
        objective,
        scenario,
        uncertainty,
        paper_gains,
        key=tune_key,
        validation_members=args.validation_members,
    )
    z0 = np.asarray(space.to_vector(paper_gains))
    members_per_evaluation = args.validation_members + per_evaluation
    start_gains, screen = paper_gains, None
    if args.screen:
        # a global look before the local descent: the best of the paper's gains and --screen
        # random candidates on the validation set is the gradient's start (own key stream)
        screen = tuning.random_search(
            val_loss,
            space,
            candidates=args.screen + 1,
            key=args.seed + 2,
            z0=z0,
            members=members_per_evaluation,
        )
        start_gains = space.from_vector(screen.best_z, paper_gains)
        if lead:
            print(
                f"screened {screen.evaluations} candidates in {screen.seconds:.1f} s: start at "
                + ", ".join(f"{n}={float(tuning.get_gain(start_gains, n)):.5g}" for n in names),
                flush=True,
            )
    try:
        result = tuning.tune(
            space,
            objective,
            scenario,
            uncertainty,
            start_gains,
            steps=args.steps,
            members=args.members,
            validation_members=args.validation_members,
            key=tune_key,
            learning_rate=args.learning_rate,
            checkpoint_dir=out / "checkpoints",
            checkpoint_every=args.checkpoint_every,
            resume=args.resume,
            callback=progress,
            estimator=args.estimator,
            pairs=args.pairs,
            patience=getattr(args, "patience", 10),
        )
    finally:
        if bar is not None:
            bar.close()
    if lead and result.resumed_from is not None:
        print(f"resumed from the checkpoint of step {result.resumed_from}")
    if lead and result.estimator_report is not None:
        print(
            "estimator per gain (check_estimators): "
            + ", ".join(f"{n}: {e}" for n, e in zip(names, result.estimator))
        )
    validated = sum(r["val_loss"] is not None for r in result.history)
    # rollouts per member and step: one reverse pass for pathwise coordinates, 2 pairs + 1
    # forwards for smoothed ones
    forwards = (1 if "pathwise" in result.estimator else 0) + (
        2 * args.pairs + 1 if "smoothed" in result.estimator else 0
    )
    tuning_rollouts = len(result.history) * (args.members + per_evaluation) * forwards + (
        validated + 1
    ) * (args.validation_members + per_evaluation)

    designs = {"paper": (paper_gains, 0, 0.0, 0)}
    tuner_seconds = result.wall_time + (screen.seconds if screen else 0.0)
    if screen:
        tuning_rollouts += screen.rollouts
    designs["tuned"] = (result.gains, tuning_rollouts, tuner_seconds, len(result.history))
    searches = {}
    cap = args.baseline_evaluations or 100_000
    budget = None if args.baseline_evaluations else tuner_seconds
    if processes > 1 and args.baseline_evaluations is None:
        # every process must take the same evaluations: equal rollouts, not equal wall time
        cap, budget = max(1, tuning_rollouts // members_per_evaluation), None
    if baselines:
        # compiled before any search's clock starts: each search gets the tuner's whole wall
        # time (which includes the tuner's own compilation) for evaluations alone
        val_loss(z0)
    for name in baselines:
        if lead:
            limit = f"{budget:.1f} s" if budget else f"{cap} evaluations"
            print(f"baseline {name}: {limit} on the validation set", flush=True)
        if name == "random":
            search = tuning.random_search(
                val_loss,
                space,
                candidates=cap,
                key=args.seed + 1,
                z0=z0,
                members=members_per_evaluation,
                max_seconds=budget,
            )
        elif name == "cma":
            search = tuning.cma_search(
                val_loss,
                space,
                z0,
                budget_evaluations=cap,
                seed=args.seed + 1,
                members=members_per_evaluation,
                max_seconds=budget,
            )
        else:
            side = max(2, int(math.isqrt(cap))) if args.baseline_evaluations else 8
            search = tuning.grid_search(
                val_loss, space, points_per_axis=side, members=members_per_evaluation
            )
        searches[name] = search
        designs[name] = (
            space.from_vector(search.best_z, paper_gains),
            search.rollouts,
            search.seconds,
            search.evaluations,
        )
    return result, designs, searches, val_loss, tuning_rollouts, screen


def _tuning_record(args, result, tuning_rollouts, screen, processes=1) -> dict:
    """`summary.json`'s `tuning` object (both systems)."""
    return {
        "steps": args.steps,
        "members": args.members,
        "validation_members": args.validation_members,
        "horizon_s": args.horizon,
        "learning_rate": args.learning_rate,
        "seed": args.seed,
        "patience": getattr(args, "patience", 10),
        "steps_taken": len(result.history),
        "best_step": result.best_step,
        "start_val_loss": result.start_val_loss,
        "best_val_loss": result.best_val_loss,
        "skipped": result.skipped,
        "stopped": result.stopped,
        "resumed_from": result.resumed_from,
        "rollouts": tuning_rollouts,
        "seconds": result.wall_time,
        "traces": result.traces,
        "processes": processes,
        "screened": 0 if screen is None else screen.evaluations,
        "screen_seconds": 0.0 if screen is None else screen.seconds,
    }


def _paired(runs: dict, metric: str, seed: int, run_name: str = "heldout") -> dict:
    """Tuned minus every other design on the shared held-out members
    (`tuning.paired_difference` of `metric`)."""
    import tuning

    tuned_run = runs["tuned"][run_name]
    paired = {}
    for label, sets in runs.items():
        if label != "tuned":
            other = sets[run_name]
            paired[f"tuned - {label}"] = tuning.paired_difference(
                tuned_run.metrics[metric],
                other.metrics[metric],
                tuned_run.ok,
                other.ok,
                seed=seed,
            )
    return paired


def tune_command(args) -> dict:
    """`jarc tune quarter-car`: tune seed 1's controller gains (`tuning.tune` on
    `tuning.quarter_car_objective`), run the baseline searches on the same validation set for
    the same wall time, and score the paper's, the tuned and the baselines' gains on the same
    held-out sets (random roads, the paper's sine-road test, a shifted world): a table,
    gains.json, history.jsonl, summary.json, samples.npz, loss.png, before_after.png,
    heldout_ecdf.png and checkpoints/ in `--out`.

    Under `--coordinator` (`jax.distributed`) every process runs the same command: each tuning
    batch is split over all the processes' devices and the loss and gradient reduced by JAX
    collectives (`tuning.tune`), the baselines' budget is in evaluations (equal rollouts to the
    tuner's, unless `--baseline-evaluations`: a wall clock differs between hosts), the held-out
    members are shared out by chunks (`jarc.montecarlo`, merged through `--out`/heldout/, so
    `--out` must be a directory every process can write), and process 0 alone prints and writes
    the files."""
    out = _writable_out(args.out)
    space, names, baselines = check_args(args)
    import tuning

    from .studies import quarter_car

    uncertainty = quarter_car.default_uncertainty()
    _start_runtime(args)
    _enable_x64()
    import jax

    import jarc

    processes, lead = jax.process_count(), jax.process_index() == 0
    chunks = {
        "heldout": _heldout_chunk(args.heldout, processes),
        "test": _heldout_chunk(args.test_members, processes, "--test-members"),
    }
    kind = quarter_car.MONTECARLO_CONTROLLERS[args.controller]
    scenario, paper_gains = quarter_car.make_scenario(kind, horizon=args.horizon)
    heldout_scenario, _ = quarter_car.make_scenario(kind, horizon=args.heldout_horizon)
    objective = tuning.quarter_car_objective(args.controller, horizon=args.horizon, risk=args.risk)
    per_evaluation = objective.certification.members  # the sine-road test's rollouts
    # one root key: the tuning's (split again into training and validation) and the held-out
    # sets', disjoint by construction
    tune_key, heldout_key = jax.random.split(jax.random.key(args.seed))
    if lead:
        print(
            f"tuning {', '.join(names)} of quarter-car {args.controller}: {args.steps} steps x "
            f"{args.members} members x {args.horizon:g} s ({args.estimator} gradient), "
            f"validation {args.validation_members}, risk {args.risk}, "
            f"{len(jax.local_devices())} device(s) x {jax.process_count()} process(es)"
        )
    result, designs, searches, val_loss, tuning_rollouts, screen = _search(
        args,
        space,
        names,
        objective,
        scenario,
        uncertainty,
        paper_gains,
        baselines,
        out=out,
        tune_key=tune_key,
        per_evaluation=per_evaluation,
        lead=lead,
        processes=processes,
    )

    test_scenario, _ = quarter_car.make_scenario(kind, horizon=args.heldout_horizon)
    sets = {
        "heldout": (heldout_scenario, uncertainty, args.heldout, heldout_key),
        "test": (
            test_scenario,
            tuning.quarter_car_test_uncertainty(),
            args.test_members,
            jax.random.fold_in(heldout_key, 1),
        ),
        "shifted": (
            heldout_scenario,
            tuning.quarter_car_shifted_uncertainty(),
            args.heldout,
            jax.random.fold_in(heldout_key, 2),
        ),
    }
    runs, summaries = {}, {}
    for label, (gains, rollouts, seconds, evaluations) in designs.items():
        start = time.perf_counter()
        runs[label] = {
            name: jarc.montecarlo(
                s,
                u,
                gains,
                n=n,
                key=k,
                progress=False,
                chunk=chunks.get(name, chunks["heldout"]),
                out=None if processes == 1 else out / "heldout" / label / name,
            )
            for name, (s, u, n, k) in sets.items()
        }
        spent = time.perf_counter() - start
        held = sum(n for _, _, n, _ in sets.values())
        summaries[label] = _design_summary(
            gains,
            names,
            runs[label],
            seconds=seconds + spent,
            rollouts=rollouts + held,
            val_loss=val_loss(space.to_vector(gains)),
            evaluations=evaluations,
        )
    paired = _paired(runs, "force_error_std", args.seed)
    payload = {
        "system": "quarter-car",
        "controller": args.controller,
        "tuned_gains": names,
        "risk": args.risk,
        "estimator": list(result.estimator),
        "uncertainty": uncertainty.to_json(),
        "tuning": _tuning_record(args, result, tuning_rollouts, screen, processes),
        "heldout": {
            "members": args.heldout,
            "horizon_s": args.heldout_horizon,
            "test_members": args.test_members,
            "shifted": tuning.quarter_car_shifted_uncertainty().label,
        },
        "baseline": summaries["paper"],
        "tuned": summaries["tuned"],
        **{name: summaries[name] for name in baselines},
        "paired": paired,
    }
    if not lead:
        return payload
    _print_table(
        summaries,
        f"\nheld-out: {args.heldout} members x {args.heldout_horizon:g} s on random roads (own "
        f"key), the sine-road test ({args.test_members} members) and the shifted set; "
        "rollouts and seconds include each design's search",
    )
    _print_paired(paired)
    _write_common(out, result, space, paper_gains, payload, runs, searches, "force_error_std", "N")
    _write_before_after(out, args, result, paper_gains)
    print(
        f"wrote gains.json, history.jsonl, summary.json, samples.npz, loss.png, "
        f"before_after.png and heldout_ecdf.png to {out}"
    )
    return payload


def _write_common(
    out: pathlib.Path, result, space, paper_gains, payload, runs, searches, metric: str, unit: str
) -> None:
    """The files both systems write: gains.json, history.jsonl, summary.json, samples.npz
    (`baseline/...` for the paper's design, `<design>/<set>/...` beyond the main held-out set),
    loss.png and heldout_ecdf.png (of `metric`, in `unit`)."""
    import numpy as np

    import jarc
    import tuning

    tuning.save_gains(out / "gains.json", result.gains, space, paper_gains)
    with open(out / "history.jsonl", "w") as f:
        for record in result.history:
            f.write(json.dumps(record) + "\n")
    (out / "summary.json").write_text(json.dumps(_jsonable(payload), indent=2))
    np.savez(
        out / "samples.npz",
        **{
            f"{label if label != 'paper' else 'baseline'}{'' if s == 'heldout' else '/' + s}/{k}": v
            for label, sets in runs.items()
            for s, r in sets.items()
            for k, v in r.samples().items()
        },
    )
    fig, _ = tuning.plot_loss(result.history, result.start_val_loss, searches)
    fig.savefig(out / "loss.png", dpi=110)
    _close(fig)
    fig, _ = jarc.plot_ecdf(
        {
            f"{label} gains": {"ok": r["heldout"].ok, **r["heldout"].metrics}
            for label, r in runs.items()
        },
        metric,
        unit=unit,
    )
    fig.savefig(out / "heldout_ecdf.png", dpi=110)
    _close(fig)


def _write_before_after(out: pathlib.Path, args, result, paper_gains) -> None:
    """The quarter car's time responses: the paper's sine road (nominal plant) and held-out
    member 0's random road, paper vs tuned gains."""
    import jax

    import tuning

    from .studies import quarter_car

    kind = quarter_car.MONTECARLO_CONTROLLERS[args.controller]
    sine, _ = quarter_car.make_scenario(kind, horizon=args.heldout_horizon)
    key = jax.random.key(args.seed)
    panels = {"the paper's sine road, nominal plant": {}, "a random road (a held-out draw)": {}}
    draws = quarter_car.default_uncertainty()
    for label, gains in (("paper", paper_gains), ("tuned", result.gains)):
        panels["the paper's sine road, nominal plant"][label] = sine.rollout(gains, key)
        drawn = draws.apply(sine, draws.draw(key, sine), key)
        panels["a random road (a held-out draw)"][label] = drawn.rollout(gains, key)
    fig, _ = tuning.plot_before_after(
        panels, f"quarter-car {args.controller}: paper vs tuned gains"
    )
    fig.savefig(out / "before_after.png", dpi=110)
    _close(fig)
