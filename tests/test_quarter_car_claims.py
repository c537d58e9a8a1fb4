"""Seed 1's qualitative claims (Figs. 7-16) as tests on shortened scenarios.

Each test asserts the paper's claim. Where it does not hold under jarc's documented defaults
(`quarter_car.QuarterCarSetup`), the test is `xfail(strict=True, raises=AssertionError)` with the measured
numbers as the reason, so it documents the discrepancy and flags any change in behaviour: a claim
that starts to hold fails the test (strict), and so does any other exception (a missing controller
or scenario raises, it is not an expected failure).
"""

import dataclasses

import jax
import pytest

from jarc.studies import quarter_car


SETUP = quarter_car.QuarterCarSetup().shortened(
    0.5
)  # Figs. 7-10: 0.75 s; Figs. 12-15: 1.5 s, switch 0.5 s


@pytest.fixture(scope="module")
def metrics():
    return {}  # filled lazily by the claim functions, shared between the tests


@pytest.mark.xfail(
    strict=True,
    raises=AssertionError,
    reason="measured: F_a RMS above 30 Hz 6.35 N (two-state) vs 3.89 N (one-state); the "
    "two-state ARC tracks far better (std 60 vs 257 N) but its command saturates 30 mA",
)
def test_two_state_less_high_frequency(metrics):
    claim = quarter_car.claim_two_state_smoother(SETUP, jax.random.key(0), metrics)
    m = claim["measured"]
    assert m["hf_rms_two_state_N"] < m["hf_rms_one_state_N"], m


def test_cancellation_improves_tracking(metrics):
    m = quarter_car.claim_cancellation_smoother(SETUP, jax.random.key(0), metrics)["measured"]
    assert m["std_cancellation_N"] < m["std_one_state_N"], m  # "slightly improved"


@pytest.mark.xfail(
    strict=True,
    raises=AssertionError,
    reason="measured: cancellation cuts the F_a RMS above 30 Hz only to 0.83x (3.21 vs 3.89 N), "
    "not 'greatly' (< 0.5x)",
)
def test_cancellation_reduces_high_frequency(metrics):
    claim = quarter_car.claim_cancellation_smoother(SETUP, jax.random.key(0), metrics)
    assert claim["holds"], claim["measured"]


@pytest.mark.xfail(
    strict=True,
    raises=AssertionError,
    reason="measured (0.03 m road, 2 kHz): one-state Ind max 19.2 N over 0.75 s (onset 0.79 s "
    "in the 1.5 s run), while cancellation vibrates from the start (Ind max 69.8 N, onset 0.1 s)",
)
def test_large_input_one_state_unstable_cancellation_stable(metrics):
    claim = quarter_car.claim_large_input_instability(SETUP, jax.random.key(0), metrics)
    assert claim["holds"], claim["measured"]


def test_epsilon_adaptation():
    # The paper's 3 s / switch at 1 s: eps needs the 2 s after the switch to come back down
    # (with a 1.5 s run the final-window std is 314 vs 306 N for eps = 60000).
    setup = dataclasses.replace(SETUP, adaptation_horizon=3.0, switch_time=1.0, final_window=1.0)
    claim = quarter_car.claim_epsilon_adaptation(setup, jax.random.key(0), {})
    m = claim["measured"]
    assert m["stable"], m
    assert m["epsilon_max"] > m["epsilon_initial"]
    assert m["std_final_adaptive_N"] < m["std_final_constant_60000_N"], m
    assert claim["holds"], m


@pytest.mark.slow
@pytest.mark.xfail(
    strict=True,
    raises=AssertionError,
    reason="measured (3 rates x 16 designs, 0.5 s): best std at 400/1000/2000 Hz one-state "
    "-/79.5/52.9 N, two-state 715.7/-/33.4 N, cancellation -/121.8/34.0 N (- no feasible "
    "design); all three need 2000 Hz for 52.9-66.2 N, so cancellation is never strictly below "
    "one-state",
)
def test_sampling_frequency_order():
    study = quarter_car.sampling_study(
        quarter_car.QuarterCarSetup(),
        sample_rates=(400.0, 1000.0, 2000.0),
        num_candidates=16,
        horizon=0.5,
        settle=0.25,
    )
    claim = quarter_car.claim_sampling_order(study)
    assert claim["holds"], claim["measured"]
