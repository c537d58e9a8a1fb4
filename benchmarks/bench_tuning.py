"""Speed and quality of `tuning` on seed 1's quarter car (a script, not a test).

Usage: `.venv/bin/python benchmarks/bench_tuning.py [--quick] [--compare]`.

1. **Loop speed** (target: 100 steps at a batch of 64 members x 1 s in <= 2 minutes on 2
   cores, compilation included; the step compiled once): `tuning.tune` on
   `tuning.quarter_car_objective` (one-state ARC, p1, eps11, eps12, the default uncertainty,
   the sine-road test's 4 members inside every loss), against a reference measured in the same
   run: one forward Monte Carlo evaluation of the same 64 members (`jarc.extend.montecarlo_member`
   through `jarc.batch_map`, compiled), so the ratio says what a step costs in forward batches.
2. **`--compare`**: the default `jarc tune quarter-car` (40 steps x 8 members x 1 s, random
   search and CMA-ES at the tuner's wall time on the same validation set, 512 held-out members
   x 3 s), its table, and the issue's targets read off its summary.json: tuned mean and
   CVaR(0.9) of the held-out force-error std both >= 2x lower than the paper's gains', every
   member within the saturation limit and none failing; tuned CVaR(0.9) no worse than the best
   baseline within the paired interval.

Every wall time includes compilation; the CPU device count is one per core (`jarc.use_cpu_devices`).
"""

import argparse
import json
import pathlib
import subprocess
import sys
import tempfile
import time


ROOT = pathlib.Path(__file__).resolve().parents[1]


def loop_speed(steps: int, members: int) -> dict:
    import jax

    import jarc

    jarc.use_cpu_devices()
    jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp

    import tuning
    from jarc.studies import quarter_car

    scenario, gains = quarter_car.make_scenario("one-state", horizon=1.0)
    uncertainty = quarter_car.default_uncertainty()
    objective = tuning.quarter_car_objective(horizon=1.0)
    space = tuning.quarter_car_space()

    member = jarc.extend.montecarlo_member(scenario, uncertainty, jax.random.key(7))
    forward = jax.jit(lambda g, i: jarc.batch_map(member, g, i)[1]["force_error_std"])
    indices = jnp.arange(members)
    start = time.perf_counter()
    jax.block_until_ready(forward(gains, indices))
    forward_compile = time.perf_counter() - start
    times = []
    for _ in range(3):
        start = time.perf_counter()
        jax.block_until_ready(forward(gains, indices))
        times.append(time.perf_counter() - start)
    forward_time = min(times)

    stamps = []
    start = time.perf_counter()
    result = tuning.tune(
        tuning.Problem(space, objective, scenario, uncertainty, gains),
        steps=steps,
        members=members,
        validation_members=16,
        key=0,
        patience=steps,
        learning_rate=0.2,
        callback=lambda r: stamps.append(time.perf_counter()),
    )
    wall = time.perf_counter() - start
    # the first step holds the compilation of the step and of the validation loss
    per_step = (stamps[-1] - stamps[0]) / max(len(stamps) - 1, 1)
    return {
        "steps": len(result.history),
        "members": members,
        "wall_s": wall,
        "first_step_s": stamps[0] - start,
        "per_step_s": per_step,
        "traces": result.traces,
        "forward_batch_s": forward_time,
        "forward_compile_s": forward_compile,
        "step_over_forward": per_step / forward_time,
        "devices": len(jax.devices()),
    }


def compare(out: pathlib.Path) -> dict:
    start = time.perf_counter()
    subprocess.run(
        [sys.executable, "-m", "jarc", "tune", "quarter-car", "--out", str(out), "--no-progress"],
        check=True,
        cwd=ROOT,
    )
    wall = time.perf_counter() - start
    summary = json.loads((out / "summary.json").read_text())
    paper, tuned = summary["baseline"], summary["tuned"]
    mean_ratio = paper["force_error_std_mean"] / tuned["force_error_std_mean"]
    cvar_ratio = paper["force_error_std_cvar90"] / tuned["force_error_std_cvar90"]
    targets = {
        "mean >= 2x lower": mean_ratio >= 2.0,
        "CVaR(0.9) >= 2x lower": cvar_ratio >= 2.0,
        "every member within the saturation limit": tuned["within_limits"] == 1.0,
        "no member failed": tuned["failures"] == 0,
    }
    for name, paired in summary["paired"]["heldout"]["force_error_std"].items():
        if name != "tuned - paper" and paired["cvar_ci_low"] is not None:
            targets[f"CVaR no worse than {name.split(' - ')[1]} (interval)"] = (
                paired["cvar_ci_low"] <= 0.0
            )
    return {"wall_s": wall, "mean_ratio": mean_ratio, "cvar_ratio": cvar_ratio, "targets": targets}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="20 steps at a batch of 16")
    parser.add_argument("--compare", action="store_true", help="also the default jarc tune run")
    args = parser.parse_args()
    steps, members = (20, 16) if args.quick else (100, 64)
    speed = loop_speed(steps, members)
    print(
        f"1. tuning loop: {speed['steps']} steps x {speed['members']} members x 1 s on "
        f"{speed['devices']} device(s): {speed['wall_s']:.1f} s wall (target <= 120 s), first "
        f"step {speed['first_step_s']:.1f} s (compilation), then {speed['per_step_s']:.3f} s "
        f"per step = {speed['step_over_forward']:.2f}x one forward batch of the same members "
        f"({speed['forward_batch_s']:.3f} s); traces {speed['traces']} (target 1)"
    )
    if args.compare:
        with tempfile.TemporaryDirectory() as tmp:
            found = compare(pathlib.Path(tmp) / "tune")
        print(
            f"2. jarc tune quarter-car (default): {found['wall_s']:.0f} s wall; held-out mean "
            f"{found['mean_ratio']:.2f}x and CVaR(0.9) {found['cvar_ratio']:.2f}x lower than "
            "the paper's gains"
        )
        for name, met in found["targets"].items():
            print(f"   {'met' if met else 'NOT met'}: {name}")


if __name__ == "__main__":
    main()
