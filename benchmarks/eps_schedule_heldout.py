"""The learned eps schedule against the paper's eps adaptation and the best constant eps, held
out and paired (issue 21, item 3).

Three designs of the one-state ARC at 1 kHz (the eps adaptation's rate), each scored on the same
held-out members (own key): the paper's adaptation rule (`jarc.EpsilonAdaptation`, the paper's
gains), the best constant design (`jarc.control.EpsilonSchedule` with a flat schedule: p1 and
eps tuned) and the learned schedule (p1, eps at a quiet indicator and the five increments
tuned). Both tuned designs get the same search: a random screen and Adam steps on
`tuning.quarter_car_problem("eps-schedule", stress_members=...)` (random roads, the paper's
sine-road test and the stress set in training). Held out: force tracking (`force_error_std`,
its mean and CVaR(0.9), paired intervals) on random roads and on the stress set, and the
stress members that fail where the paper's rule holds.

    PYTHONPATH=. python benchmarks/eps_schedule_heldout.py --steps 12 --heldout 128 --stress 64

Writes the summary as JSON (`--out`).
"""

import argparse
import dataclasses
import json
import time

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

import jarc
import tuning
from jarc.studies import quarter_car


def _cvar(x, alpha=0.9):
    x = np.sort(np.asarray(x)[np.isfinite(x)])[::-1]
    m = max(1, int(round((1 - alpha) * x.size)))
    return float(np.mean(x[:m]))


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=12)
    parser.add_argument("--members", type=int, default=4)
    parser.add_argument("--validation-members", type=int, default=8)
    parser.add_argument("--screen", type=int, default=8)
    parser.add_argument("--stress-members", type=int, default=2)
    parser.add_argument("--horizon", type=float, default=1.0)
    parser.add_argument("--heldout", type=int, default=128)
    parser.add_argument("--stress", type=int, default=64)
    parser.add_argument("--heldout-horizon", type=float, default=2.0)
    parser.add_argument("--learning-rate", type=float, default=0.2)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default="eps_schedule_heldout.json")
    parser.add_argument(
        "--constant-grid",
        type=int,
        default=0,
        help="the constant design from an N x N grid over (p1, eps) (0: the gradient run)",
    )
    parser.add_argument("--reuse", default=None, help="a previous JSON's schedule gains")
    parser.add_argument(
        "--margin", action="store_true", help="the stability margin's barrier in training"
    )
    parser.add_argument(
        "--knots", type=int, default=0, help="N knots evenly over 0-20 N (0: the default knots)"
    )
    args = parser.parse_args()
    knots = jarc.control.even_knots(args.knots) if args.knots else None
    jax.config.update("jax_enable_x64", True)
    t0 = time.perf_counter()

    def tuned(gains_names=None, flat=False):
        problem = tuning.quarter_car_problem(
            "eps-schedule",
            gains=gains_names,
            horizon=args.horizon,
            stress_members=args.stress_members,
            margin=args.margin,
            knots=knots,
        )
        if flat:  # a constant eps: every increment 0, only p1 and eps_start move
            problem = problem.replace(
                base_gains=eqx.tree_at(
                    lambda g: g.eps_increments,
                    problem.base_gains,
                    jnp.zeros_like(problem.base_gains.eps_increments),
                )
            )
        start = time.perf_counter()
        comparison = tuning.compare_designs(
            problem,
            (),
            seed=args.seed,
            steps=args.steps,
            members=args.members,
            validation_members=args.validation_members,
            learning_rate=args.learning_rate,
            estimator=tuning.Pathwise(),
            screen=args.screen,
            baselines=(),
            log=lambda line: print(line, flush=True),
        )
        return comparison.designs["tuned"].gains, time.perf_counter() - start

    def grid_constant(points):
        """The best constant design of a `points` x `points` grid over (p1, eps) on the
        same validation loss (the gradient run from the paper's constant design may not
        move: measured, 10 Adam steps kept p1 = 140 1/s, eps = 15000 N^2/s)."""
        problem = tuning.quarter_car_problem(
            "eps-schedule",
            gains=["inner.p1", "eps_start"],
            horizon=args.horizon,
            stress_members=args.stress_members,
            margin=args.margin,
            knots=knots,
        )
        problem = problem.replace(
            base_gains=eqx.tree_at(
                lambda g: g.eps_increments,
                problem.base_gains,
                jnp.zeros_like(problem.base_gains.eps_increments),
            )
        )
        tuning_key, _ = tuning.experiment_keys(args.seed)
        val_loss = tuning.validation_loss(
            problem, key=tuning_key, validation_members=args.validation_members
        )
        start = time.perf_counter()
        search = tuning.grid_search(val_loss, problem.space, points_per_axis=points)
        return problem.gains(jnp.asarray(search.best_z)), time.perf_counter() - start

    if args.reuse:
        with open(args.reuse) as f:
            previous = json.load(f)["designs"]["schedule"]["gains"]
        base = tuning.quarter_car_problem("eps-schedule", knots=knots)
        space = base.space
        z = space.values_to_vector(jnp.asarray([previous[n] for n in space.names]))
        schedule_gains, schedule_s = base.gains(z), 0.0
    else:
        schedule_gains, schedule_s = tuned()
    print(f"schedule tuned in {schedule_s:.0f} s", flush=True)
    if args.constant_grid:
        constant_gains, constant_s = grid_constant(args.constant_grid)
    else:
        constant_gains, constant_s = tuned(["inner.p1", "eps_start"], flat=True)
    print(f"constant tuned in {constant_s:.0f} s", flush=True)

    _, heldout_key = tuning.experiment_keys(args.seed)
    sched_scenario, _ = tuning.quarter_car_scenario(
        "eps-schedule", horizon=args.heldout_horizon, knots=knots
    )
    paper_scenario, paper_gains = quarter_car.make_scenario(
        "epsilon_adaptation", horizon=args.heldout_horizon
    )
    stress_scenario = dataclasses.replace(sched_scenario, horizon=3.0)
    paper_stress = dataclasses.replace(paper_scenario, horizon=3.0)
    sets = {
        "heldout": (quarter_car.default_uncertainty(), args.heldout, heldout_key),
        "stress": (
            tuning.quarter_car_stress_uncertainty(),
            args.stress,
            jax.random.fold_in(heldout_key, 3),
        ),
    }
    designs = {
        "schedule": (sched_scenario, stress_scenario, schedule_gains),
        "constant": (sched_scenario, stress_scenario, constant_gains),
        "paper_rule": (paper_scenario, paper_stress, paper_gains),
    }
    runs = {}
    for name, (scenario, stress, gains) in designs.items():
        runs[name] = {}
        for set_name, (uncertainty, n, key) in sets.items():
            runs[name][set_name] = jarc.montecarlo(
                scenario if set_name == "heldout" else stress,
                uncertainty,
                gains,
                n=n,
                key=key,
                progress=False,
            )
        print(f"held out {name}: {time.perf_counter() - t0:.0f} s", flush=True)

    summary = {
        "args": vars(args),
        "seconds": time.perf_counter() - t0,
        "search_seconds": {"schedule": schedule_s, "constant": constant_s},
        "designs": {},
    }
    space = tuning.GainSpace.default_eps_schedule(knots)
    for name, (_, _, gains) in designs.items():
        row = {}
        if name != "paper_rule":
            row["gains"] = {n: float(tuning.get_gain(gains, n)) for n in space.names}
        for set_name in sets:
            run = runs[name][set_name]
            fe = np.asarray(run.metrics["force_error_std"])
            ok = np.asarray(run.ok)
            sat = np.asarray(run.metrics["current_saturation_fraction"])
            row[set_name] = {
                "force_error_std_mean": float(np.mean(fe[ok])),
                "force_error_std_cvar90": _cvar(fe[ok]),
                "force_error_std_max": float(np.max(fe[ok])),
                "failures": int(np.sum(~ok)),
                "saturating_members": int(np.sum(~ok | (sat > tuning.SATURATION_LIMIT))),
            }
        summary["designs"][name] = row
    summary["paired"] = {}
    for set_name in sets:
        a = runs["schedule"][set_name]
        for other in ("paper_rule", "constant"):
            b = runs[other][set_name]
            summary["paired"][f"{set_name}: schedule - {other}"] = tuning.paired_difference(
                a.metrics["force_error_std"],
                b.metrics["force_error_std"],
                a.ok,
                b.ok,
                seed=args.seed,
            )
    paper_ok = np.asarray(runs["paper_rule"]["stress"].ok)
    for name in ("schedule", "constant"):
        ok = np.asarray(runs[name]["stress"].ok)
        summary["designs"][name]["stress"]["failures_where_paper_holds"] = int(
            np.sum(~ok & paper_ok)
        )
    print(json.dumps(summary, indent=1, default=float))
    with open(args.out, "w") as f:
        json.dump(summary, f, indent=1, default=float)


if __name__ == "__main__":
    main()
