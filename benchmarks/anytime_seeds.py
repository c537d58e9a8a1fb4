"""Anytime curves over several seeds: the best validation loss each search holds against its
wall time, for the gradient tuner (the screen, then `tuning.refine` by Levenberg-Marquardt or
the trust region from the screen's best starts), random search and CMA-ES with IPOP restarts,
each scoring a population per call, on the quarter car's tuning problem
(`tuning.quarter_car_problem`, the stability margin's barrier and the stress members in
training, as `jarc tune quarter-car`).
(A measurement, not a test.)

Usage: `.venv/bin/python benchmarks/anytime_seeds.py [--controller one-state|two-state]
[--seeds 0,1,2,3,4] [--steps 40] [--starts 4] [--members 8] [--fixed-members]
[--baselines random,cma] [--method lm|trust] [--estimator pathwise|smoothed]
[--compile-first] [--out anytime_seeds.json]` (`cma` must be among the baselines;
Levenberg-Marquardt takes the pathwise residuals only; one seed of the one-state default about
10 minutes on 2 cores). One CPU device per core (`jarc.use_cpu_devices`). `--compile-first`:
the tuner's step compiled before its clock starts and the screen scored 16 candidates per call,
as the baselines are (`compare_designs(compile_first=True, screen_batch=16)`; the runs in the
tuning guide predate it: there the tuner's clock includes its compilation).

Per seed, `tuning.compare_designs(problem, [], ...)` runs the three searches on the same
validation members (its own per seed), the baselines for the tuner's wall time. From each
curve it reports, against CMA-ES's final validation loss of the same seed (the target):

- `time_to_target`: the first wall second at which the search's best is at or below it
  (None: never), and its ratio to CMA-ES's own time to its final value;
- `at_equal_time`: each search's best at the tuner's final wall second.

Prints a table per seed, the medians over seeds, writes the curves and the table as JSON
(`--out`) and draws the curves (`--figure`, one panel per seed).
"""

import argparse
import json
import time

import jax
import numpy as np


jax.config.update("jax_enable_x64", True)

import jarc  # noqa: E402
import tuning  # noqa: E402


def first_time_at(curve, target):
    """The first wall second at which `curve` ([[seconds, best], ...]) is <= target."""
    for seconds, best in curve:
        if best <= target:
            return float(seconds)
    return None


def best_at(curve, seconds):
    """The best value `curve` holds at wall second `seconds` (inf before its first point)."""
    held = [best for t, best in curve if t <= seconds]
    return float(min(held)) if held else float("inf")


def measure(curves):
    """Per search: its time to CMA-ES's final value and its best at the tuner's last second."""
    target = curves["cma"][-1][1]
    cma_time = first_time_at(curves["cma"], target)
    horizon = curves["tuned"][-1][0]
    rows = {}
    for name, curve in curves.items():
        reach = first_time_at(curve, target)
        rows[name] = {
            "final": float(curve[-1][1]),
            "time_to_target_s": reach,
            "time_to_target_over_cma": None if reach is None else reach / cma_time,
            "at_equal_time": best_at(curve, horizon),
        }
    return {"target": float(target), "tuner_seconds": float(horizon), "searches": rows}


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--controller", default="one-state")
    parser.add_argument("--seeds", default="0,1,2,3,4")
    parser.add_argument("--steps", type=int, default=40)
    parser.add_argument("--starts", type=int, default=4)
    parser.add_argument("--members", type=int, default=8)
    parser.add_argument("--fixed-members", action="store_true")
    parser.add_argument("--baselines", default="random,cma")
    parser.add_argument("--method", default="lm", choices=("lm", "trust"))
    parser.add_argument("--estimator", default="pathwise", choices=("pathwise", "smoothed"))
    parser.add_argument("--compile-first", action="store_true")
    parser.add_argument("--out", default="anytime_seeds.json")
    parser.add_argument("--figure", default="anytime_seeds.png")
    args = parser.parse_args()
    jarc.use_cpu_devices()
    seeds = [int(s) for s in args.seeds.split(",")]
    problem = tuning.quarter_car_problem(args.controller, margin=True, stress_members=4)
    results = {}
    for seed in seeds:
        began = time.perf_counter()
        comparison = tuning.compare_designs(
            problem,
            [],
            seed=seed,
            steps=args.steps,
            members=args.members,
            method=tuning.LevenbergMarquardt() if args.method == "lm" else tuning.TrustRegion(),
            estimator=tuning.Pathwise() if args.estimator == "pathwise" else tuning.Smoothed(),
            starts=args.starts,
            resample=not args.fixed_members,
            baselines=tuple(args.baselines.split(",")),
            baseline_batch=16,
            cma_restarts=9,
            compile_first=args.compile_first,
            screen_batch=16 if args.compile_first else None,
        )
        row = measure(comparison.anytime)
        row["curves"] = comparison.anytime
        row["wall_s"] = time.perf_counter() - began
        results[seed] = row
        with open(args.out, "w") as f:  # the seeds so far, in case the run is stopped
            json.dump({"controller": args.controller, "settings": vars(args), "seeds": results}, f)
        print(
            f"seed {seed}: CMA-ES final {row['target']:.4g}, tuner {row['tuner_seconds']:.0f} s",
            flush=True,
        )
        for name, r in row["searches"].items():
            ratio = r["time_to_target_over_cma"]
            print(
                f"  {name:6s} final {r['final']:.4g}  at equal time {r['at_equal_time']:.4g}  "
                f"time to CMA-ES's final: "
                + ("never" if ratio is None else f"{r['time_to_target_s']:.0f} s ({ratio:.2f}x)")
            )
    names = list(next(iter(results.values()))["searches"])
    medians = {}
    for name in names:
        ratios = [results[s]["searches"][name]["time_to_target_over_cma"] for s in seeds]
        reached = [r for r in ratios if r is not None]
        gaps = [results[s]["searches"][name]["at_equal_time"] / results[s]["target"] for s in seeds]
        medians[name] = {
            "reached_target": f"{len(reached)} of {len(seeds)}",
            "median_time_over_cma": float(np.median(reached)) if reached else None,
            "median_at_equal_time_over_target": float(np.median(gaps)),
        }
        print(f"median {name}: {medians[name]}")
    record = {
        "controller": args.controller,
        "settings": vars(args),
        "seeds": results,
        "medians": medians,
    }
    with open(args.out, "w") as f:
        json.dump(record, f, indent=1)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(seeds), figsize=(3.2 * len(seeds), 3), squeeze=False)
    for ax, seed in zip(axes[0], seeds):
        for name, curve in results[seed]["curves"].items():
            curve = np.asarray(curve)
            ax.step(curve[:, 0], curve[:, 1], where="post", label=name)
        ax.set_yscale("log")
        ax.set_title(f"seed {seed}")
        ax.set_xlabel("wall time (s)")
    axes[0][0].set_ylabel("best validation loss")
    axes[0][0].legend()
    fig.tight_layout()
    fig.savefig(args.figure, dpi=90)


if __name__ == "__main__":
    main()
