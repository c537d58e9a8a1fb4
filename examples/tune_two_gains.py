"""Robust tuning of two gains with the `tuning` package: p1 and eps11 of seed 1's one-state
ARC over random roads and plant spread, held to the paper's instability test on its sine road.

    python examples/tune_two_gains.py [--horizon SECONDS] [--steps N]
"""

import argparse

import jax


jax.config.update("jax_enable_x64", True)
import tuning  # noqa: E402
from jarc.studies import quarter_car  # noqa: E402


parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--horizon", type=float, default=1.0, help="training horizon, s")
parser.add_argument("--steps", type=int, default=20, help="gradient steps")
args = parser.parse_args()

scenario, paper = quarter_car.make_scenario("one-state", horizon=args.horizon)
space = tuning.GainSpace.from_bounds({"p1": (20.0, 2000.0), "eps11": (1e3, 1e6)}, like=paper)
objective = tuning.papers.quarter_car.make_objective(horizon=args.horizon)  # + the paper's test
result = tuning.tune(
    tuning.Problem(space, objective, scenario, quarter_car.default_uncertainty(), paper),
    steps=args.steps,
    members=8,
    learning_rate=0.2,
    key=0,
)
print(
    f"validation loss {result.start_val_loss:.4g} -> {result.best_val_loss:.4g} "
    f"(step {result.best_step} of {len(result.history)}, {result.wall_time:.0f} s)"
)
before = space.vector_to_values(space.to_vector(paper))  # the gains, in their own units
after = space.vector_to_values(result.z)
for name, unit, old, new in zip(space.names, space.units, before, after):
    print(f"{name}: {float(old):.5g} -> {float(new):.5g} {unit}")  # each unit as its field's
