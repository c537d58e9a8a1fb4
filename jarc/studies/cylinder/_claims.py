"""The paper's claims as checks: Exp. 1 (C1 vs C2, idle and congested), Table I (Exp. 2: RC, ARC,
ET-ARC with unlimited and limited bandwidth), Fig. 7 (ET-ARC below the cap) and Theorem 1 (no Zeno
behaviour), as listed in `docs/models/cylinder.md#3-results-to-reproduce`. Each claim function
returns `{"holds": bool, "measured": {...}, "paper": {...}}`.

"Better tracking" is decided on the three metrics of Table I: $\\|z_1\\|_1 = \\int|z_1|dt$,
$\\int z_1^2dt$ (the reading of the column "$\\|z_1\\|_2$" in
`docs/models/cylinder.md#04-the-l2-column-of-table-i`; its square root orders the runs
identically) and $\\max|z_1|$: A is better than B when it is smaller on all three.
"""

#: Table I of the paper (Exp. 2, 30 s): L1 (mm s), "L2" (printed, read as mm^2 s), max (mm).
PAPER_TABLE1 = {
    "inf_rc": {"l1_mm_s": 12.92, "l2_printed": 15.16, "max_mm": 3.21},
    "inf_arc": {"l1_mm_s": 8.12, "l2_printed": 6.88, "max_mm": 3.08},
    "lim_rc": {"l1_mm_s": 19.27, "l2_printed": 29.73, "max_mm": 4.27},
    "lim_arc": {"l1_mm_s": 16.34, "l2_printed": 26.52, "max_mm": 4.03},
    "lim_etarc": {"l1_mm_s": 11.03, "l2_printed": 16.73, "max_mm": 3.51},
}
TABLE1_LABELS = {
    "inf_rc": "Infinite bandwidth, RC",
    "inf_arc": "Infinite bandwidth, ARC",
    "lim_rc": "Limited bandwidth, RC",
    "lim_arc": "Limited bandwidth, ARC",
    "lim_etarc": "Limited bandwidth, ET-ARC",
}
#: The metrics that decide "better" (Table I's columns).
DECIDING_METRICS = ("l1_mm_s", "l2sq_mm2_s", "max_mm")


def _claim(holds, measured, paper):
    return {"holds": bool(holds), "measured": measured, "paper": paper}


def better(a: dict, b: dict, metrics=DECIDING_METRICS) -> bool:
    """A tracks better than B: smaller on every one of `metrics`."""
    return all(a[m] < b[m] for m in metrics)


def _pick(row: dict):
    keys = ("l1_mm_s", "l2sq_mm2_s", "l2_mm_s05", "max_mm", "transmissions_per_s", "drop_fraction")
    return {k: row[k] for k in keys if k in row}


#: Drop fraction above which a phase counts as a loss blackout (the loop is open, so "tracks
#: better" compares two lost loops and says nothing about the trigger).
BLACKOUT_DROP_FRACTION = 0.5


def claim_exp1_congested(c1: dict, c2: dict):
    """Exp. 1, congested phase: C1 transmits less than C2 and tracks better (all 3 metrics),
    with the control still reaching the valve: the claim is about tracking under congestion, so
    it does not hold when either run's drop fraction exceeds `BLACKOUT_DROP_FRACTION`."""
    parts = {
        "c1_transmits_less": c1["transmissions"] < c2["transmissions"],
        "c1_tracks_better": better(c1, c2),
        "no_blackout": max(c1["drop_fraction"], c2["drop_fraction"]) <= BLACKOUT_DROP_FRACTION,
    }
    measured = {
        **parts,
        "c1": _pick(c1) | {"transmissions": c1["transmissions"], "drops": c1["drops"]},
        "c2": _pick(c2) | {"transmissions": c2["transmissions"], "drops": c2["drops"]},
    }
    paper = {"statement": "t in [15, 30): C1 fewer triggers than C2 and better tracking (Fig. 5)"}
    return _claim(all(parts.values()), measured, paper)


def claim_exp1_idle(c1: dict, c2: dict):
    """Exp. 1, idle phase: C1 tracks better than C2 (and, with smaller thresholds, sends
    more; reported, not required)."""
    measured = {
        "c1_tracks_better": better(c1, c2),
        "c1_transmits_more": c1["transmissions"] > c2["transmissions"],
        "c1": _pick(c1) | {"transmissions": c1["transmissions"], "drops": c1["drops"]},
        "c2": _pick(c2) | {"transmissions": c2["transmissions"], "drops": c2["drops"]},
    }
    paper = {"statement": "t in [0, 15): more accurate tracking by C1 with smaller thresholds"}
    return _claim(measured["c1_tracks_better"], measured, paper)


def claim_unlimited_arc_beats_rc(table: dict):
    """Table I, infinite bandwidth: ARC < RC on L1, $\\int z_1^2$ and max."""
    paper = {
        "inf_rc": PAPER_TABLE1["inf_rc"],
        "inf_arc": PAPER_TABLE1["inf_arc"],
        "ratio_rc_over_arc": {"l1": 1.59, "l2_printed": 2.20, "max": 1.04},
    }
    a, r = table["inf_arc"], table["inf_rc"]
    measured = {
        "inf_rc": _pick(r),
        "inf_arc": _pick(a),
        "ratio_rc_over_arc": {m: r[m] / a[m] for m in DECIDING_METRICS},
    }
    return _claim(better(a, r), measured, paper)


def claim_limited_order(table: dict):
    """Table I, limited bandwidth: ET-ARC better than ARC and RC, and ARC better than RC."""
    e, a, r = table["lim_etarc"], table["lim_arc"], table["lim_rc"]
    parts = {
        "etarc_beats_arc": better(e, a),
        "etarc_beats_rc": better(e, r),
        "arc_beats_rc": better(a, r),
    }
    paper = {k: PAPER_TABLE1[k] for k in ("lim_rc", "lim_arc", "lim_etarc")}
    paper["ratio_arc_over_etarc"] = {"l1": 1.48, "l2_printed": 1.59, "max": 1.15}
    measured = {
        **parts,
        **{k: _pick(table[k]) for k in ("lim_rc", "lim_arc", "lim_etarc")},
        "ratio_arc_over_etarc": {m: a[m] / e[m] for m in DECIDING_METRICS},
    }
    return _claim(all(parts.values()), measured, paper)


def claim_limited_etarc_beats_arc(table: dict):
    """Limited bandwidth: ET-ARC better than ARC (one part of `claim_limited_order`)."""
    e, a = table["lim_etarc"], table["lim_arc"]
    return _claim(
        better(e, a),
        {"lim_etarc": _pick(e), "lim_arc": _pick(a)},
        {k: PAPER_TABLE1[k] for k in ("lim_arc", "lim_etarc")},
    )


def claim_limited_arc_beats_rc(table: dict):
    """Limited bandwidth: ARC better than RC."""
    a, r = table["lim_arc"], table["lim_rc"]
    return _claim(
        better(a, r),
        {"lim_arc": _pick(a), "lim_rc": _pick(r)},
        {k: PAPER_TABLE1[k] for k in ("lim_rc", "lim_arc")},
    )


def claim_unlimited_arc_best(table: dict):
    """ARC with infinite bandwidth is the best of the five rows on every Table I metric."""
    best = table["inf_arc"]
    others = {k: v for k, v in table.items() if k != "inf_arc"}
    parts = {k: better(best, v) for k, v in others.items()}
    measured = {
        "beats": parts,
        **{k: _pick(v) for k, v in table.items()},
        "degradation_lim_over_inf_arc": {
            m: table["lim_arc"][m] / best[m] for m in DECIDING_METRICS
        },
    }
    paper = {
        "table1": PAPER_TABLE1,
        "degradation_lim_over_inf_arc": {"l1": 2.0, "l2_printed": 3.9, "max": 1.3},
    }
    return _claim(all(parts.values()), measured, paper)


def claim_etarc_below_cap(table: dict, rate_cap: float):
    """Fig. 7: ET-ARC's mean trigger rate stays below the cap while ARC/RC (1 kHz) exceed it."""
    e = table["lim_etarc"]["transmissions_per_s"]
    a = table["lim_arc"]["transmissions_per_s"]
    r = table["lim_rc"]["transmissions_per_s"]
    measured = {
        "rate_cap_Hz": rate_cap,
        "etarc_per_s": e,
        "arc_per_s": a,
        "rc_per_s": r,
        "etarc_drop_fraction": table["lim_etarc"]["drop_fraction"],
        "arc_drop_fraction": table["lim_arc"]["drop_fraction"],
    }
    paper = {
        "statement": "ET-ARC average triggers per second below the cap; ARC and RC "
        "above it, losing data stochastically (Fig. 7, no numbers)"
    }
    return _claim(e < rate_cap < min(a, r), measured, paper)


def claim_no_zeno(coarse: dict, fine: dict, coarse_period: float, fine_period: float):
    """Theorem 1 (no Zeno behaviour), checked with a discrete trigger: the minimum
    inter-event time exceeds the check period both at `coarse_period` (1 ms) and at
    `fine_period` (0.1 ms), i.e. the trigger never fires on two consecutive checks."""
    keys = ("inter_event_min_s", "inter_event_p1_s", "inter_event_mean_s", "transmissions_per_s")
    measured = {
        "check_1ms": {"check_period_s": coarse_period, **{k: coarse[k] for k in keys}},
        "check_0p1ms": {"check_period_s": fine_period, **{k: fine[k] for k in keys}},
    }
    holds = (coarse["inter_event_min_s"] > coarse_period * (1 + 1e-9)) and (
        fine["inter_event_min_s"] > fine_period * (1 + 1e-9)
    )
    paper = {"statement": "t_j^* > 0 for every inter-event interval (Theorem 1, Zeno-free)"}
    return _claim(holds, measured, paper)
