"""`jarc tune quarter-car`: seed 1's controller gains tuned (`tuning.papers.quarter_car.Config`)
against the paper's design, random search and CMA-ES on the same held-out sets."""

from .._common import (
    check_out,
    enable_x64,
    lock_out,
    print_designs,
    save_figure,
    start_runtime,
    writable_out,
)
from . import add_flags, check_work, compare, make_config, print_all_paired


def register(systems) -> None:
    from tuning.papers import quarter_car

    parser = systems.add_parser(
        "quarter-car", help="seed 1 quarter car: tune the ARC's gains (tuning.compare_designs)"
    )
    add_flags(parser, quarter_car.Config, out="out/tune")
    parser.set_defaults(run=run)


def run(args) -> dict:
    """Tune seed 1's controller gains: a table, gains.json, history.jsonl, summary.json,
    samples.npz, loss.png, anytime.png, before_after.png, heldout_ecdf.png and checkpoints/ in
    `--out`. Every flag, the problem and every held-out set are checked before `--out` is
    created or anything is compiled; under `--coordinator` every process runs the same
    command and process 0 alone prints and writes."""
    from tuning.papers import quarter_car

    check_out(args.out, resume=args.resume, overwrite=args.overwrite)
    config = make_config(quarter_car.Config, args)
    start_runtime(args)
    enable_x64()
    import tuning

    problem = config.problem()
    _, heldout_key = tuning.experiments.experiment_keys(config.seed)
    heldout = config.heldout_sets(heldout_key)
    check_work(config, problem.scenario, problem.uncertainty, problem.base_gains, heldout)
    out = writable_out(args.out)
    lock = lock_out(out)
    try:
        return _run(config, problem, heldout, args, out)
    finally:
        if lock is not None:
            lock.release()


def _run(config, problem, heldout, args, out) -> dict:
    import jax

    import tuning
    from tuning.papers import quarter_car

    lead = jax.process_index() == 0
    if lead:
        print(
            f"tuning {', '.join(config.gains)} of quarter-car {config.controller}: {config.steps} "
            f"steps x {config.members} members x {config.horizon:g} s ({config.estimator} "
            f"gradient), validation {config.validation_members}, risk {config.risk}, "
            f"{len(jax.local_devices())} device(s) x {jax.process_count()} process(es)"
        )
    comparison = compare(config, problem, heldout, args, out, lead)
    extra = config.record()
    payload = {**extra, **comparison.to_json()}
    if not lead:
        return payload
    print_designs(
        comparison.summaries,
        f"\nheld-out: {config.heldout} members x {config.heldout_horizon:g} s on random roads "
        f"(own key), the sine-road test ({config.test_members} members) and the shifted set; "
        "rollouts and seconds include each design's search",
        quarter_car.ROWS,
    )
    print_all_paired(comparison, {"force_error_std": "N"}, {"heldout": "random roads"})
    tuning.io.save_comparison(out, comparison, metric="force_error_std", unit="N", extra=extra)
    _before_after(out, config, comparison)
    print(
        f"wrote gains.json, history.jsonl, summary.json, samples.npz, loss.png, anytime.png, "
        f"before_after.png and heldout_ecdf.png to {out}"
    )
    return payload


def _before_after(out, config, comparison) -> None:
    """The time responses: the paper's sine road (nominal plant) and a held-out draw's random
    road, paper vs tuned gains."""
    import jax

    import tuning
    from jarc.studies import quarter_car as study
    from tuning.papers import quarter_car

    sine, _ = quarter_car.make_scenario(
        config.controller, horizon=config.heldout_horizon, knots=config.knots
    )
    key = jax.random.key(config.seed)
    panels = {"the paper's sine road, nominal plant": {}, "a random road (a held-out draw)": {}}
    draws = study.default_uncertainty()
    for label in ("paper", "tuned"):
        gains = comparison.designs[label].gains
        panels["the paper's sine road, nominal plant"][label] = sine.rollout(gains, key)
        drawn = draws.apply(sine, draws.draw(key, sine), key)
        panels["a random road (a held-out draw)"][label] = drawn.rollout(gains, key)
    fig, _ = tuning.plots.plot_before_after(
        panels, f"quarter-car {config.controller}: paper vs tuned gains"
    )
    save_figure(fig, out / "before_after.png")
