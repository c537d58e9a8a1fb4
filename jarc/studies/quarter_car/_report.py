"""`jarc reproduce seed1`: run the seed 1 study, write figures, `report.md` and `metrics.json`."""

import dataclasses
import json
import math
import pathlib
import time

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from jarc import (
    ARCGains,
    FixedStep,
    SineRoad,
    batch_map,
    force_error_std,
    instability_indicator,
    masked_mean,
    plot_force_tracking,
    plot_lyapunov_rate,
    simulate,
)

from .._report import format_value, jsonable, write_report
from ._study import (
    DEFAULT_SAMPLE_RATES,
    QuarterCarSetup,
    SamplingStudy,
    claim_cancellation_smoother,
    claim_epsilon_adaptation,
    claim_large_input_instability,
    claim_sampling_order,
    claim_two_state_smoother,
    make_controller,
    make_plant,
    make_sensor,
    run_scenario,
    sampling_study,
    scenario_metrics,
    scenarios,
)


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


# --- calibration evidence --------------------------------------------------------------------


def calibration_table(setup: QuarterCarSetup, key, horizon: float = 1.0, settle: float = 0.5):
    """One batched (`jarc.batch_map`) run of the one-state ARC at `setup.sample_rate` over the
    calibration knobs (road amplitude, eps, k1/k3 mismatch, noise, F_d' corner, valve time
    constant), common random numbers from `key`; each row changes one knob from `setup`.
    **Returns:** list of dicts (knob, value, metrics)."""
    rows = []

    def add(knob, value, **changes):
        rows.append((knob, value, dataclasses.replace(setup, **changes)))

    for amp in (0.001, 0.00254, 0.005, 0.01, 0.02, 0.03, 0.1):
        for eps in (setup.eps_design, setup.eps_conservative):
            add(f"road amplitude (eps={eps:.0f})", amp, road_amplitude=amp, eps_design=eps)
    add("k1/k3 factors exact", "1.0/1.0", k1_factor=1.0, k3_factor=1.0)
    add("noise off", 0.0, noise_scale=0.0)
    add("F_d' corner", 15.0, filter_frequency=15.0)
    add("F_d' corner", 60.0, filter_frequency=60.0)
    add("valve time constant", 0.0046 / 3, valve_time_constant=0.0046 / 3)
    add("bulk modulus", 4.4e8, bulk_modulus=4.4e8)

    fields = ("road_amplitude", "eps_design", "k1_factor", "k3_factor", "noise_scale")
    fields += ("filter_frequency", "valve_time_constant", "bulk_modulus")
    batch = {f: jnp.array([float(getattr(s, f)) for _, _, s in rows]) for f in fields}
    rate = setup.sample_rate
    controller0 = make_controller("one_state", setup, rate)
    sensor0 = make_sensor(dataclasses.replace(setup, noise_scale=1.0))
    substeps = max(1, math.ceil((1.0 / rate) / setup.substep - 1e-9))

    def one(key, p):
        plant = eqx.tree_at(
            lambda q: (q.servo_valve_time_constant, q.bulk_modulus),
            make_plant(setup),
            (p["valve_time_constant"], p["bulk_modulus"]),
        )
        model = eqx.tree_at(
            lambda m: (m.k1, m.k3, m.theta1_min, m.theta1_max),
            controller0.model,
            (
                p["k1_factor"] * plant.k1,
                p["k3_factor"] * plant.k3,
                0.9 * plant.theta1,
                1.05 * plant.theta1,
            ),
        )
        controller = eqx.tree_at(lambda c: c.model, controller0, model)
        gains = ARCGains(
            p1=140.0,
            eps11=p["eps_design"],
            eps12=p["eps_design"],
            filter_frequency=p["filter_frequency"],
            theta1_hat0=0.95 * plant.theta1,
        )
        sensor = eqx.tree_at(lambda s: s.noise_std, sensor0, sensor0.noise_std * p["noise_scale"])
        road = SineRoad(amplitude=p["road_amplitude"], frequency=setup.road_frequency)
        r = simulate(
            plant,
            controller,
            gains,
            road,
            horizon=horizon,
            key=key,
            sensor=sensor,
            integrator=FixedStep(substeps=substeps),
            validate=False,
        )
        ind = instability_indicator(r)
        after = r.ts >= settle
        return {
            "std_N": force_error_std(r, horizon - settle),
            "indicator_mean_N": masked_mean(ind, after),
            "indicator_max_N": jnp.max(jnp.where(after, ind, 0.0)),
            "max_current_mA": 1e3 * jnp.max(jnp.abs(r.commands)),
            "force_demand_max_N": jnp.max(jnp.abs(r.signals["force_demand"])),
            "ok": r.ok,
        }

    out = jax.jit(lambda batch: batch_map(one, key, batch))(batch)
    table = []
    for i, (knob, value, _) in enumerate(rows):
        table.append(
            {"knob": knob, "value": value, **{k: float(np.asarray(v)[i]) for k, v in out.items()}}
        )
    return table


#: Every calibration choice next to the paper's value (the report's table).
CALIBRATION_CHOICES = (
    (
        "road amplitude, Figs. 7-9, 16, Fig. 12 after 1 s",
        "0.1 m ('0.1sin(10πt)')",
        "0.01 m",
        "literal needs ~10 kN > A_pP_s = 7.6 kN; 0.01 m gives ~1.1 kN of F_d",
    ),
    (
        "large road amplitude, Figs. 10, 12 (0-1 s)",
        "not given ('more intense')",
        "0.03 m",
        "3x Fig. 7 (top of the sheet's 2-3x); chosen before the claims were checked",
    ),
    ("road frequency", "5 Hz", "5 Hz", "paper"),
    ("controller k1, k3", "1.05 k1, 0.95 k3", "1.05 k1, 0.95 k3", "paper"),
    ("sensor noise", "'level of our experiment'", "sheet: 2 N, 1e-4 m, 2e-3 m/s (x1)", "sheet s.7"),
    ("F_d' filter", "not given", "30 Hz, zeta 0.707", "sheet s.3"),
    ("valve time constant", "0.0046 s", "0.0046 s", "paper"),
    ("bulk modulus", "4.4e7 Pa", "4.4e7 Pa", "paper (4.4e8 as sensitivity row)"),
    ("eps, p1", "15000 N^2/s, 140 1/s", "15000, 140", "paper"),
    (
        "'unstable'",
        "not defined",
        "Ind (measured e1) > 20 N after 0.1 s",
        "2x the 10 N design error",
    ),
    (
        "high-frequency content",
        "not defined",
        "RMS of F_a above 30 Hz (4-pole HP), t >= settle",
        "also 70-150 Hz band reported",
    ),
    (
        "Fig. 16 Ind < 2.5 N",
        "statistic not given",
        "time-mean of online Ind, t >= 0.5 s",
        "max is noise-dominated (~2.5 N on a quiet run)",
    ),
    ("Fig. 16 horizon", "not given", "1.0 s (stats over 0.5-1.0 s)", "fits the 5 min budget"),
    ("Fig. 16 sweep", "not given", "400-4000 Hz, 8 rates", "Ind band needs f_s > 300 Hz"),
    (
        "Fig. 16 search",
        "'a number of controllers'",
        "64 log-uniform designs (p1, eps; p2, delta)",
        "same draw at every rate",
    ),
)


# --- figures ---------------------------------------------------------------------------------


def _save(fig, path):
    fig.savefig(path, dpi=110)
    import matplotlib.pyplot as plt

    plt.close(fig)


def _plot_lyapunov(out: pathlib.Path):
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(15, 4.5), constrained_layout=True)
    plot_lyapunov_rate(ARCGains(), ax=axes[0], title="Fig. 4: eps = 15000")
    close = {"e1_range": (-40.0, 40.0), "z2_range": (-0.02, 0.02)}
    plot_lyapunov_rate(ARCGains(), ax=axes[1], title="Fig. 5: 10 N (eps = 15000)", **close)
    plot_lyapunov_rate(
        ARCGains(eps11=60000.0, eps12=60000.0),
        ax=axes[2],
        title="Fig. 6: 20 N (eps = 60000)",
        **close,
    )
    _save(fig, out / "fig04_06_lyapunov.png")
    return "fig04_06_lyapunov.png"


def _plot_adaptation(rollout, out: pathlib.Path):
    import matplotlib.pyplot as plt

    t = np.asarray(rollout.ts)
    fig, axes = plt.subplots(2, 1, figsize=(9, 6), sharex=True, constrained_layout=True)
    axes[0].plot(t, np.asarray(rollout.signals["indicator"]), lw=0.8)
    axes[0].set_ylabel("Ind [N]")
    axes[0].set_title("Figs. 13-14: instability indicator and eps (eps adaptation)")
    axes[1].plot(t, np.asarray(rollout.signals["epsilon"]), lw=0.8)
    axes[1].set_ylabel("eps [N$^2$/s]")
    axes[1].set_xlabel("time [s]")
    for ax in axes:
        ax.grid(alpha=0.3)
    _save(fig, out / "fig13_14_indicator_epsilon.png")


def plot_sampling_study(study: SamplingStudy):
    """Fig. 16 style: best force-error std against sampling frequency per controller.
    **Returns:** `(fig, ax)`."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.5), constrained_layout=True)
    for kind in study.kinds:
        ax.plot(study.sample_rates, study.best_std[kind], "o-", label=kind)
    ax.set_xscale("log")
    ax.set_xlabel("sampling frequency [Hz]")
    ax.set_ylabel("best force-error std [N]")
    ax.set_title(
        f"Fig. 16: best of {study.num_candidates} designs, Ind < {study.indicator_limit} N"
    )
    ax.legend()
    ax.grid(alpha=0.3, which="both")
    return fig, ax


# --- report ----------------------------------------------------------------------------------


def _write_report(out, setup, metrics, claims, calibration, study, timings, figures, quick):
    lines = [
        "# jarc reproduction of seed 1 (Chantranuwathana & Peng)",
        "",
        f"Mode: {'quick (smoke run, shortened horizons)' if quick else 'full'}. "
        "Numbers are jarc's; the paper's are beside them. Claim definitions are in "
        "`jarc/studies/quarter_car/_study.py` (each `claim_*` docstring).",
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
