"""Seed 2 claims on the shortened scenario (`reproduce_seed2(quick=True)`: 6 s horizons, Exp. 1
congestion from 3 s, Zeno run 1 s at a 0.1 ms check), and the report files.

Verdicts of the full 30 s run (`jarc reproduce seed2`, paper Gamma, f_cap 250 Hz) for
comparison: unlimited ARC beats RC True; limited order True; unlimited ARC best True; ET-ARC
below cap True (200/s); Exp. 1 congested False (loss blackout, max |z1| 479 mm); Exp. 1 idle
True; no Zeno False (min inter-event = check period). Under the tamed Gamma the first three
are False (ARC's max |z1| 0.282 mm exceeds RC's 0.209 mm) and Exp. 1 idle is False.
"""

import json

import pytest

from jarc.studies.cylinder import CLAIM_KEYS, reproduce as reproduce_seed2


# the module fixture is expensive: its tests share one worker under `-n 2`
pytestmark = pytest.mark.xdist_group("seed2_claims")


@pytest.fixture(scope="module")
def payload(tmp_path_factory):
    out = tmp_path_factory.mktemp("seed2")
    data = reproduce_seed2(out, quick=True, verbose=False)
    return out, data


def _holds(payload, name):
    claim = payload[1]["claims"][name]
    assert set(claim) == {"holds", "measured", "paper"}
    return claim["holds"]


def test_report_files_have_claims_and_table1(payload):
    out, data = payload
    text = (out / "report.md").read_text()
    assert "Table I" in text and "Assumptions" in text
    saved = json.loads((out / "metrics.json").read_text())
    assert set(CLAIM_KEYS) <= set(saved["claims"])
    for c in saved["claims"].values():
        assert isinstance(c["holds"], bool) and "measured" in c and "paper" in c
    assert set(saved["table1"]["rows"]) == {"inf_rc", "inf_arc", "lim_rc", "lim_arc", "lim_etarc"}
    for row in saved["table1"]["rows"].values():
        assert {"l1_mm_s", "l2sq_mm2_s", "l2_mm_s05", "max_mm"} <= set(row)
    assert data["extras"]["all rollouts ok"]


def test_unlimited_arc_beats_rc(payload):
    assert _holds(payload, "unlimited_arc_beats_rc")


def test_limited_etarc_beats_arc_and_rc(payload):
    assert _holds(payload, "limited_etarc_beats_arc_and_rc_and_arc_beats_rc")


def test_unlimited_arc_best_overall(payload):
    assert _holds(payload, "unlimited_arc_best_overall")


def test_etarc_rate_below_cap(payload):
    assert _holds(payload, "etarc_rate_below_cap")


@pytest.mark.xfail(
    strict=True,
    reason="loss blackout under the congestion model q = 0.2 + r/500: C1 and C2 send "
    "730-780/s in congestion and lose 99.9 % of packets (6 s run: max |z1| 141 vs 147 mm; 30 s: "
    "479 mm); the trigger comparison is meaningless with the loop open",
)
def test_exp1_congested_c1_fewer_and_better(payload):
    assert _holds(payload, "exp1_congested_c1_fewer_and_better")


@pytest.mark.xfail(
    strict=True,
    reason="6 s run, idle 0-3 s: C1 L1 0.1369 vs C2 0.1361 mm s, max 0.098 vs 0.096 mm (C1 sends "
    "783/s vs 591/s); the 30 s run (idle 0-15 s) holds: L1 0.914 vs 0.952, max 0.131 vs 0.145 mm",
)
def test_exp1_idle_c1_better(payload):
    assert _holds(payload, "exp1_idle_c1_better")


@pytest.mark.xfail(
    strict=True,
    reason="the minimum inter-event time equals the check period: 1 ms at a 1 ms check, "
    "0.1 ms at a 0.1 ms check (1st percentile the same; means 8.1 ms and 1.95 ms)",
)
def test_no_zeno(payload):
    assert _holds(payload, "no_zeno")
