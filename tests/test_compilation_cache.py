"""The command line's persistent compilation cache: where it lives (flag, environment variable,
default, off), a second run reading every program back, and a clear error for a directory that
cannot be made."""

import json
import pathlib
import subprocess
import sys

import pytest

from jarc.cli import main
from jarc.cli._common import COMPILATION_CACHE_ENV, compilation_cache_dir


def test_the_cache_directory_from_flag_environment_and_default(monkeypatch, tmp_path):
    monkeypatch.delenv(COMPILATION_CACHE_ENV, raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert compilation_cache_dir(None) == tmp_path / "xdg" / "jarc" / "jax-compilation-cache"
    monkeypatch.setenv(COMPILATION_CACHE_ENV, str(tmp_path / "env"))
    assert compilation_cache_dir(None) == tmp_path / "env"
    assert compilation_cache_dir(str(tmp_path / "flag")) == tmp_path / "flag"  # the flag wins
    for off in ("off", "OFF", "none", "0"):
        assert compilation_cache_dir(off) is None
        monkeypatch.setenv(COMPILATION_CACHE_ENV, off)
        assert compilation_cache_dir(None) is None


def test_an_unusable_cache_directory_is_a_clear_error(tmp_path, capsys):
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    out = tmp_path / "out"
    code = main(
        [
            "--compilation-cache",
            str(blocker / "cache"),
            "simulate",
            "quarter-car",
            "--out",
            str(out),
        ]
    )
    assert code == 2
    err = capsys.readouterr().err
    assert f"--compilation-cache {blocker / 'cache'}: cannot create the directory" in err


# A `jarc` command in a fresh process, with JAX's own counters of the persistent cache.
_DRIVER = r"""
import json, sys
import jax.monitoring
counts = {}
jax.monitoring.register_event_listener(lambda name, **kw: counts.__setitem__(name, counts.get(name, 0) + 1))
from jarc.cli import main
code = main(sys.argv[1:])
print(json.dumps({"code": code, **{k.rsplit("/", 1)[-1]: v for k, v in counts.items() if "compilation_cache" in k}}))
"""


def _run(cache: pathlib.Path, out: pathlib.Path) -> dict:
    args = ["--compilation-cache", str(cache), "simulate", "quarter-car", "--horizon", "0.05"]
    proc = subprocess.run(
        [sys.executable, "-c", _DRIVER, *args, "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=600,
        check=True,
    )
    return json.loads(proc.stdout.strip().splitlines()[-1])


@pytest.mark.xdist_group("compilation_cache")
def test_a_second_run_reads_every_program_back(tmp_path):
    cache = tmp_path / "cache"
    first = _run(cache, tmp_path / "one")
    # (a program compiled twice within the first run is read back the second time already)
    assert first["code"] == 0 and first.get("cache_misses", 0) > 0
    assert any(cache.iterdir())  # the programs are on disk
    second = _run(cache, tmp_path / "two")
    assert second["code"] == 0 and not second.get("cache_misses")
    assert second["cache_hits"] == first["compile_requests_use_cache"]
