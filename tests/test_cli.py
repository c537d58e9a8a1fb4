"""`jarc simulate quarter-car`: files, table, clear errors for bad input and an unwritable
`--out`, no metrics from a diverged rollout, one validation entry point."""

import json
import math
import os
import re
import time

import pytest

import jarc
from jarc.cli import main


def test_simulate_writes_metrics_and_figure(tmp_path, capsys):
    assert main(["simulate", "quarter-car", "--horizon", "0.2", "--out", str(tmp_path)]) == 0
    table = capsys.readouterr().out
    assert "force_error_std" in table and "ok" in table
    payload = json.loads((tmp_path / "metrics.json").read_text())
    assert payload["ok"] is True and payload["failure_time_s"] is None
    assert payload["metrics"]["ok"] == 1.0
    assert math.isfinite(payload["metrics"]["force_error_std"])
    assert payload["scenario"]["horizon_s"] == 0.2
    assert (tmp_path / "force_tracking.png").stat().st_size > 10_000


@pytest.mark.parametrize(
    "args, message",
    [
        (["--eps", "nan"], r"ARCGains.eps11 must be finite, got nan N\^2/s"),
        (["--amplitude", "inf"], r"SineRoad.amplitude must be finite, got inf m"),
        (["--fs", "-5"], r"--fs must be finite and > 0, got -5.0 Hz"),
        (["--horizon", "1.0003"], r"whole number of sample periods"),
        (["--p1", "0"], r"ARCGains.p1 must be > 0, got 0.0 1/s"),
        (["--substeps", "0"], r"FixedStep.substeps must be an integer >= 1, got 0 substeps"),
    ],
)
def test_bad_input_is_a_clear_error(tmp_path, capsys, args, message):
    base = ["simulate", "quarter-car", "--horizon", "0.2", "--out", str(tmp_path)]
    code = main(base + args)  # later options override the base ones
    err = capsys.readouterr().err
    assert code == 2
    assert re.search(message, err), err


def test_a_diverged_rollout_shows_and_stores_no_metrics(tmp_path, capsys):
    # a 1e9 m road: the state leaves the plant's envelope in the first sample
    code = main(
        [
            "simulate",
            "quarter-car",
            "--amplitude",
            "1e9",
            "--horizon",
            "0.2",
            "--out",
            str(tmp_path),
        ]
    )
    captured = capsys.readouterr()
    assert code == 1
    assert re.search(
        r"the rollout diverged at t = [\d.e+-]+ s \(failure_time\): no metrics", captured.out
    )
    assert "force_error_std" not in captured.out  # no table of a frozen trajectory's numbers
    assert re.search(r"jarc: error: the rollout diverged at t = [\d.e+-]+ s", captured.err)
    payload = json.loads((tmp_path / "metrics.json").read_text())
    assert payload["ok"] is False
    failure_time = payload["failure_time_s"]
    assert isinstance(failure_time, float) and 0.0 <= failure_time < 0.2
    assert payload["metrics"]["ok"] == 0.0 and payload["metrics"]["failure_time"] == failure_time
    measured = {k: v for k, v in payload["metrics"].items() if k not in ("ok", "failure_time")}
    assert "force_error_std" in measured and set(measured.values()) == {None}
    assert "diverged" in payload["note"]
    assert (tmp_path / "force_tracking.png").stat().st_size > 10_000  # the failure time marked


def _unwritable(tmp_path, kind):
    if kind == "a file":
        (tmp_path / "taken").write_text("")
        return tmp_path / "taken"
    if kind == "below a file":
        (tmp_path / "taken").write_text("")
        return tmp_path / "taken" / "out"
    read_only = tmp_path / "read-only"
    read_only.mkdir()
    read_only.chmod(0o500)
    return read_only / "out"


@pytest.mark.parametrize(
    "kind",
    [
        "a file",
        "below a file",
        pytest.param(
            "below a read-only directory",
            marks=pytest.mark.skipif(
                hasattr(os, "geteuid") and os.geteuid() == 0,
                reason="root writes into read-only directories",
            ),
        ),
    ],
)
@pytest.mark.parametrize(
    "command", [["simulate", "quarter-car"], ["reproduce", "seed1"], ["reproduce", "seed2"]]
)
def test_an_unwritable_out_is_a_clear_error_before_anything_runs(
    tmp_path, capsys, monkeypatch, kind, command
):
    def no_simulation(*args, **kwargs):
        raise AssertionError("simulated although --out cannot be written")

    monkeypatch.setattr(jarc, "simulate", no_simulation)
    out = _unwritable(tmp_path, kind)
    start = time.perf_counter()
    code = main(command + ["--out", str(out)])
    wall = time.perf_counter() - start
    err = capsys.readouterr().err
    assert code == 2
    assert err.startswith(f"jarc: error: --out {out}: "), err
    assert wall < 5.0  # nothing compiled, nothing ran
    assert not list(tmp_path.rglob("*.json"))


def test_the_cli_validates_through_jarc_validate(tmp_path, monkeypatch):
    calls = []
    original = jarc.validate

    def recording(*args, **kwargs):
        calls.append((args, kwargs))
        return original(*args, **kwargs)

    monkeypatch.setattr(jarc, "validate", recording)
    assert main(["simulate", "quarter-car", "--horizon", "0.05", "--out", str(tmp_path)]) == 0
    assert len(calls) == 1
    (plant, controller, gains, road), kwargs = calls[0]
    assert isinstance(plant, jarc.QuarterCar) and isinstance(controller, jarc.OneStateARC)
    assert isinstance(gains, jarc.ARCGains) and isinstance(road, jarc.SineRoad)
    assert set(kwargs) == {"sensor", "driver"}
    assert isinstance(kwargs["sensor"], jarc.SensorChain)
    assert isinstance(kwargs["driver"], jarc.CurrentDriver)
