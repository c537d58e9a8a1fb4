"""The cylinder's stress set in training: the references at the valve's speed, the problem's
stress certifications (ideal network and RateCap(250)) held to the paper design's tracking
there, and the stress set's bad input before any work."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jarc
import tuning
from tuning.papers import cylinder as seed2
from tuning.search import Context


def test_the_training_stress_references_run_at_the_valve_edge():
    # the peak speed of each drawn reference, from its own velocity over two periods, against
    # the nominal valve's no-load speed 0.30 m/s: 1.0-1.5x it
    scenario, _ = seed2.make_scenario("etarc", horizon=4.0)
    draws = seed2.stress_uncertainty(
        seed2.STRESS_TRAINING_AMPLITUDE, seed2.STRESS_TRAINING_FREQUENCY
    )
    draws.validate(scenario)
    key = jax.random.key(2)
    sample = draws.sample(key, 8, scenario)
    assert np.all(np.asarray(sample["reference.amplitude"]) == pytest.approx(1.0 / 3.0))
    t = jnp.linspace(0.0, 2.0, 4001)
    speeds = []
    for i in range(8):
        member = {name: value[i] for name, value in sample.items()}
        applied = draws.apply(scenario, member, jax.random.fold_in(key, i))
        velocity = np.asarray(applied.reference.derivatives(t))[1]
        speeds.append(np.max(np.abs(velocity)))
        f = float(member["reference.sine_frequency"])
        assert 1.0 <= f <= 1.4
        # a sinusoid of travel L peaks at pi f L
        assert speeds[-1] == pytest.approx(math.pi * f * 0.10, rel=1e-3)
    assert 0.30 <= min(speeds) and max(speeds) <= 1.5 * 0.30
    # the held-out default spans from inside to well past it
    held = seed2.stress_uncertainty()
    assert "0.14-0.75 m/s" in held.label


def test_stress_set_bad_input_names_the_field_the_value_and_the_unit():
    with pytest.raises(ValueError, match=r"stress set: amplitude must satisfy 0 < low <= high"):
        seed2.stress_uncertainty(amplitude=(0.5, 0.25))
    with pytest.raises(ValueError, match=r"amplitude .*fraction of the 0.30 m stroke.*1\.5"):
        seed2.stress_uncertainty(amplitude=(0.5, 1.5))
    with pytest.raises(ValueError, match=r"frequency must satisfy 0 < low .*\(Hz\), got \(0"):
        seed2.stress_uncertainty(frequency=(0.0, 1.0))
    with pytest.raises(ValueError, match=r"frequency must be a \(low, high\) pair in Hz"):
        seed2.stress_uncertainty(frequency=1.0)
    key = jax.random.key(0)
    with pytest.raises(ValueError, match=r"stress_members must be an integer >= 0 .*got -1"):
        seed2.make_problem(stress_members=-1, key=key)
    with pytest.raises(ValueError, match=r"stress_horizon must be a finite number > 0 \(s\)"):
        seed2.make_problem(stress_members=2, stress_horizon=0.0, key=key)


@pytest.fixture(scope="module")
def stressed_problem():
    key = jax.random.key(4)
    problem = seed2.make_problem(
        horizon=0.1,
        rate_limit=None,
        certify=0,
        key=key,
        probe_members=2,
        stress_members=2,
        stress_horizon=0.3,
    )
    return key, problem


@pytest.mark.slow  # ~100 s on 2 busy cores: the probes compile both stress scenarios
def test_a_problem_with_stress_members_holds_them_to_the_paper_design(stressed_problem):
    key, problem = stressed_problem
    tests = problem.objective.certifications
    assert len(tests) == len(seed2.STRESS_NETWORKS) == 2
    info = problem.info
    assert info["stress_members"] == 2 and info["stress_horizon_s"] == 0.3
    assert set(info["stress_l2sq_limit_mm2_s"]) == {"ideal", "ratecap:250"}
    draws = seed2.stress_uncertainty(
        seed2.STRESS_TRAINING_AMPLITUDE, seed2.STRESS_TRAINING_FREQUENCY
    )
    for net, test, stream in zip(seed2.STRESS_NETWORKS, tests, (9, 10), strict=True):
        assert test.members == 2
        assert test.failure_penalty == seed2.STRESS_FAILURE_PENALTY
        (constraint,) = test.constraints
        assert constraint.metric == "l2sq_mm2_s"
        # the limit is the paper design's own mean there: its montecarlo on the probe's key
        scenario, paper = seed2.make_scenario("etarc", network=net, horizon=0.3)
        run = jarc.montecarlo(
            scenario, draws, paper, n=2, key=jax.random.fold_in(key, stream), progress=False
        )
        assert constraint.limit == pytest.approx(float(np.nanmean(run.metrics["l2sq_mm2_s"])))
        assert constraint.limit == info["stress_l2sq_limit_mm2_s"][net]
        assert float(test.scenario.horizon) == pytest.approx(0.3)
    capped = tests[1].scenario.controller.network
    assert float(capped.max_rate) == 250.0
    # a design that tracks the stress references worse than the paper's pays for it: the
    # failure price of a member that fails, the hinge of a mean int z1^2 over the limit
    (constraint,) = tests[0].constraints
    worse = {
        "l2sq_mm2_s": jnp.array([2.0, 2.0]) * constraint.limit,
        "ok": jnp.array([True, False]),
    }
    penalty = float(tests[0].penalty(worse))
    # the failed member enters the mean at the limit: (2 + 1) / 2 = 1.5x the limit
    expected = 10.0 * 0.5**2 + seed2.STRESS_FAILURE_PENALTY * 0.5
    assert penalty == pytest.approx(expected)
    held = {"l2sq_mm2_s": jnp.array([0.5, 1.0]) * constraint.limit, "ok": jnp.array([True, True])}
    assert float(tests[0].penalty(held)) == 0.0


@pytest.mark.slow  # ~270 s on 2 busy cores
def test_the_stress_loss_is_the_plain_loss_plus_its_stress_penalties(stressed_problem):
    key, problem = stressed_problem
    plain = seed2.make_problem(horizon=0.1, rate_limit=None, certify=0, key=key)
    z = problem.space.to_vector(problem.base_gains)
    members = jnp.arange(2)
    value, values = tuning.make_loss(problem)(z, jax.random.key(1), members)
    base, _ = tuning.make_loss(plain)(z, jax.random.key(1), members)
    stress = values["certification"]
    assert len(stress) == 2
    penalties = [float(t.penalty(v)) for t, v in zip(problem.objective.certifications, stress)]
    assert all(p >= 0.0 for p in penalties)
    assert float(value) == pytest.approx(float(base) + sum(penalties), rel=1e-12)
    for v in stress:
        assert v["l2sq_mm2_s"].shape == (2,) and bool(jnp.all(jnp.isfinite(v["l2sq_mm2_s"])))


@pytest.mark.slow  # ~150 s on 2 busy cores
def test_a_validation_stress_limit_puts_the_paper_design_exactly_at_it():
    # paired where designs are compared: on the validation members tune() and the baselines
    # select by, the paper design's stress penalties are 0 and each limit is its own mean
    key = jax.random.key(6)
    common = dict(horizon=0.1, rate_limit=None, certify=0, key=key, probe_members=2)
    paired = seed2.make_problem(
        **common, stress_members=2, stress_horizon=0.3, stress_limit="validation"
    )
    plain = seed2.make_problem(**common)
    assert paired.info["stress_limit_from"] == "validation"
    z = paired.space.to_vector(paired.base_gains)
    validation = Context(paired, key=key, validation_members=2).programs.one()(z)
    assert validation == pytest.approx(
        Context(plain, key=key, validation_members=2).programs.one()(z), rel=1e-12
    )
    limits = paired.info["stress_l2sq_limit_mm2_s"]
    assert set(limits) == {"ideal", "ratecap:250"} and all(v > 0 for v in limits.values())
    with pytest.raises(ValueError, match=r"stress_limit must be 'probe' or 'validation'"):
        seed2.make_problem(**common, stress_members=2, stress_limit="paper")


def test_a_reference_excuses_only_the_failures_it_shares():
    # the stress set's rule: a failure costs only where the reference (the paper's design)
    # holds on the same member
    test = tuning.Certification(
        scenario=None, uncertainty=None, members=4, failure_penalty=10.0, reference=()
    )
    ok = jnp.array([False, False, True, True])
    alone = {"ok": ok}
    paired = {"ok": ok, "reference_ok": jnp.array([False, True, True, True])}
    assert float(test.penalty(alone)) == pytest.approx(10.0 * 2 / 4)
    assert float(test.penalty(paired)) == pytest.approx(10.0 * 1 / 4)
    for values in (alone, paired):
        residuals = test.residuals(values)
        assert float(jnp.sum(residuals**2)) == pytest.approx(float(test.penalty(values)))


def test_the_stress_certifications_run_the_paper_design_on_the_same_members():
    scenario, paper = seed2.make_scenario("etarc", horizon=0.05)
    draws = seed2.stress_uncertainty(
        seed2.STRESS_TRAINING_AMPLITUDE, seed2.STRESS_TRAINING_FREQUENCY
    )
    test = tuning.Certification(
        scenario=scenario, uncertainty=draws, members=2, failure_penalty=10.0, reference=paper
    )
    values = jax.jit(lambda g: test.values(g, jax.random.key(1)))(paper)
    # the reference is the design itself here, so it holds exactly where the design holds
    np.testing.assert_array_equal(values["reference_ok"], values["ok"])
    # and the loss's derivative is the design's alone (the reference enters by its ok flags)
    limit = (tuning.Constraint("l2sq_mm2_s", 1e-3),)
    plain = tuning.Certification(
        scenario=scenario, uncertainty=draws, members=2, constraints=limit, failure_penalty=10.0
    )
    with_reference = tuning.Certification(
        scenario=scenario,
        uncertainty=draws,
        members=2,
        constraints=limit,
        failure_penalty=10.0,
        reference=paper,
    )

    def loss(test):
        return lambda g: test.penalty(test.values(g, jax.random.key(1)))

    g_plain = jax.grad(loss(plain))(paper)
    g_reference = jax.grad(loss(with_reference))(paper)
    for a, b in zip(jax.tree.leaves(g_plain), jax.tree.leaves(g_reference), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=0)
