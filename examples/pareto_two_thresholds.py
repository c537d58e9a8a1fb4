"""The tracking vs communication front of seed 2's event trigger, tuning its two thresholds
sigma and m (ET-ARC, the paper's k1 = K2 = K3 = 60 kept), one tuning per communication weight,
each from the paper's design (`jarc tune cylinder --pareto` tunes the gains too and warm-starts).

    python examples/pareto_two_thresholds.py [--horizon SECONDS] [--steps N]
"""

import argparse

import jax


jax.config.update("jax_enable_x64", True)
import jarc  # noqa: E402
import tuning  # noqa: E402
from jarc.studies import cylinder  # noqa: E402


parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--horizon", type=float, default=2.0, help="training horizon, s")
parser.add_argument("--steps", type=int, default=20, help="smoothed-gradient steps per weight")
args = parser.parse_args()
heldout_horizon = min(30.0, 15 * args.horizon)  # the full Exp. 2 S-curve at the default

seed2 = tuning.papers.cylinder  # the paper's tuning problem
scenario, paper = seed2.make_scenario("etarc", horizon=args.horizon)
heldout, _ = seed2.make_scenario("etarc", horizon=heldout_horizon)
training = seed2.training_uncertainty("etarc")  # plant, load, occupation, references
space = tuning.GainSpace.from_bounds(
    {"trigger.sigma": (1e-3, 0.9), "trigger.m": (1e-3, 1.0)}, like=paper
)


def score(gains):
    """Mean transmissions/s and mean integral of z1^2 (mm^2 s) on 32 held-out members."""
    run = jarc.montecarlo(
        heldout, cylinder.default_uncertainty(), gains, n=32, key=1, progress=False
    )
    return run.summary["transmissions_per_s_mean"], run.summary["l2sq_mm2_s_mean"]


paper_xy = score(paper)
points = []
print(f"{'weight':>7} {'sigma':>8} {'m (V)':>8} {'rate (1/s)':>11} {'int z1^2 (mm^2 s)':>18}")
for weight in (0.0, 0.3, 3.0):
    objective = seed2.make_objective(horizon=args.horizon, communication_weight=weight)
    result = tuning.tune(
        tuning.Problem(space, objective, scenario, training, paper),
        steps=args.steps,
        members=4,
        estimator=tuning.estimators.Smoothed(pairs=4),
        learning_rate=0.3,
        key=0,
    )
    points.append(score(result.gains))
    sigma, m = (float(v) for v in space.vector_to_values(result.z))  # trigger.sigma, trigger.m
    print(f"{weight:7.3g} {sigma:8.4g} {m:8.4g} {points[-1][0]:11.4g} {points[-1][1]:18.4g}")
print(f"{'paper':>7} {0.02:8.4g} {0.02:8.4g} {paper_xy[0]:11.4g} {paper_xy[1]:18.4g}")

front = tuning.experiments.pareto_front(points)
reference = [1.1 * paper_xy[0], 1.1 * paper_xy[1]]
print(f"non-dominated: {[(0.0, 0.3, 3.0)[i] for i in front]}")
print(
    "hypervolume against 1.1x the paper design: "
    f"{tuning.experiments.hypervolume_2d(points, reference):.4g}"
    " (mm^2 s x 1/s)"
)
