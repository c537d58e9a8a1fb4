"""A short end-to-end tuning run of the cylinder's ET-ARC (seed 2), as a script.

Usage: `.venv/bin/python benchmarks/tune_cylinder_probe.py [--steps 20] [--horizon 2]
[--members 8] [--heldout 32] [--heldout-horizon 30] [--full-check]`.

1. The problem: `tuning.cylinder_scenario("etarc")` (ideal network, 80 % occupation, tamed
   Gamma) over `tuning.cylinder_training_uncertainty()` (plant, load, occupation, references),
   `tuning.cylinder_space()` (k1, K2, K3, sigma, m in log coordinates) and
   `tuning.cylinder_objective(rate_limit=R, certification=C)`: tracking subject to a mean
   transmission rate of at most R, the paper design's own mean rate on the training draws,
   and (unless `--no-certify`) C: the paper design's mean rate on the Exp. 2 S-curve as a
   limit on 4 members of it per evaluation (a budget met over the family need not hold on
   the paper's reference).
2. The estimator check (`tuning.check_estimators` on 4 members at the tuning horizon; with
   `--full-check` also at 1 s, tamed and printed Gamma), printed as a table, and the choice
   per coordinate (`tuning.choose`) that the run then uses.
3. `tuning.tune` from the paper's Exp. 2 gains.
4. The held-out set: `jarc.montecarlo` of the paper's and the tuned gains on `--heldout`
   members of the paper's own Exp. 2 scenario (`cylinder.make_scenario("etarc")`, the 30 s S-curve)
   under `cylinder.default_uncertainty()`, with keys the training never drew; then the same on the
   training family of references (other members of the same distribution, 10 s). Means and
   paired bootstrap intervals (tuned minus paper) of l2sq_mm2_s and transmissions_per_s.

Prints each section's numbers and wall time (about 5 minutes on 2 busy cores by default).
"""

import argparse
import time

import jax


jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

import jarc  # noqa: E402
import tuning  # noqa: E402
from jarc.studies import cylinder  # noqa: E402


def check_table(horizon, gamma, members, key):
    """`check_estimators` of the tracking objective at `horizon` s with `gamma`: a Markdown
    table and the per-coordinate choice."""
    scenario, gains = tuning.cylinder_scenario("etarc", horizon=horizon, gamma=gamma)
    space = tuning.cylinder_space("etarc")
    objective = tuning.cylinder_objective(horizon=horizon)
    loss = tuning.make_loss(
        tuning.Problem(space, objective, scenario, tuning.cylinder_training_uncertainty(), gains)
    )
    report = tuning.check_estimators(
        loss, space.to_vector(gains), jax.random.key(key), members, names=space.names
    )
    choice = tuning.choose(report)
    print(f"\n{gamma} Gamma, {horizon:g} s, {members} members (loss {report['loss']:.4g}):")
    print(
        "| gain | pathwise | smoothed | slope w=0.05 | slope w=0.2 | err pathwise | "
        "err smoothed | choice |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for j, name in enumerate(space.names):
        errors = {
            e: "/".join(f"{x:.2g}" for x in report["relative_error"][e][j])
            for e in ("pathwise", "smoothed")
        }
        slopes = report["slopes"][j]
        print(
            f"| {name} | {report['pathwise'][j]:+.4g} | {report['smoothed'][j]:+.4g} | "
            f"{slopes[0]:+.4g} | {slopes[1]:+.4g} | {errors['pathwise']} | "
            f"{errors['smoothed']} | {choice[j]} |"
        )
    return choice


def evaluate(scenario, uncertainty, designs, n, key):
    """`jarc.montecarlo` of every design on the same `n` members of `key`."""
    return {
        name: jarc.montecarlo(
            scenario, uncertainty, gains, n=n, key=key, chunk=n, block=n, progress=False
        )
        for name, gains in designs.items()
    }


def compare(title, results):
    paper, tuned = results["paper"], results["tuned"]
    print(f"\n{title}:")
    print("| metric | paper mean | tuned mean | tuned - paper (95 % CI) |")
    print("|---|---|---|---|")
    for metric in ("l2sq_mm2_s", "transmissions_per_s", "l1_mm_s", "max_mm", "drop_fraction"):
        a, b = tuned.metrics[metric], paper.metrics[metric]
        d = tuning.paired_difference(a, b, tuned.ok, paper.ok)
        print(
            f"| {metric} | {np.nanmean(b):.4g} | {np.nanmean(a):.4g} | "
            f"{d['mean_difference']:+.3g} ({d['mean_ci_low']:+.3g}, {d['mean_ci_high']:+.3g}) |"
        )
    print(f"failures: paper {int((~paper.ok).sum())}, tuned {int((~tuned.ok).sum())}")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20)
    parser.add_argument("--horizon", type=float, default=2.0, help="training horizon, s")
    parser.add_argument("--members", type=int, default=8, help="training members per step")
    parser.add_argument("--validation-members", type=int, default=16)
    parser.add_argument("--heldout", type=int, default=32, help="held-out members")
    parser.add_argument("--heldout-horizon", type=float, default=30.0, help="s")
    parser.add_argument(
        "--no-certify",
        action="store_true",
        help="drop the rate budget on the paper's Exp. 2 S-curve",
    )
    parser.add_argument(
        "--full-check",
        action="store_true",
        help="also check the estimators at 1 s (tamed and printed Gamma)",
    )
    args = parser.parse_args()
    start = time.perf_counter()

    scenario, paper = tuning.cylinder_scenario("etarc", horizon=args.horizon)
    uncertainty = tuning.cylinder_training_uncertainty("etarc")
    space = tuning.cylinder_space("etarc")
    draws = jarc.montecarlo(
        scenario, uncertainty, paper, n=32, key=7, chunk=32, block=32, progress=False
    )
    rate = float(np.nanmean(draws.metrics["transmissions_per_s"]))
    test = None
    if not args.no_certify:
        # the same budget held on the paper's own reference: the family's nominal member is the
        # Exp. 2 S-curve at 80 %, and the plant-and-load draws leave it so
        plant_and_load = cylinder.default_uncertainty()
        exp2_draws = jarc.montecarlo(
            scenario, plant_and_load, paper, n=32, key=8, chunk=32, block=32, progress=False
        )
        exp2_rate = float(np.nanmean(exp2_draws.metrics["transmissions_per_s"]))
        test = tuning.Certification(
            scenario=scenario,
            uncertainty=plant_and_load,
            members=4,
            constraints=(tuning.Constraint("transmissions_per_s", exp2_rate),),
        )
    objective = tuning.cylinder_objective(horizon=args.horizon, rate_limit=rate, certification=test)
    print(
        f"paper design on 32 training draws at {args.horizon:g} s: l2sq_mm2_s mean "
        f"{np.nanmean(draws.metrics['l2sq_mm2_s']):.4g}, transmissions_per_s mean {rate:.4g} "
        f"(the rate limit) [{time.perf_counter() - start:.0f} s]"
    )
    if test is not None:
        print(f"certification: mean rate on the Exp. 2 S-curve <= {exp2_rate:.4g} /s")

    section = time.perf_counter()
    checks = [(1.0, "tamed"), (1.0, "paper")] if args.full_check else []
    for horizon, gamma in checks:
        check_table(horizon, gamma, 4, key=3)
    choice = check_table(args.horizon, "tamed", 4, key=3)
    print(
        f"estimator per coordinate: {dict(zip(space.names, choice))} "
        f"[{time.perf_counter() - section:.0f} s]"
    )

    section = time.perf_counter()
    result = tuning.tune(
        tuning.Problem(space, objective, scenario, uncertainty, paper),
        steps=args.steps,
        members=args.members,
        validation_members=args.validation_members,
        key=0,
        estimator=tuning.PerCoordinate(choice),
        patience=args.steps,
        callback=lambda r: print(
            f"  step {r['step']:3d}  loss {r['loss']:.4f}  |g| {r['grad_norm']:.3g}  "
            f"val {r['val_loss'] if r['val_loss'] is None else round(r['val_loss'], 4)}"
        ),
    )
    values = space.vector_to_values(result.z)
    print(
        f"tuned (best step {result.best_step} of {len(result.history)}, validation loss "
        f"{result.start_val_loss:.4f} -> {result.best_val_loss:.4f}): "
        + ", ".join(f"{n} = {float(v):.4g}" for n, v in zip(space.names, values))
        + f" [{result.wall_time:.0f} s]"
    )
    designs = {"paper": paper, "tuned": result.gains}
    tuned_draws = jarc.montecarlo(
        scenario, uncertainty, result.gains, n=32, key=7, chunk=32, block=32, progress=False
    )
    compare(
        f"the 32 training draws of the rate limit ({args.horizon:g} s)",
        {"paper": draws, "tuned": tuned_draws},
    )

    section = time.perf_counter()
    heldout, _ = cylinder.make_scenario("etarc", horizon=args.heldout_horizon, gamma="tamed")
    results = evaluate(heldout, cylinder.default_uncertainty(), designs, args.heldout, key=2024)
    compare(
        f"held-out: {args.heldout} members x {args.heldout_horizon:g} s of the paper's Exp. 2 "
        f"S-curve, cylinder.default_uncertainty [{time.perf_counter() - section:.0f} s]",
        results,
    )
    section = time.perf_counter()
    family, _ = tuning.cylinder_scenario("etarc", horizon=10.0)
    results = evaluate(family, uncertainty, designs, args.heldout, key=2025)
    compare(
        f"held-out: {args.heldout} members x 10 s of the training family (references, "
        f"occupation, plant, load) [{time.perf_counter() - section:.0f} s]",
        results,
    )
    print(f"\ntotal {time.perf_counter() - start:.0f} s")


if __name__ == "__main__":
    main()
