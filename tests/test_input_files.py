"""Every input file is checked before any work: an uncertainty file (`jarc.Uncertainty.from_json`
and `validate` against the scenario it perturbs) and a tuned-gains file (`tuning.load_gains`).
Property tests mutate valid documents: any malformed one is a `ValueError` naming the file,
the field and the value, never another exception and never a silently different result."""

import json
import math
import pathlib

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings, strategies as st

import jarc
import tuning
from jarc.distributions import Choice, Fixed, LogNormal, Normal, RelativeUniform, Uniform
from jarc.studies import cylinder, quarter_car
from tuning._core import get_gain, set_gain
from tuning.papers import cylinder as seed2, quarter_car as seed1


HORIZON = 0.05


@pytest.fixture(scope="module")
def qc():
    return quarter_car.make_scenario("one_state", horizon=HORIZON)


@pytest.fixture(scope="module")
def cyl():
    return cylinder.make_scenario("rc", horizon=HORIZON)


def _write(tmp_path, payload=None, raw=None, name="u.json") -> pathlib.Path:
    path = tmp_path / name
    path.write_text(raw if raw is not None else json.dumps(payload))
    return path


# --- uncertainty files: the format ------------------------------------------------------------

VALID = {
    "label": "a test",
    "perturb_model": False,
    "parameters": {
        "plant.sprung_mass": {"kind": "uniform", "low": 200.0, "high": 280.0},
        "plant.bulk_modulus": {"kind": "relative_uniform", "spread": 0.2},
        "exogenous.amplitude": {"kind": "choice", "values": [0.005, 0.01], "weights": None},
        "plant.unsprung_mass": {"kind": "normal", "mean": 40.0, "std": 2.0},
        "plant.tyre_stiffness": {"kind": "lognormal", "median": 1.2e5, "sigma": 0.1},
        "plant.suspension_damping": {"kind": "fixed", "value": 400.0},
    },
}

#: Values that are not a finite number, as a file can hold them.
NOT_A_NUMBER = st.sampled_from(["200", "", None, True, False, [], [1.0], {}, {"a": 1}]) | (
    st.sampled_from([math.nan, math.inf, -math.inf])
)


def test_a_valid_file_round_trips(tmp_path, qc):
    scenario, _ = qc
    loaded = jarc.Uncertainty.from_json(str(_write(tmp_path, VALID)))
    loaded.validate(scenario)
    assert loaded.to_json() == {**VALID, "parameters": dict(sorted(VALID["parameters"].items()))}


def _mutations():
    """(mutated document, fragments the message must hold) for one change of `VALID`."""
    names = sorted(VALID["parameters"])
    name = st.sampled_from(names)
    scalar = st.sampled_from([n for n in names if VALID["parameters"][n]["kind"] != "choice"])
    choice = "exogenous.amplitude"

    def at(name, field, value):
        doc = json.loads(json.dumps(VALID))
        doc["parameters"][name][field] = value
        return doc

    def top(key, value):
        doc = json.loads(json.dumps(VALID))
        doc[key] = value
        return doc

    def field_of(name):
        fields = sorted(set(VALID["parameters"][name]) - {"kind", "weights"})
        return st.sampled_from(fields)

    bad_value = scalar.flatmap(
        lambda n: st.tuples(field_of(n), NOT_A_NUMBER).map(
            lambda fv: (at(n, fv[0], fv[1]), [n, fv[0]])
        )
    )
    bad_choice = st.tuples(st.integers(0, 1), NOT_A_NUMBER).map(
        lambda iv: (
            at(choice, "values", [iv[1] if i == iv[0] else 0.01 for i in range(2)]),
            [choice, "values"],
        )
    ) | st.sampled_from(["0.01", 0.01, None, {}]).map(
        lambda v: (at(choice, "values", v), [choice, "Choice.values"])
    )
    unknown_field = st.tuples(name, st.text("abcxyz_", min_size=3, max_size=8)).map(
        lambda nf: (at(nf[0], nf[1] + "_x", 1.0), [nf[0], nf[1] + "_x"])
    )
    missing_field = scalar.flatmap(
        lambda n: field_of(n).map(
            lambda f: (
                {
                    **VALID,
                    "parameters": {
                        **VALID["parameters"],
                        n: {k: v for k, v in VALID["parameters"][n].items() if k != f},
                    },
                },
                [n, f],
            )
        )
    )
    bad_kind = st.tuples(name, st.sampled_from(["uniformly", "", 3, None, "Uniform"])).map(
        lambda nk: (at(nk[0], "kind", nk[1]), [nk[0], "kind"])
    )
    not_an_object = st.tuples(name, NOT_A_NUMBER | st.floats(allow_nan=False)).map(
        lambda nv: (
            {**VALID, "parameters": {**VALID["parameters"], nv[0]: nv[1]}},
            [nv[0], "distribution"],
        )
    )
    bad_perturb = st.sampled_from(["false", "true", 0, 1, None, [], "no"]).map(
        lambda v: (top("perturb_model", v), ["perturb_model"])
    )
    bad_parameters = st.sampled_from([[], [1, 2], 3, "plant.sprung_mass", None, True]).map(
        lambda v: (top("parameters", v), ["parameters"])
    )
    bad_label = st.sampled_from([3, None, [], {}]).map(lambda v: (top("label", v), ["label"]))
    unknown_top = st.sampled_from(["parameter", "seed", "Parameters"]).map(
        lambda k: (top(k, {}), [k])
    )
    not_a_document = st.sampled_from([3, None, [], "x", [VALID], True]).map(
        lambda d: (d, ["uncertainty"])
    )
    return st.one_of(
        bad_value,
        bad_choice,
        unknown_field,
        missing_field,
        bad_kind,
        not_an_object,
        bad_perturb,
        bad_parameters,
        bad_label,
        unknown_top,
        not_a_document,
    )


@settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(case=_mutations())
def test_a_malformed_uncertainty_file_names_the_file_and_the_field(tmp_path, case):
    document, fragments = case
    path = _write(tmp_path, document)
    with pytest.raises(ValueError) as info:
        jarc.Uncertainty.from_json(str(path))
    message = str(info.value)
    assert message.startswith(str(path)), message
    for fragment in fragments:
        assert fragment in message, (fragment, message)
    assert "\n" not in message


@settings(
    max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(cut=st.integers(min_value=0, max_value=len(json.dumps(VALID)) - 1))
@example(cut=0)
def test_a_truncated_uncertainty_file_names_the_file(tmp_path, cut):
    path = _write(tmp_path, raw=json.dumps(VALID)[:cut])
    with pytest.raises(ValueError) as info:
        jarc.Uncertainty.from_json(str(path))
    assert str(info.value).startswith(f"{path}: "), str(info.value)


@pytest.mark.parametrize(
    "raw, match",
    [
        ("", "the file is empty"),
        ("   \n", "the file is empty"),
        ("[" * 100_000 + "]" * 100_000, "nested too deeply"),
        (
            '{"parameters": {"plant.sprung_mass": {"kind": "fixed", "value": 250}, '
            '"plant.sprung_mass": {"kind": "fixed", "value": 260}}}',
            "the key 'plant.sprung_mass' appears twice",
        ),
        ('{"parameters": {}, "parameters": {}}', "the key 'parameters' appears twice"),
        ("{'parameters': {}}", "not valid JSON"),
        (b"\xff\xfe".decode("latin-1"), "not valid JSON"),
    ],
)
def test_unreadable_uncertainty_text_is_named(tmp_path, raw, match):
    path = _write(tmp_path, raw=raw)
    with pytest.raises(ValueError, match=match) as info:
        jarc.Uncertainty.from_json(str(path))
    assert str(info.value).startswith(str(path))


def test_the_python_constructor_takes_no_string_for_a_flag():
    # "false" is a true string: a flag is a bool or an error, never bool("false")
    with pytest.raises(ValueError, match=r"perturb_model must be true or false, got 'false'"):
        jarc.Uncertainty({}, perturb_model="false")
    with pytest.raises(ValueError, match="parameters must be a dict"):
        jarc.Uncertainty([("plant.sprung_mass", Fixed(250.0))])


# --- uncertainty files: what applies to the scenario ----------------------------------------


def _refused(uncertainty, scenario, *fragments):
    with pytest.raises(ValueError) as info:
        uncertainty.validate(scenario)
    message = str(info.value)
    for fragment in fragments:
        assert fragment in message, (fragment, message)
    return message


@pytest.mark.parametrize("name", ["road.speed", "road.roughness"])
def test_a_random_road_does_not_apply_to_the_cylinder(cyl, name):
    scenario, _ = cyl
    dist = Uniform(10.0, 20.0) if name == "road.speed" else Fixed(6.4e-5)
    _refused(jarc.Uncertainty({name: dist}), scenario, name, "does not apply", "LoadForce")


@pytest.mark.parametrize(
    "name, dist, owner",
    [
        ("controller.sample_period", Uniform(4e-4, 6e-4), "OneStateARC"),
        ("sensor.bits", Choice([10, 12]), "SensorChain"),
        ("driver.bits", Choice([10, 12]), "CurrentDriver"),
        ("integrator.substeps", Choice([5, 10]), "FixedStep"),
    ],
)
def test_a_static_field_cannot_be_drawn(qc, name, dist, owner):
    scenario, _ = qc
    if name.startswith("integrator"):  # not a root a parameter may name at all
        _refused(jarc.Uncertainty({name: dist}), scenario, "unknown parameter", name)
        return
    _refused(jarc.Uncertainty({name: dist}), scenario, name, "static field", owner)


def test_a_path_to_a_module_is_not_a_number(qc):
    scenario, _ = qc
    _refused(jarc.Uncertainty({"plant": Fixed(1.0)}), scenario, "plant", "not a number")


def test_y0_entries_are_drawn_where_the_scenario_takes_them(qc, cyl):
    scenario, gains = qc
    u = jarc.Uncertainty({"y0[4]": Uniform(-10.0, 10.0)})  # the actuator force, N
    u.validate(scenario)
    result = jarc.montecarlo(scenario, u, gains, n=2, key=1, block=2, progress=False)
    key = jax.random.fold_in(jax.random.key(1), 0)
    member = u.apply(scenario, u.draw(key, scenario), key)
    assert float(member.y0[4]) == pytest.approx(float(result.draws["y0[4]"][0]))
    np.testing.assert_array_equal(
        np.asarray(member.y0[:4]), np.asarray(scenario.plant.equilibrium())[:4]
    )
    assert result.ok.all()
    # the cylinder computes its initial state from each member's plant and load
    _refused(u, cyl[0], "y0[4]", "does not apply", "initial_state")


@settings(max_examples=15, deadline=None)
@given(factor=st.floats(min_value=1.01e6, max_value=1e300))
@example(factor=math.inf)
def test_a_range_far_beyond_the_nominal_is_refused(qc, factor):
    scenario, _ = qc
    high = 243.0 * factor  # the sprung mass's nominal is 243 kg
    u = jarc.Uncertainty({"plant.sprung_mass": Uniform(200.0, high)})
    if math.isfinite(high):
        _refused(u, scenario, "plant.sprung_mass", "kg", "times the nominal")
    else:
        _refused(u, scenario, "plant.sprung_mass", "must be finite")


def test_a_range_of_no_finite_width_is_refused(qc):
    scenario, _ = qc
    u = jarc.Uncertainty({"exogenous.phase": Uniform(-1e308, 1e308)})  # width overflows
    _refused(u, scenario, "exogenous.phase", "not a finite range")
    lognormal = jarc.Uncertainty({"plant.sprung_mass": LogNormal(243.0, 1000.0)})
    _refused(lognormal, scenario, "plant.sprung_mass", "LogNormal sigma must be <= 10")


def test_crossed_bounds_of_the_controller_model_are_refused(qc):
    scenario, _ = qc
    high = float(scenario.controller.model.theta1_max)
    u = jarc.Uncertainty({"controller.model.theta1_min": Fixed(1.2 * high)})
    _refused(u, scenario, "theta1_min", "theta1_max", "N/m^5")
    # the controller itself refuses them, so a run built by hand does too
    bad = jarc.OneStateARC.from_plant(jarc.QuarterCar(), theta1_min_factor=2.0)
    with pytest.raises(ValueError, match="ForceModel.theta1_min must be <= theta1_max"):
        bad.validate(bad.default_gains())


@pytest.mark.parametrize(
    "dist, match",
    [
        (
            Uniform("200", 250.0),
            r"Uniform.low must be a number \(in the units of plant.sprung_mass\), got '200'",
        ),
        (Uniform(200.0, True), r"Uniform.high must be a number .* got True"),
        (Normal(243.0, math.nan), r"Normal.std must be finite"),
        (RelativeUniform(None), r"RelativeUniform.spread must be a number \(dimensionless\)"),
        (Choice([200.0, "a"]), r"Choice.values\[1\] must be a number"),
        (Choice([200.0, 250.0], [1.0, math.inf]), r"Choice.weights\[1\] must be finite"),
        (Fixed([250.0]), r"Fixed.value must be a number"),
    ],
)
def test_python_distributions_are_checked_like_files(qc, dist, match):
    scenario, _ = qc
    with pytest.raises(ValueError, match=match):
        jarc.Uncertainty({"plant.sprung_mass": dist}).validate(scenario)


def test_the_default_uncertainties_pass(qc, cyl):
    quarter_car.default_uncertainty().validate(qc[0])
    cylinder.default_uncertainty().validate(cyl[0])
    scenario, _ = seed2.make_scenario("etarc", horizon=HORIZON)
    seed2.training_uncertainty("etarc").validate(scenario)


# --- tuned-gains files ----------------------------------------------------------------------


@pytest.fixture(scope="module")
def saved(tmp_path_factory):
    _, paper = quarter_car.make_scenario("one_state", horizon=HORIZON)
    space = seed1.make_space("one-state")
    tuned = set_gain(paper, "p1", jnp.asarray(321.0))
    path = tuning.save_gains(tmp_path_factory.mktemp("gains") / "gains.json", tuned, space, paper)
    return json.loads(path.read_text()), paper, space


def test_saved_gains_load_back_exactly(tmp_path, saved):
    document, paper, space = saved
    path = _write(tmp_path, document, name="gains.json")
    for kwargs in ({}, {"space": space}):
        loaded = tuning.load_gains(path, like=paper, **kwargs)
        assert float(get_gain(loaded, "p1")) == 321.0
        assert float(get_gain(loaded, "eps11")) == float(paper.eps11)


def _gain_mutations():
    names = ["p1", "eps11", "eps12"]
    name = st.sampled_from(names)

    def edit(document, fn):
        doc = json.loads(json.dumps(document))
        fn(doc)
        return doc

    def set_field(n, field, value):
        return lambda d: d["gains"][n].__setitem__(field, value)

    number_fields = st.sampled_from(["value", "paper", "low", "high"])
    cases = [
        st.tuples(name, number_fields, NOT_A_NUMBER).map(lambda c: (set_field(*c), [c[0], c[1]])),
        st.tuples(name, st.sampled_from(["log"]), st.sampled_from(["true", 1, None, 0.0])).map(
            lambda c: (set_field(*c), [c[0], "log"])
        ),
        st.tuples(name, st.sampled_from(["unit"]), st.sampled_from(["Hz", "", "rad/s", 3])).map(
            lambda c: (set_field(*c), [c[0], "unit" if c[2] == 3 else "in the file"])
        ),
        name.map(lambda n: (lambda d: d["gains"].pop(n), [n, "missing"])),
        st.just((lambda d: d.__setitem__("gains", {}), ["'gains' is empty"])),
        st.sampled_from([[], [1, 2], 3, None, "p1"]).map(
            lambda v: (lambda d: d.__setitem__("gains", v), ["'gains' must be an object"])
        ),
        st.tuples(name, NOT_A_NUMBER | st.floats(allow_nan=False)).map(
            lambda c: (lambda d: d["gains"].__setitem__(c[0], c[1]), [f"gain {c[0]!r} must"])
        ),
        st.tuples(name, st.sampled_from(["valeu", "units", "bounds"])).map(
            lambda c: (set_field(c[0], c[1], 1.0), [c[0], c[1]])
        ),
        name.map(lambda n: (lambda d: d["gains"][n].pop("low"), [n, "missing ['low']"])),
        st.sampled_from(["jarc-tuned-gains/2", None, 1]).map(
            lambda v: (lambda d: d.__setitem__("format", v), ["not a tuned-gains file"])
        ),
        st.just((lambda d: d["gains"].__setitem__("p9", d["gains"]["p1"]), ["p9"])),
    ]
    return st.one_of(*cases)


@settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(case=_gain_mutations())
def test_a_malformed_gains_file_names_the_file_and_the_gain(tmp_path, saved, case):
    document, paper, space = saved
    fn, fragments = case
    doc = json.loads(json.dumps(document))
    fn(doc)
    path = _write(tmp_path, doc, name="gains.json")
    for kwargs in ({}, {"space": space}):
        with pytest.raises(ValueError) as info:
            tuning.load_gains(path, like=paper, **kwargs)
        message = str(info.value)
        assert message.startswith(str(path)), message
        for fragment in fragments:
            assert fragment in message, (fragment, message)


@settings(
    max_examples=20, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    name=st.sampled_from(["p1", "eps11", "eps12"]),
    above=st.booleans(),
    fraction=st.floats(min_value=1e-6, max_value=0.999),
)
def test_a_gain_outside_its_bounds_is_refused(tmp_path, saved, name, above, fraction):
    document, paper, _ = saved
    doc = json.loads(json.dumps(document))
    entry = doc["gains"][name]
    # beyond the bounds by a relative `fraction` (far beyond the 1e-12 rounding slack)
    entry["value"] = entry["high"] * (1 + fraction) if above else entry["low"] * (1 - fraction)
    path = _write(tmp_path, doc, name="gains.json")
    with pytest.raises(ValueError, match=rf"gain '{name}' = .* lies outside its bounds"):
        tuning.load_gains(path, like=paper)


def test_a_gains_file_of_other_bounds_is_refused_against_the_space(tmp_path, saved):
    document, paper, space = saved
    doc = json.loads(json.dumps(document))
    doc["gains"]["p1"]["low"] = 100.0  # the value 321 stays inside: only the space can tell
    path = _write(tmp_path, doc, name="gains.json")
    tuning.load_gains(path, like=paper)  # the file alone is consistent
    with pytest.raises(ValueError, match=r"gain 'p1': the file's bounds \[100.0, 2000.0\] 1/s"):
        tuning.load_gains(path, like=paper, space=space)
    narrow = space.select(["p1", "eps11"])  # a space without eps12: the file is of another
    with pytest.raises(ValueError, match=r"\['eps12'\] in 'gains' are not the space's"):
        tuning.load_gains(_write(tmp_path, document, name="g2.json"), like=paper, space=narrow)


@pytest.mark.parametrize(
    "raw, match",
    [
        ("", "the file is empty"),
        ('{"format": "jarc-tuned-gains/1", "gains": {"p1": {}, "p1": {}}}', "appears twice"),
        ("{", "not valid JSON"),
    ],
)
def test_unreadable_gains_text_is_named(tmp_path, saved, raw, match):
    _, paper, _ = saved
    path = _write(tmp_path, raw=raw, name="gains.json")
    with pytest.raises(ValueError, match=match) as info:
        tuning.load_gains(path, like=paper)
    assert str(info.value).startswith(str(path))
