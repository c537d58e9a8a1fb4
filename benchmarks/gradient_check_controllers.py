"""The pathwise gradient of seed 1's tuning loss against least-squares slopes of the exact loss,
per gain, for the two-state ARC and the epsilon adaptation (a measurement, not a test).

Usage: `.venv/bin/python benchmarks/gradient_check_controllers.py [--controllers two-state
eps-adaptive] [--members 4] [--seeds 0 1] [--horizon 1.0]`.

For each controller and seed: `tuning.check_estimators` on `tuning.quarter_car_objective(
controller, horizon=H)` at the paper's gains (`quarter_car.make_scenario`), in the controller's
default space (`tuning.quarter_car_space`), windows 0.05 and 0.2 (log gain), tolerance 0.2.
Prints, per gain, the pathwise and smoothed gradients, the two slopes, the pathwise relative
error at each window and what `tuning.choose` picks, and the wall time.
"""

import argparse
import time

import jax


jax.config.update("jax_enable_x64", True)

import tuning  # noqa: E402
from jarc.studies import quarter_car  # noqa: E402


def check(controller: str, members: int, seed: int, horizon: float) -> dict:
    scenario, gains = quarter_car.make_scenario(controller, horizon=horizon)
    space = tuning.quarter_car_space(controller)
    objective = tuning.quarter_car_objective(controller, horizon=horizon)
    loss = tuning.make_loss(
        tuning.Problem(space, objective, scenario, quarter_car.default_uncertainty(), gains)
    )
    start = time.perf_counter()
    report = tuning.check_estimators(
        loss, space.to_vector(gains), seed, members, names=space.names, smoothing_key=seed
    )
    report["seconds"] = time.perf_counter() - start
    return report


def print_report(controller: str, seed: int, members: int, horizon: float, report: dict):
    windows = report["windows"]
    print(
        f"\n{controller}, seed {seed}, {members} members x {horizon:g} s: loss "
        f"{report['loss']:.5f}, {report['seconds']:.0f} s"
    )
    head = "| gain | pathwise | smoothed | " + " | ".join(f"slope w={w:g}" for w in windows)
    head += " | " + " | ".join(f"rel. err. w={w:g}" for w in windows) + " | choose |"
    print(head)
    print("|" + "---|" * (5 + 2 * len(windows)))
    choice = tuning.choose(report)
    for j, name in enumerate(report["names"]):
        slopes = " | ".join(f"{s:.4g}" for s in report["slopes"][j])
        errors = " | ".join(f"{e:.2g}" for e in report["relative_error"]["pathwise"][j])
        print(
            f"| {name} | {report['pathwise'][j]:.4g} | {report['smoothed'][j]:.4g} | "
            f"{slopes} | {errors} | {choice[j]} |"
        )


def main():
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--controllers", nargs="+", default=["two-state", "eps-adaptive"])
    parser.add_argument("--members", type=int, default=4)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    parser.add_argument("--horizon", type=float, default=1.0)
    args = parser.parse_args()
    start = time.perf_counter()
    for controller in args.controllers:
        for seed in args.seeds:
            report = check(controller, args.members, seed, args.horizon)
            print_report(controller, seed, args.members, args.horizon, report)
    print(f"\nwall {time.perf_counter() - start:.0f} s")


if __name__ == "__main__":
    main()
