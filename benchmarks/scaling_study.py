"""The scaling study: how the gradient tuner, CMA-ES and random search fare as the design grows
from 3 to 24 parameters (a measurement, not a test).

The problems: one family of the same design at four resolutions, the learned eps schedule
(`tuning.quarter_car_problem("eps-schedule", knots=jarc.control.even_knots(n))`: p1, eps at a
quiet indicator and one rise per segment between `n` knots evenly spaced over 0-20 N of the
instability indicator), `n` = 2, 5, 11, 23 knots for 3, 6, 12 and 24 parameters, on the random
roads with the paper's sine-road test and the stress set in every evaluation (`jarc tune
quarter-car --controller eps-schedule --knots n` runs each). One family keeps the cost of an
evaluation the same at every size, so what changes is the dimension alone.

Per size and seed, `tuning.compare_designs` runs the three searches on the same validation
members (their own per seed): the screen (15 random candidates and the start, scored in one
batch of 16 as the baselines score theirs), then the gradient tuner from the screen's best
`--starts` 4 points at once (`--method`: by default Levenberg-Marquardt on the residuals'
forward-mode Jacobian, one tangent per parameter; `adam`: Adam on the pathwise gradient,
reverse mode through the discrete adjoint), random search and CMA-ES with IPOP restarts, both
scoring 16 points per call, each for the tuner's wall time. From the anytime curves, against
the fixed target of each size and seed (CMA-ES's final validation loss at equal wall time,
the strongest baseline's):

- `time_to_target_s`, and its fraction of CMA-ES's wall time (the issue's target: at most 1/3
  for 12 or more parameters);
- `at_equal_time`: each search's best at the tuner's last second, over the target.

From `--heldout-from` parameters on, every design is also scored on `--heldout` held-out
members of the training distribution (own key), and the tuned design's paired force-error
difference against CMA-ES's design (mean and CVaR(0.9), bootstrap intervals) is reported.

Every search's clock runs on compiled programs (`compare_designs(compile_first=True)`: the
baselines' validation loss and the tuner's step are compiled before their clocks start), so
the race is between searches, not compilers; the tuner's compilation, which a single fresh
run would wait for, is reported beside it (`timing.tuner_compile_s`: 20-60 s per size and
seed on 2 cores, its training and validation keys being constants of the program). The
persistent compilation cache (`--cache`) is on.

Usage: `.venv/bin/python benchmarks/scaling_study.py [--knots 2,5,11,23] [--seeds 0,1,2,3,4]
[--steps 30] [--method lm|trust|adam] [--heldout 64] [--out scaling_study.json]
[--figure scaling_study.png]`; about 40 minutes on 2 cores at the defaults.
"""

import argparse
import json
import time

import jax
import numpy as np


jax.config.update("jax_enable_x64", True)

from anytime_seeds import measure  # noqa: E402

import jarc  # noqa: E402
import tuning  # noqa: E402


SEARCHES = ("tuned", "cma", "random")


def study_problem(count: int, args):
    """The eps schedule at `count` knots evenly over 0-20 N, as `jarc tune` builds it."""
    knots = jarc.control.even_knots(count)
    problem = tuning.quarter_car_problem(
        "eps-schedule",
        horizon=args.horizon,
        margin=args.margin,
        stress_members=args.stress_members,
        knots=knots,
    )
    return problem, knots


def run_seed(problem, knots, seed: int, args) -> dict:
    """One size and seed: the three searches, the anytime measures and the held-out pairs."""
    heldout = ()
    if args.heldout and problem.space.size >= args.heldout_from:
        _, heldout_key = tuning.experiment_keys(seed)
        heldout = tuning.quarter_car_heldout_sets(
            "eps-schedule",
            key=heldout_key,
            horizon=args.heldout_horizon,
            members=args.heldout,
            knots=knots,
        )[:1]  # the training distribution's held-out members
    methods = {
        "adam": None,
        "lm": tuning.LevenbergMarquardt(),
        "trust": tuning.TrustRegion(),
    }
    began = time.perf_counter()
    comparison = tuning.compare_designs(
        problem,
        heldout,
        seed=seed,
        steps=args.steps,
        members=args.members,
        validation_members=args.validation_members,
        learning_rate=args.learning_rate,
        method=methods[args.method],
        estimator=tuning.Pathwise(),
        screen=args.screen,
        screen_batch=16,
        starts=args.starts,
        baselines=("random", "cma"),
        baseline_batch=16,
        cma_restarts=9,
        compile_first=True,
    )
    row = measure(comparison.anytime)
    row["timing"] = comparison.timing
    budget = row["tuner_seconds"]  # every search's wall time
    for r in row["searches"].values():
        reach = r["time_to_target_s"]
        r["time_to_target_over_budget"] = None if reach is None else reach / budget
        r["at_equal_time_over_target"] = r["at_equal_time"] / row["target"]
    row["curves"] = comparison.anytime
    row["wall_s"] = time.perf_counter() - began
    if heldout:
        paired = comparison.paired["heldout"]["force_error_std"]
        row["heldout_paired_tuned_minus"] = {
            name: paired[f"tuned - {name}"] for name in ("cma", "random", "paper")
        }
        row["heldout"] = {
            name: {
                k: v
                for k, v in comparison.summaries[name].items()
                if k.startswith("force_error_std") or k in ("within_limits", "failures")
            }
            for name in ("paper", "tuned", "cma", "random")
        }
    return row


def medians(rows: dict) -> dict:
    """Per search over the seeds: how many reached the target, the median time to it as a
    fraction of the budget, the median best at equal time over the target."""
    out = {}
    for name in SEARCHES:
        reach = [r["searches"][name]["time_to_target_over_budget"] for r in rows.values()]
        reached = [x for x in reach if x is not None]
        gaps = [r["searches"][name]["at_equal_time_over_target"] for r in rows.values()]
        out[name] = {
            "reached_target": len(reached),
            "seeds": len(reach),
            "median_time_over_budget": float(np.median(reached)) if reached else None,
            "median_at_equal_time_over_target": float(np.median(gaps)),
        }
    return out


def draw(record: dict, path: str) -> None:
    """One figure: time to the target over the budget, and best at equal time over the
    target, against the number of parameters (median and each seed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (left, right) = plt.subplots(1, 2, figsize=(9, 3.4))
    sizes = sorted(int(s) for s in record["sizes"])
    for shift, name in zip((0.93, 1.0, 1.07), SEARCHES):
        times, gaps = [], []
        for size in sizes:
            rows = record["sizes"][str(size)]["seeds"].values()
            t = [r["searches"][name]["time_to_target_over_budget"] for r in rows]
            g = [r["searches"][name]["at_equal_time_over_target"] for r in rows]
            times.append([1.05 if x is None else x for x in t])  # never: drawn above 1
            gaps.append(g)
        for ax, values in ((left, times), (right, gaps)):
            (line,) = ax.plot(sizes, [np.median(v) for v in values], marker="o", label=name)
            for size, v in zip(sizes, values):  # each seed, beside the median
                ax.scatter([size * shift] * len(v), v, s=10, alpha=0.5, color=line.get_color())
    left.axhline(1.0 / 3.0, color="k", lw=0.6, ls="--")
    left.set_ylabel("time to CMA-ES's final / budget\n(1.05: never)")
    right.set_ylabel("best at equal time / target")
    right.set_yscale("log")
    for ax in (left, right):
        ax.set_xlabel("parameters")
        ax.set_xscale("log", base=2)
        ax.set_xticks(sizes, [str(s) for s in sizes])
    left.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=90)


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--knots", default="2,5,11,23")
    parser.add_argument("--seeds", default="0,1,2,3,4")
    parser.add_argument("--steps", type=int, default=30)
    parser.add_argument("--members", type=int, default=4)
    parser.add_argument("--validation-members", type=int, default=8)
    parser.add_argument("--screen", type=int, default=15)
    parser.add_argument("--starts", type=int, default=4)
    parser.add_argument("--learning-rate", type=float, default=0.2)
    parser.add_argument("--method", default="lm", choices=("adam", "lm", "trust"))
    parser.add_argument("--horizon", type=float, default=1.0)
    parser.add_argument("--stress-members", type=int, default=2)
    parser.add_argument("--margin", action="store_true")
    parser.add_argument("--heldout", type=int, default=64)
    parser.add_argument("--heldout-horizon", type=float, default=2.0)
    parser.add_argument("--heldout-from", type=int, default=12)
    parser.add_argument("--cache", default="out/compilation-cache")
    parser.add_argument("--out", default="scaling_study.json")
    parser.add_argument("--figure", default="scaling_study.png")
    parser.add_argument(
        "--redraw", action="store_true", help="draw --out's JSON again, run nothing"
    )
    args = parser.parse_args()
    if args.redraw:
        with open(args.out) as f:
            draw(json.load(f), args.figure)
        return
    jarc.use_cpu_devices()
    if args.cache != "off":
        jax.config.update("jax_compilation_cache_dir", args.cache)
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0)
    seeds = [int(s) for s in args.seeds.split(",")]
    record = {"settings": vars(args), "sizes": {}}
    for count in (int(k) for k in args.knots.split(",")):
        problem, knots = study_problem(count, args)
        size = problem.space.size
        rows = {}
        for seed in seeds:
            rows[str(seed)] = row = run_seed(problem, knots, seed, args)
            line = ", ".join(
                f"{name} {r['at_equal_time_over_target']:.3f}x"
                + (
                    ""
                    if r["time_to_target_over_budget"] is None
                    else f" (target at {r['time_to_target_over_budget']:.2f})"
                )
                for name, r in row["searches"].items()
            )
            print(
                f"{size} parameters, seed {seed}: budget {row['tuner_seconds']:.0f} s, "
                f"target {row['target']:.4g}; {line}",
                flush=True,
            )
            if "heldout_paired_tuned_minus" in row:
                p = row["heldout_paired_tuned_minus"]["cma"]
                print(
                    f"  held out, tuned - CMA-ES: mean {p['mean_difference']:+.2f} "
                    f"[{p['mean_ci_low']:+.2f}, {p['mean_ci_high']:+.2f}] N, CVaR "
                    f"{p['cvar_difference']:+.2f} [{p['cvar_ci_low']:+.2f}, "
                    f"{p['cvar_ci_high']:+.2f}] N",
                    flush=True,
                )
            record["sizes"][str(size)] = {"knots": list(knots), "seeds": rows}
            with open(args.out, "w") as f:  # the runs so far, in case the study is stopped
                json.dump(record, f, default=float)
        record["sizes"][str(size)]["medians"] = medians(rows)
        print(f"{size} parameters, medians: {record['sizes'][str(size)]['medians']}", flush=True)
    with open(args.out, "w") as f:
        json.dump(record, f, indent=1, default=float)
    draw(record, args.figure)


if __name__ == "__main__":
    main()
