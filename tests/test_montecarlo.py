"""`jarc.Scenario`, `jarc.Uncertainty` and `jarc.montecarlo`: draws from explicit keys, member i
the same whatever the chunk, n or device count, resumable chunk files, a diverging member
counted as a failure, bad input named."""

import dataclasses
import json
import os
import signal
import subprocess
import sys
import time

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jarc
from jarc.studies import cylinder, quarter_car


pytestmark = pytest.mark.xdist_group("montecarlo")

HORIZON = 0.1


@pytest.fixture(scope="module")
def qc_case():
    scenario, gains = quarter_car.make_scenario("one_state", horizon=HORIZON)
    return scenario, gains, quarter_car.default_uncertainty()


def _run(qc, **kwargs):
    scenario, gains, uncertainty = qc
    kwargs.setdefault("progress", False)
    kwargs.setdefault("block", 2)
    return jarc.montecarlo(scenario, uncertainty, gains, key=7, **kwargs)


def test_member_results_do_not_depend_on_chunk_or_n(qc_case):
    a = _run(qc_case, n=6, chunk=2)
    b = _run(qc_case, n=9, chunk=4)
    for name in a.metrics:
        assert np.array_equal(a.metrics[name], b.metrics[name][:6]), name
    for name in a.draws:
        assert np.array_equal(a.draws[name], b.draws[name][:6]), name
    assert np.array_equal(a.index, np.arange(6)) and np.array_equal(b.index, np.arange(9))


def test_draws_follow_the_member_keys(qc_case):
    scenario, gains, uncertainty = qc_case
    direct = uncertainty.sample(jax.random.key(7), 5, scenario)
    result = _run(qc_case, n=5, chunk=2)
    for name, values in direct.items():
        assert np.array_equal(np.asarray(values), result.draws[name]), name
    # the relative spreads stay inside their bounds, the class mix takes only its classes
    mass = result.draws["plant.sprung_mass"]
    assert np.all((mass >= 0.8 * 243.0) & (mass <= 1.2 * 243.0))
    classes = {jarc.signals.ISO8608_CLASSES[c] for c in "ABC"}
    assert set(np.unique(result.draws["road.roughness"])) <= classes
    # the true plant is perturbed, the controller keeps its nominal model
    draw = {k: v[0] for k, v in direct.items()}
    member = uncertainty.apply(scenario, draw, jax.random.key(0))
    assert float(member.plant.sprung_mass) == pytest.approx(float(mass[0]))
    assert eqx.tree_equal(member.controller, scenario.controller)


def test_perturbed_members_differ_and_the_nominal_set_repeats_the_nominal(qc_case):
    scenario, gains, _ = qc_case
    varied = _run(qc_case, n=4, chunk=4)
    assert len(np.unique(varied.metrics["force_error_std"])) == 4
    nominal = jarc.montecarlo(
        scenario, jarc.Uncertainty.nominal(), gains, n=2, key=7, block=2, progress=False
    )
    direct = scenario.evaluate(
        gains, jax.random.fold_in(jax.random.fold_in(jax.random.key(7), 0), _rollout_stream())
    )
    assert nominal.metrics["force_error_std"][0] == pytest.approx(
        float(direct["force_error_std"]), rel=1e-12
    )


def _rollout_stream():
    import zlib

    return zlib.crc32(b"rollout") & 0x7FFFFFFF


def test_resume_skips_finished_chunks_and_ends_with_the_same_samples(qc_case, tmp_path):
    full = _run(qc_case, n=6, chunk=2, out=tmp_path / "a")
    first = _run(qc_case, n=6, chunk=2, out=tmp_path / "b")
    chunks = sorted((tmp_path / "b" / "chunks").glob("chunk_*.npz"))
    assert len(chunks) == 3
    stamp = chunks[0].stat().st_mtime_ns
    chunks[2].write_bytes(b"cut short by a kill")  # a truncated file is recomputed
    chunks[1].unlink()
    resumed = _run(qc_case, n=6, chunk=2, out=tmp_path / "b", resume=True)
    assert chunks[0].stat().st_mtime_ns == stamp  # finished chunk not recomputed
    for name in full.metrics:
        assert np.array_equal(full.metrics[name], resumed.metrics[name])
        assert np.array_equal(first.metrics[name], resumed.metrics[name])


def test_resume_with_another_specification_names_what_differs(qc_case, tmp_path):
    _run(qc_case, n=4, chunk=2, out=tmp_path)
    with pytest.raises(ValueError, match=r"n: was 4, now 6"):
        _run(qc_case, n=6, chunk=2, out=tmp_path, resume=True)
    scenario, gains, uncertainty = qc_case
    other = jarc.Uncertainty({"plant.sprung_mass": jarc.distributions.RelativeUniform(0.1)})
    with pytest.raises(ValueError, match="uncertainty"):
        jarc.montecarlo(
            scenario,
            other,
            gains,
            n=4,
            chunk=2,
            block=2,
            key=7,
            out=tmp_path,
            resume=True,
            progress=False,
        )


def test_a_diverging_member_is_a_failure_with_its_draw_and_no_metrics(qc_case):
    scenario, gains, _ = qc_case
    # the literal paper road 30x over: the quarter car leaves its envelope for large amplitudes
    uncertainty = jarc.Uncertainty({"exogenous.amplitude": jarc.distributions.Choice([0.01, 3.0])})
    result = jarc.montecarlo(
        scenario, uncertainty, gains, n=8, key=1, chunk=4, block=2, progress=False
    )
    failed = ~result.ok
    assert failed.any() and result.ok.any()
    assert np.all(result.draws["exogenous.amplitude"][failed] == 3.0)
    assert np.all(np.isnan(result.metrics["force_error_std"][failed]))
    assert np.all(np.isfinite(result.failure_time[failed]))
    summary = result.summary
    assert summary["failures"] == int(failed.sum())
    ok_values = result.metrics["force_error_std"][result.ok]
    assert summary["force_error_std_mean"] == pytest.approx(float(np.mean(ok_values)))
    assert summary["failure_ci_low"] <= summary["failure_fraction"] <= summary["failure_ci_high"]
    json.dumps(summary, allow_nan=False)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(n=0), r"n must be an integer >= 1, got 0 members"),
        (dict(n=4, chunk=1), r"chunk must be an integer >= 2, got 1 members"),
        (dict(n=4, block=1), r"block must be an integer >= 2, got 1 members per device"),
    ],
)
def test_bad_run_settings_are_named(qc_case, kwargs, match):
    with pytest.raises(ValueError, match=match):
        _run(qc_case, **{"chunk": 2, **kwargs})


@pytest.mark.parametrize(
    "parameters, match",
    [
        (
            {"plant.no_such_field": jarc.distributions.Uniform(1.0, 2.0)},
            "unknown parameter 'plant.no_such_field'",
        ),
        (
            {"weather.rain": jarc.distributions.Uniform(1.0, 2.0)},
            "unknown parameter 'weather.rain'",
        ),
        (
            {"plant.sprung_mass": jarc.distributions.Uniform(300.0, 200.0)},
            r"low < high, got low = 300.0",
        ),
        ({"plant.sprung_mass": jarc.distributions.Normal(243.0, -1.0)}, r"std must be >= 0"),
        ({"plant.sprung_mass": jarc.distributions.RelativeUniform(-0.1)}, r"spread must be >= 0"),
        (
            {"plant.sprung_mass": jarc.distributions.RelativeUniform(1.5)},
            r"QuarterCar.sprung_mass must be > 0",
        ),
        (
            {"road.speed": jarc.distributions.Uniform(-5.0, 10.0)},
            r"road.speed must stay > 0 \(m/s\)",
        ),
        (
            {"plant.bulk_modulus": jarc.distributions.Uniform(-1e7, 4e7)},
            r"QuarterCar.bulk_modulus must be > 0",
        ),
    ],
)
def test_bad_uncertainty_is_named(qc_case, parameters, match):
    scenario, gains, _ = qc_case
    with pytest.raises(ValueError, match=match):
        jarc.Uncertainty(parameters).validate(scenario)


def test_uncertainty_json_round_trip_and_fingerprint(tmp_path):
    for u in (quarter_car.default_uncertainty(), cylinder.default_uncertainty()):
        data = json.loads(json.dumps(u.to_json()))
        back = jarc.Uncertainty.from_json(data)
        assert back.to_json() == u.to_json() and back.fingerprint() == u.fingerprint()
        path = tmp_path / "u.json"
        path.write_text(json.dumps(u.to_json()))
        assert jarc.Uncertainty.from_json(str(path)).fingerprint() == u.fingerprint()
    assert (
        quarter_car.default_uncertainty().fingerprint()
        != cylinder.default_uncertainty().fingerprint()
    )


def test_seed2_default_draws_stay_inside_the_arc_bounds():
    scenario, gains = cylinder.make_scenario("etarc", horizon=0.05)
    u = cylinder.default_uncertainty()
    draws = u.sample(jax.random.key(0), 512, scenario)
    mass = np.asarray(draws["plant.mass"])
    theta = [
        1.0 / mass,
        np.asarray(draws["plant.viscous_friction_coefficient"]) / mass,
        np.asarray(draws["plant.coulomb_friction_coefficient"]) / mass,
        np.asarray(draws["plant.bulk_modulus"]),
        np.asarray(draws["plant.bulk_modulus"]) * np.asarray(draws["plant.leakage_flow_1"]),
    ]
    low, high = np.asarray(gains.theta_min), np.asarray(gains.theta_max)
    for i, values in zip((0, 1, 2, 4, 5), theta):
        assert np.all((values >= low[i]) & (values <= high[i])), i
    load = (np.asarray(draws["exogenous.mean"]) - np.asarray(draws["exogenous.amplitude"])) / mass
    assert np.all(np.abs(load) <= high[3])


def test_cylinder_members_start_from_their_own_equilibrium():
    scenario, gains = cylinder.make_scenario("arc", horizon=0.05)
    u = jarc.Uncertainty({"exogenous.mean": jarc.distributions.Fixed(-400.0)})
    member = u.apply(scenario, {"exogenous.mean": jnp.asarray(-400.0)})
    y0 = np.asarray(member.initial_y0())
    plant = member.plant
    force = float(plant.piston_area) * y0[2] - float(plant.annulus_area) * y0[3]
    assert force == pytest.approx(400.0, rel=1e-9)  # balances F(0) = -400 N
    result = jarc.montecarlo(scenario, u, gains, n=2, key=0, block=2, progress=False)
    assert result.ok.all()


_DEVICES = """
import json, sys
import equinox as eqx
import jax
import jarc
jarc.use_cpu_devices(int(sys.argv[1]))
jax.config.update("jax_enable_x64", True)
from jarc.studies import quarter_car
scenario, gains = quarter_car.make_scenario("one_state", horizon=0.1)
r = jarc.montecarlo(scenario, quarter_car.default_uncertainty(), gains, n=8, key=3, chunk=8, block=2,
                    progress=False)
print(json.dumps({"devices": r.devices, "std": r.metrics["force_error_std"].tolist(),
                  "travel": r.metrics["suspension_travel_max"].tolist()}))
"""


@pytest.mark.slow  # ~50 s on 2 cores
def test_the_same_members_on_one_and_two_devices():
    out = {}
    for devices in (1, 2):
        run = subprocess.run(
            [sys.executable, "-c", _DEVICES, str(devices)],
            capture_output=True,
            text=True,
            timeout=600,
            check=True,
        )
        out[devices] = json.loads(run.stdout.strip().splitlines()[-1])
    assert out[1]["devices"] == 1 and out[2]["devices"] == 2
    for name in ("std", "travel"):
        a, b = np.asarray(out[1][name]), np.asarray(out[2][name])
        assert np.max(np.abs(a - b) / np.abs(a)) <= 1e-12, (name, a - b)
    print("bit-identical across 1 and 2 devices:", out[1] == {**out[2], "devices": 1})


_KILLED = """
import sys
import equinox as eqx
import jax
jax.config.update("jax_enable_x64", True)
import jarc
from jarc.studies import quarter_car
scenario, gains = quarter_car.make_scenario("one_state", horizon=0.1)
jarc.montecarlo(scenario, quarter_car.default_uncertainty(), gains, n=200, key=5, chunk=2, block=2,
                out=sys.argv[1], resume=True, progress=False)
"""


@pytest.mark.slow  # ~65 s on 2 cores
def test_kill_9_mid_run_loses_at_most_the_chunk_in_flight(tmp_path):
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-c", _KILLED, str(out)])
    deadline = time.time() + 300
    while time.time() < deadline and len(list((out / "chunks").glob("chunk_*.npz"))) < 3:
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    done = sorted((out / "chunks").glob("chunk_*.npz"))
    assert 3 <= len(done) < 100 and not (out / "samples.npz").exists()
    for path in done:  # every file on disk is whole
        with np.load(path) as data:
            assert data["index"].shape == (2,)
    subprocess.run([sys.executable, "-c", _KILLED, str(out)], timeout=600, check=True)
    subprocess.run(
        [sys.executable, "-c", _KILLED, str(tmp_path / "fresh")], timeout=600, check=True
    )
    with np.load(out / "samples.npz") as a, np.load(tmp_path / "fresh" / "samples.npz") as b:
        assert sorted(a.files) == sorted(b.files)
        for name in a.files:
            assert np.array_equal(a[name], b[name], equal_nan=True), name


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _cli(*args, timeout=600):
    return [sys.executable, "-m", "jarc", "montecarlo", *args]


@pytest.mark.slow  # ~35 s on 2 cores
def test_two_processes_on_jax_distributed_merge_to_the_single_process_run(tmp_path):
    """`jax.distributed` on localhost: process p of 2 takes the chunks c with c % 2 = p and
    process 0 merges them; the merged samples equal one process's run bit for bit."""
    common = [
        "cylinder",
        "--n",
        "6",
        "--chunk",
        "2",
        "--block",
        "2",
        "--horizon",
        "0.2",
        "--controller",
        "etarc",
        "--devices",
        "1",
        "--no-progress",
    ]
    port = _free_port()
    procs = [
        subprocess.Popen(
            _cli(
                *common,
                "--coordinator",
                f"127.0.0.1:{port}",
                "--num-processes",
                "2",
                "--process-id",
                str(i),
                "--out",
                str(tmp_path / "multi"),
            ),
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        for i in (0, 1)
    ]
    subprocess.run(_cli(*common, "--out", str(tmp_path / "single")), check=True, timeout=600)
    for proc in procs:
        output, _ = proc.communicate(timeout=600)
        assert proc.returncode == 0, output
    with np.load(tmp_path / "multi" / "samples.npz") as a:
        with np.load(tmp_path / "single" / "samples.npz") as b:
            assert sorted(a.files) == sorted(b.files) and len(a["etarc/index"]) == 6
            for name in a.files:
                assert np.array_equal(a[name], b[name], equal_nan=True), name
    summary = json.loads((tmp_path / "multi" / "summary.json").read_text())
    assert summary["controllers"]["etarc"]["processes"] == 2


def test_cli_writes_the_table_summary_samples_and_figures(tmp_path):
    run = subprocess.run(
        _cli(
            "cylinder",
            "--n",
            "4",
            "--chunk",
            "2",
            "--block",
            "2",
            "--horizon",
            "0.2",
            "--controller",
            "rc,etarc",
            "--out",
            str(tmp_path),
            "--no-progress",
        ),
        capture_output=True,
        text=True,
        timeout=600,
        check=True,
    )
    assert "failures 0/4" in run.stdout and "upper bound" in run.stdout
    assert "CVaR0.9" in run.stdout and "l2sq_mm2_s" in run.stdout
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert set(summary["controllers"]) == {"rc", "etarc"}
    etarc = summary["controllers"]["etarc"]
    assert etarc["failure_fraction"] == 0.0 and etarc["failure_upper_bound_only"]
    assert (
        etarc["transmissions_per_s_mean"] < summary["controllers"]["rc"]["transmissions_per_s_mean"]
    )
    with np.load(tmp_path / "samples.npz") as s:
        assert s["etarc/metric/l1_mm_s"].shape == (4,) and "etarc/draw/plant.mass" in s.files
    pngs = {p.name for p in tmp_path.glob("*.png")}
    assert {"ecdf_l1_mm_s.png", "etarc_l1_mm_s_vs_parameters.png", "etarc_failure_map.png"} <= pngs
    # the cylinder's substeps come from its step bound, recorded as not checked by a budget
    integrator = etarc["integrator"]
    assert integrator["substeps"] == 10 and integrator["step_s"] == pytest.approx(1e-4)
    assert integrator["source"] == "the study's choice" and integrator["checked"] is False


def test_cli_quarter_car_records_the_checked_substeps(tmp_path):
    run = subprocess.run(
        _cli(
            "quarter-car",
            "--n",
            "4",
            "--block",
            "2",
            "--horizon",
            "0.1",
            "--controller",
            "one-state,two-state",
            "--out",
            str(tmp_path),
            "--no-progress",
        ),
        capture_output=True,
        text=True,
        timeout=600,
        check=True,
    )
    assert "2 RK4 substeps per sample (the study's choice)" in run.stdout
    controllers = json.loads((tmp_path / "summary.json").read_text())["controllers"]
    one, two = controllers["one-state"]["integrator"], controllers["two-state"]["integrator"]
    assert one["substeps"] == quarter_car.CHECKED_SUBSTEPS["one_state"][2000.0] == 2
    assert one["checked"] is True and one["checked_for_n"] == quarter_car.SUBSTEP_CHECK["n"]
    assert one["step_s"] == pytest.approx(2.5e-4)
    assert two["substeps"] == 10 and two["checked"] is False and "5e-05 s" in two["rule"]


@pytest.mark.parametrize(
    "args, message",
    [
        (["--n", "0"], "--n must be an integer >= 1, got 0 members"),
        (["--controller", "pid"], "--controller: unknown ['pid']"),
        (["--uncertainty", "nope.json"], "--uncertainty must be 'default', 'nominal' or a JSON"),
        (["--chunk", "1"], "chunk must be an integer >= 2, got 1 members"),
        (["--substeps", "0"], "--substeps must be auto, check or an integer >= 1, got '0'"),
    ],
)
def test_cli_bad_input_is_a_clear_error(tmp_path, args, message):
    run = subprocess.run(
        _cli("cylinder", "--horizon", "0.2", "--out", str(tmp_path), "--no-progress", *args),
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert run.returncode == 2, run.stderr
    assert message in run.stderr


def test_perturb_model_rebuilds_the_controller_from_the_drawn_plant(qc_case):
    scenario, gains, _ = qc_case
    draw = {"plant.bulk_modulus": jnp.asarray(5.5e7)}
    true_only = jarc.Uncertainty({"plant.bulk_modulus": jarc.distributions.RelativeUniform(0.3)})
    both = jarc.Uncertainty(
        {"plant.bulk_modulus": jarc.distributions.RelativeUniform(0.3)}, perturb_model=True
    )
    nominal = float(scenario.controller.model.theta1_min)
    assert float(true_only.apply(scenario, draw).controller.model.theta1_min) == nominal
    rebuilt = both.apply(scenario, draw).controller.model
    # the model's theta1 bound, 0.9 beta / V (seed 1), follows the drawn bulk modulus
    assert float(rebuilt.theta1_min) == pytest.approx(nominal * 5.5e7 / 4.4e7, rel=1e-12)
    assert both.to_json()["perturb_model"] is True
    bare = jarc.Scenario(
        scenario.plant, scenario.controller, scenario.exogenous, horizon=0.1, settle=0.05
    )
    with pytest.raises(ValueError, match="perturb_model needs Scenario.controller_for"):
        both.validate(bare)


def test_a_second_run_with_other_gains_reuses_the_compiled_program(qc_case):
    scenario, gains, uncertainty = qc_case
    traces = []

    def counted(s, rollout):  # traced once per compilation of the member function
        traces.append(1)
        return {"force_error_std": jarc.metrics.force_error_std(rollout)}

    counting = dataclasses.replace(scenario, metrics=counted)
    first = jarc.montecarlo(counting, uncertainty, gains, n=4, key=11, block=2, progress=False)
    other = eqx.tree_at(lambda g: g.p1, gains, 2.0 * gains.p1)
    second = jarc.montecarlo(counting, uncertainty, other, n=6, key=11, block=2, progress=False)
    assert len(traces) == 1
    assert not np.array_equal(
        first.metrics["force_error_std"], second.metrics["force_error_std"][:4]
    )
