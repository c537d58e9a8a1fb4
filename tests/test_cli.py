"""`jarc simulate quarter-car`: files, table, and clear errors for bad input."""

import json
import re

import pytest

from jarc.cli import main


def test_simulate_writes_metrics_and_figure(tmp_path, capsys):
    assert main(["simulate", "quarter-car", "--horizon", "0.2", "--out", str(tmp_path)]) == 0
    table = capsys.readouterr().out
    assert "force_error_std" in table and "ok" in table
    payload = json.loads((tmp_path / "metrics.json").read_text())
    assert payload["metrics"]["ok"] == 1.0
    assert payload["scenario"]["horizon_s"] == 0.2
    assert (tmp_path / "force_tracking.png").stat().st_size > 10_000


@pytest.mark.parametrize(
    "args, message",
    [
        (["--eps", "nan"], r"ARCGains.eps11 must be finite, got nan N\^2/s"),
        (["--amplitude", "inf"], r"SineRoad.amplitude must be finite, got inf m"),
        (["--fs", "-5"], r"sample_rate must be > 0, got -5.0 Hz"),
        (["--horizon", "1.0003"], r"whole number of sample periods"),
        (["--p1", "0"], r"ARCGains.p1 must be > 0, got 0.0 1/s"),
    ],
)
def test_bad_input_is_a_clear_error(tmp_path, capsys, args, message):
    base = ["simulate", "quarter-car", "--horizon", "0.2", "--out", str(tmp_path)]
    code = main(base + args)  # later options override the base ones
    err = capsys.readouterr().err
    assert code == 2
    assert re.search(message, err), err
