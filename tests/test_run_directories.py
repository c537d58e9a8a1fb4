"""A Monte Carlo's output directory is this run's and nobody else's: `spec.json` is written once,
before any chunk, every chunk carries the specification that made it, `resume` takes only
matching files (naming what differs), a directory holding a run is reused only with `resume`
or `overwrite`, a lock refuses a second writer, and a failed write (a full disk) is an
`OSError` naming the file with no temporary file left behind."""

import errno
import json
import os
import pathlib
import shutil
import subprocess
import sys

import numpy as np
import pytest

import jarc
from jarc.studies import quarter_car


pytestmark = pytest.mark.xdist_group("montecarlo")

ROOT = pathlib.Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def case():
    scenario, gains = quarter_car.make_scenario("one_state", horizon=0.05)
    return scenario, gains, quarter_car.default_uncertainty()


def _run(case, out, key=7, **kwargs):
    scenario, gains, uncertainty = case
    kwargs.setdefault("n", 4)
    kwargs.setdefault("chunk", 2)
    return jarc.montecarlo(
        scenario, uncertainty, gains, key=key, block=2, out=out, progress=False, **kwargs
    )


def _same(a, b) -> bool:
    return all(np.array_equal(a.metrics[k], b.metrics[k], equal_nan=True) for k in a.metrics)


@pytest.fixture(scope="module")
def runs(case, tmp_path_factory):
    """Two finished runs of other keys, to copy files between."""
    base = tmp_path_factory.mktemp("runs")
    return {key: (base / f"key{key}", _run(case, base / f"key{key}", key=key)) for key in (1, 2)}


def _copy(runs, key, tmp_path) -> pathlib.Path:
    out = tmp_path / f"copy{key}"
    shutil.copytree(runs[key][0], out)
    return out


def test_every_chunk_carries_its_specification(runs):
    out, result = runs[1]
    spec = json.loads((out / "spec.json").read_text())
    assert spec == result.spec
    for path in sorted((out / "chunks").glob("chunk_*.npz")):
        with np.load(path) as data:
            assert json.loads(str(data["spec"])) == spec


def test_a_chunk_of_another_run_is_refused_naming_what_differs(case, runs, tmp_path):
    out = _copy(runs, 1, tmp_path)
    other = runs[2][0] / "chunks" / "chunk_000001.npz"
    shutil.copy(other, out / "chunks" / "chunk_000001.npz")
    with pytest.raises(ValueError, match=r"chunk_000001.npz was written by another run \(key:"):
        _run(case, out, key=1, resume=True)


def test_a_specification_swapped_under_finished_chunks_is_refused(case, runs, tmp_path):
    # a run killed after writing its spec.json over another run's chunks: the chunks say whose
    # they are, so the new key's run never reports the old key's numbers
    out = _copy(runs, 1, tmp_path)
    shutil.copy(runs[2][0] / "spec.json", out / "spec.json")
    (out / "samples.npz").unlink()
    with pytest.raises(ValueError, match=r"chunk_000000.npz was written by another run"):
        _run(case, out, key=2, resume=True)


def test_chunks_without_a_specification_are_refused(case, runs, tmp_path):
    out = _copy(runs, 1, tmp_path)
    (out / "spec.json").unlink()
    with pytest.raises(ValueError, match="holds chunks but no spec.json"):
        _run(case, out, key=1, resume=True)


@pytest.mark.parametrize("text", ["", "{", "[1, 2]"])
def test_an_unreadable_specification_is_named_and_overwrite_replaces_it(case, tmp_path, text):
    out = tmp_path / "run"
    out.mkdir()
    (out / "spec.json").write_text(text)
    with pytest.raises(ValueError, match=r"spec.json"):
        _run(case, out, resume=True)
    with pytest.raises(ValueError, match=r"holds a Monte Carlo run already \(spec.json\)"):
        _run(case, out)
    fresh = _run(case, out, overwrite=True)
    assert json.loads((out / "spec.json").read_text()) == fresh.spec


def test_a_used_directory_needs_resume_or_overwrite(case, runs, tmp_path):
    out = _copy(runs, 1, tmp_path)
    before = {p.name: p.read_bytes() for p in (out / "chunks").iterdir()}
    with pytest.raises(ValueError, match=r"holds a Monte Carlo run already .*resume.*overwrite"):
        _run(case, out, key=1)
    assert {p.name: p.read_bytes() for p in (out / "chunks").iterdir()} == before  # untouched
    with pytest.raises(ValueError, match="contradict"):
        _run(case, out, key=1, resume=True, overwrite=True)
    replaced = _run(case, out, key=2, overwrite=True)  # another key: the old files go first
    assert _same(replaced, runs[2][1])
    assert json.loads((out / "spec.json").read_text())["key"] == runs[2][1].spec["key"]


def test_a_resumed_run_equals_the_uninterrupted_one(case, runs, tmp_path):
    out = _copy(runs, 1, tmp_path)
    (out / "chunks" / "chunk_000001.npz").unlink()
    (out / "samples.npz").unlink()
    assert _same(_run(case, out, key=1, resume=True), runs[1][1])


def test_a_second_writer_is_refused_while_the_first_holds_the_lock(case, tmp_path):
    out = tmp_path / "run"
    holder = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import sys, time; from jarc.io import DirectoryLock\n"
            "lock = DirectoryLock(sys.argv[1]).acquire(); print('held', flush=True)\n"
            "time.sleep(600)",
            str(out),
        ],
        env={**os.environ, "PYTHONPATH": str(ROOT)},
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(ValueError, match=rf"in use by another run \(process id {holder.pid} "):
            _run(case, out)
        assert not (out / "spec.json").exists()
    finally:
        holder.kill()
        holder.wait()
    # the holder is gone (killed: the OS released its lock), so the directory is free again
    _run(case, out)
    assert (out / "samples.npz").exists()


def test_a_full_disk_is_an_os_error_naming_the_file_with_no_temporary_file_left(
    case, tmp_path, monkeypatch
):
    out = tmp_path / "run"
    real = np.savez
    calls = []

    def full_disk(f, **arrays):
        calls.append(1)
        if len(calls) == 2:  # the second chunk: half a file, then no space
            f.write(b"PK\x03\x04 partial")
            raise OSError(errno.ENOSPC, "No space left on device")
        return real(f, **arrays)

    monkeypatch.setattr(np, "savez", full_disk)
    with pytest.raises(OSError) as info:
        _run(case, out)
    assert info.value.errno == errno.ENOSPC
    assert info.value.filename == str(out / "chunks" / "chunk_000001.npz")
    leftovers = [p.name for p in out.rglob("*") if ".tmp" in p.name]
    assert leftovers == []
    monkeypatch.setattr(np, "savez", real)
    resumed = _run(case, out, resume=True)  # the chunk written before the failure is kept
    assert _same(resumed, _run(case, tmp_path / "fresh"))


def test_the_cli_reports_a_write_that_fails_on_one_line(tmp_path):
    """A real failing write (a file size limit: EFBIG from the kernel) under `jarc montecarlo`:
    exit 2, one line naming the file, no temporary file."""
    out = tmp_path / "mc"
    # a fresh interpreter sets the limit and becomes the command (no fork of this threaded one)
    limited = (
        "import os, resource, signal, sys; signal.signal(signal.SIGXFSZ, signal.SIG_IGN); "
        "resource.setrlimit(resource.RLIMIT_FSIZE, (4000, 4000)); "
        "os.execv(sys.executable, [sys.executable] + sys.argv[1:])"
    )
    run = subprocess.run(
        [sys.executable, "-c", limited, "-m", "jarc", "montecarlo", "quarter-car", "--n", "4"]
        + ["--chunk", "2", "--block", "2", "--horizon", "0.05", "--no-progress", "--out", str(out)],
        env={**os.environ, "PYTHONPATH": str(ROOT)},
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert run.returncode == 2, run.stderr
    assert "Traceback" not in run.stderr
    (line,) = [entry for entry in run.stderr.splitlines() if entry.startswith("jarc: error:")]
    assert line.startswith(f"jarc: error: cannot write {out}/"), line
    assert not [p for p in out.rglob("*") if ".tmp" in p.name]
