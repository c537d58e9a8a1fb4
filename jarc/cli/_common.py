"""What every command shares: exit codes, the `--out` check, the persistent compilation cache,
the JAX runtime of batch work, x64, tables, and the flag checks that turn a bad value into one line naming the flag, the
value and the unit."""

import math
import os
import pathlib


EXIT_DIVERGED = 1
EXIT_BAD_INPUT = 2
EXIT_INTERRUPTED = 130


class RolloutDiverged(Exception):
    """The simulated closed loop diverged: its files are written, its metrics withheld."""


#: The environment variable that moves the persistent compilation cache (a directory) or turns
#: it off (`off`); the `--compilation-cache` flag wins over it.
COMPILATION_CACHE_ENV = "JARC_COMPILATION_CACHE"

_OFF = ("off", "none", "0", "false", "no")


def default_compilation_cache() -> pathlib.Path:
    """The default place of the compilation cache: `$XDG_CACHE_HOME/jarc/jax-compilation-cache`
    (`~/.cache/jarc/jax-compilation-cache` without `XDG_CACHE_HOME`)."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return pathlib.Path(base) / "jarc" / "jax-compilation-cache"


def compilation_cache_dir(flag: str | None) -> pathlib.Path | None:
    """The cache directory a command uses: `flag` (`--compilation-cache`), else the environment
    variable `JARC_COMPILATION_CACHE`, else `default_compilation_cache()`; None when the value is
    `off` (or `none`, `0`, `false`, `no`)."""
    value = flag if flag is not None else os.environ.get(COMPILATION_CACHE_ENV)
    if value is None or value == "":
        return default_compilation_cache()
    if value.strip().lower() in _OFF:
        return None
    return pathlib.Path(value).expanduser()


def start_compilation_cache(flag: str | None) -> pathlib.Path | None:
    """JAX's persistent compilation cache (`jax_compilation_cache_dir`) in the directory of
    `compilation_cache_dir(flag)`, before anything compiles: a program compiled once (the
    Monte Carlo's block, a tuning step, a rollout) is read back from disk by the next process
    instead of compiled again (measured in `benchmarks/bench_montecarlo.py`). Every program is
    cached, however short its compilation (`jax_persistent_cache_min_compile_time_secs` 0: the
    CLI compiles many programs of 0.1-1 s). The cache grows without bound; delete the
    directory to empty it. A directory that cannot be created is a clear error naming it.

    **Returns:** the directory, or None when the cache is off."""
    import jax
    from jax.experimental.compilation_cache import compilation_cache

    path = compilation_cache_dir(flag)
    if path is None:
        if jax.config.jax_compilation_cache_dir is not None:
            jax.config.update("jax_compilation_cache_dir", None)
            compilation_cache.reset_cache()
        return None
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise ValueError(
            f"--compilation-cache {path}: cannot create the directory ({err.strerror or err}); "
            f"pass another directory, or off (also ${COMPILATION_CACHE_ENV})"
        ) from err
    if jax.config.jax_compilation_cache_dir != str(path):
        jax.config.update("jax_compilation_cache_dir", str(path))
        compilation_cache.reset_cache()
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    return path


def enable_x64() -> None:
    """float64 for every command (the library never flips it itself)."""
    import jax

    jax.config.update("jax_enable_x64", True)


def writable_out(path: str) -> pathlib.Path:
    """Create the `--out` directory and write (then remove) a probe file in it, so that an
    unwritable place is a clear error before anything is simulated."""
    out = pathlib.Path(path)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {path}: exists and is not a directory")
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / f".jarc-write-probe-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as err:
        raise ValueError(f"--out {path}: cannot write there ({err.strerror or err})") from err
    return out


def save_figure(fig, path, dpi: int = 110) -> None:
    """Save `fig` to `path` and close it."""
    import matplotlib.pyplot as plt

    fig.savefig(path, dpi=dpi)
    plt.close(fig)


def print_metrics(rows: dict[str, float], title: str) -> None:
    """A two-column table of named numbers."""
    width = max(len(k) for k in rows)
    print(title)
    print("-" * (width + 16))
    for name, value in rows.items():
        print(f"{name:<{width}}  {value:>13.6g}")


def print_designs(summaries: dict, title: str, rows) -> None:
    """A table with one column per design: `rows` are `(label, key, format)`; each design's
    gains below it."""
    labels = list(summaries)
    width = max(len(r[0]) for r in rows)
    print(title)
    print(f"{'':<{width}}  " + " ".join(f"{label:>13}" for label in labels))
    for label, key, fmt in rows:
        cells = []
        for d in summaries.values():
            value = d.get(key)
            cells.append("-" if value is None else fmt.format(value))
        print(f"{label:<{width}}  " + " ".join(f"{c:>13}" for c in cells))
    for label, d in summaries.items():
        print(f"{label} gains: " + ", ".join(f"{k}={v:.5g}" for k, v in d["gains"].items()))


def print_paired(paired: dict, unit: str) -> None:
    """Paired differences (`tuning.paired_difference` per design) with their intervals."""
    print("paired on the held-out members (negative: the first design is better), 95% bootstrap:")
    for name, p in paired.items():
        if p["mean_difference"] is None:
            print(f"  {name}: no member shared")
            continue
        tail = (
            "no tail"
            if p["cvar_difference"] is None
            else (
                f"{p['cvar_difference']:+.3g} {unit} [{p['cvar_ci_low']:+.3g}, "
                f"{p['cvar_ci_high']:+.3g}]"
            )
        )
        print(
            f"  {name}: mean {p['mean_difference']:+.3g} {unit} [{p['mean_ci_low']:+.3g}, "
            f"{p['mean_ci_high']:+.3g}], CVaR0.9 {tail} ({p['pairs']} pairs)"
        )


def positive_int(value, flag: str, unit: str) -> int:
    if value < 1:
        raise ValueError(f"{flag} must be an integer >= 1, got {value} {unit}")
    return value


def positive_float(value, flag: str, unit: str) -> float:
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"{flag} must be finite and > 0, got {value} {unit}")
    return value


def add_runtime_flags(parser) -> None:
    """The flags of a batch command's runtime (`start_runtime`): CPU devices, the
    `jax.distributed` coordinator, process count and number, and the progress bar."""
    parser.add_argument(
        "--devices",
        type=int,
        default=None,
        help="CPU devices to split each batch over (default: one per core)",
    )
    parser.add_argument(
        "--coordinator",
        default=None,
        help="host:port of process 0 for a multi-process run (jax.distributed)",
    )
    parser.add_argument("--num-processes", type=int, default=None, help="processes in the run")
    parser.add_argument("--process-id", type=int, default=None, help="this process's number")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def start_runtime(args) -> None:
    """The process's JAX runtime for batch work, before any JAX computation: one CPU device
    per core (or `--devices`), and `jax.distributed.initialize` when a coordinator is given (by
    flag or by JAX's own environment variables)."""
    import jarc

    coordinator = args.coordinator or os.environ.get("JAX_COORDINATOR_ADDRESS")
    try:
        jarc.use_cpu_devices(args.devices)
    except RuntimeError as err:
        raise ValueError(f"--devices: {err}") from err
    if coordinator:
        import jax

        jax.config.update("jax_cpu_collectives_implementation", "gloo")
        jax.distributed.initialize(
            coordinator_address=coordinator,
            num_processes=args.num_processes,
            process_id=args.process_id,
        )
