"""What one gradient of the tuning loss costs against one forward batch of the same members, as
the design grows from 3 to 24 parameters (a script, not a test).

The problems are the scaling study's (`benchmarks/scaling_study.py`): the learned eps schedule
at 2, 5, 11 and 23 knots (3, 6, 12, 24 parameters), the paper's sine-road test and the stress
set inside every loss. Per size, each compiled once and then timed (the median of `--repeats`):

- **forward**: the loss alone (`tuning.make_loss`), `--members` training members plus the
  certifications' members: the reference every ratio is measured against;
- **reverse**: `jax.value_and_grad` of it, the pathwise estimator `tuning.Pathwise` (reverse
  mode through the discrete adjoint of every rollout): one Adam step's work;
- **forward tangents**: `jax.jacfwd`, one tangent per parameter (what
  `tuning.LevenbergMarquardt`'s Jacobian costs per residual set).

Target (24 parameters): one gradient step at most 3x a forward batch.

Usage: `.venv/bin/python benchmarks/bench_gradient_cost.py [--knots 2,5,11,23] [--members 8]
[--repeats 3]`.
"""

import argparse
import statistics
import time

import jax
import jax.numpy as jnp


jax.config.update("jax_enable_x64", True)

import jarc  # noqa: E402
import tuning  # noqa: E402


def timed(fn, *args, repeats: int) -> tuple[float, float]:
    """(compile-and-first-call seconds, median seconds of `repeats` further calls)."""
    began = time.perf_counter()
    jax.block_until_ready(fn(*args))
    first = time.perf_counter() - began
    times = []
    for _ in range(repeats):
        began = time.perf_counter()
        jax.block_until_ready(fn(*args))
        times.append(time.perf_counter() - began)
    return first, statistics.median(times)


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--knots", default="2,5,11,23")
    parser.add_argument("--members", type=int, default=8)
    parser.add_argument("--stress-members", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--no-jacfwd", action="store_true")
    parser.add_argument(
        "--checkpoint",
        default="controller",
        choices=("controller", "true", "false"),
        help="what the reverse pass (jarc.DiscreteAdjoint) recomputes",
    )
    args = parser.parse_args()
    jarc.use_cpu_devices()
    print(
        f"{args.members} training members x 1 s + 4 sine-road test + {args.stress_members} "
        f"stress members per loss, {len(jax.devices())} CPU device(s), reverse mode through "
        f"jarc.DiscreteAdjoint(checkpoint={args.checkpoint}); seconds, compiled"
    )
    print(
        f"{'params':>6s} {'forward':>9s} {'reverse':>9s} {'ratio':>6s} {'jacfwd':>9s} {'ratio':>6s}"
    )
    for count in (int(k) for k in args.knots.split(",")):
        problem = tuning.quarter_car_problem(
            "eps-schedule",
            stress_members=args.stress_members,
            knots=jarc.control.even_knots(count),
        )
        checkpoint = {"controller": "controller", "true": True, "false": False}[args.checkpoint]
        loss = tuning.make_loss(problem.with_adjoint(jarc.DiscreteAdjoint(checkpoint)))

        def scalar(z, key, members):
            return loss(z, key, members)[0]

        z, key = problem.start, jax.random.key(0)
        members = jnp.arange(args.members)
        _, forward = timed(jax.jit(scalar), z, key, members, repeats=args.repeats)
        _, reverse = timed(
            jax.jit(jax.value_and_grad(scalar)), z, key, members, repeats=args.repeats
        )
        line = f"{problem.space.size:6d} {forward:9.3f} {reverse:9.3f} {reverse / forward:6.2f}"
        if not args.no_jacfwd:
            tangent_loss = tuning.make_loss(problem.with_adjoint(jarc.AutodiffAdjoint(False)))
            _, tangents = timed(
                jax.jit(jax.jacfwd(lambda z, k, m: tangent_loss(z, k, m)[0])),
                z,
                key,
                members,
                repeats=args.repeats,
            )
            line += f" {tangents:9.3f} {tangents / forward:6.2f}"
        print(line, flush=True)


if __name__ == "__main__":
    main()
