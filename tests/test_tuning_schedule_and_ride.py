"""The tuning problems of the learned eps schedule (`"eps-schedule"`) and of the LQ weights with
the one-state ARC (`"lq-arc"`): their spaces, units and starts, monotone schedules over the whole
box, the ride objective's limits, and their bad input before any work (library and command
line)."""

import re

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jarc
import tuning
from jarc.cli import main
from tuning.papers import quarter_car as seed1


def test_eps_schedule_space_is_monotone_over_its_whole_box():
    problem = seed1.make_problem("eps-schedule")
    space = problem.space
    assert space.names[:2] == ("inner.p1", "eps_start")
    assert space.units == ("1/s",) + ("N^2/s",) * 6
    assert isinstance(problem.scenario.controller, jarc.control.EpsilonSchedule)
    problem.scenario.validate(problem.base_gains)
    low, high = space.coordinate_bounds()
    rng = np.random.default_rng(1)
    for z in rng.uniform(low, high, size=(50, space.size)):
        g = problem.gains(jnp.asarray(z))
        values = np.asarray(jarc.control.knot_values(g.eps_start, g.eps_increments))
        assert np.all(np.diff(values) > 0)
        assert values[0] == pytest.approx(np.exp(z[1]), rel=1e-12)


def test_eps_schedule_space_rejects_a_gain_the_controller_does_not_have():
    with pytest.raises(ValueError, match=r"unknown gain\(s\) \['eta1'\]"):
        seed1.make_problem("eps-schedule", gains=["inner.p1", "eta1"])
    with pytest.raises(ValueError, match=r"EpsilonScheduleGains.*no field 'eps_knots'"):
        tuning.GainSpace.from_bounds(
            {"eps_knots[0]": (1.0, 2.0)},
            like=jarc.control.EpsilonSchedule(
                seed1.make_scenario("eps-schedule")[0].controller.inner
            ).default_gains(),
        )


def test_eps_schedule_knots_set_the_size_and_start_from_the_same_map():
    knots = jarc.control.even_knots(11)
    assert knots == pytest.approx(np.arange(0.0, 22.0, 2.0), abs=1e-12)
    problem = seed1.make_problem("eps-schedule", knots=knots, stress_members=1)
    assert problem.space.size == 12
    assert problem.space.names[-1] == "eps_increments[9]"
    assert problem.scenario.controller.knots == knots
    # every certification runs the same schedule (the loss would not trace otherwise)
    for certification in problem.objective.certification:
        assert certification.scenario.controller.knots == knots
    (main_set, *_) = seed1.make_heldout_sets(
        "eps-schedule", key=jax.random.key(0), members=2, test_members=2, knots=knots
    )
    assert main_set.scenario.controller.knots == knots
    problem.scenario.validate(problem.base_gains)
    # the start: the default map (0, 2.5, 5, 7.5, 10, 20 N -> 15000 ... 100500 N^2/s) read at
    # the new knots by numpy, each rise at least 10 N^2/s (the space's lower bound)
    default = seed1.make_problem("eps-schedule").base_gains
    default_values = np.asarray(jarc.control.knot_values(default.eps_start, default.eps_increments))
    want = np.interp(knots, jarc.control.DEFAULT_INDICATOR_KNOTS, default_values)
    got = np.asarray(
        jarc.control.knot_values(problem.base_gains.eps_start, problem.base_gains.eps_increments)
    )
    assert np.all(np.diff(got) >= 10.0 - 1e-9)
    np.testing.assert_allclose(got, want, atol=10.0 * len(knots))
    low, high = problem.space.coordinate_bounds()
    assert np.all(problem.start >= low) and np.all(problem.start <= high)


def test_eps_schedule_knots_bad_input_names_the_knots_and_unit():
    with pytest.raises(ValueError, match=r"knots.*strictly increasing.*N"):
        seed1.make_problem("eps-schedule", knots=(0.0, 5.0, 5.0))
    with pytest.raises(ValueError, match=r"knots: only the eps-schedule controller"):
        seed1.make_problem("one-state", knots=(0.0, 5.0))
    with pytest.raises(ValueError, match=r"knots: need an integer count >= 2, got 1"):
        jarc.control.even_knots(1)


def test_lq_arc_problem_space_objective_and_heldout_limits():
    problem = seed1.make_problem("lq-arc")
    assert problem.space.names[:5] == tuple(f"state_weights[{i}]" for i in range(4)) + (
        "force_weight",
    )
    assert problem.space.units[:5] == ("1/m^2", "s^2/m^2", "1/m^2", "s^2/m^2", "1/N^2")
    assert problem.objective.terms == (("body_acceleration_rms", 1.0, 1.0),)
    assert problem.objective.risk == "mean"
    metrics = {c.metric for c in problem.objective.constraints}
    assert {"suspension_travel_max", "tyre_load_rms", "force_error_std"} <= metrics
    barriers = {b.metric for b in problem.objective.barriers}
    assert {"suspension_travel_max", "tyre_load_rms", "current_saturation_fraction"} <= barriers
    with_margin = seed1.make_problem("lq-arc", margin=True)
    assert "stability_margin" in {b.metric for b in with_margin.objective.barriers}
    (main_set, *_) = seed1.make_heldout_sets(
        "lq-arc", key=jax.random.key(0), members=4, test_members=2
    )
    assert main_set.paired[0] == "body_acceleration_rms"
    assert main_set.limits["suspension_travel_max"] == seed1.SUSPENSION_TRAVEL_LIMIT
    assert main_set.limits["tyre_load_rms"] == seed1.TYRE_LOAD_LIMIT


def test_lq_arc_start_is_brysons_weights_and_ill_posed_weights_fail_before_work():
    problem = seed1.make_problem("lq-arc")
    k = np.asarray(problem.scenario.controller.lq_gain(problem.base_gains))
    assert k[3] == pytest.approx(2980.6, rel=1e-3)  # the skyhook gain near the paper's 3e3
    bad = eqx.tree_at(lambda g: g.force_weight, problem.base_gains, jnp.asarray(-1e-5))
    with pytest.raises(ValueError, match=r"LQRDesignGains\.force_weight.*1/N\^2"):
        problem.scenario.validate(bad)
    with pytest.raises(ValueError, match=r"log coordinates need positive bounds.*1/N\^2"):
        tuning.GainSpace.from_bounds(
            {"force_weight": (0.0, 1.0)},
            log={"force_weight": True},
            like=jarc.control.LQRDesignGains,
        )


TINY = ["--steps", "1", "--members", "4", "--validation-members", "4", "--heldout", "4"]


@pytest.mark.parametrize(
    "controller, args, message",
    [
        ("eps-schedule", ["--gains", "inner.p1,eta1"], r"unknown gain\(s\) \['eta1'\]"),
        ("lq-arc", ["--gains", "state_weights[4]"], r"unknown gain\(s\) \['state_weights\[4\]'\]"),
        ("eps-schedule", ["--horizon", "0.0005"], r"--horizon"),
        ("eps-schedule", ["--knots", "1"], r"--knots '1'.*integer count >= 2"),
        ("eps-schedule", ["--knots", "0,4,3"], r"--knots '0,4,3'.*strictly increasing.*N"),
        ("one-state", ["--knots", "5"], r"--knots: only --controller eps-schedule"),
    ],
)
def test_jarc_tune_new_controllers_bad_input_is_exit_2(tmp_path, capsys, controller, args, message):
    out = tmp_path / "tune"
    code = main(
        ["tune", "quarter-car", "--controller", controller, *TINY, "--out", str(out), *args]
    )
    err = capsys.readouterr().err
    assert code == 2
    assert re.search(message, err), err
    assert not out.exists()
