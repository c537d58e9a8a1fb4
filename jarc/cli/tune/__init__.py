"""`jarc tune quarter-car|cylinder`: robust gain tuning of a paper's controller against the
paper's design, random search and CMA-ES on the same held-out Monte Carlo sets, or the
cylinder's tracking-communication front. One module per paper; this one holds the flags and
steps both share. A command turns its flags into the paper's study config
(`tuning.papers.quarter_car.Config`, `tuning.papers.cylinder.Config`, which check every
setting before any work), runs it, prints the tables and writes the files."""

from .._common import (
    add_runtime_flags,
    check_memory,
    check_runtime,
    print_paired,
    record_bytes,
)


def register(subparsers, summary: str) -> None:
    from . import cylinder, quarter_car

    tune = subparsers.add_parser("tune", help=summary, description=__doc__)
    systems = tune.add_subparsers(dest="system", required=True)
    quarter_car.register(systems)
    cylinder.register(systems)


def add_flags(parser, config, *, out: str) -> None:
    """The flags of a paper's study config (`config.FLAGS`: field -> (type, help), each field's
    default the config's), then `--out`, `--resume`, `--overwrite` and the runtime flags."""
    import dataclasses

    defaults = {f.name: f.default for f in dataclasses.fields(config)}
    for field, (kind, text) in config.FLAGS.items():
        if kind is bool:
            name = "--no-margin" if field == "margin" else flag(field)
            parser.add_argument(name, action="store_true", help=text)
            continue
        default = defaults[field]
        if isinstance(default, tuple):
            default = ",".join(default)
        shown = "" if default is None else f" (default: {default})"
        parser.add_argument(flag(field), type=kind, default=default, help=text + shown)
    parser.add_argument("--out", default=out, help="output directory")
    parser.add_argument("--resume", action="store_true", help="continue from --out/checkpoints")
    parser.add_argument(
        "--overwrite",
        action="store_true",
        help="replace the run in a non-empty --out, its checkpoints included (without it, or "
        "--resume, a used --out is refused)",
    )
    add_runtime_flags(parser)


def flag(field: str) -> str:
    """The command-line flag of a study config's field."""
    return "--no-margin" if field == "margin" else "--" + field.replace("_", "-")


def make_config(cls, args, **changes):
    """`cls` (a paper's study config) from the flags of the same names: its `ConfigError`
    becomes a `ValueError` naming the flag. Then the runtime flags and the held-out sets'
    share of several processes."""
    import tuning

    check_runtime(args)
    settings = {n: getattr(args, n) for n in cls.FLAGS if hasattr(args, n)}
    if hasattr(args, "no_margin"):
        settings["margin"] = not args.no_margin
    try:
        config = cls(**{**settings, **changes})
        if args.num_processes is not None:
            config.check_processes(args.num_processes, config.heldout_members())
    except tuning.ConfigError as err:
        raise ValueError(err.shown(flag(err.field))) from None
    return config


def progress(steps: int, args, lead: bool):
    """A tqdm bar over the steps (None without one) and the callback that moves it."""
    if not lead or args.no_progress:
        return None, None
    from tqdm.auto import tqdm

    bar = tqdm(total=steps, unit="step", desc="tune", dynamic_ncols=True)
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


def compare(config, problem, heldout, args, out, lead: bool):
    """The study's comparison with a progress bar and printed stages."""
    import jax

    import tuning

    bar, callback = progress(config.steps, args, lead)
    try:
        return config.compare(
            problem,
            heldout,
            checkpoints=tuning.Checkpoints(
                out / "checkpoints", every=config.checkpoint_every, resume=args.resume
            ),
            callback=callback,
            log=(lambda line: print(line, flush=True)) if lead else None,
            heldout_dir=None if jax.process_count() == 1 else out / "heldout",
        )
    finally:
        if bar is not None:
            bar.close()


def print_all_paired(comparison, units: dict, names: dict) -> None:
    for set_name, by_metric in comparison.paired.items():
        for metric, paired in by_metric.items():
            print(f"{metric}, {names.get(set_name, set_name)}:")
            print_paired(paired, units.get(metric, ""))


def check_work(config, scenario, uncertainty, gains, heldout) -> None:
    """Before any search: the training draws apply to the scenario and its gains, every
    held-out set's scenario takes the design's gains, and a training batch's and a held-out
    call's records fit this machine's memory."""
    import jax

    uncertainty.validate(scenario)
    scenario.validate(gains)
    members = max(config.members, config.validation_members)
    check_memory(
        f"--horizon {config.horizon:g} --members {config.members}",
        f"a training batch of {members} members x {config.horizon:g} s",
        record_bytes(scenario, gains) * members,
    )
    devices = len(jax.devices())
    for s in heldout:
        design = s.gains_for(gains)
        try:
            s.scenario.validate(design)
            s.uncertainty.validate(s.scenario)
        except ValueError as err:
            raise ValueError(
                f"--heldout-horizon {config.heldout_horizon:g}: held-out set {s.name!r}: {err}"
            ) from None
        block = min(s.members, 128)
        check_memory(
            f"--heldout-horizon {config.heldout_horizon:g}",
            f"a held-out call of {block} members x {devices} device(s) x "
            f"{config.heldout_horizon:g} s",
            record_bytes(s.scenario, design) * block * devices,
        )
