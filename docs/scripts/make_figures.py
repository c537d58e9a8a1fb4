"""The figures the documentation shows, made by the library's public API.

    python docs/scripts/make_figures.py [--only tour,montecarlo,seed1,seed2,scaling]
        [--work DIR] [--reproduced]

Writes small PNGs into `docs/figures/` (low dpi, a 128-colour palette), each named in
`FIGURES` with the page that shows it. `tour` draws the getting-started rollout,
`montecarlo` runs 512 quarter-car members x 3 s over the default uncertainty and draws two of its
figures, `seed1` and `seed2` run `jarc.studies.quarter_car.reproduce` and
`jarc.studies.cylinder.reproduce` into `--work` (their report and metrics stay there) and shrink
the figures the reproduction pages show (`--reproduced`: take them from an earlier `jarc
reproduce seed1 --out DIR/seed1` and `jarc reproduce seed2 --out DIR/seed2`, `DIR` the
`--work` directory, instead of running the studies again; their numbers are the reproduction
pages' tables); `scaling` draws the tuning guide's scaling study from its table
(`docs/figures/scaling_study.json`, written by `benchmarks/scaling_study.py`, whose figure
function it uses; the study itself runs 52 minutes and is not run here). About 12 minutes on 2
cores, most of it seed 1's
Fig. 16 search; CI does not run it (`tests/test_docs.py` checks that every figure a page shows
is one of `FIGURES`, and that the file is there).
"""

import argparse
import pathlib
import tempfile


FIGURES_DIR = pathlib.Path(__file__).resolve().parents[1] / "figures"

#: file in docs/figures -> (section, what it shows; the page that shows it)
FIGURES = {
    "tour_force_tracking.png": ("tour", "the tour's rollout; getting-started.md"),
    "mc_ecdf.png": ("montecarlo", "ECDF of the force-error std; guides/montecarlo.md"),
    "mc_vs_parameters.png": ("montecarlo", "the metric against each draw; guides/montecarlo.md"),
    "seed1_fig04_06_lyapunov.png": ("seed1", "Figs. 4-6; reproductions/quarter_car.md"),
    "seed1_fig7.png": ("seed1", "Fig. 7; reproductions/quarter_car.md"),
    "seed1_fig8.png": ("seed1", "Fig. 8; reproductions/quarter_car.md"),
    "seed1_fig9.png": ("seed1", "Fig. 9; reproductions/quarter_car.md"),
    "seed1_fig10.png": ("seed1", "Fig. 10; reproductions/quarter_car.md"),
    "seed1_fig10_no_cancellation.png": ("seed1", "Fig. 10; reproductions/quarter_car.md"),
    "seed1_fig12.png": ("seed1", "Fig. 12; reproductions/quarter_car.md"),
    "seed1_fig13_14_indicator_epsilon.png": ("seed1", "Figs. 13-14; reproductions/quarter_car.md"),
    "seed1_fig15.png": ("seed1", "Fig. 15; reproductions/quarter_car.md"),
    "seed1_fig16_sampling.png": ("seed1", "Fig. 16; reproductions/quarter_car.md"),
    "seed2_fig04_exp1_tracking.png": ("seed2", "Exp. 1, Fig. 4; reproductions/cylinder.md"),
    "seed2_fig05_exp1_phases.png": ("seed2", "Exp. 1, Fig. 5; reproductions/cylinder.md"),
    "seed2_fig06_exp2_tracking.png": ("seed2", "Exp. 2, Fig. 6; reproductions/cylinder.md"),
    "seed2_fig07_exp2_update_frequency.png": ("seed2", "Exp. 2, Fig. 7; reproductions/cylinder.md"),
    "seed2_fig10_theta_hat.png": ("seed2", "the estimates; reproductions/cylinder.md"),
    "seed2_inter_event_times.png": ("seed2", "the Zeno check; reproductions/cylinder.md"),
    "scaling_study.png": ("scaling", "the tuners against the parameters; guides/tuning.md"),
}
SECTIONS = ("tour", "montecarlo", "seed1", "seed2", "scaling")
DPI = 60  # the figures the library draws directly
SCALE = 0.5  # the reproductions' figures (saved at 110 dpi by the studies)


def shrink(source: pathlib.Path, name: str, scale: float = SCALE) -> None:
    """Scale `source` by `scale` and store it as a palette PNG `docs/figures/<name>`."""
    from PIL import Image

    image = Image.open(source).convert("RGB")
    size = (round(image.width * scale), round(image.height * scale))
    small = image.resize(size, Image.LANCZOS).quantize(colors=128)
    small.save(FIGURES_DIR / name, optimize=True)
    print(f"wrote docs/figures/{name} ({(FIGURES_DIR / name).stat().st_size // 1024} kB)")


def save(fig, name: str) -> None:
    """Save a figure the library returned, at `DPI`, as a palette PNG."""
    import matplotlib.pyplot as plt

    with tempfile.TemporaryDirectory() as tmp:
        path = pathlib.Path(tmp) / name
        fig.savefig(path, dpi=DPI)
        plt.close(fig)
        shrink(path, name, scale=1.0)


def tour(work: pathlib.Path) -> None:
    """The getting-started tour's rollout, 1.5 s of the paper's sine road."""
    import jax

    import jarc
    import jarc.plots

    plant = jarc.QuarterCar()
    controller = jarc.OneStateARC.from_plant(plant)
    road = jarc.SineRoad(amplitude=0.01, frequency=5.0)
    rollout = jarc.simulate(
        plant, controller, controller.default_gains(), road, horizon=1.5, key=jax.random.key(0)
    )
    fig, _ = jarc.plots.plot_force_tracking(rollout, "one-state ARC, paper's gains, sine road")
    save(fig, "tour_force_tracking.png")


def montecarlo(work: pathlib.Path) -> None:
    """512 members x 3 s of the one-state ARC over seed 1's default uncertainty."""
    import jarc
    import jarc.plots
    from jarc.studies import quarter_car

    scenario, gains = quarter_car.make_scenario("one_state", horizon=3.0)
    result = jarc.montecarlo(
        scenario, quarter_car.default_uncertainty(), gains, n=512, key=0, progress=False
    )
    metric = "force_error_std"
    fig, _ = jarc.plots.plot_ecdf({"one-state ARC": {"ok": result.ok, **result.metrics}}, metric)
    save(fig, "mc_ecdf.png")
    fig, _ = jarc.plots.plot_metric_vs_parameters(
        result.metrics[metric], result.ok, result.draws, metric
    )
    save(fig, "mc_vs_parameters.png")
    s = result.summary
    print(
        f"montecarlo: {s['failures']} of {s['n']} failed; {metric} p50 {s[f'{metric}_p50']:.4g}"
        f" N, CVaR0.9 {s[f'{metric}_cvar90']:.4g} N; {result.seconds:.0f} s"
    )


def _reproduced(study, out: pathlib.Path, section: str, run: bool) -> None:
    if run:
        study.reproduce(out)
    for name, (where, _) in FIGURES.items():
        if where != section:
            continue
        stem = name.removeprefix(f"{section}_")
        matches = sorted(out.glob(stem)) or sorted(out.glob(stem.replace(".png", "*.png")))
        if not matches:
            raise FileNotFoundError(f"{section}: the reproduction wrote no {stem} in {out}")
        shrink(matches[0], name)


def seed1(work: pathlib.Path, run: bool = True) -> None:
    from jarc.studies import quarter_car

    _reproduced(quarter_car, work / "seed1", "seed1", run)


def seed2(work: pathlib.Path, run: bool = True) -> None:
    from jarc.studies import cylinder

    _reproduced(cylinder, work / "seed2", "seed2", run)


def scaling(work: pathlib.Path) -> None:
    """The scaling study's figure, from the table in `docs/figures/scaling_study.json`."""
    import importlib.util
    import json
    import sys

    benchmarks = FIGURES_DIR.parents[1] / "benchmarks"
    sys.path.insert(0, str(benchmarks))  # the study imports its sibling anytime_seeds
    spec = importlib.util.spec_from_file_location("scaling_study", benchmarks / "scaling_study.py")
    study = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(study)
    record = json.loads((FIGURES_DIR / "scaling_study.json").read_text())
    drawn = work / "scaling_study.png"
    study.draw(record, str(drawn))
    shrink(drawn, "scaling_study.png", scale=1.0)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", default=",".join(SECTIONS), help="comma-separated sections")
    parser.add_argument("--work", default="out/docs-figures", help="where the runs write")
    parser.add_argument(
        "--reproduced",
        action="store_true",
        help="seed1 / seed2: shrink the figures of earlier reproductions in --work/seed1 and "
        "--work/seed2 instead of running them",
    )
    args = parser.parse_args(argv)
    sections = [s for s in args.only.split(",") if s]
    unknown = sorted(set(sections) - set(SECTIONS))
    if unknown:
        parser.error(f"--only: unknown sections {unknown}; choose from {', '.join(SECTIONS)}")

    import jax

    jax.config.update("jax_enable_x64", True)
    import matplotlib

    matplotlib.use("Agg")
    work = pathlib.Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    FIGURES_DIR.mkdir(exist_ok=True)
    runs = {
        "tour": lambda: tour(work),
        "montecarlo": lambda: montecarlo(work),
        "seed1": lambda: seed1(work, run=not args.reproduced),
        "seed2": lambda: seed2(work, run=not args.reproduced),
        "scaling": lambda: scaling(work),
    }
    for section in sections:
        runs[section]()
    if "seed1" in sections or "seed2" in sections:
        print(f"the reproductions' reports and metrics are in {work}")


if __name__ == "__main__":
    main()
