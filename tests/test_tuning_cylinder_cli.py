"""`jarc tune cylinder`: a tiny run's files and keys, and bad input before any work."""

import json
import os
import pathlib
import re
import subprocess
import sys

import numpy as np
import pytest

import tuning
from jarc.cli import main
from tuning._core import get_gain
from tuning.experiments import hypervolume_2d
from tuning.papers import cylinder as seed2


ROOT = pathlib.Path(__file__).resolve().parents[1]
TINY = [
    "--steps",
    "2",
    "--members",
    "2",
    "--validation-members",
    "2",
    "--heldout",
    "4",
    "--horizon",
    "0.1",
    "--heldout-horizon",
    "0.2",
    "--baselines",
    "random",
    "--baseline-evaluations",
    "2",
    "--screen",
    "2",
    "--pairs",
    "2",
    "--estimator",
    "smoothed",
    "--stress-members",
    "1",
    "--stress-horizon",
    "0.1",
    "--stress-heldout",
    "2",
    "--no-progress",
]
METRICS = ("l1_mm_s", "l2sq_mm2_s", "max_mm", "transmissions_per_s", "drop_fraction")


@pytest.mark.slow  # ~120 s on 2 cores
def test_jarc_tune_cylinder_writes_its_files(tmp_path):
    out = tmp_path / "tune"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    command = [sys.executable, "-m", "jarc.cli", "tune", "cylinder", *TINY, "--out", str(out)]
    done = subprocess.run(command, cwd=tmp_path, env=env, capture_output=True, text=True)
    print(done.stdout, done.stderr)
    assert done.returncode == 0, done.stderr
    assert re.search(r"l2sq_mm2_s mean \(mm\^2 s\) +[\d.e-]+ +[\d.e-]+", done.stdout)
    for name in ("gains.json", "history.jsonl", "summary.json", "samples.npz"):
        assert (out / name).is_file(), name
    for name in ("loss.png", "heldout_ecdf.png"):
        assert (out / name).stat().st_size > 10_000, name
    assert sorted(p.name for p in (out / "checkpoints").glob("*.json")) == ["step-000002.json"]
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["baseline"]) == set(summary["tuned"]) == set(summary["random"])
    for prefix in ("", "unseen_"):
        for metric in METRICS:
            for stat in ("mean", "cvar90"):
                assert f"{prefix}{metric}_{stat}" in summary["tuned"], (prefix, metric, stat)
        assert f"{prefix}failure_fraction" in summary["tuned"]
    for key in ("rollouts", "seconds", "validation_loss", "gains"):
        assert key in summary["tuned"], key
    assert summary["baseline"]["gains"] == {
        "k1": 60.0,
        "K2": 60.0,
        "K3": 60.0,
        "trigger.sigma": 0.02,
        "trigger.m": 0.02,
    }
    # the Exp. 2 S-curve, the unseen sinusoid, the S-curve over RateCap(250), the printed
    # Gamma, and the two stress sets (ideal, RateCap(250)) of 2 members
    held = 4 * 4 + 2 * 2
    assert summary["baseline"]["rollouts"] == held
    # 3 screened candidates, 2 steps of 2 members x (2 pairs x 2 + 1) forwards, 3 validations,
    # each with the 4 members of the Exp. 2 S-curve's rate certification and a stress member
    # per network
    each = 2 + 4 + 2
    assert summary["tuned"]["rollouts"] == held + 3 * each + 2 * each * 5 + 3 * each
    assert summary["random"]["rollouts"] == held + 2 * each
    assert summary["objective"]["certification_members"] == 4
    assert summary["objective"]["stress_members"] == 1
    assert set(summary["objective"]["stress_l2sq_limit_mm2_s"]) == {"ideal", "ratecap:250"}
    for prefix in ("stress_", "stress_ratecap250_"):
        for label in ("tuned", "random"):
            assert summary[label][f"{prefix}failures_where_paper_holds"] >= 0
        assert summary["baseline"][f"{prefix}failures_where_paper_holds"] == 0
        assert f"{prefix}l2sq_mm2_s_max" in summary["tuned"]
    assert summary["heldout"]["stress"]["horizon_s"] == seed2.STRESS_HORIZON
    assert "stress RateCap(250): failed where paper holds" in done.stdout
    assert summary["objective"]["certified_rate_per_s"] > 0
    assert summary["estimator"] == ["smoothed"] * 5
    # the rate budget defaults to the paper design's own rate on training draws
    assert summary["objective"]["rate_limit_from_paper"] is True
    assert summary["objective"]["rate_limit_per_s"] > 0
    assert summary["heldout"]["heldout"]["horizon_s"] == 0.2
    paired = summary["paired"]
    assert set(paired["heldout"]) == {"l2sq_mm2_s", "transmissions_per_s"}  # nothing drops
    assert set(paired["heldout"]["l2sq_mm2_s"]) == {"tuned - paper", "tuned - random"}
    assert paired["heldout"]["l2sq_mm2_s"]["tuned - paper"]["pairs"] == 4
    assert set(paired["unseen"]) == {"l2sq_mm2_s"}
    assert set(paired["other_gamma"]) == {"l2sq_mm2_s"}
    assert set(paired["ratecap250"]) == {"drop_fraction"}
    for pairs in (paired["unseen"]["l2sq_mm2_s"], paired["ratecap250"]["drop_fraction"]):
        assert set(pairs) == set(paired["heldout"]["l2sq_mm2_s"])
    for prefix in ("ratecap250_", "printed_gamma_"):
        for metric in METRICS:
            assert f"{prefix}{metric}_mean" in summary["tuned"], (prefix, metric)
    # no packet is dropped on the ideal network; the rate cap set is a RateCap's
    assert summary["baseline"]["drop_fraction_mean"] == 0.0
    assert summary["heldout"]["ratecap250"]["prefix"] == "ratecap250_"
    assert summary["heldout"]["ratecap250"]["members"] == 4
    assert summary["heldout"]["other_gamma"]["prefix"] == "printed_gamma_"
    timing = summary["timing"]
    assert set(timing) == {"tuner_s", "random_s", "heldout_s", "total_s"}
    assert timing["total_s"] >= timing["tuner_s"] + timing["random_s"] + timing["heldout_s"]
    samples = np.load(out / "samples.npz")
    assert samples["baseline/metric/l2sq_mm2_s"].shape == (4,)
    assert samples["tuned/unseen/metric/l2sq_mm2_s"].shape == (4,)
    np.testing.assert_array_equal(
        samples["baseline/draw/plant.mass"], samples["tuned/draw/plant.mass"]
    )
    _, design = seed2.make_scenario("etarc", horizon=0.1)
    # the printed-Gamma set is the paper's design as printed: seed 2's own gains with the
    # printed Gamma on the same members (the set's key is the held-out key's stream 3)
    import jax

    import jarc
    from jarc.studies import cylinder

    jax.config.update("jax_enable_x64", True)
    scenario, printed = seed2.make_scenario("etarc", horizon=0.2, gamma="paper")
    heldout_key = jax.random.split(jax.random.key(0))[1]
    direct = jarc.montecarlo(
        scenario,
        cylinder.default_uncertainty(),
        printed,
        n=4,
        key=jax.random.fold_in(heldout_key, 3),
        progress=False,
    )
    np.testing.assert_allclose(
        samples["baseline/other_gamma/metric/l2sq_mm2_s"], direct.metrics["l2sq_mm2_s"], rtol=1e-12
    )
    assert not np.allclose(
        samples["baseline/other_gamma/metric/l2sq_mm2_s"], samples["baseline/metric/l2sq_mm2_s"]
    )
    loaded = tuning.load_gains(out / "gains.json", like=design)
    for name in seed2.make_space("etarc").names:
        assert float(get_gain(loaded, name)) == summary["tuned"]["gains"][name]


@pytest.mark.slow  # ~60 s on 2 cores
def test_jarc_tune_cylinder_over_the_drop_network_itself(tmp_path):
    # the network given with its sample period is still RateCap(250): the main set has the
    # drops, no separate RateCap(250) set is run
    out = tmp_path / "cap"
    tiny = list(TINY)
    tiny[tiny.index("--baselines") + 1] = "none"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}  # a fresh process: its own CPU devices
    command = [
        sys.executable,
        "-m",
        "jarc.cli",
        "tune",
        "cylinder",
        *tiny,
        "--network",
        "ratecap:250@0.001",
        "--rate-limit",
        "none",
        "--out",
        str(out),
    ]
    done = subprocess.run(command, cwd=tmp_path, env=env, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["heldout"]) == {
        "heldout",
        "unseen",
        "other_gamma",
        "stress",
        "stress_ratecap250",
    }
    assert "ratecap250_drop_fraction_mean" not in summary["tuned"]
    assert summary["paired"]["heldout"]["drop_fraction"]["tuned - paper"]["pairs"] == 4
    assert "drop_fraction, the Exp. 2 S-curve over ratecap:250" in done.stdout


@pytest.mark.parametrize(
    "args, message",
    [
        # the quarter car's list
        (["--steps", "0"], r"--steps must be an integer >= 1, got 0"),
        (["--members", "-1"], r"--members must be an integer >= 1, got -1"),
        (["--validation-members", "0"], r"--validation-members must be an integer >= 1"),
        (["--heldout", "0"], r"--heldout must be an integer >= 1"),
        (["--pairs", "0"], r"--pairs must be an integer >= 1, got 0"),
        (["--screen", "-1"], r"--screen must be an integer >= 0, got -1 candidates"),
        (["--baseline-evaluations", "0"], r"--baseline-evaluations must be an integer >= 1"),
        (["--baselines", "random,bayes"], r"--baselines: unknown \['bayes'\]"),
        (["--baselines", "grid"], r"grid needs exactly 2 tuned gains \(a plane.*got 5"),
        (["--estimator", "adjoint"], r"--estimator must be pathwise, smoothed or auto"),
        (["--learning-rate", "nan"], r"--learning-rate must be finite and > 0, got nan"),
        (["--horizon", "-1"], r"--horizon must be finite and > 0, got -1.0 s"),
        (["--heldout-horizon", "0"], r"--heldout-horizon must be finite and > 0, got 0.0 s"),
        (["--risk", "cvar:1.5"], r"--risk: .*alpha must be in \(0, 1\)"),
        (["--risk", "cvar:0.9"], r"CVaR tail .* --members 2 holds less than one member"),
        # the cylinder's own
        (
            ["--rate-weight", "-0.1"],
            r"--rate-weight must be finite and >= 0, got -0.1 \(dimensionless, per 150 "
            r"transmissions/s\)",
        ),
        (
            ["--rate-limit", "0"],
            r"--rate-limit must be finite and > 0, got 0 \(a number of transmissions/s\)",
        ),
        (["--rate-limit", "-250"], r"--rate-limit must be finite and > 0, got -250 \(a number"),
        (["--rate-limit", "fast"], r"--rate-limit must be a number of transmissions/s, paper"),
        (
            ["--bounds", "trigger.sigma=0.01:1.5"],
            r"--bounds trigger.sigma=0.01:1.5: trigger.sigma's bounds must lie in \(0, 1\) "
            r"\(dimensionless\) for "
            r"ET-ARC.*got \(0.01, 1.5\)",
        ),
        (
            ["--bounds", "trigger.sigma=0:0.5"],
            r"trigger.sigma's bounds must lie in \(0, 1\).*got \(0.0, 0.5\)",
        ),
        (
            ["--trigger", "c1", "--bounds", "trigger.sigma=0.1:0.5"],
            r"bounds name 'trigger.sigma', not a gain",
        ),
        (
            ["--trigger", "etarc2"],
            r"--trigger: unknown 'etarc2'; choose from rc, arc, etarc, c1, c2",
        ),
        (
            ["--network", "ideal@0.002"],
            r"--network ideal@0.002: the network's sample period 0.002 s differs from the "
            r"controller's 0.001 s",
        ),
        (["--network", "ratecap:250@0.0005"], r"sample period 0.0005 s differs"),
        (["--network", "ratecap:0"], r"--network ratecap:0: network rate cap .*0.0.*updates/s"),
        (["--network", "ratecap:fast"], r"the rate cap must be a number of updates/s, got 'fast'"),
        (["--network", "wifi"], r"--network wifi: network must be 'ideal', 'ratecap:RATE'"),
        (["--certify", "-1"], r"--certify must be an integer >= 0, got -1 members"),
        (["--gamma", "wild"], r"--gamma must be tamed or paper, got 'wild'"),
        (["--trigger", "arc", "--pareto", "0,1"], r"--pareto: the time-triggered arc sends every"),
        (["--relaxation", "0"], r"--relaxation must be finite and > 0, got 0.0 V"),
        (["--pareto", "0,1", "--num-processes", "2"], r"--pareto runs in one process"),
        (["--num-processes", "2"], r"--validation-members 2 members cannot give each of"),
        (["--drop-limit", "0.05"], r"--drop-limit 0.05: the ideal network drops no packet"),
        (
            ["--network", "ratecap:250", "--drop-limit", "1.5"],
            r"--drop-limit must be in \(0, 1\], got 1.5 \(a fraction of the sent packets\)",
        ),
        (
            ["--network", "ratecap:250", "--drop-limit", "lots"],
            r"--drop-limit must be a fraction .*paper or none, got 'lots'",
        ),
        (["--trigger", "rc", "--relaxation", "0.005"], r"--relaxation: the time-triggered rc has"),
        (["--pareto", "0,1", "--grid", "1"], r"--grid must be 0 \(no grid\) or an integer >= 2"),
        (["--space", "huge"], r"--space must be one of design, full, got 'huge'"),
        (
            ["--space", "full", "--bounds", "eps1=0.001:1"],
            r"bounds name 'eps1', not a gain of the etarc full space.*pragmatic robust terms",
        ),
        (
            ["--space", "full", "--bounds", "Gamma[1]=0:0.001"],
            r"bounds of 'Gamma\[1\]' must be positive.*got \(0.0, 0.001\) theta_i/\(s tau_i\)",
        ),
        (["--bounds", "w2=1e6:1e9"], r"'w2', not a gain of the etarc design space.*space='full'"),
        (["--stress-members", "-1"], r"--stress-members must be an integer >= 0, got -1 members"),
        (["--stress-heldout", "-2"], r"--stress-heldout must be an integer >= 0, got -2 members"),
        (["--stress-horizon", "0"], r"--stress-horizon must be finite and > 0, got 0.0 s"),
        (["--stress-limit", "paper"], r"--stress-limit must be probe or validation, got 'paper'"),
    ],
)
def test_jarc_tune_cylinder_bad_input_is_exit_2_before_any_work(tmp_path, capsys, args, message):
    out = tmp_path / "tune"
    code = main(["tune", "cylinder", *TINY, "--out", str(out), *args])
    err = capsys.readouterr().err
    assert code == 2
    assert err.startswith("jarc: error: ") and re.search(message, err), err
    assert not out.exists()  # nothing ran: no checkpoint, no file, not even --out


@pytest.mark.slow  # ~110 s on 2 cores
def test_jarc_tune_cylinder_pareto_writes_the_front(tmp_path):
    out = tmp_path / "front"
    args = [
        "--pareto",
        "1,0,3",
        "--steps",
        "1",
        "--members",
        "2",
        "--validation-members",
        "2",
        "--heldout",
        "4",
        "--horizon",
        "0.1",
        "--heldout-horizon",
        "0.2",
        "--pairs",
        "2",
        "--screen",
        "0",
        "--grid",
        "2",
        "--no-progress",
        # the straight-through experiment: pathwise through the relaxed trigger in training,
        # every scored design on the hard one
        "--relaxation",
        "0.005",
        "--estimator",
        "pathwise",
    ]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}  # a fresh process: its own CPU devices
    command = [sys.executable, "-m", "jarc.cli", "tune", "cylinder", *args, "--out", str(out)]
    done = subprocess.run(command, cwd=tmp_path, env=env, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert "non-dominated: weights" in done.stdout
    front = json.loads((out / "pareto.json").read_text())
    assert front["weights"] == [0.0, 1.0, 3.0]  # sorted: each warm-starts the next
    assert front["relaxation_temperature_V"] == 0.005 and front["estimator"] == "pathwise"
    assert front["steps"] == 1 and front["patience"] == 25  # a front's default patience
    assert [p["learning_rate"] for p in front["points"]] == pytest.approx([0.3, 0.1, 0.1])
    assert [p["weight"] for p in front["points"]] == [0.0, 1.0, 3.0]
    for point in [front["baseline"], *front["points"]]:
        for metric in METRICS:
            assert f"{metric}_mean" in point and f"{metric}_cvar90" in point, metric
    assert front["non_dominated"] and set(front["non_dominated"]) <= {0, 1, 2}
    coords = [(p["transmissions_per_s_mean"], p["l2sq_mm2_s_mean"]) for p in front["points"]]
    for i in front["non_dominated"]:  # no point is better in both coordinates
        assert not any(c < coords[i][0] and d < coords[i][1] for c, d in coords)
    assert (out / "pareto.png").stat().st_size > 10_000
    # the 2 x 2 (sigma, m) grid at the paper's k, on the same members
    grid = front["grid"]["points"]
    assert len(grid) == 4 and front["grid"]["gains"] == ["trigger.sigma", "trigger.m"]
    corners = sorted(
        (
            round(np.log10(g["gains"]["trigger.sigma"]), 9),
            round(np.log10(g["gains"]["trigger.m"]), 9),
        )
        for g in grid
    )
    sigma_ends, m_ends = np.log10([1e-3, 0.9]), np.log10([1e-3, 1.0])
    assert np.allclose(corners, [(s, m) for s in sigma_ends for m in m_ends], atol=1e-9)
    paper = (front["baseline"]["transmissions_per_s_mean"], front["baseline"]["l2sq_mm2_s_mean"])
    reference = front["hypervolume"]["reference"]
    assert reference == pytest.approx([1.1 * paper[0], 1.1 * paper[1]])
    grid_coords = [(g["transmissions_per_s_mean"], g["l2sq_mm2_s_mean"]) for g in grid]
    assert front["hypervolume"]["tuned"] == pytest.approx(hypervolume_2d(coords, reference))
    assert front["hypervolume"]["grid"] == pytest.approx(hypervolume_2d(grid_coords, reference))
    for i in front["non_dominated"]:
        paired = front["points"][i]["paired_vs_paper"]
        assert set(paired) == {"transmissions_per_s", "l2sq_mm2_s"}
        assert paired["l2sq_mm2_s"]["pairs"] == 4
    # the other controllers at their paper designs, on the same axes; the time-triggered ARC
    # sends every 1 ms sample
    assert set(front["compared"]) == {"c1", "c2", "arc"}
    assert front["compared"]["arc"]["transmissions_per_s_mean"] == pytest.approx(1000.0, rel=0.01)
    assert front["compared"]["c1"]["transmissions_per_s_mean"] < 1000.0


@pytest.mark.parametrize(
    "weights, message",
    [
        ("0,-1", r"--pareto: communication weight -1 must be a finite number >= 0"),
        ("0,lots", r"--pareto: 'lots' is not a communication weight"),
        ("0.3", r"--pareto needs at least 2 weights"),
    ],
)
def test_jarc_tune_cylinder_pareto_bad_weights(tmp_path, capsys, weights, message):
    out = tmp_path / "front"
    assert main(["tune", "cylinder", *TINY, "--pareto", weights, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("jarc: error: ") and re.search(message, err), err
    assert not out.exists()
