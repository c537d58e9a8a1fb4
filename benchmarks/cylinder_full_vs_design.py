"""The cylinder's whole ARC design against the best k/sigma/m-only design, held out and paired
(a measurement, not a test).

Two runs of `jarc tune cylinder` with the same seed, so with the same training, validation and
held-out members: `--space design` (k1, K2, K3, sigma, m) and `--space full` (also w2 and the 7
adaptation rates Gamma[0]..Gamma[6]: 13 gains), each with the stress set in training and its
default budgets (the paper design's rate on the training draws and on Exp. 2's S-curve). The
full run also races CMA-ES at its wall time (`--full-baselines`, default `cma`). Read off both
runs' `samples.npz` (every held-out member of every design):

- the held-out int z1^2 (`l2sq_mm2_s`), full - design: mean and CVaR(0.9) with paired
  bootstrap intervals (`tuning.paired_difference`), on every held-out set;
- the rate (`transmissions_per_s`), full - design, paired (the target: no higher);
- on the two stress sets, the members each tuned design fails where the paper's holds (the
  target: none for the full design);
- the full run's race against CMA-ES (from its `summary.json`): the time the tuner takes to
  reach CMA-ES's final validation loss, over CMA-ES's wall time (the target for 12 or more
  parameters: at most 1/3), and the held-out paired CVaR, tuned - CMA-ES.

Usage: `.venv/bin/python benchmarks/cylinder_full_vs_design.py [--out DIR] [--seed 0]
[--reuse]` (`--reuse`: read finished runs in DIR/design and DIR/full instead of running them);
about 25 minutes on 2 cores.
"""

import argparse
import json
import pathlib
import subprocess
import sys
import time

import numpy as np
from anytime_seeds import measure


def run(space: str, out: pathlib.Path, args, baselines: str) -> float:
    command = [
        sys.executable,
        "-m",
        "jarc",
        "tune",
        "cylinder",
        "--space",
        space,
        "--seed",
        str(args.seed),
        "--baselines",
        baselines,
        "--out",
        str(out),
        "--overwrite",
        "--no-progress",
    ]
    began = time.perf_counter()
    subprocess.run(command, check=True)
    return time.perf_counter() - began


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default="out/cylinder_full_vs_design")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--full-baselines", default="cma")
    parser.add_argument("--reuse", action="store_true")
    args = parser.parse_args()
    import tuning

    root = pathlib.Path(args.out)
    seconds = {}
    if not args.reuse:
        seconds["design"] = run("design", root / "design", args, "none")
        seconds["full"] = run("full", root / "full", args, args.full_baselines)
    design = np.load(root / "design" / "samples.npz")
    full = np.load(root / "full" / "samples.npz")
    sets = sorted(
        {k.split("/")[1] for k in full.files if k.startswith("tuned/") and k.endswith("/ok")}
        - {"ok"}
    )
    report = {"seed": args.seed, "seconds": seconds, "sets": {}}
    for name in [""] + sets:
        prefix = "" if not name else f"{name}/"
        label = name or "heldout"
        a_ok = full[f"tuned/{prefix}ok"]
        b_ok = design[f"tuned/{prefix}ok"]
        row = {
            "l2sq_full_minus_design": tuning.paired_difference(
                full[f"tuned/{prefix}metric/l2sq_mm2_s"],
                design[f"tuned/{prefix}metric/l2sq_mm2_s"],
                a_ok,
                b_ok,
                seed=args.seed,
            ),
            "rate_full_minus_design": tuning.paired_difference(
                full[f"tuned/{prefix}metric/transmissions_per_s"],
                design[f"tuned/{prefix}metric/transmissions_per_s"],
                a_ok,
                b_ok,
                seed=args.seed,
            ),
            "l2sq_mean": {
                "full": float(np.mean(full[f"tuned/{prefix}metric/l2sq_mm2_s"][a_ok])),
                "design": float(np.mean(design[f"tuned/{prefix}metric/l2sq_mm2_s"][b_ok])),
                "paper": float(
                    np.mean(
                        full[f"baseline/{prefix}metric/l2sq_mm2_s"][full[f"baseline/{prefix}ok"]]
                    )
                ),
            },
        }
        if name.startswith("stress"):
            paper_ok = full[f"baseline/{prefix}ok"]
            row["failures_where_paper_holds"] = {
                "full": int(np.sum(~a_ok & paper_ok)),
                "design": int(np.sum(~b_ok & paper_ok)),
            }
        report["sets"][label] = row
    summary = json.loads((root / "full" / "summary.json").read_text())
    report["full_summary_timing"] = summary.get("timing")
    if "cma" in summary.get("anytime", {}):
        race = measure(summary["anytime"])
        reach = race["searches"]["tuned"]["time_to_target_s"]
        race["tuned_time_to_target_over_budget"] = (
            None if reach is None else reach / race["tuner_seconds"]
        )
        race["heldout_paired_tuned_minus_cma"] = summary["paired"]["heldout"]["l2sq_mm2_s"][
            "tuned - cma"
        ]
        report["race_full_vs_cma"] = race
        p = race["heldout_paired_tuned_minus_cma"]
        print(
            f"full space vs CMA-ES: target {race['target']:.4g}, tuner at "
            f"{race['searches']['tuned']['at_equal_time']:.4g} after {race['tuner_seconds']:.0f} s"
            + ("" if reach is None else f", reached at {reach:.0f} s")
            + f"; held out tuned - CMA-ES CVaR {p['cvar_difference']:+.4g} "
            f"[{p['cvar_ci_low']:+.4g}, {p['cvar_ci_high']:+.4g}] mm^2 s"
        )
    for label, row in report["sets"].items():
        d, r = row["l2sq_full_minus_design"], row["rate_full_minus_design"]
        print(
            f"{label}: int z1^2 full - design mean {d['mean_difference']:+.4g} "
            f"[{d['mean_ci_low']:+.4g}, {d['mean_ci_high']:+.4g}], CVaR "
            f"{d['cvar_difference']:+.4g} [{d['cvar_ci_low']:+.4g}, {d['cvar_ci_high']:+.4g}] "
            f"mm^2 s; rate {r['mean_difference']:+.4g} [{r['mean_ci_low']:+.4g}, "
            f"{r['mean_ci_high']:+.4g}] 1/s; means {row['l2sq_mean']}"
            + (
                f"; failed where paper holds {row['failures_where_paper_holds']}"
                if "failures_where_paper_holds" in row
                else ""
            )
        )
    (root / "full_vs_design.json").write_text(json.dumps(report, indent=1, default=float))


if __name__ == "__main__":
    main()
