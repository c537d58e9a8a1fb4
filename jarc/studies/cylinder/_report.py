"""`jarc reproduce seed2`: run the seed 2 study, write figures, `report.md` and `metrics.json`."""

import dataclasses
import json
import pathlib
import time

import jax
import numpy as np

from .._report import format_value, jsonable, write_report
from ._claims import (
    DECIDING_METRICS,
    PAPER_TABLE1,
    TABLE1_LABELS,
    claim_etarc_below_cap,
    claim_exp1_congested,
    claim_exp1_idle,
    claim_limited_order,
    claim_no_zeno,
    claim_unlimited_arc_beats_rc,
    claim_unlimited_arc_best,
)
from ._figures import (
    _save,
    plot_control_inputs,
    plot_etarc_signals,
    plot_inter_event_histogram,
    plot_phase_metrics,
    plot_theta,
    plot_tracking_errors,
    plot_update_frequency,
)
from ._measures import metrics_dict, theta_bound_fraction
from ._scenarios import UNLIMITED_RATE, exp1_batch, exp2_batch, member
from ._setup import CylinderSetup, gains_for, make_reference


CLAIM_KEYS = (
    "unlimited_arc_beats_rc",
    "limited_etarc_beats_arc_and_rc_and_arc_beats_rc",
    "unlimited_arc_best_overall",
    "etarc_rate_below_cap",
    "exp1_congested_c1_fewer_and_better",
    "exp1_idle_c1_better",
    "no_zeno",
)

#: Every assumption the run depends on, with its section of `docs/models/cylinder.md` (shown in
#: report.md).
ASSUMPTIONS = (
    ("units", "SI; theta bounds and Gamma as printed", "§0.1 [F]"),
    (
        "valve gain kq kv",
        "2.7e-8 m^3/(s V Pa^0.5) per edge, +-10 V hard saturation",
        "§0.3 [F]",
    ),
    (
        "true plant mismatch",
        "M 75 kg, Bf 150 N s/m, Af 60 N, beta_e 8e8 Pa, D1 = D2 = 3e-8 m^3/s "
        "(+10 % ripple at 1 Hz)",
        "§1.2 [A]; ripple frequency [A] (code)",
    ),
    ("external load", "F(t) = -50 + 20 sin(2 pi 0.5 t) N, an exogenous input", "§1.2 [A]"),
    (
        "controller model",
        "nominal SingleRodCylinder (areas, volumes V01 4.14e-4, V02 2.91e-4 m^3, "
        "valve gains, Ps 4 MPa, Pr 0)",
        "§1.2 [P]/[A]",
    ),
    (
        "sampling",
        "controller, trigger and network at 1 kHz; plant RK4 at 0.1 ms (10 substeps)",
        "§1.2 [A]",
    ),
    ("sensors", "ideal position, velocity, P1, P2 (noise option off)", "[A]"),
    (
        "initial state",
        "at rest at xd(0) = -0.15 m, pressures balancing F(0) with equal valve drops",
        "§1.2 [A] (F(0) balance: ours)",
    ),
    ("robust terms", "pragmatic alpha2s = -K2 z2/theta1min, alpha3s = -K3 z3/(g theta5min)", "[P]"),
    (
        "references",
        "7-segment S-curves over 0.30 m, Exp 1 0.15 m/s, 0.15 m/s^2, 1.5 m/s^3, half "
        "period 5 s; Exp 2 0.25 m/s, 1 m/s^2, 10 m/s^3, half period 2.5 s",
        "§2.8 (v, a [P])",
    ),
    (
        "Gamma",
        "claims on the printed (paper) Gamma by default (CylinderSetup.gamma); the tamed Gamma "
        "(gamma2 = gamma3 = 1e-5) reported beside",
        "paper [P]; tamed: §0.2 [A]",
    ),
    (
        "Exp 1 network",
        "CongestionDropout: p = 20 % idle (t < 15 s), 80 % congested; loss "
        "q = clip((p/100 + r/2000 - 0.75)/0.25, 0, 1), r the own 1-s rate; no ACK",
        "§2.9 [A]",
    ),
    ("C1", "sigma = 0, N = -1, m = 0.02 V, eps_j = p/100", "[P] structure, m [A]"),
    ("C2", "C1 with a static eps = 0.5 (threshold 0.01 V)", "§2.7 [A]; ref [11] unavailable"),
    (
        "Exp 2 network",
        "RateCap stochastic: delivered with prob. min(1, f_cap/r), f_cap = 250 Hz, "
        "r the own 1-s rate; infinite bandwidth = RateCap(1e12)",
        "§2.9 [A]",
    ),
    (
        "Exp 2 occupation",
        "the ET-ARC trigger sees p = 80 % (eps_j = 0.8)",
        "[A]: 'bulk of the bandwidth hogged', no number",
    ),
    ("ET-ARC", "sigma = 0.02, m = 0.02 V, xi(0) = 1.86, k1 = K2 = K3 = 60", "[P]"),
    ("sign of g in mu", "branch chosen self-consistently (§2.4)", "§2.4 [A]"),
    ("no ACK", "trigger compares with the last sent value", "§2.6 [A]"),
)


def quick_setup() -> CylinderSetup:
    """The `--quick` smoke run: 6 s horizons, congestion from 3 s, Zeno run over 1 s."""
    return dataclasses.replace(CylinderSetup().shortened(6.0), zeno_horizon=1.0)


def _other(gamma: str) -> str:
    return "paper" if gamma == "tamed" else "tamed"


def _table_lines(table: dict, title: str):
    lines = [
        title,
        "",
        "| case | jarc L1 (mm s) | paper L1 | jarc int z1^2 (mm^2 s) | jarc sqrt (mm s^0.5) | "
        "paper 'L2' | jarc max (mm) | paper max | jarc sends/s | drop % | u RMS (V) | sat % |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for key, row in table.items():
        p = PAPER_TABLE1[key]
        lines.append(
            f"| {TABLE1_LABELS[key]} | {row['l1_mm_s']:.4g} | {p['l1_mm_s']} | "
            f"{row['l2sq_mm2_s']:.4g} | {row['l2_mm_s05']:.4g} | {p['l2_printed']} | "
            f"{row['max_mm']:.4g} | {p['max_mm']} | {row['transmissions_per_s']:.1f} | "
            f"{100 * row['drop_fraction']:.1f} | {row['u_rms_V']:.3g} | "
            f"{100 * row['saturation_fraction']:.2f} |"
        )
    return lines + [""]


def _write_report(
    out,
    setup,
    table,
    table_other,
    sensitivity,
    exp1,
    zeno,
    claims,
    claims_other,
    extras,
    timings,
    figures,
    quick,
):
    g, o = setup.gamma, _other(setup.gamma)
    lines = [
        "# jarc reproduction of seed 2 (Chen et al., event-triggered ARC, IEEE TSMC 2025)",
        "",
        f"Mode: {'quick (smoke run, 6 s horizons)' if quick else 'full (30 s horizons)'}. "
        "Claim definitions in `jarc/studies/cylinder/_claims.py`. 'Better' = smaller on all "
        "three Table I metrics (L1, int z1^2, max |z1|); the square root of int z1^2 orders runs "
        "identically. "
        "The paper's 'L2' column is printed beside both readings (it is consistent "
        "with int z1^2 only: docs/models/cylinder.md#04-the-l2-column-of-table-i).",
        "",
        "## Claims",
        "",
        f"| claim | holds ({g} Gamma) | holds ({o} Gamma) | jarc measured ({g}) | paper |",
        "|---|---|---|---|---|",
    ]
    for name, c in claims.items():
        other = claims_other.get(name, {}).get("holds", "n/a")
        lines.append(
            f"| {name} | {c['holds']} | {other} | {format_value(c['measured'])} | {format_value(c['paper'])} |"
        )
    lines += [""]
    lines += _table_lines(table, f"## Table I, {g} Gamma, f_cap = {setup.rate_cap:g} Hz")
    lines += _table_lines(table_other, f"## Table I, {o} Gamma (same network draws)")
    lines += [
        "## f_cap sensitivity (limited-bandwidth rows)",
        "",
        "| f_cap (Hz) | case | Gamma | L1 (mm s) | int z1^2 (mm^2 s) | max (mm) | sends/s | "
        "drop % |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for row in sensitivity:
        lines.append(
            f"| {row['rate_cap']:g} | {row['case']} | {row['gamma']} | {row['l1_mm_s']:.4g} | "
            f"{row['l2sq_mm2_s']:.4g} | {row['max_mm']:.4g} | "
            f"{row['transmissions_per_s']:.1f} | {100 * row['drop_fraction']:.1f} |"
        )
    lines += [
        "",
        "## Exp. 1 (C1 vs C2, CongestionDropout)",
        "",
        "| gamma | controller | phase | L1 (mm s) | int z1^2 (mm^2 s) | max (mm) | "
        "transmissions | drops | sends/s |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for gamma, rows in exp1.items():
        for ctrl, phases in rows.items():
            for phase, m in phases.items():
                lines.append(
                    f"| {gamma} | {ctrl} | {phase} | {m['l1_mm_s']:.4g} | {m['l2sq_mm2_s']:.4g} | "
                    f"{m['max_mm']:.4g} | {m['transmissions']:.0f} | {m['drops']:.0f} | "
                    f"{m['transmissions_per_s']:.1f} |"
                )
    lines += [
        "",
        "## Zeno statistics (ET-ARC, unlimited network)",
        "",
        "| check period | horizon (s) | min inter-event (ms) | 1st pct (ms) | mean (ms) | "
        "sends/s |",
        "|---|---|---|---|---|---|",
    ]
    for name, z in zeno.items():
        lines.append(
            f"| {name} | {z['duration_s']:.3g} | {1e3 * z['inter_event_min_s']:.4g} | "
            f"{1e3 * z['inter_event_p1_s']:.4g} | {1e3 * z['inter_event_mean_s']:.4g} | "
            f"{z['transmissions_per_s']:.1f} |"
        )
    lines += ["", "## Other observations", ""]
    lines += [f"- {k}: {format_value(v)}" for k, v in extras.items()]
    lines += [
        "",
        "## Assumptions this run depends on",
        "",
        "| item | value | source (section of docs/models/cylinder.md) |",
        "|---|---|---|",
    ]
    lines += [f"| {a} | {b} | {c} |" for a, b, c in ASSUMPTIONS]
    write_report(out / "report.md", lines, timings, figures)


def reproduce(
    out_dir, quick: bool = False, *, setup: CylinderSetup | None = None, verbose: bool = True
) -> dict:
    """Run the seed 2 study and write `out_dir/report.md`, `out_dir/metrics.json` and the
    PNG figures (Figs. 4-10 styles and an inter-event histogram).

    Parts (timed, printed): Exp. 2 (RC, ARC, ET-ARC, each one `vmap` over the rate caps
    $\\{\\infty, f_{cap}, \\ldots\\}$ and both $\\Gamma$), Exp. 1 (C1, C2, `vmap` over both
    $\\Gamma$), the 0.1 ms Zeno run, claims, figures and report. `quick=True` runs 6 s
    horizons (`quick_setup`) without the f_cap sensitivity. **Returns:** the `metrics.json`
    payload (`claims`, `table1`, ...).
    """
    out = pathlib.Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    setup = (quick_setup() if quick else CylinderSetup()) if setup is None else setup
    timings, figures = {}, []
    g, o = setup.gamma, _other(setup.gamma)
    key = jax.random.key(setup.seeds[0])

    def tick(name, start):
        timings[name] = time.perf_counter() - start
        if verbose:
            print(f"[seed2] {name}: {timings[name]:.1f} s", flush=True)

    ref2, ref1 = make_reference(2), make_reference(1)
    caps = [UNLIMITED_RATE, setup.rate_cap]
    if not quick:
        caps += list(setup.rate_cap_sensitivity)
    # --- Exp. 2 ---
    exp2 = {}
    for kind in ("rc", "arc", "etarc"):
        start = time.perf_counter()
        gammas = (g,) if kind == "rc" else (g, o)
        batch = jax.block_until_ready(exp2_batch(kind, setup, caps, gammas, keys=[key]))
        exp2[kind] = {
            (cap, gam): member(batch, i * len(gammas) + j)
            for i, cap in enumerate(caps)
            for j, gam in enumerate(gammas)
        }
        tick(f"exp2 {kind} ({len(caps) * len(gammas)} rollouts, vmap)", start)

    start = time.perf_counter()

    def row(kind, cap, gam):
        gam = g if kind == "rc" else gam
        return metrics_dict(exp2[kind][(cap, gam)], ref2)

    def table_for(gam):
        return {
            "inf_rc": row("rc", UNLIMITED_RATE, gam),
            "inf_arc": row("arc", UNLIMITED_RATE, gam),
            "lim_rc": row("rc", setup.rate_cap, gam),
            "lim_arc": row("arc", setup.rate_cap, gam),
            "lim_etarc": row("etarc", setup.rate_cap, gam),
        }

    table, table_other = table_for(g), table_for(o)
    sensitivity = []
    for cap in caps[1:]:
        for kind in ("rc", "arc", "etarc"):
            for gam in (g,) if kind == "rc" else (g, o):
                sensitivity.append(
                    {"rate_cap": cap, "case": kind, "gamma": gam, **row(kind, cap, gam)}
                )
    etarc_inf = row("etarc", UNLIMITED_RATE, g)
    tick("exp2 metrics", start)

    # --- Exp. 1 ---
    exp1_rollouts, exp1 = {}, {g: {}, o: {}}
    phases = {
        "idle": (0.0, setup.exp1_switch_time),
        "congested": (setup.exp1_switch_time, setup.horizon),
    }
    for kind in ("c1", "c2"):
        start = time.perf_counter()
        batch = jax.block_until_ready(exp1_batch(kind, setup, (g, o), keys=[key]))
        for j, gam in enumerate((g, o)):
            r = member(batch, j)
            exp1_rollouts[(kind, gam)] = r
            exp1[gam][kind] = {p: metrics_dict(r, ref1, *w) for p, w in phases.items()}
            exp1[gam][kind]["whole"] = metrics_dict(r, ref1)
        tick(f"exp1 {kind} (2 rollouts, vmap)", start)

    # --- Zeno: ET-ARC with a 0.1 ms trigger check ---
    start = time.perf_counter()
    fine = member(
        jax.block_until_ready(
            exp2_batch(
                "etarc",
                setup,
                [UNLIMITED_RATE],
                (g,),
                keys=[key],
                horizon=setup.zeno_horizon,
                sample_period=setup.zeno_sample_period,
            )
        ),
        0,
    )
    coarse = exp2["etarc"][(UNLIMITED_RATE, g)]
    zeno_horizon = setup.zeno_horizon
    zeno = {
        f"{1e3 * setup.sample_period:g} ms": metrics_dict(coarse, ref2, 0.0, zeno_horizon),
        f"{1e3 * setup.zeno_sample_period:g} ms": metrics_dict(fine, ref2),
    }
    tick(
        f"zeno run (ET-ARC, {1e3 * setup.zeno_sample_period:g} ms check, {zeno_horizon:g} s)", start
    )

    # --- claims ---
    start = time.perf_counter()

    def claims_for(tab, ex1):
        return {
            "unlimited_arc_beats_rc": claim_unlimited_arc_beats_rc(tab),
            "limited_etarc_beats_arc_and_rc_and_arc_beats_rc": claim_limited_order(tab),
            "unlimited_arc_best_overall": claim_unlimited_arc_best(tab),
            "etarc_rate_below_cap": claim_etarc_below_cap(tab, setup.rate_cap),
            "exp1_congested_c1_fewer_and_better": claim_exp1_congested(
                ex1["c1"]["congested"], ex1["c2"]["congested"]
            ),
            "exp1_idle_c1_better": claim_exp1_idle(ex1["c1"]["idle"], ex1["c2"]["idle"]),
        }

    claims = claims_for(table, exp1[g])
    zlist = list(zeno.values())
    claims["no_zeno"] = claim_no_zeno(
        zlist[0], zlist[1], setup.sample_period, setup.zeno_sample_period
    )
    claims_other = claims_for(table_other, exp1[o])
    gains2 = gains_for(2, g)
    extras = {
        f"theta_hat bound fraction, lim ARC ({g})": theta_bound_fraction(
            exp2["arc"][(setup.rate_cap, g)], gains2
        ),
        f"theta_hat bound fraction, lim ARC ({o})": theta_bound_fraction(
            exp2["arc"][(setup.rate_cap, o)], gains2
        ),
        f"theta_hat bound fraction, lim ET-ARC ({g})": theta_bound_fraction(
            exp2["etarc"][(setup.rate_cap, g)], gains2
        ),
        "ET-ARC unlimited bandwidth (not in Table I)": {
            k: etarc_inf[k] for k in DECIDING_METRICS + ("transmissions_per_s",)
        },
        "xi range lim ET-ARC": [
            float(np.min(np.asarray(exp2["etarc"][(setup.rate_cap, g)].signals["xi"]))),
            float(np.max(np.asarray(exp2["etarc"][(setup.rate_cap, g)].signals["xi"]))),
        ],
        "all rollouts ok": all(bool(r.ok) for d in exp2.values() for r in d.values())
        and all(bool(r.ok) for r in exp1_rollouts.values())
        and bool(fine.ok),
    }
    tick("claims", start)

    # --- figures ---
    start = time.perf_counter()
    c1, c2 = exp1_rollouts[("c1", g)], exp1_rollouts[("c2", g)]
    fig, _ = plot_tracking_errors(
        {"C1": c1, "C2": c2},
        ref1,
        f"Fig. 4: Exp. 1 tracking, {g} Gamma",
        switch_time=setup.exp1_switch_time,
    )
    _save(fig, out / "fig04_exp1_tracking.png")
    fig, _ = plot_phase_metrics(
        {p: exp1[g]["c1"][p] for p in phases}, {p: exp1[g]["c2"][p] for p in phases}
    )
    _save(fig, out / "fig05_exp1_phases.png")
    lim = {
        "RC": exp2["rc"][(setup.rate_cap, g)],
        "ARC": exp2["arc"][(setup.rate_cap, g)],
        "ET-ARC": exp2["etarc"][(setup.rate_cap, g)],
    }
    both = {
        "inf RC": exp2["rc"][(UNLIMITED_RATE, g)],
        "inf ARC": exp2["arc"][(UNLIMITED_RATE, g)],
        **{f"lim {k}": v for k, v in lim.items()},
    }
    fig, _ = plot_tracking_errors(both, ref2, f"Fig. 6: Exp. 2 tracking errors, {g} Gamma")
    _save(fig, out / "fig06_exp2_tracking.png")
    fig, _ = plot_update_frequency(lim, setup.rate_cap)
    _save(fig, out / "fig07_exp2_update_frequency.png")
    fig, _ = plot_control_inputs(lim)
    _save(fig, out / "fig08_exp2_control_inputs.png")
    fig, _ = plot_etarc_signals(lim["ET-ARC"])
    _save(fig, out / "fig09_etarc_signals.png")
    fig, _ = plot_theta(
        {"lim ARC": lim["ARC"], "lim ET-ARC": lim["ET-ARC"], "inf ARC": both["inf ARC"]}, gains2
    )
    _save(fig, out / "fig10_theta_hat.png")
    fig, _ = plot_inter_event_histogram(coarse, fine)
    _save(fig, out / "inter_event_times.png")
    figures += [
        "fig04_exp1_tracking.png",
        "fig05_exp1_phases.png",
        "fig06_exp2_tracking.png",
        "fig07_exp2_update_frequency.png",
        "fig08_exp2_control_inputs.png",
        "fig09_etarc_signals.png",
        "fig10_theta_hat.png",
        "inter_event_times.png",
    ]
    tick("figures", start)
    timings["total"] = sum(timings.values())

    payload = {
        "mode": "quick" if quick else "full",
        "setup": dataclasses.asdict(setup),
        "claims": claims,
        "claims_other_gamma": {"gamma": o, **claims_other},
        "table1": {
            "gamma": g,
            "rate_cap_Hz": setup.rate_cap,
            "rows": table,
            "paper": PAPER_TABLE1,
        },
        "table1_other_gamma": {"gamma": o, "rows": table_other},
        "rate_cap_sensitivity": sensitivity,
        "exp1": exp1,
        "zeno": zeno,
        "extras": extras,
        "timings_s": timings,
    }
    _write_report(
        out,
        setup,
        table,
        table_other,
        sensitivity,
        exp1,
        zeno,
        claims,
        claims_other,
        extras,
        timings,
        figures,
        quick,
    )
    (out / "metrics.json").write_text(json.dumps(jsonable(payload), indent=2))
    if verbose:
        for name, c in claims.items():
            print(f"[seed2] claim {name}: holds={c['holds']}")
        print(f"[seed2] wrote {out / 'report.md'} and {out / 'metrics.json'}")
    return payload
