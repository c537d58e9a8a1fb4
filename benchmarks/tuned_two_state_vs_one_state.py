"""Seed 1's question with tuned gains: is the two-state ARC both smoother above 30 Hz and
better at force tracking than the one-state ARC, each tuned by `tuning.tune`? (A measurement,
not a test.) With the paper's hand-picked gains it tracks better but is not smoother: 5.93
against 4.29 N above 30 Hz, with a force-error std of 60.6 against 257.2 N on the same run
(`quarter_car.claim_two_state_smoother`).

Usage: `.venv/bin/python benchmarks/tuned_two_state_vs_one_state.py [--steps 40] [--members 8]
[--validation-members 16] [--learning-rate 0.2] [--patience 40] [--heldout 128] [--seed 0]`
(2.5-4 min on 2 cores).

For the one-state and the two-state ARC, from the paper's gains:

1. `tuning.tune` in `tuning.quarter_car_space(controller)` on
   `tuning.quarter_car_objective(controller, horizon=1.0)` (force tracking over random roads
   of `quarter_car.default_uncertainty()`, the saturation limit, the paper's indicator test on the
   sine road), the root key split into the tuning's and the held-out set's as `jarc tune`
   does; both controllers see the same training, validation and held-out members.
2. Held-out tracking: `jarc.montecarlo` of the paper's and the tuned gains on `--heldout`
   members x 3 s of the same uncertainty, own key: the mean, p90 and max of `force_error_std`.
3. Smoothness: the high-frequency RMS of $F_a$ above 30 Hz (`quarter_car.high_frequency_content`)
   on the run behind Figs. 7 and 8 (`quarter_car.scenarios`' fig7 / fig8: 0.01 m, 5 Hz sine road,
   1.5 s at 2 kHz, settled after 0.5 s, sensor key 0, as `claim_two_state_smoother` measures
   5.93 vs 4.29 N), and its mean over `--noise-keys` sensor-noise keys.

Prints the tuned gains, the tuning's validation losses and a table of the four designs.
"""

import argparse
import time

import jax
import numpy as np


jax.config.update("jax_enable_x64", True)

import jarc  # noqa: E402
import tuning  # noqa: E402
from jarc.studies import quarter_car  # noqa: E402


CONTROLLERS = ("one-state", "two-state")


def tune_controller(controller, args, tune_key, uncertainty):
    scenario, paper = quarter_car.make_scenario(controller, horizon=args.horizon)
    space = tuning.quarter_car_space(controller)
    objective = tuning.quarter_car_objective(controller, horizon=args.horizon)
    result = tuning.tune(
        tuning.Problem(space, objective, scenario, uncertainty, paper),
        steps=args.steps,
        members=args.members,
        validation_members=args.validation_members,
        key=tune_key,
        learning_rate=args.learning_rate,
        patience=args.patience,
    )
    return space, paper, result


def heldout(controller, gains, args, heldout_key, uncertainty):
    scenario, _ = quarter_car.make_scenario(controller, horizon=args.heldout_horizon)
    run = jarc.montecarlo(
        scenario, uncertainty, gains, n=args.heldout, key=heldout_key, progress=False
    )
    std = run.metrics["force_error_std"][run.ok]
    return {
        "std_mean": float(np.mean(std)),
        "std_p90": float(np.percentile(std, 90)),
        "std_max": float(np.max(std)),
        "failures": int(np.sum(~run.ok)),
        "seconds": run.seconds,
    }


def sine_road(controller, designs, noise_keys):
    """The fig7 / fig8 run (`quarter_car.scenarios`) with each of `designs` (`{label: gains}`): the
    high-frequency RMS above 30 Hz and the settled force-error std, at sensor key 0 (the
    claim's) and averaged over `noise_keys` keys."""
    setup = quarter_car.QuarterCarSetup()
    figure = quarter_car.scenarios(setup)["fig7" if controller == "one-state" else "fig8"]
    scenario, _ = quarter_car.make_scenario(
        figure.kind,
        setup,
        horizon=figure.horizon,
        sample_rate=figure.sample_rate,
        road=figure.road,
    )
    rollout = jax.jit(lambda gains, key: scenario.rollout(gains, key))
    out = {}
    for label, gains in designs.items():
        rows = [
            quarter_car.scenario_metrics(rollout(gains, jax.random.key(k)), setup)
            for k in range(noise_keys)
        ]
        out[label] = {
            "hf_key0": rows[0]["high_frequency_rms"],
            "hf_mean": float(np.mean([r["high_frequency_rms"] for r in rows])),
            "band_key0": rows[0]["band_70_150_rms"],
            "std_key0": rows[0]["force_error_std"],
            "std_mean": float(np.mean([r["force_error_std"] for r in rows])),
        }
    return out


def main():
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--steps", type=int, default=40)
    parser.add_argument("--members", type=int, default=8)
    parser.add_argument("--validation-members", type=int, default=16)
    parser.add_argument("--learning-rate", type=float, default=0.2)
    # every step by default: tune's patience of 10 stopped the one-state ARC at step 19 of
    # seed 0, still improving (run on, its validation loss fell to its best at step 40)
    parser.add_argument("--patience", type=int, default=40)
    parser.add_argument("--horizon", type=float, default=1.0)
    parser.add_argument("--heldout", type=int, default=128)
    parser.add_argument("--heldout-horizon", type=float, default=3.0)
    parser.add_argument("--noise-keys", type=int, default=8)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    start = time.perf_counter()
    uncertainty = quarter_car.default_uncertainty()
    # one root key, as jarc tune: the tuning's (split again into training and validation) and
    # the held-out set's, disjoint by construction and the same for both controllers
    tune_key, heldout_key = jax.random.split(jax.random.key(args.seed))
    rows = {}
    for controller in CONTROLLERS:
        space, paper, result = tune_controller(controller, args, tune_key, uncertainty)
        tuned = {n: float(tuning.get_gain(result.gains, n)) for n in space.names}
        print(
            f"\n{controller}: {len(result.history)} steps in {result.wall_time:.0f} s, "
            f"validation loss {result.start_val_loss:.4f} -> {result.best_val_loss:.4f} "
            f"(best step {result.best_step}, {result.skipped} skipped, stopped by "
            f"{result.stopped})"
        )
        print("  grad norms: " + ", ".join(f"{r['grad_norm']:.2g}" for r in result.history))
        for name, value in tuned.items():
            paper_value = float(tuning.get_gain(paper, name))
            unit = jarc.extend.unit_of(paper, name)
            print(f"  {name:<16s} {paper_value:>11.5g} -> {value:<11.5g} {unit}")
        designs = {"paper": paper, "tuned": result.gains}
        smooth = sine_road(controller, designs, args.noise_keys)
        for label, gains in designs.items():
            rows[(controller, label)] = {
                **heldout(controller, gains, args, heldout_key, uncertainty),
                **{f"sine_{k}": v for k, v in smooth[label].items()},
                "val_loss": result.start_val_loss if label == "paper" else result.best_val_loss,
            }
        print(f"  ({time.perf_counter() - start:.0f} s so far)", flush=True)

    print(
        f"\nheld-out: {args.heldout} members x {args.heldout_horizon:g} s of the default "
        f"uncertainty (force_error_std, N); sine road: fig7/fig8 run, F_a RMS above 30 Hz "
        f"and in 70-150 Hz (N), key 0 and the mean of {args.noise_keys} sensor keys"
    )
    print(
        "| design | val. loss | held-out std mean | p90 | max | failures | HF>30 Hz key 0 | "
        "HF mean | 70-150 Hz key 0 | sine std key 0 | sine std mean |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for (controller, label), r in rows.items():
        print(
            f"| {controller} {label} | {r['val_loss']:.4f} | {r['std_mean']:.2f} | "
            f"{r['std_p90']:.2f} | {r['std_max']:.1f} | {r['failures']} | {r['sine_hf_key0']:.2f} | "
            f"{r['sine_hf_mean']:.2f} | {r['sine_band_key0']:.2f} | {r['sine_std_key0']:.2f} | "
            f"{r['sine_std_mean']:.2f} |"
        )
    one, two = rows[("one-state", "tuned")], rows[("two-state", "tuned")]
    smoother = (
        two["sine_hf_key0"] < one["sine_hf_key0"] and two["sine_hf_mean"] < one["sine_hf_mean"]
    )
    tracks = two["std_mean"] < one["std_mean"]
    print(
        f"\ntuned two-state smoother above 30 Hz than tuned one-state: {smoother} "
        f"({two['sine_hf_key0']:.2f} vs {one['sine_hf_key0']:.2f} N at key 0, "
        f"{two['sine_hf_mean']:.2f} vs {one['sine_hf_mean']:.2f} N mean)"
    )
    print(
        f"tuned two-state tracks better (held-out std): {tracks} ({two['std_mean']:.2f} vs "
        f"{one['std_mean']:.2f} N)"
    )
    print(f"both: {smoother and tracks}")
    print(f"\nwall {time.perf_counter() - start:.0f} s")


if __name__ == "__main__":
    main()
