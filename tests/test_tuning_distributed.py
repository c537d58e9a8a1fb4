"""`jarc tune quarter-car` over two processes on localhost (`jax.distributed`, gloo CPU
collectives): each training batch split over both processes' devices, the loss and gradient
reduced by collectives, the held-out members shared out by chunks; the same gains and held-out
numbers as one process, and a resumed run in both processes from process 0's checkpoint."""

import json
import os
import pathlib
import socket
import subprocess
import sys
import time

import numpy as np
import pytest


ROOT = pathlib.Path(__file__).resolve().parents[1]
TINY = [
    "quarter-car",
    "--steps",
    "3",
    "--members",
    "4",
    "--validation-members",
    "4",
    "--heldout",
    "4",
    "--test-members",
    "4",
    "--horizon",
    "0.05",
    "--heldout-horizon",
    "0.05",
    "--baselines",
    "random",
    "--baseline-evaluations",
    "2",
    "--devices",
    "1",
    "--no-progress",
    "--method",
    "adam",
    "--starts",
    "1",
    "--no-margin",
    "--stress-members",
    "0",
    "--stress-heldout",
    "4",
]
TIMEOUT = 600  # s, for all the runs: a hung collective fails the test instead of hanging it
#: summary.json's wall times and process counts differ between the runs by nature
_RUN_ONLY = {"seconds", "screen_seconds", "processes"}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


#: seed 2's cylinder: every default probe and held-out set (the rate budget from the paper
#: design, its Exp. 2 certification, RateCap(250), the printed Gamma), tiny
TINY_CYLINDER = [
    "cylinder",
    "--steps",
    "2",
    "--members",
    "4",
    "--validation-members",
    "4",
    "--heldout",
    "4",
    "--horizon",
    "0.05",
    "--heldout-horizon",
    "0.05",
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
    "--devices",
    "1",
    "--no-progress",
]


def _jarc_tune(*args, tiny=TINY) -> list:
    return [sys.executable, "-m", "jarc", "tune", *tiny, *args]


def _numbers(tree, path=""):
    """The numbers of a JSON tree by path, without the per-run ones (`_RUN_ONLY`)."""
    if isinstance(tree, dict):
        inner = {f"{path}/{k}": v for k, v in tree.items() if k not in _RUN_ONLY}
        return {p: x for q, v in inner.items() for p, x in _numbers(v, q).items()}
    if isinstance(tree, list):
        return {p: x for i, v in enumerate(tree) for p, x in _numbers(v, f"{path}/{i}").items()}
    if isinstance(tree, (int, float)) and not isinstance(tree, bool):
        return {path: float(tree)}
    return {}


def _relative_differences(a: dict, b: dict) -> dict:
    assert sorted(a) == sorted(b)
    return {k: abs(a[k] - b[k]) / max(abs(b[k]), 1e-300) for k in a if a[k] != b[k]}


def _two_processes(out, deadline: float, *args, status: int = 0, tiny=TINY) -> list[str]:
    """Run `jarc tune` as processes 0 and 1 of a localhost `jax.distributed` run and check
    that both exit with `status`: their outputs. Both are killed at `deadline`
    (`time.monotonic()`) or as soon as one fails (the other would wait for it in a
    collective)."""
    port = _free_port()
    logs = [out.parent / f"{out.name}-process-{i}.log" for i in (0, 1)]
    procs = []
    try:
        for i, log in enumerate(logs):
            with open(log, "w") as f:
                procs.append(
                    subprocess.Popen(
                        _jarc_tune(
                            "--coordinator",
                            f"127.0.0.1:{port}",
                            "--num-processes",
                            "2",
                            "--process-id",
                            str(i),
                            "--out",
                            str(out),
                            *args,
                            tiny=tiny,
                        ),
                        cwd=out.parent,
                        env={**os.environ, "PYTHONPATH": str(ROOT)},
                        stdout=f,
                        stderr=subprocess.STDOUT,
                    )
                )
        while time.monotonic() < deadline:
            codes = [proc.poll() for proc in procs]
            if all(c is not None for c in codes) or any(c not in (None, status) for c in codes):
                break
            time.sleep(0.5)
    finally:
        for proc in procs:
            if proc.poll() is None:
                proc.kill()
            proc.wait()
    outputs = [log.read_text() for log in logs]
    for i, (proc, output) in enumerate(zip(procs, outputs)):
        assert proc.returncode == status, f"process {i} (exit {proc.returncode}):\n{output}"
    return outputs


@pytest.mark.slow  # 100-300 s on 2 busy cores (three JAX processes compiling at once)
def test_two_processes_tune_to_the_gains_of_one(tmp_path):
    deadline = time.monotonic() + TIMEOUT
    single = subprocess.Popen(
        _jarc_tune("--out", str(tmp_path / "single")),
        cwd=tmp_path,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        outputs = _two_processes(tmp_path / "multi", deadline)
        single_output = single.communicate(timeout=max(deadline - time.monotonic(), 1))[0]
    finally:
        if single.poll() is None:
            single.kill()
            single.communicate()
    assert single.returncode == 0, single_output
    # process 0 alone prints the run and writes the files
    assert "1 device(s) x 2 process(es)" in outputs[0] and "wrote gains.json" in outputs[0]
    assert "tuning p1" not in outputs[1] and "held-out:" not in outputs[1]
    multi, one = tmp_path / "multi", tmp_path / "single"
    assert sorted(p.name for p in (multi / "checkpoints").iterdir()) == [
        "step-000003.eqx",
        "step-000003.json",
    ]
    assert sorted(p.name for p in (multi / "heldout").iterdir()) == ["paper", "random", "tuned"]

    gains = [json.loads((d / "gains.json").read_text()) for d in (multi, one)]
    tuned = [_numbers(g) for g in gains]
    assert len(tuned[1]) >= 3
    gains_difference = _relative_differences(*tuned)
    assert max(gains_difference.values(), default=0.0) <= 1e-12, gains_difference
    summaries = [json.loads((d / "summary.json").read_text()) for d in (multi, one)]
    assert summaries[0]["tuning"]["processes"] == 2 and summaries[1]["tuning"]["processes"] == 1
    parts = ("tuning", "baseline", "tuned", "random", "paired")
    numbers = [_numbers({k: s[k] for k in parts}) for s in summaries]
    summary_difference = _relative_differences(*numbers)
    assert max(summary_difference.values(), default=0.0) <= 1e-12, summary_difference
    print(
        f"2 processes against 1: gains differ by {gains_difference or 'nothing'}, the "
        f"summary's numbers by {summary_difference or 'nothing'} (relative)"
    )
    # the held-out members are computed alike in both: the paper's gains' column bit for bit
    with np.load(multi / "samples.npz") as a, np.load(one / "samples.npz") as b:
        assert sorted(a.files) == sorted(b.files)
        for name in a.files:
            if name.startswith("baseline/"):
                assert np.array_equal(a[name], b[name], equal_nan=True), name
            else:
                np.testing.assert_allclose(a[name], b[name], rtol=1e-12, atol=0, err_msg=name)

    # --resume in both processes: process 0 reads its checkpoint (step 3, the last) and sends it
    # to process 1 (one that started afresh would wait forever in a training step's collective)
    before = (multi / "gains.json").read_text()
    outputs = _two_processes(multi, time.monotonic() + TIMEOUT, "--resume")
    assert "resumed from the checkpoint of step 3" in outputs[0]
    assert (multi / "gains.json").read_text() == before
    assert json.loads((multi / "summary.json").read_text())["tuning"]["resumed_from"] == 3
    # a checkpoint of another problem: bad input in both processes, not a hang
    outputs = _two_processes(
        multi, time.monotonic() + TIMEOUT, "--resume", "--learning-rate", "0.1", status=2
    )
    assert "holds a checkpoint of a different tuning problem" in outputs[0]
    assert "process 0 could not resume from its checkpoint directory" in outputs[1]


@pytest.mark.slow  # 100-200 s on 2 busy cores
def test_two_processes_tune_the_cylinder_like_one(tmp_path):
    deadline = time.monotonic() + TIMEOUT
    one, multi = tmp_path / "single", tmp_path / "multi"
    single = subprocess.run(
        _jarc_tune("--out", str(one), tiny=TINY_CYLINDER),
        cwd=tmp_path,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
        capture_output=True,
        text=True,
        timeout=TIMEOUT,
    )
    assert single.returncode == 0, single.stdout + single.stderr
    outputs = _two_processes(multi, deadline, tiny=TINY_CYLINDER)
    assert "1 device(s) x 2 process(es)" in outputs[0] and "wrote gains.json" in outputs[0]
    assert "held-out:" not in outputs[1]
    assert sorted(p.name for p in (multi / "heldout").iterdir()) == ["paper", "random", "tuned"]
    gains = [_numbers(json.loads((d / "gains.json").read_text())) for d in (multi, one)]
    gains_difference = _relative_differences(*gains)
    assert max(gains_difference.values(), default=0.0) <= 1e-12, gains_difference
    summaries = [json.loads((d / "summary.json").read_text()) for d in (multi, one)]
    assert summaries[0]["tuning"]["processes"] == 2
    # the budgets measured from the paper design's members are the same in both runs
    assert summaries[0]["objective"] == summaries[1]["objective"]
    parts = ("baseline", "tuned", "random", "paired")
    numbers = [_numbers({k: s[k] for k in parts}) for s in summaries]
    summary_difference = _relative_differences(*numbers)
    assert max(summary_difference.values(), default=0.0) <= 1e-12, summary_difference
