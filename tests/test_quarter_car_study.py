"""Seed 1 study machinery: input checks, the Fig. 16 design selection, the reproduce run."""

import json

import jax
import numpy as np
import pytest

from jarc.studies import quarter_car


def test_sweep_rate_without_whole_samples_raises():
    with pytest.raises(ValueError, match="whole number of sample periods"):
        quarter_car.sampling_study(
            quarter_car.QuarterCarSetup(), sample_rates=(400.0, 333.3), horizon=1.0
        )


def test_sweep_rate_below_indicator_band_raises():
    designs = quarter_car.candidate_designs(4, jax.random.key(0))
    with pytest.raises(ValueError, match="Nyquist"):
        quarter_car.evaluate_designs(
            "one_state",
            250.0,
            designs,
            quarter_car.QuarterCarSetup(),
            horizon=1.0,
            settle=0.5,
            key=jax.random.key(0),
        )


def test_with_design_names_each_controllers_fields():
    setup = quarter_car.QuarterCarSetup()
    gains = {
        k: quarter_car.make_controller(k, setup, 2000.0).default_gains()
        for k in quarter_car.CONTROLLER_KINDS
    }
    one = quarter_car.with_design(gains["one_state"], p1=100.0, eps=2e4, filter_frequency=20.0)
    assert (float(one.p1), float(one.eps11), float(one.eps12)) == (100.0, 2e4, 2e4)
    assert float(one.filter_frequency) == 20.0
    two = quarter_car.with_design(gains["two_state"], p1=100.0, eps=2e4, p2=300.0, delta=2e6)
    assert (float(two.one_state.p1), float(two.one_state.eps11)) == (100.0, 2e4)
    assert (float(two.p2), float(two.delta)) == (300.0, 2e6)
    canc = quarter_car.with_design(gains["cancellation"], eps=2e4)
    assert float(canc.eps12) == 2e4
    # the adaptation drives the inner eps11/eps12: eps sets its initial value eps0
    ada = quarter_car.with_design(gains["epsilon_adaptation"], p1=100.0, eps=2e4)
    assert (float(ada.eps0), float(ada.inner.p1)) == (2e4, 100.0)
    assert float(ada.inner.eps11) == float(gains["epsilon_adaptation"].inner.eps11)
    with pytest.raises(ValueError, match="two-state ARC.*ARCGains"):
        quarter_car.with_design(gains["one_state"], p2=300.0)
    with pytest.raises(TypeError, match="got QuarterCar"):
        quarter_car.with_design(quarter_car.make_plant(setup), p1=100.0)


def test_evaluate_designs_validates_every_candidate():
    designs = quarter_car.candidate_designs(4, jax.random.key(0))
    designs = dict(designs, p1=designs["p1"].at[2].set(-1.0))
    with pytest.raises(ValueError, match="ARCGains.p1 must be > 0"):
        quarter_car.evaluate_designs(
            "one_state",
            1000.0,
            designs,
            quarter_car.QuarterCarSetup(),
            horizon=0.3,
            settle=0.15,
            key=jax.random.key(0),
        )


def test_candidate_designs_include_paper_design_and_ranges():
    d = quarter_car.candidate_designs(64, jax.random.key(3))
    assert float(d["p1"][0]) == 140.0 and float(d["eps"][0]) == 15000.0
    lo, hi = quarter_car.SEARCH_RANGES["p1"]
    assert np.all((np.asarray(d["p1"][1:]) >= lo) & (np.asarray(d["p1"][1:]) <= hi))


def _brute_force(std, ind, ok, limit):
    best, best_std = -1, np.inf
    for i in range(len(std)):
        if ok[i] and np.isfinite(std[i]) and ind[i] < limit and std[i] < best_std:
            best, best_std = i, std[i]
    return best


def test_select_best_matches_brute_force_on_a_simulated_batch():
    designs = quarter_car.candidate_designs(8, jax.random.key(1))
    std, ind, ok = quarter_car.evaluate_designs(
        "one_state",
        1000.0,
        designs,
        quarter_car.QuarterCarSetup(),
        horizon=0.3,
        settle=0.15,
        key=jax.random.key(2),
        chunk=4,
    )
    assert std.shape == ind.shape == ok.shape == (8,)
    for limit in (np.median(ind), np.max(ind) + 1.0, np.min(ind)):
        assert quarter_car.select_best(std, ind, ok, limit) == _brute_force(std, ind, ok, limit)
    assert quarter_car.select_best(std, ind, ok, np.min(ind)) == -1  # strict: nothing below the min


def test_select_best_synthetic():
    rng = np.random.default_rng(0)
    for _ in range(20):
        std, ind = rng.uniform(10, 100, 64), rng.uniform(0, 5, 64)
        ok = rng.uniform(size=64) > 0.2
        std[rng.integers(64)] = np.nan
        assert quarter_car.select_best(std, ind, ok, 2.5) == _brute_force(std, ind, ok, 2.5)


def test_reproduce_quick_writes_report_and_claims(tmp_path):
    payload = quarter_car.reproduce(tmp_path, quick=True, verbose=False)
    report = (tmp_path / "report.md").read_text()
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    keys = set(quarter_car.CLAIM_KEYS)
    assert set(metrics["claims"]) == keys == set(payload["claims"])
    for claim in metrics["claims"].values():
        assert isinstance(claim["holds"], bool)
        assert isinstance(claim["measured"], dict) and isinstance(claim["paper"], dict)
    assert "## Calibration" in report and "## Claims" in report
    assert (tmp_path / "fig16_sampling.png").exists() and (tmp_path / "fig7.png").exists()
