"""Does the pathwise gradient pass `tuning.check_estimators` once the stability margin's
barrier sits on every training member, and where it does not, do the short-window (truncated)
gradient and the inverse-variance blend? Per gain, for seed 1's two-state quarter car (6
gains) and seed 2's cylinder under ET-ARC (a measurement, not a test).

Usage: `.venv/bin/python benchmarks/estimators_barrier.py [--problems two-state etarc]
[--members 4] [--seed 0] [--qc-horizon 1.0] [--cyl-horizon 2.0] [--qc-window 0.025]
[--cyl-window 0.05] [--barrier both]`.

Configurations, each at the paper's gains (the problem's start), on members 0..M-1 of the
validation key of `tuning.experiment_keys(seed)[0]` (as `tune` checks with `tuning.Auto`):

- `two-state`: `tuning.quarter_car_problem("two-state", horizon=H)` without and with
  `margin=True` (the project's barrier: `tuning.Barrier("stability_margin",
  tuning.STABILITY_MARGIN_LIMIT, ...)` on every training member, and on the sine-road test's);
- `etarc`: `tuning.cylinder_problem("etarc", horizon=H)` with the hard trigger; then with a
  straight-through `jarc.control.SigmoidRelaxation` (forward exact, the margins need a
  differentiable decision) without and with a barrier on every training member's
  `stability_margin` (`jarc.stability.Margins(every=50)`), its limit the paper design's
  largest margin over these members (so every member sits at or below the knee), weight 0.1,
  temperature 0.5 (the quarter car's).

For each: `tuning.check_estimators` (windows 0.05 and 0.2 in log gain, 5 points, tolerance
0.2, 8 antithetic pairs at sigma 0.05) with `extra` = the truncated gradient
(`tuning.truncated_loss_and_grad`, window W) and the blend (`tuning.blend_loss_and_grad`, the
same smoothing key). Prints per gain each estimate, the least-squares slopes, each estimator's
relative error at both windows, the blend's pathwise weight alpha and the two variances, which
estimators pass and what `tuning.choose(report, fallback="blend")` picks; and the members'
margins.
"""

import argparse
import dataclasses
import time

import jax


jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

import jarc  # noqa: E402
import tuning  # noqa: E402


def _quarter_car(horizon: float, margin: bool):
    return tuning.quarter_car_problem("two-state", horizon=horizon, margin=margin)


def _with_cylinder_barrier(problem, limit: float):
    scenario = dataclasses.replace(problem.scenario, margins=jarc.stability.Margins(every=50))
    barrier = tuning.Barrier("stability_margin", limit, 0.1, 0.5)
    objective = dataclasses.replace(problem.objective, barriers=(barrier,))
    return problem.replace(scenario=scenario, objective=objective)


def check(problem, key, members: int, window: float, seed: int) -> dict:
    loss = tuning.make_loss(problem)
    indices = np.arange(members)
    z = problem.start
    smoothing_key = jax.random.fold_in(key, 1)
    start = time.perf_counter()
    _, truncated = tuning.truncated_loss_and_grad(problem, key, indices, window=window, z=z)
    _, blended, parts = tuning.blend_loss_and_grad(
        problem, z, key, indices, smoothing_key=smoothing_key
    )
    report = tuning.check_estimators(
        loss,
        z,
        key,
        indices,
        names=problem.space.names,
        smoothing_key=smoothing_key,
        extra={"truncated": truncated, "blend": blended},
    )
    _, values = jax.jit(loss)(z, key, indices)
    report["margins"] = (
        np.asarray(values["stability_margin"]).tolist() if "stability_margin" in values else None
    )
    report["parts"] = {k: np.asarray(v).tolist() for k, v in parts.items()}
    report["window"] = window
    report["seconds"] = time.perf_counter() - start
    return report


def print_report(label: str, report: dict):
    windows = report["windows"]
    margins = report["margins"]
    extra = "" if margins is None else f"; member margins {np.round(margins, 2).tolist()}"
    print(
        f"\n### {label}: loss {report['loss']:.5f}, truncated window {report['window']:g} s, "
        f"{report['seconds']:.0f} s{extra}\n"
    )
    estimators = report["estimators"]
    head = "| gain | " + " | ".join(estimators) + " | "
    head += " | ".join(f"slope {w:g}" for w in windows)
    head += " | " + " | ".join(f"err {e[:5]}" for e in estimators)
    head += " | alpha | v_p | v_s | passes | choose |"
    print(head)
    print("|" + "---|" * (head.count("|") - 1))
    choice = tuning.choose(report, fallback="blend")
    parts = report["parts"]
    for j, name in enumerate(report["names"]):
        row = [name] + [f"{report[e][j]:.4g}" for e in estimators]
        row += [f"{s:.4g}" for s in report["slopes"][j]]
        row += ["/".join(f"{x:.2g}" for x in report["relative_error"][e][j]) for e in estimators]
        row += [
            f"{parts['alpha'][j]:.2g}",
            f"{parts['pathwise_variance'][j]:.3g}",
            f"{parts['smoothed_variance'][j]:.3g}",
            ",".join(report["passes"][j]) or "none",
            choice[j],
        ]
        print("| " + " | ".join(row) + " |")


def main():
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--problems", nargs="+", default=["two-state", "etarc"])
    parser.add_argument("--members", type=int, default=4)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--qc-horizon", type=float, default=1.0)
    parser.add_argument("--cyl-horizon", type=float, default=2.0)
    parser.add_argument("--qc-window", type=float, default=0.025)
    parser.add_argument("--cyl-window", type=float, default=0.05)
    parser.add_argument("--barrier", choices=["both", "off", "on"], default="both")
    args = parser.parse_args()
    start = time.perf_counter()
    tune_key = tuning.experiment_keys(args.seed)[0]
    _, key = jax.random.split(tune_key)  # the validation key, as tune's
    if "two-state" in args.problems:
        for margin in {"both": (False, True), "off": (False,), "on": (True,)}[args.barrier]:
            problem = _quarter_car(args.qc_horizon, margin)
            report = check(problem, key, args.members, args.qc_window, args.seed)
            barrier = "with" if margin else "without"
            print_report(f"two-state quarter car, {barrier} the margin barrier", report)
    if "etarc" in args.problems:
        hard = tuning.cylinder_problem("etarc", horizon=args.cyl_horizon, key=tune_key)
        report = check(hard, key, args.members, args.cyl_window, args.seed)
        print_report("cylinder ET-ARC, hard trigger, no barrier", report)
        relaxed = tuning.cylinder_problem(
            "etarc",
            horizon=args.cyl_horizon,
            key=tune_key,
            relaxation=jarc.control.SigmoidRelaxation(straight_through=True),
        )
        probe = _with_cylinder_barrier(relaxed, 1e9)  # a barrier that never bites: the margins
        _, values = jax.jit(tuning.make_loss(probe))(probe.start, key, np.arange(args.members))
        limit = float(np.max(values["stability_margin"]))
        print(f"\ncylinder barrier limit (the paper design's largest margin): {limit:.3f}")
        report = check(relaxed, key, args.members, args.cyl_window, args.seed)
        print_report("cylinder ET-ARC, straight-through trigger, no barrier", report)
        report = check(
            _with_cylinder_barrier(relaxed, limit), key, args.members, args.cyl_window, args.seed
        )
        print_report("cylinder ET-ARC, straight-through trigger, margin barrier", report)
    print(f"\nwall {time.perf_counter() - start:.0f} s")


if __name__ == "__main__":
    main()
