"""How far a Monte Carlo member's metrics move with the device count: the same members on 1 and
on 2 CPU devices (`jarc.use_cpu_devices`, one fresh process each), per metric the members that
agree bit for bit and the largest relative difference. The README's determinism paragraph
quotes this script's numbers.

Run: `python benchmarks/devices_agreement.py [--quarter-car N] [--cylinder N] [--horizon S]`.
"""

import argparse
import json
import subprocess
import sys

import numpy as np


MEMBERS = """
import json, sys
import jax
import jarc

jarc.use_cpu_devices(int(sys.argv[1]))
jax.config.update("jax_enable_x64", True)
from jarc.studies import cylinder, quarter_car

n_qc, n_cyl, horizon = int(sys.argv[2]), int(sys.argv[3]), float(sys.argv[4])
out = {}
for name, study, kind, n in (("quarter car", quarter_car, "one_state", n_qc),
                             ("cylinder", cylinder, "etarc", n_cyl)):
    scenario, gains = study.make_scenario(kind, horizon=horizon)
    r = jarc.montecarlo(scenario, study.default_uncertainty(), gains, n=n, key=3, chunk=n,
                        block=8, progress=False)
    out[name] = {k: v.tolist() for k, v in r.metrics.items()}
print(json.dumps(out))
"""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quarter-car", type=int, default=64, help="members")
    parser.add_argument("--cylinder", type=int, default=32, help="members")
    parser.add_argument("--horizon", type=float, default=0.5, help="s")
    args = parser.parse_args()
    runs = {}
    for devices in (1, 2):
        done = subprocess.run(
            [sys.executable, "-c", MEMBERS, str(devices), str(args.quarter_car)]
            + [str(args.cylinder), str(args.horizon)],
            capture_output=True,
            text=True,
            check=True,
        )
        runs[devices] = json.loads(done.stdout.strip().splitlines()[-1])
    print(f"1 against 2 CPU devices, {args.horizon:g} s per member")
    for system, metrics in runs[1].items():
        for name, values in metrics.items():
            a = np.asarray(values, dtype=float)
            b = np.asarray(runs[2][system][name], dtype=float)
            relative = np.abs(a - b) / np.maximum(np.abs(a), np.finfo(float).tiny)
            print(
                f"{system:>11} {name:<28} bit-identical {int(np.sum(a == b)):>3}/{a.size:<3} "
                f"max relative difference {np.nanmax(relative):.2g}"
            )


if __name__ == "__main__":
    main()
