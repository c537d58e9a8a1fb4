"""`jarc reproduce seed1`: run the seed 1 study, write figures, `report.md` and `metrics.json`."""

import dataclasses
import json
import pathlib
import time

import jax

from jarc.plots import plot_force_tracking

from .._report import format_value, jsonable, write_report
from ._calibration import CALIBRATION_CHOICES, calibration_table
from ._claims import (
    claim_cancellation_smoother,
    claim_epsilon_adaptation,
    claim_large_input_instability,
    claim_two_state_smoother,
)
from ._figures import _plot_adaptation, _plot_lyapunov, _save, plot_sampling_study
from ._measures import scenario_metrics
from ._sampling import DEFAULT_SAMPLE_RATES, claim_sampling_order, sampling_study
from ._scenarios import run_scenario, scenarios
from ._setup import QuarterCarSetup


CLAIM_KEYS = (
    "two_state_less_high_frequency",
    "cancellation_reduces_high_frequency",
    "large_input_one_state_unstable",
    "epsilon_adaptation",
    "sampling_frequency_order",
)

_FIGURE_TEXT = {
    "fig7": "one-state ARC tracks F_d with visible high-frequency content in F_a",
    "fig8": "two-state ARC: smoother force, less high-frequency content than Fig. 7",
    "fig9": "cancellation: tracking slightly better than Fig. 7, high-frequency content greatly reduced",
    "fig10": "large road, with cancellation: stable",
    "fig10_no_cancellation": "large road, no cancellation: unstable at about 0.25 s",
    "fig12": "eps adaptation (1 kHz): stable; last-1 s error std 26.2 N",
    "fig12_no_adaptation": "constant eps = 15000 (1 kHz): unstable at about 0.25 s",
    "fig15": "constant eps = 60000: stable but worse, last-1 s error std 35.7 N",
}


def quick_setup() -> QuarterCarSetup:
    """The `--quick` calibration: defaults with horizons shortened to 0.4x (smoke run)."""
    return QuarterCarSetup().shortened(0.4)


def _write_report(out, setup, metrics, claims, calibration, study, timings, figures, quick):
    lines = [
        "# jarc reproduction of seed 1 (Chantranuwathana & Peng)",
        "",
        f"Mode: {'quick (smoke run, shortened horizons)' if quick else 'full'}. "
        "Numbers are jarc's; the paper's are beside them. Claim definitions are in "
        "`jarc/studies/quarter_car/_claims.py` and `_sampling.py` (each `claim_*` docstring).",
        "",
        "## Claims",
        "",
        "| claim | holds | jarc measured | paper |",
        "|---|---|---|---|",
    ]
    for name, c in claims.items():
        lines.append(
            f"| {name} | {c['holds']} | {format_value(c['measured'])} | {format_value(c['paper'])} |"
        )
    lines += ["", "## Figures", "", "| figure | paper states | jarc measured |", "|---|---|---|"]
    for name, m in metrics.items():
        keys = (
            "force_error_std",
            "force_error_std_final",
            "high_frequency_rms",
            "band_70_150_rms",
            "indicator_max",
            "instability_onset",
            "epsilon_max",
            "epsilon_final",
            "max_current_mA",
        )
        shown = {k: m[k] for k in keys if k in m}
        lines.append(f"| {name} | {_FIGURE_TEXT.get(name, '')} | {format_value(shown)} |")
    lines += [
        "",
        "Figs. 4-6: contours of the rebuilt Eq. (4.5), `fig04_06_lyapunov.png` "
        "(paper: the V̇ < 0 region is unbounded and narrows with |z2|; 10 N vs 20 N design).",
        "",
        "## Fig. 16",
        "",
        f"Sweep {list(study.sample_rates)} Hz, {study.num_candidates} candidates per point, "
        f"horizon {study.horizon} s (stats over t >= {study.settle} s), Ind < "
        f"{study.indicator_limit} N.",
        "",
        "| controller | best std per rate (N) | feasible designs per rate |",
        "|---|---|---|",
    ]
    for kind in study.kinds:
        lines.append(f"| {kind} | {format_value(study.best_std[kind])} | {study.feasible[kind]} |")
    lines += [
        "",
        "## Calibration",
        "",
        "| choice | paper | jarc default | why |",
        "|---|---|---|---|",
    ]
    lines += [f"| {a} | {b} | {c} | {d} |" for a, b, c, d in CALIBRATION_CHOICES]
    lines += [
        "",
        f"Evidence: one-state ARC, {setup.sample_rate:g} Hz, 1 s runs (std over the last 0.5 s), "
        "one knob changed per row (batched with `vmap`). The paper's magnitudes are 26.2 N / "
        "35.7 N (Figs. 12/15).",
        "",
        "| knob | value | std e1 (N) | mean Ind (N) | max Ind (N) | max i_sv (mA) | max F_d (N) | ok |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in calibration:
        lines.append(
            f"| {r['knob']} | {r['value']} | {r['std_N']:.1f} | {r['indicator_mean_N']:.2f} | "
            f"{r['indicator_max_N']:.1f} | {r['max_current_mA']:.1f} | "
            f"{r['force_demand_max_N']:.0f} | {bool(r['ok'])} |"
        )
    write_report(out / "report.md", lines, timings, figures)


def reproduce(
    out_dir, *, quick: bool = False, setup: QuarterCarSetup | None = None, key=None, verbose=True
) -> dict:
    """Run the whole seed 1 study and write `out_dir/report.md`, `out_dir/metrics.json` and the
    PNG figures (Figs. 4-6, 7, 8, 9, 10, 12-15, 16). `quick=True` shortens every horizon
    (`quick_setup`) and runs Fig. 16 on 3 rates x 8 candidates over 0.25 s (a smoke run).

    Parts (timed, printed): calibration batch, scenarios (Figs. 7-15), Lyapunov (Figs. 4-6),
    sampling study (Fig. 16), report. **Returns:** the `metrics.json` payload.
    """
    out = pathlib.Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    setup = (quick_setup() if quick else QuarterCarSetup()) if setup is None else setup
    key = jax.random.key(0) if key is None else key
    timings, figures = {}, []

    def tick(name, start):
        timings[name] = time.perf_counter() - start
        if verbose:
            print(f"[seed1] {name}: {timings[name]:.1f} s", flush=True)

    start = time.perf_counter()
    calibration = calibration_table(
        setup, key, horizon=0.4 if quick else 1.0, settle=0.2 if quick else 0.5
    )
    tick("calibration", start)

    start = time.perf_counter()
    metrics, rollouts = {}, {}
    for name, scenario in scenarios(setup).items():
        rollouts[name] = run_scenario(scenario, setup, key)
        metrics[name] = scenario_metrics(rollouts[name], setup)
    tick("scenarios (Figs. 7-15)", start)

    start = time.perf_counter()
    figures.append(_plot_lyapunov(out))
    tick("lyapunov (Figs. 4-6)", start)

    start = time.perf_counter()
    if quick:
        study = sampling_study(
            setup,
            sample_rates=(400.0, 1000.0, 2000.0),
            num_candidates=8,
            horizon=0.25,
            settle=0.125,
            key=key,
        )
    else:
        study = sampling_study(setup, sample_rates=DEFAULT_SAMPLE_RATES, num_candidates=64, key=key)
    tick("sampling study (Fig. 16)", start)

    start = time.perf_counter()
    claims = {
        "two_state_less_high_frequency": claim_two_state_smoother(setup, key, metrics),
        "cancellation_reduces_high_frequency": claim_cancellation_smoother(setup, key, metrics),
        "large_input_one_state_unstable": claim_large_input_instability(setup, key, metrics),
        "epsilon_adaptation": claim_epsilon_adaptation(setup, key, metrics),
        "sampling_frequency_order": claim_sampling_order(study),
    }
    titles = {
        "fig7": "Fig. 7: one-state ARC",
        "fig8": "Fig. 8: two-state ARC",
        "fig9": "Fig. 9: one-state + cancellation",
        "fig10": "Fig. 10: large road, cancellation",
        "fig10_no_cancellation": "Fig. 10 (companion): large road, no cancellation",
        "fig12": "Fig. 12: eps adaptation",
        "fig12_no_adaptation": "constant eps = 15000",
        "fig15": "Fig. 15: constant eps = 60000",
    }
    for name, rollout in rollouts.items():
        fig, _ = plot_force_tracking(rollout, title=titles.get(name, name))
        _save(fig, out / f"{name}.png")
        figures.append(f"{name}.png")
    _plot_adaptation(rollouts["fig12"], out)
    figures.append("fig13_14_indicator_epsilon.png")
    fig, _ = plot_sampling_study(study)
    _save(fig, out / "fig16_sampling.png")
    figures.append("fig16_sampling.png")
    tick("figures and report", start)
    timings["total"] = sum(timings.values())

    payload = {
        "mode": "quick" if quick else "full",
        "setup": dataclasses.asdict(setup),
        "claims": claims,
        "figures": metrics,
        "sampling_study": {
            "sample_rates_Hz": list(study.sample_rates),
            "num_candidates": study.num_candidates,
            "horizon_s": study.horizon,
            "best_std_N": study.best_std,
            "best_design": study.best_design,
            "feasible": study.feasible,
            "seconds": study.seconds,
        },
        "calibration": calibration,
        "timings_s": timings,
    }
    _write_report(out, setup, metrics, claims, calibration, study, timings, figures, quick)
    (out / "metrics.json").write_text(json.dumps(jsonable(payload), indent=2))
    if verbose:
        for name, c in claims.items():
            print(f"[seed1] claim {name}: holds={c['holds']}")
        print(f"[seed1] wrote {out / 'report.md'} and {out / 'metrics.json'}")
    return payload
