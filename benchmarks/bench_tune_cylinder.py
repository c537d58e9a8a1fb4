"""Speed and quality of `jarc tune cylinder` (a script, not a test).

Usage: `.venv/bin/python benchmarks/bench_tune_cylinder.py [--pareto] [--out DIR]`.

1. **Reference**, measured in the same run: one forward Monte Carlo of the held-out set, the
   paper's ET-ARC design on 256 members x the 30 s Exp. 2 S-curve (`jarc.montecarlo`,
   compiled first), the unit every wall time below is also given in.
2. **The default run** (`jarc tune cylinder`: k1, K2, K3, sigma, m; smoothed steps of 8
   members x 2 s with 4 stress members per network x 4 s; random search and CMA-ES at the
   tuner's wall time; 256 held-out members x 30 s on four sets and 256 x 10 s on the two
   stress sets) and the issue's targets read off its summary.json: the tuned design
   beats the paper's on the held-out mean integral of z1^2 (paired interval below 0) at a mean
   rate no higher (paired interval's upper end <= 0, or the mean no higher); under
   RateCap(250) a drop fraction no higher; on the unseen sinusoid no worse; on the stress sets
   no failure where the paper's design holds (and their int z1^2 beside the paper's); the run
   <= 10 min on 2 cores, and what dominates its time. `--summary PATH` reads the targets off a
   finished run's summary.json instead.
3. **`--pareto`**: `jarc tune cylinder --pareto 0,0.03,0.1,0.3,1,3` (the front, the 8 x 8
   (sigma, m) grid at the paper's k, C1, C2 and the time-triggered ARC) and its targets: >= 5
   distinct front points, one dominating the paper's design beyond the paired intervals, the
   front's hypervolume against the grid front's.

Every wall time includes compilation; one CPU device per core (`jarc.use_cpu_devices`).
"""

import argparse
import json
import math
import pathlib
import subprocess
import sys
import tempfile
import time


ROOT = pathlib.Path(__file__).resolve().parents[1]
PARETO_WEIGHTS = "0,0.03,0.1,0.3,1,3"


def reference_seconds() -> float:
    import jax

    import jarc

    jarc.use_cpu_devices()
    jax.config.update("jax_enable_x64", True)
    import tuning
    from jarc.studies import cylinder

    scenario, gains = tuning.cylinder_scenario("etarc", horizon=30.0)
    plant_and_load = cylinder.default_uncertainty()
    jarc.montecarlo(scenario, plant_and_load, gains, n=256, key=0, progress=False)  # compile
    start = time.perf_counter()
    jarc.montecarlo(scenario, plant_and_load, gains, n=256, key=1, progress=False)
    return time.perf_counter() - start


def run_cli(args, out: pathlib.Path) -> float:
    command = [
        sys.executable,
        "-m",
        "jarc.cli",
        "tune",
        "cylinder",
        *args,
        "--out",
        str(out),
        "--no-progress",
    ]
    start = time.perf_counter()
    done = subprocess.run(command, cwd=ROOT, capture_output=True, text=True)
    wall = time.perf_counter() - start
    print(done.stdout)
    if done.returncode:
        sys.exit(f"jarc tune cylinder failed:\n{done.stderr[-4000:]}")
    return wall


def _interval(p: dict) -> str:
    return f"{p['mean_difference']:+.4g} [{p['mean_ci_low']:+.4g}, {p['mean_ci_high']:+.4g}]"


def _number(value) -> str:
    return "-" if value is None else f"{value:.4g}"


def default_targets(summary: dict, wall: float, unit: float) -> list:
    paper, tuned = summary["baseline"], summary["tuned"]
    paired = summary["paired"]
    l2 = paired["heldout"]["l2sq_mm2_s"]["tuned - paper"]
    rate = paired["heldout"]["transmissions_per_s"]["tuned - paper"]
    unseen = paired["unseen"]["l2sq_mm2_s"]["tuned - paper"]
    drop = paired.get("ratecap250", {}).get("drop_fraction", {}).get("tuned - paper")
    timing = summary["timing"]
    search = sum(v for k, v in timing.items() if k not in ("heldout_s", "total_s"))
    rows = [
        ("held-out int z1^2: tuned - paper, mm^2 s", _interval(l2), l2["mean_ci_high"] < 0),
        (
            "held-out rate: tuned - paper, 1/s",
            _interval(rate),
            tuned["transmissions_per_s_mean"] <= paper["transmissions_per_s_mean"],
        ),
        (
            "RateCap(250) drop fraction: paper / tuned",
            f"{paper['ratecap250_drop_fraction_mean']:.4g} / "
            f"{tuned['ratecap250_drop_fraction_mean']:.4g}"
            + ("" if drop is None else f" (paired {_interval(drop)})"),
            tuned["ratecap250_drop_fraction_mean"] <= paper["ratecap250_drop_fraction_mean"],
        ),
        ("unseen sinusoid int z1^2: tuned - paper", _interval(unseen), unseen["mean_ci_high"] <= 0),
        (
            f"default run wall, s (x the reference {unit:.1f} s)",
            f"{wall:.0f} ({wall / unit:.1f}x): the searches {search:.0f} s (the tuner "
            f"{timing['tuner_s']:.0f} s, each baseline as long), held-out "
            f"{timing['heldout_s']:.0f} s, start-up and files the rest",
            wall <= 600,
        ),
    ]
    for key in ("printed_gamma_l2sq_mm2_s_mean", "printed_gamma_transmissions_per_s_mean"):
        rows.append((f"{key}: paper / tuned", f"{paper[key]:.4g} / {tuned[key]:.4g}", None))
    # the stress sets (sinusoids up to and past the valve's speed, ideal and RateCap(250)): no
    # failure where the paper's design holds; the CVaR beside the paper's
    for prefix, name in (("stress_", "stress"), ("stress_ratecap250_", "stress RateCap(250)")):
        key = f"{prefix}failures_where_paper_holds"
        if key not in tuned:
            continue
        rows.append(
            (
                f"{name}: failed where the paper's design holds (members)",
                f"{tuned[key]} (failure fraction paper {paper[prefix + 'failure_fraction']:.3g}, "
                f"tuned {tuned[prefix + 'failure_fraction']:.3g})",
                tuned[key] == 0,
            )
        )
        rows.append(
            (
                f"{name}: int z1^2 mean / CVaR0.9 / max, paper vs tuned, mm^2 s",
                " vs ".join(
                    " / ".join(
                        _number(d[f"{prefix}l2sq_mm2_s_{s}"]) for s in ("mean", "cvar90", "max")
                    )
                    for d in (paper, tuned)
                ),
                None,
            )
        )
    return rows


def pareto_targets(front: dict, wall: float, unit: float) -> list:
    hv = front["hypervolume"]
    return [
        (
            "distinct front points",
            front["distinct_front_points"],
            front["distinct_front_points"] >= 5,
        ),
        (
            "front points dominating the paper beyond the paired intervals (weights)",
            [front["points"][i]["weight"] for i in front["dominating_the_paper_beyond_intervals"]],
            bool(front["dominating_the_paper_beyond_intervals"]),
        ),
        (
            "hypervolume tuned / grid (mm^2 s x 1/s)",
            f"{hv['tuned']:.4g} / {hv['grid']:.4g} (ratio {hv['tuned_over_grid']:.3g})",
            hv["tuned"] >= hv["grid"],
        ),
        (
            f"--pareto wall, s (x the reference {unit:.1f} s)",
            f"{wall:.0f} ({wall / unit:.1f}x)",
            None,
        ),
    ]


def print_targets(title: str, rows: list) -> None:
    print(f"\n### {title}\n\n| target | measured | met |\n|---|---|---|")
    for name, value, met in rows:
        print(f"| {name} | {value} | {'-' if met is None else ('yes' if met else 'no')} |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pareto", action="store_true", help="also run the front")
    parser.add_argument("--out", default=None, help="keep the runs' files here")
    parser.add_argument(
        "--summary",
        default=None,
        help="only read the targets off this default run's summary.json (no run, no timing)",
    )
    args = parser.parse_args()
    if args.summary:
        summary = json.loads(pathlib.Path(args.summary).read_text())
        wall = summary["timing"]["total_s"]
        print_targets("jarc tune cylinder (default)", default_targets(summary, wall, math.nan))
        return
    base = pathlib.Path(args.out or tempfile.mkdtemp(prefix="bench-tune-cylinder-"))
    unit = reference_seconds()
    print(f"reference: the paper design on 256 held-out members x 30 s: {unit:.2f} s")
    wall = run_cli([], base / "default")
    summary = json.loads((base / "default" / "summary.json").read_text())
    print_targets("jarc tune cylinder (default)", default_targets(summary, wall, unit))
    if args.pareto:
        wall = run_cli(["--pareto", PARETO_WEIGHTS], base / "pareto")
        front = json.loads((base / "pareto" / "pareto.json").read_text())
        print_targets(
            f"jarc tune cylinder --pareto {PARETO_WEIGHTS}", pareto_targets(front, wall, unit)
        )
    print(f"\nfiles in {base}")


if __name__ == "__main__":
    main()
