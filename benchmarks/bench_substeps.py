"""The substeps of the quarter-car study's Monte Carlo scenarios checked against the accuracy
budget (a script, not a test): `jarc.check_substeps` per controller, printing every candidate's
largest share of the sampling error (the metric that sets it) and the choice, against the
study's `CHECKED_SUBSTEPS`.

Usage: `.venv/bin/python benchmarks/bench_substeps.py [--kind one_state] [--candidates 1,2,3,4]
[--members 64] [--reference 40] [--n 10000] [--horizon 3]`.
"""

import argparse
import time

import jax

import jarc
from jarc.studies import quarter_car


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--kind", default="one_state", help="comma-separated controller kinds")
    parser.add_argument("--candidates", default="1,2,3,4,5,6,8,10,12,16,20")
    parser.add_argument("--members", type=int, default=64)
    parser.add_argument("--reference", type=int, default=40)
    parser.add_argument("--n", type=int, default=10000, help="the Monte Carlo size of the budget")
    parser.add_argument("--horizon", type=float, default=3.0, help="s")
    args = parser.parse_args()
    jarc.use_cpu_devices(None)
    jax.config.update("jax_enable_x64", True)
    candidates = [int(c) for c in args.candidates.split(",")]
    u = quarter_car.default_uncertainty()
    for kind in args.kind.split(","):
        scenario, gains = quarter_car.make_scenario(kind, horizon=args.horizon)
        start = time.perf_counter()
        check = jarc.check_substeps(
            scenario,
            u,
            gains,
            n=args.n,
            members=args.members,
            candidates=candidates,
            reference=args.reference,
            key=0,
        )
        period = scenario.controller.sample_period
        print(
            f"{kind} at {1 / period:g} Hz: {args.members} members x {args.horizon:g} s against "
            f"{check.reference} substeps, budget {check.fraction:g} of the sampling error of a "
            f"{args.n}-member mean ({time.perf_counter() - start:.0f} s)"
        )
        for count, result in check.candidates.items():
            shares = {
                m: v["share"] for m, v in result["metrics"].items() if v.get("share") is not None
            }
            worst = max(shares, key=shares.get) if shares else None
            text = f"largest share {shares[worst]:.3f} ({worst})" if worst else "no metric"
            print(
                f"   {count:>3} substeps: {'passes' if result['passes'] else 'fails '}, {text}, "
                f"ok flags changed {result['ok_disagree']}"
            )
        rate = 1.0 / period
        held = quarter_car.CHECKED_SUBSTEPS.get(kind, {})
        study = next((c for r, c in held.items() if abs(r - rate) < 1e-9 * rate), None)
        print(f"   chosen: {check.substeps}; the study's CHECKED_SUBSTEPS: {study}")


if __name__ == "__main__":
    main()
