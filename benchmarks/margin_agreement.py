"""Does the stability margin predict the instability edge? A study, not a timed benchmark.

On a grid of the one-state ARC's designs (p1 x eps) and members of seed 1's default
uncertainty and of its stress set (rough roads, stiff oil, a slow valve), the margins of
`jarc.stability.Margins` on the 1 s training horizon are compared with what a 3 s rollout of
the same member does: fail (diverge) or saturate the valve current more than 1 % of the time.
Printed: per predictor (the smooth margin above a limit, the spectral radius above 1 at any
operating point) the agreement, the misses and the false alarms, and for the smooth margin the
limit that agrees best; written as JSON.

    python benchmarks/margin_agreement.py [--members 32] [--stress 16] [--out margin.json]
"""

import argparse
import dataclasses
import json
import time

import jax
import numpy as np


jax.config.update("jax_enable_x64", True)
import jarc  # noqa: E402
import tuning  # noqa: E402
from jarc.studies import quarter_car  # noqa: E402


P1 = (100.0, 200.0, 400.0, 700.0, 1000.0, 1400.0, 2000.0)
EPS = (3e3, 3e4, 3e5, 1e6)
SATURATION_LIMIT = 0.01


def run(scenario, uncertainty, gains, n, key):
    return jarc.montecarlo(scenario, uncertainty, gains, n=n, key=key, progress=False, chunk=256)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--members", type=int, default=32, help="default-uncertainty members")
    parser.add_argument("--stress", type=int, default=16, help="stress-set members")
    parser.add_argument("--every", type=int, default=50, help="samples between operating points")
    parser.add_argument("--out", default=None, help="JSON file")
    args = parser.parse_args()
    began = time.perf_counter()
    short, paper = quarter_car.make_scenario("one_state", horizon=1.0)
    long, _ = quarter_car.make_scenario("one_state", horizon=3.0)
    short = dataclasses.replace(short, margins=jarc.stability.Margins(every=args.every))
    worlds = {
        "default": (quarter_car.default_uncertainty(), args.members),
        "stress": (tuning.quarter_car_stress_uncertainty(), args.stress),
    }
    rows = []
    for p1 in P1:
        for eps in EPS:
            gains = dataclasses.replace(paper, p1=p1, eps11=eps, eps12=eps)
            for world, (uncertainty, n) in worlds.items():
                key = jax.random.key(11 if world == "default" else 12)
                margins = run(short, uncertainty, gains, n, key)
                outcome = run(long, uncertainty, gains, n, key)
                for i in range(n):
                    rows.append(
                        {
                            "p1": p1,
                            "eps": eps,
                            "world": world,
                            "member": i,
                            "margin": float(margins.metrics["stability_margin"][i]),
                            "radius": float(margins.metrics["spectral_radius_max"][i]),
                            "unstable_fraction": float(margins.metrics["unstable_fraction"][i]),
                            "short_ok": bool(margins.ok[i]),
                            "failed": not bool(outcome.ok[i]),
                            "saturation": float(
                                np.nan_to_num(
                                    outcome.metrics["current_saturation_fraction"][i], nan=1.0
                                )
                            ),
                        }
                    )
            print(f"p1 {p1:g}, eps {eps:g}: done ({time.perf_counter() - began:.0f} s)", flush=True)
    bad = np.array([r["failed"] or r["saturation"] > SATURATION_LIMIT for r in rows])
    margin = np.array([r["margin"] if r["short_ok"] else np.inf for r in rows])
    radius = np.array([r["radius"] if r["short_ok"] else np.inf for r in rows])

    def score(predicted):
        return {
            "agreement": float(np.mean(predicted == bad)),
            "missed": int(np.sum(bad & ~predicted)),
            "false_alarms": int(np.sum(~bad & predicted)),
        }

    limits = np.linspace(np.nanmin(margin[np.isfinite(margin)]), 20.0, 200)
    sweep = [(float(limit), score(margin > limit)) for limit in limits]
    best_limit, best = max(sweep, key=lambda item: item[1]["agreement"])
    summary = {
        "members": len(rows),
        "bad": int(bad.sum()),
        "bad_fraction": float(bad.mean()),
        "margin_best_limit": best_limit,
        "margin_at_best_limit": best,
        "margin_at_tuning_limit": score(margin > tuning.STABILITY_MARGIN_LIMIT),
        "tuning_limit": tuning.STABILITY_MARGIN_LIMIT,
        "radius_above_1": score(radius > 1.0),
        "always_stable": score(np.zeros_like(bad)),
        "seconds": time.perf_counter() - began,
    }
    by_world = {}
    for world in worlds:
        pick = np.array([r["world"] == world for r in rows])
        by_world[world] = {
            "bad": int(bad[pick].sum()),
            "members": int(pick.sum()),
            "margin": {
                k: v
                for k, v in zip(
                    ("agreement", "missed", "false_alarms"),
                    (
                        float(np.mean((margin[pick] > tuning.STABILITY_MARGIN_LIMIT) == bad[pick])),
                        int(np.sum(bad[pick] & ~(margin[pick] > tuning.STABILITY_MARGIN_LIMIT))),
                        int(np.sum(~bad[pick] & (margin[pick] > tuning.STABILITY_MARGIN_LIMIT))),
                    ),
                )
            },
        }
    summary["by_world"] = by_world
    print(json.dumps(summary, indent=2))
    print("design (p1, eps): bad members / members, median margin")
    for p1 in P1:
        cells = []
        for eps in EPS:
            pick = np.array([r["p1"] == p1 and r["eps"] == eps for r in rows])
            cells.append(
                f"{int(bad[pick].sum()):2d}/{int(pick.sum())} {np.median(margin[pick]):6.2f}"
            )
        print(f"p1 {p1:6g}: " + " | ".join(cells))
    if args.out:
        with open(args.out, "w") as f:
            json.dump({"summary": summary, "rows": rows}, f, indent=1)


if __name__ == "__main__":
    main()
