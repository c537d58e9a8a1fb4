"""Units declared once, in the fields: every gain and physical parameter carries its unit in its
field's metadata, `jarc.extend.unit_of` reads it by dotted name, and the tuner's spaces, files and
messages take it from there (no table of units by bare field name)."""

import json
import subprocess
import sys

import jax
import numpy as np
import pytest

import jarc
import tuning
from jarc.studies import cylinder, quarter_car
from tuning.papers import cylinder as seed2, quarter_car as seed1


def _default_spaces():
    """Every default space of the tuner with the default gains of its controller."""
    spaces = []
    for controller, kind in quarter_car.MONTECARLO_CONTROLLERS.items():
        _, gains = quarter_car.make_scenario(kind, horizon=0.1)
        spaces.append((f"quarter car {controller}", seed1.make_space(controller), gains))
    for trigger in seed2.TRIGGERS:
        _, gains = seed2.make_scenario(trigger, horizon=0.1)
        spaces.append((f"cylinder {trigger}", seed2.make_space(trigger), gains))
    return spaces


SPACES = _default_spaces()


@pytest.mark.parametrize("label, space, gains", SPACES, ids=[label for label, _, _ in SPACES])
def test_every_tuned_name_of_every_default_space_has_its_unit(label, space, gains):
    assert all(space.units), (label, space.names, space.units)
    assert space.units == tuple(jarc.extend.unit_of(gains, name) for name in space.names), label
    space.check(gains)  # the gains' units agree with the space's


def test_the_units_of_the_default_spaces():
    assert seed1.one_state_space().units == ("1/s", "N^2/s", "N^2/s")
    assert seed1.two_state_space().units == (
        "1/s",
        "N^2/s",
        "N^2/s",
        "1/s",
        "N",
        "N^2/s",
    )
    # eta of d(eps)/dt = +-eta s_k^2 with eps in N^2/s and s_k in N: 1/s^2
    assert seed1.eps_adaptive_space().units == ("1/s", "1/s^2", "1/s^2", "N", "N^2/s")
    assert seed2.make_space("etarc").units == ("1/s", "1/s", "1/s", "-", "V")


def test_unit_of_reads_dotted_names_and_entries():
    gains = jarc.ARCGains()
    assert jarc.extend.unit_of(gains, "p1") == "1/s"
    assert jarc.extend.unit_of(gains, "filter_damping") == "-"
    assert [jarc.extend.unit_of(gains, f"lq_gain[{i}]") for i in range(4)] == [
        "N/m",
        "N s/m",
        "N/m",
        "N s/m",
    ]
    assert jarc.extend.unit_of(gains, "lq_gain") == "(N/m, N s/m, N/m, N s/m)"
    wrapped = jarc.EpsilonAdaptationGains(inner=jarc.TwoStateARCGains())
    assert jarc.extend.unit_of(wrapped, "inner.one_state.eps11") == "N^2/s"
    assert jarc.extend.unit_of(wrapped, "eta1") == "1/s^2"
    cylinder_gains = jarc.CylinderARCGains.exp2()
    assert jarc.extend.unit_of(cylinder_gains, "trigger.m") == "V"
    assert jarc.extend.unit_of(cylinder_gains, "trigger.sigma") == "-"
    assert jarc.extend.unit_of(cylinder_gains, "theta_min[4]") == "Pa"
    assert (
        jarc.extend.unit_of(cylinder_gains, "Gamma[1]") == "theta_i/(s tau_i)"
    )  # one for all entries
    # the plants' physical parameters too
    assert jarc.extend.unit_of(jarc.QuarterCar(), "servo_valve_gain") == "m/A"
    assert jarc.extend.unit_of(jarc.SingleRodCylinder(), "valve_flow_gain_1") == "m^3/(s V Pa^0.5)"
    # a whole scenario, down to its plant and its controller's trigger relaxation
    scenario, _ = cylinder.make_scenario("etarc", horizon=0.1)
    assert jarc.extend.unit_of(scenario, "plant.mass") == "kg"
    assert jarc.extend.unit_of(scenario, "controller.inner.model.bulk_modulus") == "Pa"


def test_a_class_is_enough_to_read_units():
    # the units are the class's: reading them builds no array (a space before JAX starts)
    assert jarc.extend.unit_of(jarc.CylinderARCGains, "trigger.m") == "V"
    assert jarc.extend.unit_of(jarc.ARCGains, "lq_gain[2]") == "N/m"
    assert jarc.extend.unit_of(jarc.TwoStateARCGains, "one_state.p1") == "1/s"
    # through a union annotation, the module that has the field
    assert jarc.extend.unit_of(jarc.EpsilonAdaptationGains, "inner.p1") == "1/s"
    assert jarc.extend.unit_of(jarc.EpsilonAdaptationGains, "inner.one_state.eps12") == "N^2/s"
    with pytest.raises(ValueError, match=r"unknown name 'inner.q'"):
        jarc.extend.unit_of(jarc.EpsilonAdaptationGains, "inner.q")
    with pytest.raises(ValueError, match=r"reaches a TriggerGains, not a number"):
        jarc.extend.unit_of(jarc.CylinderARCGains, "trigger")


def test_the_default_spaces_start_no_jax_computation():
    # `jarc tune ... --devices N` builds its space before it sets the CPU devices up
    code = (
        "import tuning, jarc\n"
        "from jarc.studies import quarter_car\n"
        "for c in quarter_car.MONTECARLO_CONTROLLERS:\n"
        "    tuning.papers.quarter_car.make_space(c)\n"
        "for t in tuning.papers.cylinder.TRIGGERS:\n"
        "    tuning.papers.cylinder.make_space(t)\n"
        "jarc.use_cpu_devices(2)\n"
        "print('ok')\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=300, check=True
    )
    assert out.stdout.strip().splitlines()[-1] == "ok"


def test_two_fields_named_alike_keep_their_own_units():
    # k1: the cylinder ARC's position-loop pole, the quarter-car force model's 2 A_p^2
    assert jarc.extend.unit_of(jarc.CylinderARCGains(), "k1") == "1/s"
    force_model = jarc.control.ForceModel.from_plant(jarc.QuarterCar())
    assert jarc.extend.unit_of(force_model, "k1") == "m^4"
    controller = jarc.OneStateARC.from_plant(jarc.QuarterCar())
    assert jarc.extend.unit_of(controller, "model.k1") == "m^4"
    # m: the trigger's absolute threshold (V); the cylinder's mass is another field (kg)
    assert jarc.extend.unit_of(jarc.TriggerGains(), "m") == "V"
    assert jarc.extend.unit_of(jarc.SingleRodCylinder(), "mass") == "kg"
    # the same name in one tree at two places: the one-state step's p1 and the second step's p2
    two_state = jarc.TwoStateARCGains()
    assert jarc.extend.unit_of(two_state, "one_state.eps11") == jarc.extend.unit_of(
        two_state, "eps2"
    )
    assert jarc.extend.unit_of(two_state, "delta") == "N"


def test_an_unknown_name_is_a_clear_error():
    gains = jarc.CylinderARCGains()
    with pytest.raises(ValueError, match=r"unknown name 'sigma': the tree \(CylinderARCGains\)"):
        jarc.extend.unit_of(gains, "sigma")  # now trigger.sigma
    with pytest.raises(ValueError, match=r"'trigger.q': trigger \(TriggerGains\) has no field 'q'"):
        jarc.extend.unit_of(gains, "trigger.q")
    with pytest.raises(ValueError, match=r"its fields are \['sigma', 'm', 'xi0'"):
        jarc.extend.unit_of(gains, "trigger.q")
    with pytest.raises(ValueError, match=r"reaches a TriggerGains, not a number"):
        jarc.extend.unit_of(gains, "trigger")
    with pytest.raises(ValueError, match=r"one unit per entry of 7, so give one index below 7"):
        jarc.extend.unit_of(gains, "theta_min[7]")
    with pytest.raises(ValueError, match="is not a dotted path"):
        jarc.extend.unit_of(gains, "k1..K2")
    with pytest.raises(ValueError, match=r"unknown gain 'sigma'"):
        tuning.GainSpace.from_bounds({"sigma": (0.01, 0.5)}, like=gains)


def test_a_space_for_other_gains_and_a_file_of_another_controller_are_refused(tmp_path):
    # a space built for gains whose k1 is another quantity (a force model's m^4)
    space = tuning.GainSpace(("k1",), (10.0,), (300.0,), (True,), ("m^4",))
    with pytest.raises(ValueError, match=r"'k1': the space's bounds are in m\^4, but .* 1/s"):
        space.check(jarc.CylinderARCGains())
    cylinder_gains = jarc.CylinderARCGains.exp2()
    cylinder_space = seed2.make_space("etarc")
    path = tuning.save_gains(
        tmp_path / "gains.json", cylinder_gains, cylinder_space, cylinder_gains
    )
    entries = json.loads(path.read_text())["gains"]
    assert {n: e["unit"] for n, e in entries.items()} == dict(
        zip(cylinder_space.names, cylinder_space.units)
    )
    loaded = tuning.load_gains(path, like=cylinder_gains)
    for a, b in zip(jax.tree_util.tree_leaves(loaded), jax.tree_util.tree_leaves(cylinder_gains)):
        np.testing.assert_array_equal(a, b)
    # a file whose gain is named alike but is in another unit
    entries["k1"]["unit"] = "m^4"
    (tmp_path / "other.json").write_text(
        json.dumps({"format": "jarc-tuned-gains/1", "gains": entries})
    )
    with pytest.raises(ValueError, match=r"gain 'k1' is in m\^4 in the file but in 1/s"):
        tuning.load_gains(tmp_path / "other.json", like=cylinder_gains)


def test_the_checks_read_their_units_from_the_fields():
    with pytest.raises(ValueError, match=r"EpsilonAdaptationGains.eta1 must be >= 0, .* 1/s\^2"):
        jarc.EpsilonAdaptationGains(inner=jarc.ARCGains(), eta1=-1.0).validate()
    with pytest.raises(ValueError, match=r"ARCGains.filter_damping must be > 0, .*dimensionless"):
        jarc.ARCGains(filter_damping=0.0).validate()
    with pytest.raises(ValueError, match=r"CylinderARCGains.trigger.m must be > 0, got 0.0 V"):
        jarc.CylinderARCGains.exp2(m=0.0).validate()
    with pytest.raises(ValueError, match=r"SingleRodCylinder.mass must be > 0, got -1.0 kg"):
        jarc.SingleRodCylinder(mass=-1.0).validate()
