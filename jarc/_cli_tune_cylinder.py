"""`jarc tune cylinder`: seed 2's tuning problem from the command line (imported by `jarc.cli`
only when the command runs). The screen, the gradient run, the baselines, the paired
differences and the common files are `jarc._cli_tune`'s, shared with `jarc tune quarter-car`."""

import math
import time

from ._cli_tune import (
    _heldout_chunk,
    _paired,
    _positive_float,
    _positive_int,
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


#: The steps and the patience of each front point's run (`--pareto`) unless given.
PARETO_STEPS, PARETO_PATIENCE = 80, 25
#: The network of the drop-fraction set (`ratecap250_*`): Table I's 250 updates/s cap.
DROP_NETWORK = "ratecap:250"


def _other_gamma(gamma: str) -> str:
    return "paper" if gamma == "tamed" else "tamed"


def _gamma_label(gamma: str) -> str:
    """How the report names a Gamma: the printed one (`"paper"`) or the tamed one."""
    return "printed" if gamma == "paper" else "tamed"


def _set_prefixes(sets: dict, gamma: str) -> dict:
    """The summary key prefix of each of `heldout_sets`' sets: none for the Exp. 2 S-curve on
    `--network`, `unseen_`, `ratecap250_` and, for the other Gamma than `gamma`,
    `printed_gamma_` (tuning with the tamed one) or `tamed_gamma_`."""
    fixed = {
        "heldout": "",
        "unseen": "unseen_",
        "ratecap250": "ratecap250_",
        "other_gamma": f"{_gamma_label(_other_gamma(gamma))}_gamma_",
    }
    return {name: fixed[name] for name in sets}


def _rows(prefixes: dict):
    labels = {
        "": "",
        "unseen_": "unseen: ",
        "ratecap250_": "RateCap(250): ",
        "printed_gamma_": "printed Gamma: ",
        "tamed_gamma_": "tamed Gamma: ",
    }
    rows = []
    for key in prefixes.values():
        label = labels[key]
        for metric in METRICS if key in ("", "unseen_") else ("l2sq_mm2_s", *METRICS[3:]):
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
    name without the period (`cylinder.make_network`'s)."""
    from .studies import cylinder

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
        cylinder.make_network(name, sample_period)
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

    from .studies import cylinder

    # a front's warm-started runs adjust a neighbour's optimum through a noisy validation:
    # more steps, more patience (measured: 6 weights, 50 steps and patience 10 gave 4
    # distinct front points, 80 and 25 gave 5)
    if args.steps is None:
        args.steps = PARETO_STEPS if args.pareto else 50
    if args.patience is None:
        args.patience = PARETO_PATIENCE if args.pareto else 10
    if args.trigger not in tuning.CYLINDER_TRIGGERS:
        raise ValueError(
            f"--trigger: unknown {args.trigger!r}; choose from "
            f"{', '.join(tuning.CYLINDER_TRIGGERS)}"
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
        _positive_float(args.relaxation, "--relaxation", "V")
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
    drop = str(args.drop_limit).strip().lower()
    if drop == "none":
        args.drop_value = None
    elif network == "ideal":
        raise ValueError(
            f"--drop-limit {args.drop_limit}: the ideal network drops no packet; train over "
            "--network ratecap:R or congestion to hold a drop fraction"
        )
    elif drop == "paper":
        args.drop_value = "paper"
    else:
        try:
            args.drop_value = float(drop)
        except ValueError:
            raise ValueError(
                f"--drop-limit must be a fraction of the sent packets in (0, 1], paper or "
                f"none, got {args.drop_limit!r}"
            ) from None
        if not 0.0 < args.drop_value <= 1.0:
            raise ValueError(
                f"--drop-limit must be a fraction of the sent packets in (0, 1], got "
                f"{args.drop_limit}"
            )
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
        if (
            isinstance(args.grid, bool)
            or not isinstance(args.grid, int)
            or args.grid < 0
            or (args.grid == 1)
        ):
            raise ValueError(
                f"--grid must be 0 (no grid) or an integer >= 2 (values per threshold), got "
                f"{args.grid}"
            )
        args.pareto_weights = sorted(set(weights))
    _positive_int(args.patience, "--patience", "validations without improvement")
    if args.certify < 0:
        raise ValueError(f"--certify must be an integer >= 0, got {args.certify} members")
    if args.estimator is None:
        args.estimator = "auto"
    names = list(space.names)
    baselines = check_common(
        args,
        space,
        names,
        held_sets=(("--heldout", args.heldout), ("--validation-members", args.validation_members)),
    )
    return space, names, baselines, network, rate_limit


def _design_summary(gains, names, runs, prefixes, *, seconds, rollouts, val_loss, evaluations):
    """One design's row: the same keys for every design."""
    import tuning

    row = {"gains": {n: float(tuning.get_gain(gains, n)) for n in names}}
    for name, prefix in prefixes.items():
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


def heldout_sets(args, network: str, key) -> dict:
    """The held-out sets every design of a `jarc tune cylinder` run is scored on, as `{name:
    (scenario, members, key, gains_of)}` (`gains_of` maps a design's gains to the ones the set
    runs), all over the plant-and-load spread of `cylinder.default_uncertainty` (the reference
    fixed per set), each set with its own key:

    - `heldout`: the Exp. 2 S-curve over `--network` for `--heldout-horizon`;
    - `unseen`: `UNSEEN_REFERENCE`, a reference the training never saw;
    - `ratecap250`: the Exp. 2 S-curve over `DROP_NETWORK` (its drop fraction; skipped when
      `--network` is that one);
    - `other_gamma`: the Exp. 2 S-curve with the other Gamma in the design's gains (tuned on
      the tamed Gamma, reported on the printed one: the paper's design as printed)."""
    import dataclasses

    import equinox as eqx
    import jax
    import jax.numpy as jnp

    import jarc
    import tuning

    def scenario_on(net):
        return tuning.cylinder_scenario(
            args.trigger, network=net, horizon=args.heldout_horizon, gamma=args.gamma
        )[0]

    held = scenario_on(network)
    unseen = eqx.tree_at(lambda s: s.reference, held, jarc.ReferenceFamily(**UNSEEN_REFERENCE))
    unseen = dataclasses.replace(unseen, name=f"{held.name} unseen")
    other = jnp.asarray(
        jarc.PAPER_GAMMA if _other_gamma(args.gamma) == "paper" else jarc.TAMED_GAMMA
    )
    same = lambda gains: gains  # noqa: E731
    sets = {
        "heldout": (held, args.heldout, key, same),
        "unseen": (unseen, args.heldout, jax.random.fold_in(key, 1), same),
    }
    if network != DROP_NETWORK:
        sets["ratecap250"] = (
            scenario_on(DROP_NETWORK),
            args.heldout,
            jax.random.fold_in(key, 2),
            same,
        )
    sets["other_gamma"] = (
        held,
        args.heldout,
        jax.random.fold_in(key, 3),
        lambda gains: tuning.set_gain(gains, "Gamma", other),
    )
    return sets


def _score(sets: dict, gains, *, chunk: int = 256, out=None) -> dict:
    """Every held-out set's `jarc.montecarlo` of one design, in chunks of `chunk` members;
    with `out` (several processes) each set merged through `out`/<set>/."""
    import jarc

    from .studies import cylinder

    plant_and_load = cylinder.default_uncertainty()
    return {
        name: jarc.montecarlo(
            s,
            plant_and_load,
            gains_of(gains),
            n=n,
            key=k,
            progress=False,
            chunk=chunk,
            out=None if out is None else out / name,
        )
        for name, (s, n, k, gains_of) in sets.items()
    }


def _shared_means(scenario, uncertainty, gains, metrics, *, n, key, out, processes) -> dict:
    """The means of `metrics` over `n` members of `key` (`jarc.montecarlo`): over several
    processes shared out by chunks through `out` and process 0's values sent to every process,
    so that all of them build the same objective."""
    import jax
    import numpy as np

    import jarc

    run = jarc.montecarlo(
        scenario,
        uncertainty,
        gains,
        n=n,
        key=key,
        progress=False,
        chunk=_heldout_chunk(n, processes, "--validation-members"),
        out=None if processes == 1 else out,
    )
    values = np.array(
        [np.nanmean(run.metrics[m]) if jax.process_index() == 0 else 0.0 for m in metrics]
    )
    if processes > 1:
        from jax.experimental import multihost_utils

        values = np.asarray(multihost_utils.broadcast_one_to_all(values))
    return {m: float(v) for m, v in zip(metrics, values)}


def tune_cylinder_command(args) -> dict:
    """`jarc tune cylinder`: tune seed 2's ARC gains and its trigger's thresholds
    (`tuning.tune` on `tuning.cylinder_objective` over `tuning.cylinder_training_uncertainty`),
    run the baseline searches on the same validation set for the same wall time, and score the
    paper's, the tuned and the baselines' designs on the same held-out members: the Exp. 2
    S-curve (own key, `--heldout-horizon`) and, reported separately, `UNSEEN_REFERENCE`, a
    sinusoid the training never saw. Writes gains.json, history.jsonl, summary.json,
    samples.npz, loss.png, heldout_ecdf.png and checkpoints/ in `--out`."""
    began = time.perf_counter()
    out = _writable_out(args.out)
    space, names, baselines, network, rate_limit = check_cylinder_args(args)
    import tuning

    from .studies import cylinder

    _start_runtime(args)
    _enable_x64()

    import jax

    import jarc

    processes, lead = jax.process_count(), jax.process_index() == 0
    chunk = _heldout_chunk(args.heldout, processes)

    relaxation = None
    if args.relaxation is not None:
        relaxation = jarc.SigmoidRelaxation(args.relaxation, straight_through=True)
    scenario, paper_gains = tuning.cylinder_scenario(
        args.trigger,
        network=network,
        horizon=args.horizon,
        gamma=args.gamma,
        relaxation=relaxation,
    )
    uncertainty = tuning.cylinder_training_uncertainty(args.trigger, network)
    tune_key, heldout_key = jax.random.split(jax.random.key(args.seed))
    if args.pareto:
        return _pareto(
            args,
            space,
            names,
            scenario,
            uncertainty,
            paper_gains,
            tune_key,
            heldout_key,
            network,
            out,
        )
    measured_rate, drop_limit = None, args.drop_value
    probe = {"n": args.validation_members, "processes": processes}
    # the budgets: the paper design's own mean rate (and drop fraction) on training draws of
    # their own key
    wanted = [
        m
        for m, limit in (("transmissions_per_s", rate_limit), ("drop_fraction", drop_limit))
        if limit == "paper"
    ]
    if wanted:
        paper_means = _shared_means(
            scenario,
            uncertainty,
            paper_gains,
            wanted,
            key=jax.random.fold_in(tune_key, 7),
            out=out / "probes" / "training",
            **probe,
        )
        if rate_limit == "paper":
            measured_rate = rate_limit = paper_means["transmissions_per_s"]
        if drop_limit == "paper":
            drop_limit = paper_means["drop_fraction"]
    certification, certified_rate = None, None
    if rate_limit is not None and args.certify > 0:
        # the budget held on the paper's own reference too: one met on average over the
        # training family need not hold on the Exp. 2 S-curve (the family's nominal member,
        # which the plant-and-load draws leave so)
        plant_and_load = cylinder.default_uncertainty()
        certified_rate = rate_limit
        if measured_rate is not None:
            certified_rate = _shared_means(
                scenario,
                plant_and_load,
                paper_gains,
                ["transmissions_per_s"],
                key=jax.random.fold_in(tune_key, 8),
                out=out / "probes" / "exp2",
                **probe,
            )["transmissions_per_s"]
        certification = tuning.Certification(
            scenario=scenario,
            uncertainty=plant_and_load,
            members=args.certify,
            constraints=(tuning.Constraint("transmissions_per_s", certified_rate),),
        )
    objective = tuning.cylinder_objective(
        horizon=args.horizon,
        communication_weight=args.rate_weight,
        rate_limit=rate_limit,
        drop_limit=drop_limit,
        risk=args.risk,
        certification=certification,
    )
    limit_text = "none" if rate_limit is None else f"{rate_limit:.4g}/s"
    if measured_rate is not None:
        limit_text += " (the paper design's mean on the training draws)"
    if certified_rate is not None:
        limit_text += f", and {certified_rate:.4g}/s on {args.certify} Exp. 2 S-curve members"
    if drop_limit is not None:
        limit_text += f", drop fraction limit {drop_limit:.4g}"
    if lead:
        print(
            f"tuning {', '.join(names)} of cylinder {args.trigger} over {args.network} "
            f"({args.gamma} Gamma): {args.steps} steps x {args.members} members x "
            f"{args.horizon:g} s ({args.estimator} gradient), validation "
            f"{args.validation_members}, risk {args.risk}, rate limit {limit_text}, rate "
            f"weight {args.rate_weight:g}, {len(jax.local_devices())} device(s) x "
            f"{processes} process(es)",
            flush=True,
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
        per_evaluation=0 if certification is None else certification.members,
        lead=lead,
        processes=processes,
    )

    sets = heldout_sets(args, network, heldout_key)
    prefixes = _set_prefixes(sets, args.gamma)
    held_uncertainty = cylinder.default_uncertainty()
    runs, summaries, heldout_seconds = {}, {}, 0.0
    for label, (gains, rollouts, seconds, evaluations) in designs.items():
        start = time.perf_counter()
        runs[label] = _score(
            sets, gains, chunk=chunk, out=None if processes == 1 else out / "heldout" / label
        )
        spent = time.perf_counter() - start
        heldout_seconds += spent
        held = sum(n for _, n, _, _ in sets.values())
        summaries[label] = _design_summary(
            gains,
            names,
            runs[label],
            prefixes,
            seconds=seconds + spent,
            rollouts=rollouts + held,
            val_loss=val_loss(space.to_vector(gains)),
            evaluations=evaluations,
        )
    if not lead:  # process 0 holds every member and writes the files
        return {"system": "cylinder", "process": jax.process_index()}
    paired = _paired(runs, "l2sq_mm2_s", args.seed)
    payload = {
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
        "tuned_gains": names,
        "risk": args.risk,
        "estimator": list(result.estimator),
        "objective": {
            "rate_limit_per_s": rate_limit,
            "rate_limit_from_paper": measured_rate is not None,
            "certified_rate_per_s": certified_rate,
            "drop_limit": drop_limit,
            "drop_limit_from_paper": args.drop_value == "paper",
            "certification_members": 0 if certification is None else certification.members,
            "rate_weight": args.rate_weight,
            "rate_scale_per_s": tuning.RATE_SCALE,
            "l2_scale_mm2_s": tuning.L2_SCALE_PER_S * args.horizon,
        },
        "uncertainty": uncertainty.to_json(),
        "tuning": _tuning_record(args, result, tuning_rollouts, screen, processes),
        "heldout": {
            "members": args.heldout,
            "horizon_s": args.heldout_horizon,
            "reference": "the Exp. 2 S-curve",
            "uncertainty": held_uncertainty.to_json(),
            "unseen_reference": UNSEEN_REFERENCE,
            "sets": {
                name: {"prefix": prefixes[name], "members": n}
                for name, (_, n, _, _) in sets.items()
            },
            "drop_network": DROP_NETWORK,
            "other_gamma": _other_gamma(args.gamma),
        },
        "baseline": summaries["paper"],
        "tuned": summaries["tuned"],
        **{name: summaries[name] for name in baselines},
        "paired": paired,
        "paired_transmissions_per_s": _paired(runs, "transmissions_per_s", args.seed),
        "paired_unseen": _paired(runs, "l2sq_mm2_s", args.seed, "unseen"),
        "paired_other_gamma": _paired(runs, "l2sq_mm2_s", args.seed, "other_gamma"),
    }
    if network != "ideal":
        payload["paired_drop_fraction"] = _paired(runs, "drop_fraction", args.seed)
    if "ratecap250" in sets:
        payload["paired_ratecap250_drop_fraction"] = _paired(
            runs, "drop_fraction", args.seed, "ratecap250"
        )
    payload["timing"] = {
        "tuner_s": designs["tuned"][2],
        **{f"{name}_s": designs[name][2] for name in baselines},
        "heldout_s": heldout_seconds,
        "total_s": time.perf_counter() - began,
    }
    _print_table(
        summaries,
        f"\nheld-out: {args.heldout} members x {args.heldout_horizon:g} s of the Exp. 2 S-curve "
        f"(own key) and, unseen:, of a {UNSEEN_REFERENCE['sine_frequency']:g} Hz sinusoid; "
        f"RateCap(250): the S-curve over {DROP_NETWORK}; "
        f"{_gamma_label(_other_gamma(args.gamma))} Gamma: the S-curve with the other Gamma; "
        "rollouts and seconds include each design's search",
        _rows(prefixes),
    )
    print("l2sq_mm2_s, Exp. 2 S-curve:")
    _print_paired(paired, "mm^2 s")
    print("transmissions_per_s, Exp. 2 S-curve:")
    _print_paired(payload["paired_transmissions_per_s"], "1/s")
    print("l2sq_mm2_s, unseen sinusoid:")
    _print_paired(payload["paired_unseen"], "mm^2 s")
    if network != "ideal":
        print(f"drop_fraction, Exp. 2 S-curve over {args.network}:")
        _print_paired(payload["paired_drop_fraction"], "-")
    if "ratecap250" in sets:
        print(f"drop_fraction, Exp. 2 S-curve over {DROP_NETWORK}:")
        _print_paired(payload["paired_ratecap250_drop_fraction"], "-")
    print(f"l2sq_mm2_s, Exp. 2 S-curve, {_gamma_label(_other_gamma(args.gamma))} Gamma:")
    _print_paired(payload["paired_other_gamma"], "mm^2 s")
    timing = payload["timing"]
    print("wall time: " + ", ".join(f"{k[:-2]} {v:.0f} s" for k, v in timing.items()))
    _write_common(out, result, space, paper_gains, payload, runs, searches, "l2sq_mm2_s", "mm^2 s")
    print(
        f"wrote gains.json, history.jsonl, summary.json, samples.npz, loss.png and "
        f"heldout_ecdf.png to {out}"
    )
    return payload


#: The controllers a front is drawn beside, each with the paper's design on the same held-out
#: members: ET-ARC (when the front is another trigger's), Exp. 1's C1 and C2, and the
#: time-triggered ARC (every sample sent).
_COMPARED = ("etarc", "c1", "c2", "arc")
#: The learning rate of a warm-started front point, relative to `--learning-rate`.
WARM_START_RATE = 1.0 / 3.0
#: The reference point of the fronts' hypervolume, relative to the paper design's coordinates.
HYPERVOLUME_REFERENCE = 1.1


def _beyond_intervals(paired: dict) -> bool:
    """Whether a design is better than the paper's in both coordinates beyond the paired
    intervals: each mean difference's whole interval below 0."""
    return all(p["mean_ci_high"] is not None and p["mean_ci_high"] < 0 for p in paired.values())


def _pareto(
    args, space, names, scenario, uncertainty, paper_gains, tune_key, heldout_key, network, out
) -> dict:
    """`--pareto W1,W2,...`: one tuning run per communication weight (no rate budget), in
    increasing order, each warm-started from its neighbour's gains (at `WARM_START_RATE` x
    `--learning-rate`, with the estimator per gain the first run chose); then the `--grid` x
    `--grid` (sigma, m) grid at the paper's k1, K2, K3 (m alone for C1 and C2), the paper's
    design and the other controllers of `_COMPARED` at their paper designs, every design on
    the same held-out Exp. 2 S-curve members with the hard trigger. Coordinates: (mean
    `transmissions_per_s`, mean `l2sq_mm2_s`); the tuned and the grid's non-dominated sets,
    their 2-D hypervolumes against `HYPERVOLUME_REFERENCE` x the paper design's coordinates,
    and per front point its paired differences from the paper's design. Writes pareto.json
    and pareto.png."""
    import json

    import numpy as np

    import jarc
    import tuning

    from .cli import _jsonable
    from .studies import cylinder

    began = time.perf_counter()
    heldout_scenario = heldout_sets(args, network, heldout_key)["heldout"][0]
    held = cylinder.default_uncertainty()
    axes = ("transmissions_per_s", "l2sq_mm2_s")

    def run_on(s, gains):
        return jarc.montecarlo(s, held, gains, n=args.heldout, key=heldout_key, progress=False)

    def point_of(run, gains, gain_names):
        s = run.summary
        return {
            "gains": {n: float(tuning.get_gain(gains, n)) for n in gain_names},
            **{f"{m}_{k}": s[f"{m}_{k}"] for m in METRICS for k in ("mean", "cvar90")},
            "failure_fraction": s["failure_fraction"],
        }

    paper_run = run_on(heldout_scenario, paper_gains)
    paper = point_of(paper_run, paper_gains, names)

    def versus_paper(run) -> dict:
        paired = {
            metric: tuning.paired_difference(
                run.metrics[metric], paper_run.metrics[metric], run.ok, paper_run.ok, seed=args.seed
            )
            for metric in axes
        }
        return {
            "paired_vs_paper": paired,
            "dominates_paper_beyond_intervals": _beyond_intervals(paired),
        }

    points, start, tuning_seconds = [], paper_gains, 0.0
    estimator, learning_rate = args.estimator, args.learning_rate
    for weight in args.pareto_weights:
        objective = tuning.cylinder_objective(
            horizon=args.horizon, communication_weight=weight, risk=args.risk
        )
        result = tuning.tune(
            space,
            objective,
            scenario,
            uncertainty,
            start,
            steps=args.steps,
            members=args.members,
            validation_members=args.validation_members,
            key=tune_key,
            learning_rate=learning_rate,
            estimator=estimator,
            pairs=args.pairs,
            patience=args.patience,
            checkpoint_dir=out / "checkpoints" / f"weight-{weight:g}",
            checkpoint_every=args.checkpoint_every,
            resume=args.resume,
        )
        tuning_seconds += result.wall_time
        start = result.gains  # the next weight's warm start
        # the next weights: the same estimator per gain (checked once), and a fine adjustment
        # from a neighbour's optimum: Adam's first steps move every gain by about the rate
        estimator, learning_rate = result.estimator, args.learning_rate * WARM_START_RATE
        run = run_on(heldout_scenario, result.gains)
        point = {
            "weight": weight,
            **point_of(run, result.gains, names),
            **versus_paper(run),
            "best_val_loss": result.best_val_loss,
            "start_val_loss": result.start_val_loss,
            "best_step": result.best_step,
            "steps_taken": len(result.history),
            "learning_rate": args.learning_rate * (WARM_START_RATE if points else 1.0),
            "seconds": result.wall_time,
        }
        points.append(point)
        print(
            f"weight {weight:g}: l2sq_mm2_s {point['l2sq_mm2_s_mean']:.4g}, "
            f"transmissions_per_s {point['transmissions_per_s_mean']:.4g} "
            f"({result.wall_time:.0f} s)",
            flush=True,
        )

    grid_start = time.perf_counter()
    thresholds = [n for n in names if n in ("sigma", "m")]
    grid, grid_runs = [], []
    if args.grid and thresholds:
        lower, upper = space.coordinate_bounds()
        z0 = np.asarray(space.to_vector(paper_gains))
        index = [names.index(n) for n in thresholds]
        values = [np.linspace(lower[i], upper[i], args.grid) for i in index]
        for combo in np.array(np.meshgrid(*values, indexing="ij")).reshape(len(index), -1).T:
            z = z0.copy()
            z[index] = combo
            gains = space.from_vector(z, paper_gains)
            grid_runs.append(run_on(heldout_scenario, gains))
            grid.append(point_of(grid_runs[-1], gains, thresholds))
    grid_seconds = time.perf_counter() - grid_start
    others = {}
    for trigger in (t for t in _COMPARED if t != args.trigger):
        s, gains = tuning.cylinder_scenario(
            trigger, network=network, horizon=args.heldout_horizon, gamma=args.gamma
        )
        others[trigger] = point_of(run_on(s, gains), gains, tuning.cylinder_space(trigger).names)

    def coordinates(rows):
        return [(r["transmissions_per_s_mean"], r["l2sq_mm2_s_mean"]) for r in rows]

    coords, grid_coords = coordinates(points), coordinates(grid)
    paper_xy = (paper["transmissions_per_s_mean"], paper["l2sq_mm2_s_mean"])
    reference = [HYPERVOLUME_REFERENCE * v for v in paper_xy]
    front = tuning.pareto_front(coords)
    grid_front = tuning.pareto_front(grid_coords) if grid else []
    for i in grid_front:
        grid[i].update(versus_paper(grid_runs[i]))
    hv = tuning.hypervolume_2d(coords, reference)
    grid_hv = tuning.hypervolume_2d(grid_coords, reference) if grid else None
    distinct = len({(f"{x:.6g}", f"{y:.6g}") for x, y in (coords[i] for i in front)})
    dominating = [i for i in front if points[i]["dominates_paper_beyond_intervals"]]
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
        "axes": list(axes),
        "heldout": {
            "members": args.heldout,
            "horizon_s": args.heldout_horizon,
            "reference": "the Exp. 2 S-curve",
            "uncertainty": held.to_json(),
        },
        "baseline": paper,
        "points": points,
        "non_dominated": front,
        "distinct_front_points": distinct,
        "dominating_the_paper": [i for i in front if tuning.dominates(coords[i], paper_xy)],
        "dominating_the_paper_beyond_intervals": dominating,
        "grid": {
            "points_per_axis": args.grid,
            "gains": thresholds,
            "points": grid,
            "non_dominated": grid_front,
        },
        "hypervolume": {
            "reference": reference,
            "relative_to_paper": HYPERVOLUME_REFERENCE,
            "tuned": hv,
            "grid": grid_hv,
            "tuned_over_grid": None if not grid_hv else hv / grid_hv,
        },
        "compared": others,
        "timing": {
            "tuning_s": tuning_seconds,
            "grid_s": grid_seconds,
            "total_s": time.perf_counter() - began,
        },
    }
    (out / "pareto.json").write_text(json.dumps(_jsonable(payload), indent=2))
    _plot_front(out / "pareto.png", args, payload, coords, grid_coords, paper_xy, reference)
    print(f"paper design: transmissions_per_s {paper_xy[0]:.4g}, l2sq_mm2_s {paper_xy[1]:.4g}")
    for trigger, row in others.items():
        print(
            f"{trigger} (paper design): transmissions_per_s "
            f"{row['transmissions_per_s_mean']:.4g}, l2sq_mm2_s {row['l2sq_mm2_s_mean']:.4g}"
        )
    print(
        f"non-dominated: weights {[points[i]['weight'] for i in front]} ({distinct} distinct); "
        f"dominating the paper's design beyond the paired intervals: "
        f"{[points[i]['weight'] for i in dominating]}"
    )
    if grid:
        print(
            f"hypervolume against {HYPERVOLUME_REFERENCE:g}x the paper design: tuned {hv:.4g}, "
            f"{args.grid}x{args.grid} grid {grid_hv:.4g} (mm^2 s x 1/s)"
            + (f", ratio {hv / grid_hv:.3g}" if grid_hv else "")
        )
    print("wall time: " + ", ".join(f"{k[:-2]} {v:.0f} s" for k, v in payload["timing"].items()))
    print(f"wrote pareto.json and pareto.png to {out}")
    return payload


def _plot_front(path, args, payload, coords, grid_coords, paper_xy, reference) -> None:
    import matplotlib.pyplot as plt

    from .cli import _close

    fig, ax = plt.subplots(figsize=(6.5, 4.8))
    if grid_coords:
        ax.plot(*zip(*grid_coords), ".", color="0.75", label=f"{args.grid}x{args.grid} grid")
        ordered = [grid_coords[i] for i in payload["grid"]["non_dominated"]]
        ax.step(*zip(*ordered), where="post", color="0.45", ls="--", label="grid front")
    ax.plot(*zip(*coords), "o", color="C0", alpha=0.4, label="tuned, one per weight")
    ordered = [coords[i] for i in payload["non_dominated"]]
    ax.step(*zip(*ordered), "-o", where="post", color="C0", label="tuned front")
    for point, (x, y) in zip(payload["points"], coords):
        ax.annotate(f"{point['weight']:g}", (x, y), textcoords="offset points", xytext=(4, 4))
    ax.plot(*paper_xy, "s", color="C3", label=f"paper {args.trigger}")
    for (trigger, row), marker in zip(payload["compared"].items(), "^vD<"):
        ax.plot(
            row["transmissions_per_s_mean"],
            row["l2sq_mm2_s_mean"],
            marker,
            label=f"paper {trigger}",
        )
    ax.plot(*reference, "x", color="k", label="hypervolume reference")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("mean transmissions per s (held-out)")
    ax.set_ylabel("mean integral of z1^2 (mm^2 s, held-out)")
    ax.legend(fontsize=7)
    ax.set_title(f"cylinder {args.trigger}: tracking vs communication")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    _close(fig)
