"""Time each part of `jarc reproduce seed1` (a script, not a test).

Usage: `.venv/bin/python benchmarks/bench_reproduce_seed1.py [--quick] [--out DIR]`.
Prints the time of every part (calibration batch, Figs. 7-15 scenarios, Figs. 4-6, the Fig. 16
search, figures and report) and the total.
"""

import argparse
import tempfile
import time

import jax


jax.config.update("jax_enable_x64", True)

from jarc.studies import quarter_car  # noqa: E402


def main():
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--out", default=None)
    args = parser.parse_args()
    out = args.out or tempfile.mkdtemp(prefix="jarc_seed1_")
    start = time.perf_counter()
    payload = quarter_car.reproduce(out, quick=args.quick, verbose=False)
    wall = time.perf_counter() - start
    print(f"jarc reproduce seed1 ({'quick' if args.quick else 'full'}) -> {out}")
    for part, seconds in payload["timings_s"].items():
        print(f"  {part:<28s} {seconds:8.1f} s")
    for kind, seconds in payload["sampling_study"]["seconds"].items():
        print(f"    Fig. 16 {kind:<19s} {seconds:8.1f} s")
    print(f"  {'wall (incl. import/jit)':<28s} {wall:8.1f} s")


if __name__ == "__main__":
    main()
