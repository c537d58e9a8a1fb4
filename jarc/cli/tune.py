"""`jarc tune quarter-car|cylinder`: robust gain tuning of a paper's controller against the
paper's design, random search and CMA-ES on the same held-out Monte Carlo sets
(`tuning.compare_designs`), or the cylinder's tracking-communication front
(`tuning.pareto_sweep`). The command turns flags into the library's arguments, prints the
tables and writes the files."""

import math

from ._common import (
    add_runtime_flags,
    check_memory,
    check_out,
    check_runtime,
    check_seed,
    enable_x64,
    lock_out,
    parse_network,
    positive_float,
    positive_int,
    print_designs,
    print_paired,
    record_bytes,
    save_figure,
    start_runtime,
    whole_samples,
    writable_out,
)


#: The rows of the quarter car's held-out table: (label, summary key, format).
QUARTER_CAR_ROWS = (
    ("force_error_std mean (N)", "force_error_std_mean", "{:.4g}"),
    ("force_error_std p90 (N)", "force_error_std_p90", "{:.4g}"),
    ("force_error_std CVaR0.9 (N)", "force_error_std_cvar90", "{:.4g}"),
    ("force_error_std max (N)", "force_error_std_max", "{:.4g}"),
    ("failure fraction", "failure_fraction", "{:.4g}"),
    ("saturation <= 1% (members)", "within_limits", "{:.4g}"),
    ("sine test: indicator mean (N)", "test_indicator_mean_mean", "{:.3g}"),
    ("sine test: Ind <= 2.5 N (members)", "test_within_limits", "{:.3g}"),
    ("shifted: force_error_std mean (N)", "shifted_force_error_std_mean", "{:.4g}"),
    ("shifted: CVaR0.9 (N)", "shifted_force_error_std_cvar90", "{:.4g}"),
    ("shifted: failure fraction", "shifted_failure_fraction", "{:.4g}"),
    ("stress: force_error_std mean (N)", "stress_force_error_std_mean", "{:.4g}"),
    ("stress: CVaR0.9 (N)", "stress_force_error_std_cvar90", "{:.4g}"),
    ("stress: max (N)", "stress_force_error_std_max", "{:.4g}"),
    ("stress: failure fraction", "stress_failure_fraction", "{:.4g}"),
    ("stress: failed where paper holds", "stress_failures_where_paper_holds", "{:d}"),
    ("stress: saturation <= 1% (members)", "stress_within_limits", "{:.4g}"),
    ("stress: max spectral radius (p90)", "stress_spectral_radius_max_p90", "{:.4g}"),
    ("validation loss", "validation_loss", "{:.4g}"),
    ("rollouts", "rollouts", "{:d}"),
    ("wall seconds", "seconds", "{:.1f}"),
)
#: The units of the cylinder's held-out metrics.
CYLINDER_UNITS = {
    "l1_mm_s": "mm s",
    "l2sq_mm2_s": "mm^2 s",
    "max_mm": "mm",
    "transmissions_per_s": "1/s",
    "drop_fraction": "-",
    "command_saturation_fraction": "-",
}
_GAMMAS = ("tamed", "paper")
#: The gradient run's step rules (`--method`).
METHODS = ("lm", "trust", "adam")
#: The steps and the patience of each front point's run (`--pareto`) unless given.
PARETO_STEPS, PARETO_PATIENCE = 80, 25
#: The controllers a front is drawn beside, each with the paper's design on the same held-out
#: members: ET-ARC (when the front is another trigger's), Exp. 1's C1 and C2, and the
#: time-triggered ARC (every sample sent).
PARETO_COMPARED = ("etarc", "c1", "c2", "arc")
#: The learning rate of a warm-started front point, relative to `--learning-rate`.
WARM_START_RATE = 1.0 / 3.0
#: The reference point of the fronts' hypervolume, relative to the paper design's coordinates.
HYPERVOLUME_REFERENCE = 1.1


# --- the flags ------------------------------------------------------------------------------


def register(subparsers, summary: str) -> None:
    tune = subparsers.add_parser("tune", help=summary, description=__doc__)
    systems = tune.add_subparsers(dest="system", required=True)
    t = systems.add_parser(
        "quarter-car", help="seed 1 quarter car: tune the ARC's gains (tuning.compare_designs)"
    )
    t.add_argument(
        "--controller",
        default="one-state",
        help="one-state, two-state, cancellation, eps-adaptive, eps-schedule (the learned "
        "eps schedule of the instability indicator, jarc.control.EpsilonSchedule) or lq-arc "
        "(the LQ weights with the one-state ARC, for ride: RMS body acceleration)",
    )
    t.add_argument(
        "--gains",
        default=None,
        help="comma-separated gains to tune (default: the controller's space)",
    )
    t.add_argument(
        "--knots",
        default=None,
        help="eps-schedule only: the indicator's knots, a count (evenly spaced over 0-20 N, "
        "count + 1 gains) or comma-separated values in N (default: 0,2.5,5,7.5,10,20)",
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
        help="pathwise, smoothed or auto (default: pathwise for one-state, whose gradient "
        "check passes; auto for the others)",
    )
    t.add_argument(
        "--baselines",
        default="random,cma",
        help="comma-separated searches on the same validation set: random, cma, grid (2 "
        "gains), or none",
    )
    t.add_argument(
        "--no-margin",
        action="store_true",
        help="no stability margin: neither its barrier in the loss nor its check in the steps",
    )
    t.add_argument(
        "--stress-members",
        type=int,
        default=4,
        help="stress-set members (rough roads, stiff oil, a slow valve) in every evaluation "
        "(0: none)",
    )
    t.add_argument(
        "--stress-heldout",
        type=int,
        default=256,
        help="held-out stress-set members (3 s, the margins reported; 0: none)",
    )
    _add_search_flags(t, risk="cvar:0.75", screen=32, learning_rate=0.2, out="out/tune")
    add_runtime_flags(t)
    t.set_defaults(run=run_quarter_car)

    c = systems.add_parser(
        "cylinder",
        help="seed 2 cylinder: tune the ARC's gains and the trigger's thresholds "
        "(tuning.compare_designs, or tuning.pareto_sweep with --pareto)",
    )
    c.add_argument(
        "--trigger",
        default="etarc",
        help="etarc (k1, K2, K3, trigger.sigma, trigger.m), c1 or c2 (k1, K2, K3, trigger.m), "
        "arc or rc (k1, K2, K3)",
    )
    c.add_argument(
        "--network",
        default="ideal",
        help="ideal, ratecap:RATE (updates/s) or congestion, optionally @PERIOD (s, must be "
        "the controller's 0.001)",
    )
    c.add_argument("--gamma", default="tamed", help="tamed (default) or paper (the printed Gamma)")
    c.add_argument(
        "--relaxation",
        type=float,
        default=None,
        metavar="T",
        help="experiment: train on a straight-through trigger of temperature T (V; hard "
        "forward, sigmoid backward), the estimator still per gain by check_estimators; every "
        "reported number from the hard trigger",
    )
    c.add_argument(
        "--space",
        default="design",
        help="design (k1, K2, K3 and the trigger's thresholds) or full (also w2 and the 7 "
        "adaptation rates Gamma[0]..Gamma[6]), every gain in log coordinates",
    )
    c.add_argument(
        "--bounds",
        default=None,
        help="NAME=LOW:HIGH,... replacing the space's default bounds (gain units)",
    )
    c.add_argument(
        "--rate-limit",
        default="paper",
        help="mean transmissions/s allowed (a constraint); paper (default: the paper design's "
        "mean rate on training draws) or none",
    )
    c.add_argument(
        "--drop-limit",
        default="none",
        help="mean drop fraction allowed (a constraint, in (0, 1]) over a network that drops "
        "(ratecap:R, congestion); paper (the paper design's on training draws) or none "
        "(default)",
    )
    c.add_argument(
        "--certify",
        type=int,
        default=4,
        help="Exp. 2 S-curve members per evaluation that must also meet the rate budget (the "
        "paper design's rate there under --rate-limit paper; 0: none)",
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
        "communication weight (no rate budget), warm-started from its neighbour; writes "
        "pareto.json and pareto.png",
    )
    c.add_argument(
        "--grid",
        type=int,
        default=8,
        help="with --pareto: the (sigma, m) grid's values per threshold at the paper's k, "
        "scored beside the front (0: none)",
    )
    c.add_argument(
        "--steps",
        type=int,
        default=None,
        help="optimiser steps per run (default 50, 80 per weight of --pareto; a run stops "
        "after --patience without a better validation)",
    )
    c.add_argument(
        "--patience",
        type=int,
        default=None,
        help="validations without improvement before a run stops (default 10, 25 per weight "
        "of --pareto)",
    )
    c.add_argument(
        "--heldout",
        type=int,
        default=256,
        help="held-out members of each held-out set (the Exp. 2 S-curve, the unseen "
        "sinusoid, the S-curve over RateCap(250), the other Gamma)",
    )
    c.add_argument(
        "--stress-members",
        type=int,
        default=4,
        help="stress members per evaluation and network (ideal, RateCap(250)): sinusoids of "
        "0.10 m at 1.0-1.4 Hz, 1.0-1.5x the valve's no-load speed, over --stress-horizon s, "
        "int z1^2 at most the paper design's and a failure priced (0: none)",
    )
    c.add_argument(
        "--stress-horizon",
        type=float,
        default=4.0,
        help="horizon of the stress members in training, s",
    )
    c.add_argument(
        "--stress-limit",
        default="probe",
        help="the stress members' int z1^2 limits: probe (default: the paper design's mean on "
        "--validation-members other draws) or validation (the paper design's on the "
        "validation set's own stress members: paired where designs are compared)",
    )
    c.add_argument(
        "--stress-heldout",
        type=int,
        default=256,
        help="held-out stress members per network (sinusoids of 0.14-0.75 m/s peak, 10 s, "
        "ideal and RateCap(250); 0: none)",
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
    _add_search_flags(
        c,
        risk="mean",
        screen=16,
        learning_rate=0.3,
        out="out/tune-cylinder",
        method="adam",
        starts=1,
    )
    add_runtime_flags(c)
    c.set_defaults(run=run_cylinder)


def _add_search_flags(
    parser,
    *,
    risk: str,
    screen: int,
    learning_rate: float,
    out: str,
    method: str | None = None,
    starts: int = 4,
) -> None:
    """The flags both systems share: the batch sizes, the risk, the smoothed estimator's
    pairs, the screen, the Adam rate, the baselines' budget, the seed, the output and the
    checkpoints; the defaults that differ are arguments."""
    parser.set_defaults(default_starts=starts)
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
        help="random candidates screened on the validation set; the best (or the paper's "
        "design) starts the gradient (0: start at the paper's)",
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
        "--method",
        default=method,
        help="the gradient run's steps: lm (Levenberg-Marquardt on the residuals, forward-mode "
        "Jacobian, step control on validation and margins), trust (steepest descent in a "
        "trust region) or adam (optax Adam, the best iterate by validation); default "
        + (method or "lm with the pathwise estimator, trust with the others"),
    )
    parser.add_argument(
        "--starts",
        type=int,
        default=None,
        help=f"the screen's best points refined at once (lm, trust; default {starts}, 1 with "
        "--method adam or --screen 0)",
    )
    parser.add_argument(
        "--fixed-members",
        action="store_true",
        help="lm, trust: the same training members at every step (common random numbers "
        "across the steps; default: drawn anew each step)",
    )
    parser.add_argument(
        "--cma-restarts",
        type=int,
        default=9,
        help="IPOP restarts of CMA-ES (each with a population twice as large)",
    )
    parser.add_argument(
        "--baseline-batch",
        type=int,
        default=16,
        help="points random search and CMA-ES score per call (a population at a time; 0: one)",
    )
    parser.add_argument(
        "--seed", type=int, default=0, help="root key of training, validation, held-out"
    )
    parser.add_argument("--out", default=out, help="output directory")
    parser.add_argument("--resume", action="store_true", help="continue from --out/checkpoints")
    parser.add_argument(
        "--overwrite",
        action="store_true",
        help="replace the run in a non-empty --out, its checkpoints included (without it, or "
        "--resume, a used --out is refused)",
    )
    parser.add_argument("--checkpoint-every", type=int, default=5, help="steps between checkpoints")


# --- the checks before any work ---------------------------------------------------------------


def _estimator(name: str, pairs: int):
    import tuning

    if name == "pathwise":
        return tuning.Pathwise()
    if name == "smoothed":
        return tuning.Smoothed(pairs=pairs)
    if name == "auto":
        return tuning.Auto(pairs=pairs)
    raise ValueError(f"--estimator must be pathwise, smoothed or auto, got {name!r}")


def _check_common(args, space, held_sets) -> list:
    """The checks both systems share: the sizes, the screen, the checkpoints, the learning
    rate, the horizons, the estimator, the baselines, the processes and the risk.
    `held_sets`: the held-out sets' `(flag, members)`. Returns the baselines' names."""
    import tuning

    check_seed(args.seed)
    check_runtime(args)
    positive_int(args.steps, "--steps", "optimiser steps")
    positive_int(args.members, "--members", "members")
    positive_int(args.validation_members, "--validation-members", "members")
    for flag, n in held_sets:
        positive_int(n, flag, "members")
    positive_int(args.pairs, "--pairs", "antithetic pairs")
    if args.screen < 0:
        raise ValueError(f"--screen must be an integer >= 0, got {args.screen} candidates")
    positive_int(args.checkpoint_every, "--checkpoint-every", "steps")
    if args.baseline_evaluations is not None:
        positive_int(args.baseline_evaluations, "--baseline-evaluations", "evaluations")
    positive_float(args.learning_rate, "--learning-rate", "(relative change per step)")
    positive_float(args.horizon, "--horizon", "s")
    positive_float(args.heldout_horizon, "--heldout-horizon", "s")
    _estimator(args.estimator, 8)
    if args.method is None:
        args.method = "lm" if args.estimator == "pathwise" else "trust"
    if args.method not in METHODS:
        raise ValueError(f"--method must be one of {', '.join(METHODS)}, got {args.method!r}")
    if args.starts is None:
        args.starts = 1 if args.method == "adam" or args.screen == 0 else args.default_starts
    positive_int(args.starts, "--starts", "points")
    if args.method == "adam" and args.starts != 1:
        raise ValueError("--starts: adam refines one start; use --method lm or trust for several")
    if args.method == "adam" and args.fixed_members:
        raise ValueError("--fixed-members: adam draws its members anew; use --method lm or trust")
    if args.method == "lm" and args.estimator != "pathwise":
        raise ValueError(
            f"--method lm takes the residuals' forward-mode Jacobian (the pathwise derivative); "
            f"--estimator {args.estimator} needs --method trust or adam"
        )
    if args.screen == 0 and args.starts > 1:
        raise ValueError("--starts > 1 needs a screen to take them from (--screen >= 1)")
    if args.cma_restarts < 0:
        raise ValueError(f"--cma-restarts must be an integer >= 0, got {args.cma_restarts}")
    if args.baseline_batch < 0:
        raise ValueError(f"--baseline-batch must be an integer >= 0, got {args.baseline_batch}")
    baselines = [b.strip() for b in args.baselines.split(",") if b.strip()]
    baselines = [] if baselines == ["none"] else baselines
    wrong = [b for b in baselines if b not in tuning.BASELINES]
    if wrong:
        raise ValueError(
            f"--baselines: unknown {wrong}; choose from {', '.join(tuning.BASELINES)} "
            "(comma-separated) or none"
        )
    if "grid" in baselines and space.size != 2:
        raise ValueError(
            f"--baselines grid needs exactly 2 tuned gains (a plane, as seed 1's Fig. 16), got "
            f"{space.size} ({', '.join(space.names)}); use random or cma"
        )
    processes = getattr(args, "num_processes", None)
    if processes is not None:
        positive_int(processes, "--num-processes", "processes")
        for flag, n in held_sets:
            try:
                tuning.heldout_chunk(n, processes)
            except ValueError:
                raise ValueError(
                    f"{flag} {n} members cannot give each of --num-processes {processes} "
                    f"processes a chunk of at least 2 members; give {flag} >= {2 * processes - 1}"
                ) from None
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
                    f"than one member; give {flag} >= {math.ceil(1.0 / (1.0 - alpha) - 1e-9)} or "
                    "a lower level"
                )
    return baselines


def _with_stress(args, held):
    """`held` (the `(flag, members)` pairs `_check_common` checks) with `--stress-heldout`,
    after `--stress-members` and `--stress-heldout` are checked."""
    if args.stress_members < 0 or args.stress_heldout < 0:
        raise ValueError(
            f"--stress-members and --stress-heldout must be integers >= 0, got "
            f"{args.stress_members} and {args.stress_heldout} members"
        )
    return held + ((("--stress-heldout", args.stress_heldout),) if args.stress_heldout else ())


def _parse_knots(text, controller):
    """`--knots` as a tuple of floats (None when not given): a count, evenly spaced over 0-20
    N (`jarc.control.even_knots`), or comma-separated values in N; `ValueError` naming the
    flag for another controller, a count < 2 or knots that are not strictly increasing."""
    import jarc

    if text is None or isinstance(text, tuple):
        return text
    if controller != "eps-schedule":
        raise ValueError(f"--knots: only --controller eps-schedule has knots, not {controller}")
    parts = [p.strip() for p in str(text).split(",") if p.strip()]
    try:
        if len(parts) == 1:
            return jarc.control.even_knots(int(parts[0]))
        return jarc.control.check_knots("--knots", [float(p) for p in parts], "N")
    except ValueError as err:
        raise ValueError(f"--knots {text!r}: {err}") from None


def _check_quarter_car(args):
    """Everything `jarc tune quarter-car` can check before any JAX work. Returns `(names,
    baselines)`."""
    import tuning
    from jarc.studies import quarter_car

    if args.controller not in tuning.QUARTER_CAR_CONTROLLERS:
        raise ValueError(
            f"--controller: unknown {args.controller!r}; choose from "
            f"{', '.join(tuning.QUARTER_CAR_CONTROLLERS)}"
        )
    args.knots = _parse_knots(args.knots, args.controller)
    try:
        full = tuning.quarter_car_space(args.controller, knots=args.knots)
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
    space = full.select(names)
    if args.estimator is None:
        args.estimator = "pathwise" if args.controller == "one-state" else "auto"
    held = _with_stress(args, (("--heldout", args.heldout), ("--test-members", args.test_members)))
    baselines = _check_common(args, space, held)
    setup = quarter_car.QuarterCarSetup()
    adaptive = args.controller in ("eps-adaptive", "eps-schedule")
    rate = setup.adaptation_sample_rate if adaptive else setup.sample_rate
    whole_samples(args.horizon, "--horizon", 1.0 / rate)
    whole_samples(args.heldout_horizon, "--heldout-horizon", 1.0 / rate)
    return list(names), baselines


def _progress(args, lead: bool):
    """A tqdm bar over the steps (None without one) and the callback that moves it."""
    if not lead or args.no_progress:
        return None, None
    from tqdm.auto import tqdm

    bar = tqdm(total=args.steps, unit="step", desc="tune", dynamic_ncols=True)
    skipped = [0]

    def callback(record):
        skipped[0] += int(record["skipped"])
        val = "skip" if record["val_loss"] is None else f"{record['val_loss']:.4g}"
        bar.set_postfix(
            loss=f"{record['loss']:.4g}",
            grad=f"{record['grad_norm']:.3g}",
            val=val,
            skipped=skipped[0],
        )
        bar.update(1)

    return bar, callback


def _compare(args, problem, heldout, baselines, out, lead: bool):
    """`tuning.compare_designs` with the flags' settings, a progress bar and printed stages."""
    import jax

    import tuning

    bar, callback = _progress(args, lead)
    try:
        method = {
            "lm": tuning.LevenbergMarquardt(),
            "trust": tuning.TrustRegion(radius=args.learning_rate),
            "adam": None,
        }[args.method]
        return tuning.compare_designs(
            problem,
            heldout,
            seed=args.seed,
            steps=args.steps,
            members=args.members,
            validation_members=args.validation_members,
            learning_rate=args.learning_rate,
            estimator=_estimator(args.estimator, args.pairs),
            patience=getattr(args, "patience", None) or 10,
            method=method,
            resample=not args.fixed_members,
            starts=args.starts,
            screen=args.screen,
            baselines=baselines,
            baseline_evaluations=args.baseline_evaluations,
            baseline_batch=args.baseline_batch or None,
            cma_restarts=args.cma_restarts,
            checkpoints=tuning.Checkpoints(
                out / "checkpoints", every=args.checkpoint_every, resume=args.resume
            ),
            heldout_dir=None if jax.process_count() == 1 else out / "heldout",
            callback=callback,
            log=(lambda line: print(line, flush=True)) if lead else None,
        )
    finally:
        if bar is not None:
            bar.close()


def _print_all_paired(comparison, units: dict, names: dict) -> None:
    for set_name, by_metric in comparison.paired.items():
        for metric, paired in by_metric.items():
            print(f"{metric}, {names.get(set_name, set_name)}:")
            print_paired(paired, units.get(metric, ""))


def _check_training(args, scenario, uncertainty, gains) -> None:
    """The training draws, before any search: the uncertainty applies to the scenario
    (`jarc.Uncertainty.validate`), the gains pass its checks, and a training batch's records
    fit this machine's memory."""
    uncertainty.validate(scenario)
    scenario.validate(gains)
    members = max(args.members, args.validation_members)
    check_memory(
        f"--horizon {args.horizon:g} --members {args.members}",
        f"a training batch of {members} members x {args.horizon:g} s",
        record_bytes(scenario, gains) * members,
    )


def _check_heldout(args, heldout, gains) -> None:
    """The held-out sets, before any search (they are scored after it): every set's scenario
    takes the design's gains, its uncertainty applies to it, and a held-out call's records fit
    this machine's memory."""
    import jax

    devices = len(jax.devices())
    for s in heldout:
        design = s.gains_for(gains)
        try:
            s.scenario.validate(design)
            s.uncertainty.validate(s.scenario)
        except ValueError as err:
            raise ValueError(
                f"--heldout-horizon {args.heldout_horizon:g}: held-out set {s.name!r}: {err}"
            ) from None
        block = min(s.members, 128)
        check_memory(
            f"--heldout-horizon {args.heldout_horizon:g}",
            f"a held-out call of {block} members x {devices} device(s) x "
            f"{args.heldout_horizon:g} s",
            record_bytes(s.scenario, design) * block * devices,
        )


# --- jarc tune quarter-car --------------------------------------------------------------------


def run_quarter_car(args) -> dict:
    """Tune seed 1's controller gains (`tuning.compare_designs` on `tuning.quarter_car_problem`
    and `tuning.quarter_car_heldout_sets`): a table, gains.json, history.jsonl, summary.json,
    samples.npz, loss.png, anytime.png, before_after.png, heldout_ecdf.png and checkpoints/ in
    `--out`.

    Under `--coordinator` (`jax.distributed`) every process runs the same command: each tuning
    batch is split over all the processes' devices, the baselines' budget is in evaluations,
    the held-out members are shared out by chunks (merged through `--out`/heldout/, so `--out`
    must be a directory every process can write), and process 0 alone prints and writes.
    Every flag, the problem and every held-out set are checked before `--out` is created or
    anything is compiled."""
    check_out(args.out, resume=args.resume, overwrite=args.overwrite)
    names, baselines = _check_quarter_car(args)
    import tuning

    start_runtime(args)
    enable_x64()
    problem = tuning.quarter_car_problem(
        args.controller,
        gains=names,
        horizon=args.horizon,
        risk=args.risk,
        margin=not args.no_margin,
        stress_members=args.stress_members,
        knots=args.knots,
    )
    _, heldout_key = tuning.experiment_keys(args.seed)
    heldout = tuning.quarter_car_heldout_sets(
        args.controller,
        key=heldout_key,
        horizon=args.heldout_horizon,
        members=args.heldout,
        test_members=args.test_members,
        stress_members=args.stress_heldout,
        knots=args.knots,
    )
    _check_training(args, problem.scenario, problem.uncertainty, problem.base_gains)
    _check_heldout(args, heldout, problem.base_gains)
    out = writable_out(args.out)
    lock = lock_out(out)
    try:
        return _run_quarter_car(args, problem, heldout, baselines, names, out)
    finally:
        if lock is not None:
            lock.release()


def _run_quarter_car(args, problem, heldout, baselines, names, out) -> dict:
    import jax

    import tuning
    from jarc.studies import quarter_car

    lead = jax.process_index() == 0
    if lead:
        print(
            f"tuning {', '.join(names)} of quarter-car {args.controller}: {args.steps} steps x "
            f"{args.members} members x {args.horizon:g} s ({args.estimator} gradient), "
            f"validation {args.validation_members}, risk {args.risk}, "
            f"{len(jax.local_devices())} device(s) x {jax.process_count()} process(es)"
        )
    comparison = _compare(args, problem, heldout, baselines, out, lead)
    extra = {
        "system": "quarter-car",
        "controller": args.controller,
        "knots": None if args.knots is None else list(args.knots),
        "risk": args.risk,
        "uncertainty": quarter_car.default_uncertainty().to_json(),
    }
    payload = {**extra, **comparison.to_json()}
    if not lead:
        return payload
    print_designs(
        comparison.summaries,
        f"\nheld-out: {args.heldout} members x {args.heldout_horizon:g} s on random roads (own "
        f"key), the sine-road test ({args.test_members} members) and the shifted set; "
        "rollouts and seconds include each design's search",
        QUARTER_CAR_ROWS,
    )
    _print_all_paired(comparison, {"force_error_std": "N"}, {"heldout": "random roads"})
    tuning.save_comparison(out, comparison, metric="force_error_std", unit="N", extra=extra)
    _before_after(out, args, comparison)
    print(
        f"wrote gains.json, history.jsonl, summary.json, samples.npz, loss.png, anytime.png, "
        f"before_after.png and heldout_ecdf.png to {out}"
    )
    return payload


def _before_after(out, args, comparison) -> None:
    """The quarter car's time responses: the paper's sine road (nominal plant) and a held-out
    draw's random road, paper vs tuned gains."""
    import jax

    import tuning
    from jarc.studies import quarter_car

    sine, _ = tuning.quarter_car_scenario(
        args.controller, horizon=args.heldout_horizon, knots=args.knots
    )
    key = jax.random.key(args.seed)
    panels = {"the paper's sine road, nominal plant": {}, "a random road (a held-out draw)": {}}
    draws = quarter_car.default_uncertainty()
    for label, gains in (
        ("paper", comparison.designs["paper"].gains),
        ("tuned", comparison.designs["tuned"].gains),
    ):
        panels["the paper's sine road, nominal plant"][label] = sine.rollout(gains, key)
        drawn = draws.apply(sine, draws.draw(key, sine), key)
        panels["a random road (a held-out draw)"][label] = drawn.rollout(gains, key)
    fig, _ = tuning.plot_before_after(
        panels, f"quarter-car {args.controller}: paper vs tuned gains"
    )
    save_figure(fig, out / "before_after.png")


# --- jarc tune cylinder ----------------------------------------------------------------------


def _parse_bounds(text):
    if not text:
        return None
    bounds = {}
    for item in (p.strip() for p in text.split(",") if p.strip()):
        name, _, span = item.partition("=")
        low, _, high = span.partition(":")
        if name.strip() in bounds:
            raise ValueError(
                f"--bounds: {name.strip()!r} is given twice in {text!r}; give each gain once"
            )
        try:
            bounds[name.strip()] = (float(low), float(high))
        except ValueError:
            raise ValueError(
                f"--bounds: {item!r} is not NAME=LOW:HIGH (in the gain's unit: k1, K2, K3 1/s, "
                "trigger.sigma -, trigger.m V, w2 N^2 s^2/m^2, Gamma[i] theta_i/(s tau_i))"
            ) from None
        if not all(math.isfinite(v) for v in bounds[name.strip()]):
            raise ValueError(f"--bounds: {item!r}: LOW and HIGH must be finite numbers")
        if not (bounds[name.strip()][0] < bounds[name.strip()][1]):
            raise ValueError(f"--bounds: {item!r}: LOW must be below HIGH")
    return bounds


def _budget(text: str, flag: str, unit: str):
    """`--rate-limit` / `--drop-limit`: a number, `paper` or `none`."""
    value = str(text).strip().lower()
    if value in ("paper", "none"):
        return None if value == "none" else "paper"
    try:
        return float(value)
    except ValueError:
        raise ValueError(f"{flag} must be {unit}, paper or none, got {text!r}") from None


def _check_cylinder(args):
    """Everything `jarc tune cylinder` can check before any JAX work. Returns `(space,
    baselines, network)`; sets `args.rate_value`, `args.drop_value`, `args.pareto_weights`."""
    import tuning
    from jarc.studies import cylinder

    # a front's warm-started runs adjust a neighbour's optimum through a noisy validation:
    # more steps, more patience (measured: 6 weights, 50 steps and patience 10 gave 4
    # distinct front points, 80 and 25 gave 5)
    if args.steps is None:
        args.steps = PARETO_STEPS if args.pareto else 50
    if args.patience is None:
        args.patience = PARETO_PATIENCE if args.pareto else 10
    if args.trigger not in tuning.CYLINDER_TRIGGERS:
        raise ValueError(
            f"--trigger: unknown {args.trigger!r}; choose from {', '.join(tuning.CYLINDER_TRIGGERS)}"
        )
    if args.gamma not in _GAMMAS:
        raise ValueError(f"--gamma must be tamed or paper, got {args.gamma!r}")
    network = parse_network(args.network, cylinder.CylinderSetup().sample_period)
    if args.relaxation is not None:
        if args.trigger in ("arc", "rc"):
            raise ValueError(
                f"--relaxation: the time-triggered {args.trigger} has no event decision to "
                "relax; use etarc, c1 or c2"
            )
        positive_float(args.relaxation, "--relaxation", "V")
    if args.space not in tuning.CYLINDER_SPACES:
        raise ValueError(
            f"--space must be one of {', '.join(tuning.CYLINDER_SPACES)}, got {args.space!r}"
        )
    try:
        space = tuning.cylinder_space(
            args.trigger, bounds=_parse_bounds(args.bounds), space=args.space
        )
    except ValueError as err:
        raise ValueError(f"--bounds {args.bounds}: {err}") from err
    if not (math.isfinite(args.rate_weight) and args.rate_weight >= 0):
        raise ValueError(
            f"--rate-weight must be a finite number >= 0 (dimensionless, per "
            f"{tuning.RATE_SCALE:g} transmissions/s), got {args.rate_weight}"
        )
    args.rate_value = _budget(args.rate_limit, "--rate-limit", "a number of transmissions/s")
    if isinstance(args.rate_value, float):
        positive_float(args.rate_value, "--rate-limit", "transmissions/s")
    args.drop_value = _budget(
        args.drop_limit, "--drop-limit", "a fraction of the sent packets in (0, 1]"
    )
    if isinstance(args.drop_value, float) and not 0.0 < args.drop_value <= 1.0:
        raise ValueError(
            f"--drop-limit must be a fraction of the sent packets in (0, 1], got {args.drop_limit}"
        )
    if args.drop_value is not None and network == "ideal":
        raise ValueError(
            f"--drop-limit {args.drop_limit}: the ideal network drops no packet; train over "
            "--network ratecap:R or congestion to hold a drop fraction"
        )
    if args.pareto:
        weights = []
        for item in (w.strip() for w in args.pareto.split(",") if w.strip()):
            try:
                weights.append(float(item))
            except ValueError:
                raise ValueError(
                    f"--pareto: {item!r} is not a communication weight (a number >= 0, "
                    "dimensionless); give comma-separated weights"
                ) from None
            if not (math.isfinite(weights[-1]) and weights[-1] >= 0):
                raise ValueError(
                    f"--pareto: communication weight {item} must be a finite number >= 0 "
                    f"(dimensionless, per {tuning.RATE_SCALE:g} transmissions/s)"
                )
        if len(weights) < 2:
            raise ValueError(f"--pareto needs at least 2 weights, got {args.pareto!r}")
        if args.coordinator or (args.num_processes or 1) > 1:
            raise ValueError(
                "--pareto runs in one process: drop --coordinator / --num-processes (a single "
                "jarc tune cylinder run can use several)"
            )
        if args.trigger in ("arc", "rc"):
            raise ValueError(
                f"--pareto: the time-triggered {args.trigger} sends every sample (1000 "
                "transmissions/s whatever its gains): no communication to trade; use etarc, c1 "
                "or c2"
            )
        if args.grid < 0 or args.grid == 1:
            raise ValueError(
                f"--grid must be 0 (no grid) or an integer >= 2 (values per threshold), got "
                f"{args.grid}"
            )
        args.pareto_weights = sorted(set(weights))
    positive_int(args.patience, "--patience", "validations without improvement")
    if args.certify < 0:
        raise ValueError(f"--certify must be an integer >= 0, got {args.certify} members")
    if args.estimator is None:
        args.estimator = "auto"
    held = (("--heldout", args.heldout), ("--validation-members", args.validation_members))
    held = _with_stress(args, held)
    baselines = _check_common(args, space, held)
    period = cylinder.CylinderSetup().sample_period
    whole_samples(args.horizon, "--horizon", period)
    whole_samples(args.heldout_horizon, "--heldout-horizon", period)
    if args.stress_limit not in ("probe", "validation"):
        raise ValueError(f"--stress-limit must be probe or validation, got {args.stress_limit!r}")
    positive_float(args.stress_horizon, "--stress-horizon", "s")
    whole_samples(args.stress_horizon, "--stress-horizon", period)
    return space, baselines, network


def _cylinder_rows(sets):
    labels = {
        "heldout": "",
        "unseen": "unseen: ",
        "ratecap250": "RateCap(250): ",
        "other_gamma": None,
        "stress": "stress: ",
        "stress_ratecap250": "stress RateCap(250): ",
    }
    rows = []
    for s in sets:
        label = labels.get(s.name)
        if label is None:  # the other Gamma's set, named by its prefix
            label = s.prefix.replace("_gamma_", " Gamma: ")
        metrics = s.metrics if s.name in ("heldout", "unseen") else ("l2sq_mm2_s", *s.metrics[3:])
        stats = (("mean", "mean"), ("cvar90", "CVaR0.9"))
        for metric in metrics:
            for stat, name in stats + ((("max", "max"),) if s.name.startswith("stress") else ()):
                if stat == "max" and metric != "l2sq_mm2_s":
                    continue
                rows.append(
                    (
                        f"{label}{metric} {name} ({CYLINDER_UNITS[metric]})",
                        f"{s.prefix}{metric}_{stat}",
                        "{:.4g}",
                    )
                )
        rows.append((f"{label}failure fraction", f"{s.prefix}failure_fraction", "{:.4g}"))
        if s.name.startswith("stress"):
            rows.append(
                (
                    f"{label}failed where paper holds",
                    f"{s.prefix}failures_where_paper_holds",
                    "{:d}",
                )
            )
    rows += [
        ("validation loss", "validation_loss", "{:.4g}"),
        ("rollouts", "rollouts", "{:d}"),
        ("wall seconds", "seconds", "{:.1f}"),
    ]
    return tuple(rows)


def run_cylinder(args) -> dict:
    """Tune seed 2's ARC gains and its trigger's thresholds (`tuning.compare_designs` on
    `tuning.cylinder_problem` and `tuning.cylinder_heldout_sets`), or with `--pareto` the
    tracking-communication front (`tuning.pareto_sweep`). Writes gains.json, history.jsonl,
    summary.json, samples.npz, loss.png, heldout_ecdf.png and checkpoints/ (or pareto.json and
    pareto.png) in `--out`. Every flag, the problem and every held-out set are checked before
    `--out` is created or anything is compiled."""
    check_out(args.out, resume=args.resume, overwrite=args.overwrite)
    space, baselines, network = _check_cylinder(args)
    start_runtime(args)
    enable_x64()
    import jax

    import jarc
    import tuning

    processes = jax.process_count()
    relaxation = None
    if args.relaxation is not None:
        relaxation = jarc.control.SigmoidRelaxation(args.relaxation, straight_through=True)
    tuning_key, heldout_key = tuning.experiment_keys(args.seed)
    heldout = tuning.cylinder_heldout_sets(
        args.trigger,
        key=heldout_key,
        network=network,
        gamma=args.gamma,
        horizon=args.heldout_horizon,
        members=args.heldout,
        stress_members=0 if args.pareto else args.stress_heldout,
    )
    training, paper = tuning.cylinder_scenario(
        args.trigger,
        network=network,
        horizon=args.horizon,
        gamma=args.gamma,
        relaxation=relaxation,
    )
    training_draws = tuning.cylinder_training_uncertainty(args.trigger, network)
    _check_training(args, training, training_draws, paper)
    _check_heldout(args, heldout[:1] if args.pareto else heldout, paper)
    out = writable_out(args.out)
    lock = lock_out(out)
    try:
        if args.pareto:
            return _pareto(args, space, network, relaxation, heldout[0], out)
        # the problem's budget probes run the paper's design (over several processes through
        # --out/probes): after the checks, inside the lock
        problem = tuning.cylinder_problem(
            args.trigger,
            network=network,
            horizon=args.horizon,
            gamma=args.gamma,
            relaxation=relaxation,
            bounds=_parse_bounds(args.bounds),
            rate_limit=args.rate_value,
            drop_limit=args.drop_value,
            certify=args.certify,
            rate_weight=args.rate_weight,
            risk=args.risk,
            key=tuning_key,
            probe_members=args.validation_members,
            probe_dir=None if processes == 1 else out / "probes",
            stress_members=args.stress_members,
            stress_horizon=args.stress_horizon,
            stress_limit=args.stress_limit,
            space=args.space,
        )
        return _run_cylinder(args, space, baselines, problem, heldout, relaxation, out)
    finally:
        if lock is not None:
            lock.release()


def _run_cylinder(args, space, baselines, problem, heldout, relaxation, out) -> dict:
    import jax

    import tuning
    from jarc.studies import cylinder

    processes, lead = jax.process_count(), jax.process_index() == 0
    info = problem.info
    rate_limit, certified = info["rate_limit_per_s"], info["certified_rate_per_s"]
    limit_text = "none" if rate_limit is None else f"{rate_limit:.4g}/s"
    if info["rate_limit_from_paper"]:
        limit_text += " (the paper design's mean on the training draws)"
    if certified is not None:
        limit_text += f", and {certified:.4g}/s on {args.certify} Exp. 2 S-curve members"
    if info["drop_limit"] is not None:
        limit_text += f", drop fraction limit {info['drop_limit']:.4g}"
    if info.get("stress_members"):
        limits = ", ".join(f"{v:.4g}" for v in info["stress_l2sq_limit_mm2_s"].values())
        limit_text += (
            f"; stress {info['stress_members']} members x {info['stress_horizon_s']:g} s per "
            f"network ({', '.join(info['stress_l2sq_limit_mm2_s'])}), int z1^2 at most the "
            f"paper design's {limits} mm^2 s"
        )
    if lead:
        print(
            f"tuning {', '.join(space.names)} of cylinder {args.trigger} over {args.network} "
            f"({args.gamma} Gamma): {args.steps} steps x {args.members} members x "
            f"{args.horizon:g} s ({args.estimator} gradient), validation "
            f"{args.validation_members}, risk {args.risk}, rate limit {limit_text}, rate "
            f"weight {args.rate_weight:g}, {len(jax.local_devices())} device(s) x "
            f"{processes} process(es)",
            flush=True,
        )
    comparison = _compare(args, problem, heldout, baselines, out, lead)
    if not lead:  # process 0 holds every member and writes the files
        return {"system": "cylinder", "process": jax.process_index()}
    extra = {
        "system": "cylinder",
        "trigger": args.trigger,
        "network": args.network,
        "gamma": args.gamma,
        "relaxation": None
        if relaxation is None
        else {
            "temperature_V": args.relaxation,
            "straight_through": True,
            "note": "training only; validation, the baselines and every held-out set run the "
            "hard trigger (a straight-through rollout is the hard one)",
        },
        "risk": args.risk,
        "objective": info,
        "uncertainty": problem.uncertainty.to_json(),
        "heldout_reference": "the Exp. 2 S-curve",
        "heldout_uncertainty": cylinder.default_uncertainty().to_json(),
        "unseen_reference": tuning.UNSEEN_REFERENCE,
    }
    payload = {**extra, **comparison.to_json()}
    print_designs(
        comparison.summaries,
        f"\nheld-out: {args.heldout} members x {args.heldout_horizon:g} s: "
        + "; ".join(s.description for s in heldout)
        + "; rollouts and seconds include each design's search",
        _cylinder_rows(heldout),
    )
    _print_all_paired(comparison, CYLINDER_UNITS, {s.name: s.description for s in heldout})
    print("wall time: " + ", ".join(f"{k[:-2]} {v:.0f} s" for k, v in comparison.timing.items()))
    tuning.save_comparison(out, comparison, metric="l2sq_mm2_s", unit="mm^2 s", extra=extra)
    print(
        f"wrote gains.json, history.jsonl, summary.json, samples.npz, loss.png, anytime.png "
        f"and heldout_ecdf.png to {out}"
    )
    return payload


def _pareto(args, space, network, relaxation, heldout, out) -> dict:
    """`--pareto W1,W2,...`: `tuning.pareto_sweep` over the communication weights (no rate
    budget), beside the `--grid` x `--grid` (sigma, m) grid at the paper's k (m alone for C1
    and C2) and the other controllers of `PARETO_COMPARED` at their paper designs, every design
    on the same held-out Exp. 2 S-curve members with the hard trigger. Writes pareto.json and
    pareto.png."""
    import tuning

    tuning_key, _ = tuning.experiment_keys(args.seed)
    problem = tuning.cylinder_problem(
        args.trigger,
        network=network,
        horizon=args.horizon,
        gamma=args.gamma,
        relaxation=relaxation,
        bounds=_parse_bounds(args.bounds),
        rate_limit=None,
        certify=0,
        risk=args.risk,
        key=tuning_key,
        space=args.space,
    )
    compared = {}
    for trigger in (t for t in PARETO_COMPARED if t != args.trigger):
        scenario, gains = tuning.cylinder_scenario(
            trigger, network=network, horizon=args.heldout_horizon, gamma=args.gamma
        )
        compared[trigger] = (scenario, gains, tuning.cylinder_space(trigger).names)
    front = tuning.pareto_sweep(
        problem,
        args.pareto_weights,
        lambda weight: tuning.cylinder_objective(
            horizon=args.horizon, communication_weight=weight, risk=args.risk
        ),
        heldout,
        seed=args.seed,
        steps=args.steps,
        patience=args.patience,
        members=args.members,
        validation_members=args.validation_members,
        learning_rate=args.learning_rate,
        warm_start_rate=WARM_START_RATE,
        estimator=_estimator(args.estimator, args.pairs),
        checkpoints_dir=out / "checkpoints",
        checkpoint_every=args.checkpoint_every,
        resume=args.resume,
        grid_gains=[n for n in space.names if n.split(".")[-1] in ("sigma", "m")]
        if args.grid
        else (),
        grid_points=args.grid or 8,
        compared=compared,
        reference_factor=HYPERVOLUME_REFERENCE,
        log=lambda line: print(line, flush=True),
    )
    payload = {
        "system": "cylinder",
        "trigger": args.trigger,
        "network": args.network,
        "gamma": args.gamma,
        "weights": args.pareto_weights,
        "relaxation_temperature_V": args.relaxation,
        "estimator": args.estimator,
        "steps": args.steps,
        "patience": args.patience,
        "learning_rate": args.learning_rate,
        "warm_start_rate": WARM_START_RATE,
        "rate_scale_per_s": tuning.RATE_SCALE,
        "heldout": {
            "members": args.heldout,
            "horizon_s": args.heldout_horizon,
            "reference": "the Exp. 2 S-curve",
            "uncertainty": heldout.uncertainty.to_json(),
        },
        **front.to_json(),
    }
    import jarc

    jarc.io.write_json(out / "pareto.json", payload)
    fig, _ = tuning.plot_front(
        front,
        title=f"cylinder {args.trigger}: tracking vs communication",
        labels={"paper": f"paper {args.trigger}", **{t: f"paper {t}" for t in compared}},
    )
    save_figure(fig, out / "pareto.png")
    x_name, y_name = front.axes
    paper = front.baseline
    print(
        f"paper design: {x_name} {paper[f'{x_name}_mean']:.4g}, {y_name} "
        f"{paper[f'{y_name}_mean']:.4g}"
    )
    for trigger, row in front.compared.items():
        print(
            f"{trigger} (paper design): {x_name} {row[f'{x_name}_mean']:.4g}, {y_name} "
            f"{row[f'{y_name}_mean']:.4g}"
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
            f"hypervolume against {HYPERVOLUME_REFERENCE:g}x the paper design: tuned "
            f"{hv['tuned']:.4g}, {args.grid}x{args.grid} grid {hv['grid']:.4g} (mm^2 s x 1/s)"
            + ratio
        )
    print("wall time: " + ", ".join(f"{k[:-2]} {v:.0f} s" for k, v in front.timing.items()))
    print(f"wrote pareto.json and pareto.png to {out}")
    return payload
