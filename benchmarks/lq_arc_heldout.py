"""The quarter car's LQ weights tuned with the one-state ARC for ride, against the paper's LQ
design, held out and paired (issue 21, item 2).

The tuned design: `tuning.quarter_car_problem("lq-arc")` (the diagonal of Q and R through
`jarc.control.lqr_gain`, p1, eps11, eps12; RMS body acceleration over the road spread, per
member barriers at the suspension travel and dynamic tyre load limits, the force loop's
tracking and saturation limits), a random screen and Adam steps. The reference: the paper's
design (`K` = [4.6e4, -1.1e3, -2.5e3, 3e3], p1 = 140 1/s, eps = 15000 N^2/s). Both on the same
held-out members of the training distribution (own key): RMS body acceleration (paired mean and
CVaR(0.9) intervals), and per member the limits (suspension travel, tyre load, saturation,
failure).

    PYTHONPATH=. python benchmarks/lq_arc_heldout.py --steps 12 --heldout 128

Writes the summary as JSON (`--out`).
"""

import argparse
import json
import time

import jax
import numpy as np

import jarc
import tuning
from jarc.studies import quarter_car


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=12)
    parser.add_argument("--members", type=int, default=4)
    parser.add_argument("--validation-members", type=int, default=8)
    parser.add_argument("--screen", type=int, default=8)
    parser.add_argument("--stress-members", type=int, default=0)
    parser.add_argument("--margin", action="store_true")
    parser.add_argument("--horizon", type=float, default=1.0)
    parser.add_argument("--heldout", type=int, default=128)
    parser.add_argument("--heldout-horizon", type=float, default=2.0)
    parser.add_argument("--learning-rate", type=float, default=0.2)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default="lq_arc_heldout.json")
    args = parser.parse_args()
    jax.config.update("jax_enable_x64", True)
    t0 = time.perf_counter()
    problem = tuning.quarter_car_problem(
        "lq-arc", horizon=args.horizon, margin=args.margin, stress_members=args.stress_members
    )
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
    gains = comparison.designs["tuned"].gains
    tune_s = time.perf_counter() - t0
    print(f"tuned in {tune_s:.0f} s", flush=True)
    _, key = tuning.experiment_keys(args.seed)
    tuned_scenario, start = tuning.quarter_car_scenario("lq-arc", horizon=args.heldout_horizon)
    paper_scenario, paper = quarter_car.make_scenario("one_state", horizon=args.heldout_horizon)
    uncertainty = quarter_car.default_uncertainty()
    runs = {
        name: jarc.montecarlo(s, uncertainty, g, n=args.heldout, key=key, progress=False)
        for name, (s, g) in {
            "tuned": (tuned_scenario, gains),
            "bryson_start": (tuned_scenario, start),
            "paper": (paper_scenario, paper),
        }.items()
    }
    limits = {
        "suspension_travel_max": tuning.SUSPENSION_TRAVEL_LIMIT,
        "tyre_load_rms": tuning.TYRE_LOAD_LIMIT,
        "current_saturation_fraction": tuning.SATURATION_LIMIT,
    }
    space = problem.space
    summary = {
        "args": vars(args),
        "tune_seconds": tune_s,
        "seconds": time.perf_counter() - t0,
        "tuned_gains": {n: float(tuning.get_gain(gains, n)) for n in space.names},
        "tuned_lq_gain": np.asarray(tuned_scenario.controller.lq_gain(gains)).tolist(),
        "designs": {},
    }
    for name, run in runs.items():
        ok = np.asarray(run.ok)
        row = {"failures": int(np.sum(~ok))}
        for metric in ("body_acceleration_rms", "force_error_std") + tuple(limits):
            x = np.asarray(run.metrics[metric])[ok]
            row[f"{metric}_mean"] = float(np.mean(x))
            row[f"{metric}_max"] = float(np.max(x))
        for metric, limit in limits.items():
            x = np.where(ok, np.asarray(run.metrics[metric]), np.inf)
            row[f"{metric}_violations"] = int(np.sum(x > limit))
        summary["designs"][name] = row
    summary["paired"] = {
        f"body_acceleration_rms: tuned - {other}": tuning.paired_difference(
            runs["tuned"].metrics["body_acceleration_rms"],
            runs[other].metrics["body_acceleration_rms"],
            runs["tuned"].ok,
            runs[other].ok,
            seed=args.seed,
        )
        for other in ("paper", "bryson_start")
    }
    print(json.dumps(summary, indent=1, default=float))
    with open(args.out, "w") as f:
        json.dump(summary, f, indent=1, default=float)


if __name__ == "__main__":
    main()
