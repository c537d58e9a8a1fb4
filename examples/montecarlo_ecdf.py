"""A small Monte Carlo robustness run from Python: the LQ + one-state ARC quarter car over the
default uncertainty (true plant +-10-30 %, random ISO 8608 A-C roads at 10-30 m/s, sensor
noise), its failure rate with a Wilson interval, quantiles and CVaR of the force-error std, and
the ECDF of that metric saved to a PNG.

    python examples/montecarlo_ecdf.py [--horizon SECONDS] [--n MEMBERS] [--out FILE.png]
"""

import argparse
import pathlib

import jax


jax.config.update("jax_enable_x64", True)
import jarc  # noqa: E402
from jarc.studies import quarter_car  # noqa: E402


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--horizon", type=float, default=1.0, help="simulated time, s")
    parser.add_argument("--n", type=int, default=64, help="members")
    parser.add_argument("--out", default="out/montecarlo_ecdf.png", help="the ECDF figure")
    args = parser.parse_args(argv)

    scenario, gains = quarter_car.make_scenario("one_state", horizon=args.horizon)
    uncertainty = quarter_car.default_uncertainty()
    result = jarc.montecarlo(
        scenario, uncertainty, gains, n=args.n, key=0, chunk=32, block=16, progress=False
    )
    s = result.summary
    print(f"{args.n} members x {args.horizon:g} s in {result.seconds:.1f} s (compile included)")
    print(
        f"failures {s['failures']}/{s['n']}: {s['failure_fraction']:.3g}, 95% interval "
        f"[{s['failure_ci_low']:.3g}, {s['failure_ci_high']:.3g}]"
    )
    for q in ("p50", "p90", "cvar90", "max"):
        value = s[f"force_error_std_{q}"]
        print(f"force_error_std {q}: " + ("-" if value is None else f"{value:.4g} N"))
    fig, _ = jarc.plots.plot_ecdf(
        {"one-state ARC": {"ok": result.ok, **result.metrics}}, "force_error_std"
    )
    pathlib.Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=110)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
