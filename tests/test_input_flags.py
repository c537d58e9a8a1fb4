"""Every command checks its flags before any work: a bad value is exit 2 with one line naming
the flag, the value and the unit, before `--out` is created, before JAX's runtime starts and
before anything compiles; a used `--out` is reused only with `--resume` or `--overwrite`.
Property tests draw bad values per flag (`jarc.cli.main` in this process: a check that let a
value through would reach the runtime, which this process has started already, and say so)."""

import json
import math

import pytest
from hypothesis import HealthCheck, example, given, settings, strategies as st

import jarc
from jarc.cli import main


CORES = jarc.runtime.usable_cores()

MC = ["montecarlo", "quarter-car", "--n", "4", "--chunk", "2", "--block", "2"]
MC += ["--horizon", "0.05", "--no-progress"]
MC_CYL = ["montecarlo", "cylinder", "--n", "2", "--chunk", "2", "--block", "2"]
MC_CYL += ["--horizon", "0.05", "--no-progress", "--controller", "rc"]
TUNE = ["tune", "quarter-car", "--steps", "1", "--members", "2", "--validation-members", "2"]
TUNE += ["--heldout", "2", "--test-members", "2", "--screen", "0", "--baselines", "none"]
TUNE += ["--horizon", "0.05", "--heldout-horizon", "0.05", "--risk", "mean", "--no-progress"]
TUNE_CYL = ["tune", "cylinder", "--trigger", "arc", "--steps", "1", "--members", "2"]
TUNE_CYL += ["--validation-members", "2", "--heldout", "2", "--screen", "0"]
TUNE_CYL += ["--baselines", "none", "--horizon", "0.05", "--heldout-horizon", "0.05"]
TUNE_CYL += ["--rate-limit", "none", "--certify", "0", "--no-progress"]
SIM = ["simulate", "quarter-car", "--horizon", "0.05"]

COMMANDS = {"mc": MC, "mc-cyl": MC_CYL, "tune": TUNE, "tune-cyl": TUNE_CYL, "sim": SIM}


def _refused(tmp_path, capsys, command, flags, *fragments):
    """Run `command` + `flags` into a fresh `--out`: exit 2, one line naming `fragments`,
    nothing created, the runtime never reached."""
    out = tmp_path / "never-created"
    code = main([*COMMANDS[command], "--out", str(out), *flags])
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert code == 2, err
    assert len(lines) == 1 and lines[0].startswith("jarc: error: "), err
    assert "before the first JAX computation" not in err, err  # a check let the value through
    for fragment in fragments:
        assert fragment in lines[0], (fragment, lines[0])
    assert not out.exists(), "--out created although the flags were rejected"
    return lines[0]


SETTINGS = dict(
    max_examples=12, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)


def _bad_counts(minimum):
    return st.integers(max_value=minimum - 1, min_value=-(10**12))


@settings(**SETTINGS)
@given(
    flag=st.sampled_from([("--n", 1, "members"), ("--chunk", 2, "members"), ("--block", 2, "")]),
    value=st.data(),
    command=st.sampled_from(["mc", "mc-cyl"]),
)
def test_member_counts(tmp_path, capsys, flag, value, command):
    name, minimum, unit = flag
    v = value.draw(_bad_counts(minimum))
    _refused(
        tmp_path, capsys, command, [f"{name}={v}"], f"{name} must be an integer >= {minimum}", unit
    )


HORIZONS = (
    st.floats(max_value=0.0)
    | st.sampled_from([math.nan, math.inf, -math.inf])
    | st.floats(min_value=1e7, max_value=1e308)  # beyond any loop XLA runs, or any memory
    | st.floats(min_value=1e-9, max_value=5.0).filter(
        lambda h: abs(h * 2000 - round(h * 2000)) > 1e-6
    )
)


@settings(**SETTINGS)
@given(
    horizon=HORIZONS,
    where=st.sampled_from(
        [
            ("mc", "--horizon"),
            ("mc-cyl", "--horizon"),
            ("tune", "--horizon"),
            ("tune", "--heldout-horizon"),
            ("tune-cyl", "--horizon"),
            ("tune-cyl", "--heldout-horizon"),
            ("sim", "--horizon"),
        ]
    ),
)
@example(horizon=1e308, where=("sim", "--horizon"))
@example(horizon=1e6, where=("sim", "--horizon"))  # 448 GB of record: refused before compiling
@example(horizon=0.0003, where=("tune", "--heldout-horizon"))
def test_horizons(tmp_path, capsys, horizon, where):
    command, flag = where
    line = _refused(tmp_path, capsys, command, [f"{flag}={horizon!r}"], flag)
    assert " s" in line or "GB" in line, line


def test_a_sample_rate_beyond_any_loop_is_refused(tmp_path, capsys):
    _refused(tmp_path, capsys, "sim", ["--fs=1e308"], "--fs 1e+308 Hz", "at most")


@settings(**SETTINGS)
@given(
    seed=st.integers(min_value=2**63, max_value=10**30) | st.integers(max_value=-1),
    command=st.sampled_from(sorted(COMMANDS)),
)
@example(seed=99999999999999999999, command="mc")
def test_seeds(tmp_path, capsys, seed, command):
    _refused(tmp_path, capsys, command, [f"--seed={seed}"], "--seed", str(seed))


@settings(**SETTINGS)
@given(
    devices=st.integers(max_value=0) | st.integers(min_value=CORES + 1, max_value=10**6),
    command=st.sampled_from(["mc", "mc-cyl", "tune", "tune-cyl"]),
)
@example(devices=1000, command="mc")
@example(devices=100000, command="tune")
def test_device_counts(tmp_path, capsys, devices, command):
    _refused(tmp_path, capsys, command, [f"--devices={devices}"], "--devices", f"[1, {CORES}]")


@pytest.mark.parametrize(
    "flags, fragment",
    [
        (["--num-processes=0"], "--num-processes must be an integer >= 1"),
        (["--num-processes=2", "--process-id=2"], "--process-id must be an integer in [0,"),
        (["--process-id=-1"], "--process-id"),
        (["--coordinator=localhost"], "--coordinator must be host:port"),
        (["--coordinator=host:99999"], "--coordinator must be host:port"),
    ],
)
def test_process_flags(tmp_path, capsys, flags, fragment):
    _refused(tmp_path, capsys, "mc", flags, fragment)


NETWORKS = st.one_of(
    st.text("abcxyz!?", min_size=1, max_size=6).map(lambda t: f"ratecap:{t}"),
    st.sampled_from(["ratecap:0", "ratecap:-250", "ratecap:nan", "ratecap:inf", "ratecap:"]),
    st.sampled_from(["ratecap:250@0.002", "ideal@1", "ideal@abc", "congestion@0"]),
    st.text("abcdefghijklmnopqrstuvwxyz", min_size=1, max_size=8).filter(
        lambda t: t not in ("ideal", "congestion")
    ),
)


@settings(**SETTINGS)
@given(network=NETWORKS, command=st.sampled_from(["mc-cyl", "tune-cyl"]))
@example(network="ratecap:abc", command="mc-cyl")
def test_networks(tmp_path, capsys, network, command):
    _refused(tmp_path, capsys, command, [f"--network={network}"], f"--network {network}")


@pytest.mark.parametrize(
    "bounds, fragment",
    [
        ("trigger.sigma=0.01:0.1,trigger.sigma=0.02:0.2", "'trigger.sigma' is given twice"),
        ("k1=1:nan", "must be finite"),
        ("k1=10:1", "LOW must be below HIGH"),
        ("k1=1", "is not NAME=LOW:HIGH"),
        ("k9=1:2", "--bounds k9=1:2"),
    ],
)
def test_bounds(tmp_path, capsys, bounds, fragment):
    cyl = ["--trigger=etarc", f"--bounds={bounds}"]
    _refused(tmp_path, capsys, "tune-cyl", cyl, "--bounds", fragment)


def test_a_road_class_is_checked_before_anything_runs(tmp_path, capsys):
    _refused(tmp_path, capsys, "sim", ["--road=iso", "--road-class=Z"], "--road-class", "'Z'")


@pytest.mark.parametrize("value", ["0", "-3", "2.5", "fine", ""])
@pytest.mark.parametrize("command", ["mc", "mc-cyl"])
def test_substeps_are_checked_before_anything_runs(tmp_path, capsys, value, command):
    _refused(
        tmp_path, capsys, command, ["--substeps", value], "--substeps", repr(value), "substeps"
    )


@pytest.mark.parametrize("command", ["mc", "tune"])
def test_resume_and_overwrite_contradict(tmp_path, capsys, command):
    _refused(tmp_path, capsys, command, ["--resume", "--overwrite"], "--resume and --overwrite")


@pytest.mark.parametrize("command", ["mc", "mc-cyl", "tune", "tune-cyl"])
def test_a_used_out_is_refused_without_resume_and_nothing_is_deleted(tmp_path, capsys, command):
    out = tmp_path / "used"
    checkpoints = out / "checkpoints"
    checkpoints.mkdir(parents=True)
    files = {checkpoints / "step-000005.json": b"{}", checkpoints / "step-000005.eqx": b"x"}
    for path, data in files.items():
        path.write_bytes(data)
    code = main([*COMMANDS[command], "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2, err
    assert err.startswith(f"jarc: error: --out {out}: holds the files of an earlier run "), err
    assert "--resume continues it, --overwrite replaces it" in err
    assert {p: p.read_bytes() for p in files} == files  # nothing deleted, nothing rewritten


def _uncertainty_file(tmp_path, text):
    path = tmp_path / "u.json"
    path.write_text(text)
    return path


@pytest.mark.parametrize(
    "text, fragment",
    [
        ("", "the file is empty"),
        ("3", "an uncertainty must be a JSON object"),
        ("null", "an uncertainty must be a JSON object"),
        ('{"parameters": [1, 2]}', "parameters must be an object"),
        ('{"parameters": {"plant.sprung_mass": 250}}', "plant.sprung_mass: a distribution"),
        (
            '{"parameters": {"plant.sprung_mass": {"kind": "uniform", "low": 200}}}',
            "needs ['high']",
        ),
        (
            '{"parameters": {"plant.sprung_mass": {"kind": "uniform", "low": "200", "high": 250}}}',
            "Uniform.low must be a number",
        ),
        ('{"perturb_model": "false", "parameters": {}}', "perturb_model must be true or false"),
        ("[" * 100_000 + "]" * 100_000, "nested too deeply"),
    ],
)
def test_an_uncertainty_file_is_read_before_anything_runs(tmp_path, capsys, text, fragment):
    path = _uncertainty_file(tmp_path, text)
    _refused(tmp_path, capsys, "mc", [f"--uncertainty={path}"], f"--uncertainty {path}: ", fragment)


def test_the_help_says_what_exit_2_covers(capsys):
    with pytest.raises(SystemExit):
        main(["--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "2 bad input, an unwritable or used --out included" in text
    assert "a file that could not be written (a full disk)" in text


def test_a_valid_uncertainty_file_passes_the_checks(tmp_path):
    # the same file format the checks refuse above is read back whole when it is right
    path = _uncertainty_file(
        tmp_path,
        json.dumps(
            {"parameters": {"plant.sprung_mass": {"kind": "uniform", "low": 200, "high": 260}}}
        ),
    )
    u = jarc.Uncertainty.from_json(str(path))
    assert u.parameters["plant.sprung_mass"] == jarc.distributions.Uniform(200, 260)
