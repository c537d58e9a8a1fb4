"""`jarc tune cylinder`: seed 2's tuning problem from the command line (imported by `jarc.cli`
only when the command runs). The screen, the gradient run, the baselines, the paired
differences and the common files are `jarc._cli_tune`'s, shared with `jarc tune quarter-car`."""

import math
import time

from ._cli_tune import (
    _paired,
    _positive_float,
    _print_paired,
    _print_table,
    _search,
    _tuning_record,
    _write_common,
    check_common,
)
from .cli import _enable_x64, _start_runtime, _writable_out


#: The held-out metrics of the cylinder, each reported as `<metric>_mean` and `<metric>_cvar90`.
METRICS = ("l1_mm_s", "l2sq_mm2_s", "max_mm", "transmissions_per_s", "drop_fraction")
_UNITS = {
    "l1_mm_s": "mm s",
    "l2sq_mm2_s": "mm^2 s",
    "max_mm": "mm",
    "transmissions_per_s": "1/s",
    "drop_fraction": "-",
}
#: The references the training never saw (the `unseen` held-out set): a sinusoid of 0.4 Hz at
#: amplitude 0.7 (0.21 m of travel, peak 0.26 m/s, inside the valve's 0.3 m/s). The training
#: family's sinusoids run at 0.25 Hz x speed 0.6-1.0, i.e. 0.15-0.25 Hz.
UNSEEN_REFERENCE = {"shape": 2.0, "sine_frequency": 0.4, "amplitude": 0.7}
_GAMMAS = ("tamed", "paper")


def _rows():
    rows = []
    for label, key in (("", ""), ("unseen: ", "unseen_")):
        for metric in METRICS:
            for stat, name in (("mean", "mean"), ("cvar90", "CVaR0.9")):
                rows.append(
                    (
                        f"{label}{metric} {name} ({_UNITS[metric]})",
                        f"{key}{metric}_{stat}",
                        "{:.4g}",
                    )
                )
        rows.append((f"{label}failure fraction", f"{key}failure_fraction", "{:.4g}"))
    rows += [
        ("validation loss", "validation_loss", "{:.4g}"),
        ("rollouts", "rollouts", "{:d}"),
        ("wall seconds", "seconds", "{:.1f}"),
    ]
    return tuple(rows)


def parse_network(spec: str, sample_period: float) -> str:
    """`--network`: `ideal`, `ratecap:R` (R updates/s) or `congestion`, optionally followed by
    `@T`, the network's sample period in s, which must equal the controller's. Returns the
    name without the period (`seed2.make_network`'s)."""
    from .seeds import seed2

    name, _, period = spec.partition("@")
    if period:
        try:
            value = float(period)
        except ValueError:
            raise ValueError(
                f"--network {spec}: the sample period after '@' must be a number of s, got "
                f"{period!r}"
            ) from None
        if not math.isclose(value, sample_period, rel_tol=1e-9, abs_tol=0.0):
            raise ValueError(
                f"--network {spec}: the network's sample period {value:g} s differs from the "
                f"controller's {sample_period:g} s (the trigger and the network run at the "
                "controller's rate)"
            )
    if name.startswith("ratecap:"):
        rate = name.split(":", 1)[1]
        try:
            float(rate)
        except ValueError:
            raise ValueError(
                f"--network {spec}: the rate cap must be a number of updates/s, got {rate!r}"
            ) from None
    try:
        seed2.make_network(name, sample_period)
    except ValueError as err:
        raise ValueError(f"--network {spec}: {err}") from err
    return name


def _parse_bounds(text):
    if not text:
        return None
    bounds = {}
    for item in (p.strip() for p in text.split(",") if p.strip()):
        name, _, rng = item.partition("=")
        low, _, high = rng.partition(":")
        try:
            bounds[name.strip()] = (float(low), float(high))
        except ValueError:
            raise ValueError(
                f"--bounds: {item!r} is not NAME=LOW:HIGH (in the gain's unit: k1, K2, K3 1/s, "
                "sigma -, m V)"
            ) from None
        if not (bounds[name.strip()][0] < bounds[name.strip()][1]):
            raise ValueError(f"--bounds: {item!r}: LOW must be below HIGH")
    return bounds


def check_cylinder_args(args):
    """Everything `jarc tune cylinder` can check before any JAX work. Returns `(space, names,
    baselines, network, rate_limit)`: `rate_limit` a number of updates/s, `"paper"` (the
    paper design's mean rate on the validation members, measured first) or None."""
    import tuning

    from .seeds import seed2

    if args.trigger not in tuning.CYLINDER_TRIGGERS:
        raise ValueError(
            f"--trigger: unknown {args.trigger!r}; choose from "
            f"{', '.join(tuning.CYLINDER_TRIGGERS)}"
        )
    if args.gamma not in _GAMMAS:
        raise ValueError(f"--gamma must be tamed or paper, got {args.gamma!r}")
    network = parse_network(args.network, seed2.Seed2Setup().sample_period)
    try:
        space = tuning.cylinder_space(args.trigger, bounds=_parse_bounds(args.bounds))
    except ValueError as err:
        raise ValueError(f"--bounds {args.bounds}: {err}") from err
    if not (math.isfinite(args.rate_weight) and args.rate_weight >= 0):
        raise ValueError(
            f"--rate-weight must be a finite number >= 0 (dimensionless, per "
            f"{tuning.RATE_SCALE:g} transmissions/s), got {args.rate_weight}"
        )
    limit = str(args.rate_limit).strip().lower()
    if limit in ("paper", "none"):
        rate_limit = None if limit == "none" else "paper"
    else:
        try:
            rate_limit = float(limit)
        except ValueError:
            raise ValueError(
                f"--rate-limit must be a number of transmissions/s, paper or none, got "
                f"{args.rate_limit!r}"
            ) from None
        _positive_float(rate_limit, "--rate-limit", "transmissions/s")
    weights = None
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
        args.pareto_weights = sorted(set(weights))
    if args.certify < 0:
        raise ValueError(f"--certify must be an integer >= 0, got {args.certify} members")
    if args.estimator is None:
        args.estimator = "auto"
    names = list(space.names)
    baselines = check_common(args, space, names)
    return space, names, baselines, network, rate_limit


def _design_summary(gains, names, runs, *, seconds, rollouts, val_loss, evaluations):
    """One design's row: the same keys for every design."""
    import tuning

    row = {"gains": {n: float(tuning.get_gain(gains, n)) for n in names}}
    for prefix, name in (("", "heldout"), ("unseen_", "unseen")):
        s = runs[name].summary
        for metric in METRICS:
            for stat in ("mean", "p90", "cvar90", "max"):
                row[f"{prefix}{metric}_{stat}"] = s[f"{metric}_{stat}"]
        row[f"{prefix}failure_fraction"] = s["failure_fraction"]
        row[f"{prefix}failures"] = int(s["failures"])
    s = runs["heldout"].summary
    row.update(
        {
            "failure_ci_low": s["failure_ci_low"],
            "failure_ci_high": s["failure_ci_high"],
            "validation_loss": val_loss,
            "evaluations": int(evaluations),
            "heldout_members": int(s["n"]),
            "rollouts": int(rollouts),
            "seconds": float(seconds),
        }
    )
    return row


def tune_cylinder_command(args) -> dict:
    """`jarc tune cylinder`: tune seed 2's ARC gains and its trigger's thresholds
    (`tuning.tune` on `tuning.cylinder_objective` over `tuning.cylinder_training_uncertainty`),
    run the baseline searches on the same validation set for the same wall time, and score the
    paper's, the tuned and the baselines' designs on the same held-out members: the Exp. 2
    S-curve (own key, `--heldout-horizon`) and, reported separately, `UNSEEN_REFERENCE`, a
    sinusoid the training never saw. Writes gains.json, history.jsonl, summary.json,
    samples.npz, loss.png, heldout_ecdf.png and checkpoints/ in `--out`."""
    out = _writable_out(args.out)
    space, names, baselines, network, rate_limit = check_cylinder_args(args)
    import tuning

    from .seeds import seed2

    _start_runtime(args)
    _enable_x64()
    import dataclasses

    import equinox as eqx
    import jax
    import numpy as np

    import jarc

    scenario, paper_gains = tuning.cylinder_scenario(
        args.trigger, network=network, horizon=args.horizon, gamma=args.gamma
    )
    uncertainty = tuning.cylinder_training_uncertainty(args.trigger, network)
    tune_key, heldout_key = jax.random.split(jax.random.key(args.seed))
    if args.pareto:
        return _pareto(args, space, names, scenario, uncertainty, paper_gains, tune_key,
                       heldout_key, network, out)  # fmt: skip
    measured_rate = None
    if rate_limit == "paper":
        # the budget: the paper design's own mean rate on training draws of their own key
        probe = jarc.montecarlo(
            scenario, uncertainty, paper_gains, n=args.validation_members,
            key=jax.random.fold_in(tune_key, 7), progress=False,
        )  # fmt: skip
        measured_rate = float(np.nanmean(probe.metrics["transmissions_per_s"]))
        rate_limit = measured_rate
    certification, certified_rate = None, None
    if rate_limit is not None and args.certify > 0:
        # the budget held on the paper's own reference too: one met on average over the
        # training family need not hold on the Exp. 2 S-curve (the family's nominal member,
        # which the plant-and-load draws leave so)
        plant_and_load = seed2.default_uncertainty()
        certified_rate = rate_limit
        if measured_rate is not None:
            exp2 = jarc.montecarlo(
                scenario, plant_and_load, paper_gains, n=args.validation_members,
                key=jax.random.fold_in(tune_key, 8), progress=False,
            )  # fmt: skip
            certified_rate = float(np.nanmean(exp2.metrics["transmissions_per_s"]))
        certification = tuning.Certification(
            scenario=scenario, uncertainty=plant_and_load, members=args.certify,
            constraints=(tuning.Constraint("transmissions_per_s", certified_rate),),
        )  # fmt: skip
    objective = tuning.cylinder_objective(
        horizon=args.horizon, communication_weight=args.rate_weight, rate_limit=rate_limit,
        risk=args.risk, certification=certification,
    )  # fmt: skip
    limit_text = "none" if rate_limit is None else f"{rate_limit:.4g}/s"
    if measured_rate is not None:
        limit_text += " (the paper design's mean on the training draws)"
    if certified_rate is not None:
        limit_text += f", and {certified_rate:.4g}/s on {args.certify} Exp. 2 S-curve members"
    print(f"tuning {', '.join(names)} of cylinder {args.trigger} over {args.network} "
          f"({args.gamma} Gamma): {args.steps} steps x {args.members} members x "
          f"{args.horizon:g} s ({args.estimator} gradient), validation "
          f"{args.validation_members}, risk {args.risk}, rate limit {limit_text}, rate weight "
          f"{args.rate_weight:g}, {len(jax.local_devices())} device(s)", flush=True)  # fmt: skip
    result, designs, searches, val_loss, tuning_rollouts, screen = _search(
        args, space, names, objective, scenario, uncertainty, paper_gains, baselines, out=out,
        tune_key=tune_key, per_evaluation=0 if certification is None else certification.members,
    )  # fmt: skip

    heldout_scenario, _ = tuning.cylinder_scenario(
        args.trigger, network=network, horizon=args.heldout_horizon, gamma=args.gamma
    )
    unseen_scenario = eqx.tree_at(
        lambda s: s.reference, heldout_scenario, jarc.ReferenceFamily(**UNSEEN_REFERENCE)
    )
    unseen_scenario = dataclasses.replace(unseen_scenario, name=f"{heldout_scenario.name} unseen")
    held_uncertainty = seed2.default_uncertainty()  # plant and load; the paper's reference
    sets = {
        "heldout": (heldout_scenario, args.heldout, heldout_key),
        "unseen": (unseen_scenario, args.heldout, jax.random.fold_in(heldout_key, 1)),
    }
    runs, summaries = {}, {}
    for label, (gains, rollouts, seconds, evaluations) in designs.items():
        start = time.perf_counter()
        runs[label] = {
            name: jarc.montecarlo(s, held_uncertainty, gains, n=n, key=k, progress=False)
            for name, (s, n, k) in sets.items()
        }
        spent = time.perf_counter() - start
        held = sum(n for _, n, _ in sets.values())
        summaries[label] = _design_summary(
            gains, names, runs[label], seconds=seconds + spent, rollouts=rollouts + held,
            val_loss=val_loss(space.to_vector(gains)), evaluations=evaluations,
        )  # fmt: skip
    paired = _paired(runs, "l2sq_mm2_s", args.seed)
    payload = {
        "system": "cylinder",
        "trigger": args.trigger,
        "network": args.network,
        "gamma": args.gamma,
        "tuned_gains": names,
        "risk": args.risk,
        "estimator": list(result.estimator),
        "objective": {
            "rate_limit_per_s": rate_limit, "rate_limit_from_paper": measured_rate is not None,
            "certified_rate_per_s": certified_rate,
            "certification_members": 0 if certification is None else certification.members,
            "rate_weight": args.rate_weight, "rate_scale_per_s": tuning.RATE_SCALE,
            "l2_scale_mm2_s": tuning.L2_SCALE_PER_S * args.horizon,
        },
        "uncertainty": uncertainty.to_json(),
        "tuning": _tuning_record(args, result, tuning_rollouts, screen),
        "heldout": {
            "members": args.heldout, "horizon_s": args.heldout_horizon,
            "reference": "the Exp. 2 S-curve", "uncertainty": held_uncertainty.to_json(),
            "unseen_reference": UNSEEN_REFERENCE,
        },
        "baseline": summaries["paper"],
        "tuned": summaries["tuned"],
        **{name: summaries[name] for name in baselines},
        "paired": paired,
        "paired_transmissions_per_s": _paired(runs, "transmissions_per_s", args.seed),
        "paired_unseen": _paired(runs, "l2sq_mm2_s", args.seed, "unseen"),
    }  # fmt: skip
    _print_table(
        summaries,
        f"\nheld-out: {args.heldout} members x {args.heldout_horizon:g} s of the Exp. 2 S-curve "
        f"(own key) and, unseen:, of a {UNSEEN_REFERENCE['sine_frequency']:g} Hz sinusoid; "
        "rollouts and seconds include each design's search",
        _rows(),
    )
    print("l2sq_mm2_s, Exp. 2 S-curve:")
    _print_paired(paired, "mm^2 s")
    print("transmissions_per_s, Exp. 2 S-curve:")
    _print_paired(payload["paired_transmissions_per_s"], "1/s")
    print("l2sq_mm2_s, unseen sinusoid:")
    _print_paired(payload["paired_unseen"], "mm^2 s")
    _write_common(out, result, space, paper_gains, payload, runs, searches, "l2sq_mm2_s", "mm^2 s")
    print(f"wrote gains.json, history.jsonl, summary.json, samples.npz, loss.png and "
          f"heldout_ecdf.png to {out}")  # fmt: skip
    return payload


def _non_dominated(points) -> list:
    """The indices of the points no other point dominates (both coordinates minimised)."""
    keep = []
    for i, (a, b) in enumerate(points):
        if not any(
            (c <= a and d <= b) and (c < a or d < b) for j, (c, d) in enumerate(points) if j != i
        ):
            keep.append(i)
    return keep


def _pareto(args, space, names, scenario, uncertainty, paper_gains, tune_key, heldout_key,
            network, out) -> dict:  # fmt: skip
    """`--pareto W1,W2,...`: one tuning run per communication weight (no rate budget), in
    increasing order, each warm-started from its neighbour's gains; every point and the
    paper's design scored on the same held-out Exp. 2 S-curve members; the non-dominated set
    in (mean `transmissions_per_s`, mean `l2sq_mm2_s`). Writes pareto.json and pareto.png."""
    import json

    import matplotlib.pyplot as plt

    import jarc
    import tuning

    from .cli import _close, _jsonable
    from .seeds import seed2

    heldout_scenario, _ = tuning.cylinder_scenario(
        args.trigger, network=network, horizon=args.heldout_horizon, gamma=args.gamma
    )
    held = seed2.default_uncertainty()

    def score(gains):
        run = jarc.montecarlo(heldout_scenario, held, gains, n=args.heldout, key=heldout_key,
                              progress=False)  # fmt: skip
        s = run.summary
        return {
            **{f"{m}_{k}": s[f"{m}_{k}"] for m in METRICS for k in ("mean", "cvar90")},
            "failure_fraction": s["failure_fraction"],
        }

    paper = {"gains": {n: float(tuning.get_gain(paper_gains, n)) for n in names},
             **score(paper_gains)}  # fmt: skip
    points, start = [], paper_gains
    for weight in args.pareto_weights:
        objective = tuning.cylinder_objective(
            horizon=args.horizon, communication_weight=weight, risk=args.risk
        )
        result = tuning.tune(
            space, objective, scenario, uncertainty, start, steps=args.steps,
            members=args.members, validation_members=args.validation_members, key=tune_key,
            learning_rate=args.learning_rate, estimator=args.estimator, pairs=args.pairs,
            checkpoint_dir=out / "checkpoints" / f"weight-{weight:g}",
            checkpoint_every=args.checkpoint_every, resume=args.resume,
        )  # fmt: skip
        start = result.gains  # the next weight's warm start
        point = {
            "weight": weight,
            "gains": {n: float(tuning.get_gain(result.gains, n)) for n in names},
            **score(result.gains),
            "best_val_loss": result.best_val_loss,
            "seconds": result.wall_time,
        }
        points.append(point)
        print(f"weight {weight:g}: l2sq_mm2_s {point['l2sq_mm2_s_mean']:.4g}, "
              f"transmissions_per_s {point['transmissions_per_s_mean']:.4g} "
              f"({result.wall_time:.0f} s)", flush=True)  # fmt: skip
    coords = [(p["transmissions_per_s_mean"], p["l2sq_mm2_s_mean"]) for p in points]
    front = _non_dominated(coords)
    dominating = [
        i for i in front
        if coords[i][0] <= paper["transmissions_per_s_mean"]
        and coords[i][1] <= paper["l2sq_mm2_s_mean"]
    ]  # fmt: skip
    payload = {
        "system": "cylinder", "trigger": args.trigger, "network": args.network,
        "weights": args.pareto_weights, "rate_scale_per_s": tuning.RATE_SCALE,
        "heldout": {"members": args.heldout, "horizon_s": args.heldout_horizon,
                    "reference": "the Exp. 2 S-curve"},
        "baseline": paper, "points": points, "non_dominated": front,
        "dominating_the_paper": dominating,
    }  # fmt: skip
    (out / "pareto.json").write_text(json.dumps(_jsonable(payload), indent=2))
    fig, ax = plt.subplots(figsize=(6, 4.5))
    ax.plot(*zip(*coords), "o", color="0.6", label="tuned, one per weight")
    ordered = sorted(coords[i] for i in front)
    ax.plot(*zip(*ordered), "-o", color="C0", label="non-dominated")
    ax.plot(paper["transmissions_per_s_mean"], paper["l2sq_mm2_s_mean"], "s", color="C3",
            label="paper design")  # fmt: skip
    for p, (x, y) in zip(points, coords):
        ax.annotate(f"{p['weight']:g}", (x, y), textcoords="offset points", xytext=(4, 4))
    ax.set_xlabel("mean transmissions per s (held-out)")
    ax.set_ylabel("mean integral of z1^2 (mm^2 s, held-out)")
    ax.set_yscale("log")
    ax.legend()
    ax.set_title(f"cylinder {args.trigger}: tracking vs communication")
    fig.tight_layout()
    fig.savefig(out / "pareto.png", dpi=110)
    _close(fig)
    print(f"non-dominated: weights {[points[i]['weight'] for i in front]}; dominating the "
          f"paper's design: {[points[i]['weight'] for i in dominating]}")  # fmt: skip
    print(f"wrote pareto.json and pareto.png to {out}")
    return payload
