"""What every command shares: exit codes, the `--out` checks (never created before the flags
pass, never reused without `--resume` or `--overwrite`, locked against a second writer), the
persistent compilation cache, the JAX runtime of batch work and its checks, x64, tables, and
the flag checks that turn a bad value into one line naming the flag, the value and the unit."""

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


#: Entries of an `--out` directory that are not an earlier run's files: `writable_out`'s probe
#: and the run's lock (`jarc.io.DirectoryLock`).
_NOT_A_RUN = (".jarc-write-probe-", ".jarc-lock")


def check_out(path: str, *, resume: bool = False, overwrite: bool = False) -> pathlib.Path:
    """Check `--out` before any work, creating nothing: it must be a directory or not exist,
    and a directory that holds files already is reused only with `--resume` (continue the run
    there) or `--overwrite` (replace it): nothing is deleted or overwritten unasked."""
    out = check_writable(path)
    if resume and overwrite:
        raise ValueError(
            "--resume and --overwrite contradict each other: --resume continues the run in "
            "--out, --overwrite replaces it"
        )
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {path}: exists and is not a directory")
    if out.is_dir() and not (resume or overwrite):
        held = sorted(p.name for p in out.iterdir() if not p.name.startswith(_NOT_A_RUN))
        if held:
            shown = ", ".join(held[:4]) + (f" and {len(held) - 4} more" if len(held) > 4 else "")
            raise ValueError(
                f"--out {path}: holds the files of an earlier run ({shown}); --resume continues "
                "it, --overwrite replaces it, or choose another --out"
            )
    return out


def check_writable(path: str) -> pathlib.Path:
    """An `--out` that can be written, checked before any work and creating nothing: an
    existing directory (or, when it does not exist yet, its nearest existing parent) that
    this process may write; `writable_out` creates it once every other check has passed."""
    out = pathlib.Path(path)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {path}: exists and is not a directory")
    parent = out
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise ValueError(f"--out {path}: {parent} is not a directory")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise ValueError(f"--out {path}: cannot write there ({parent}: permission denied)")
    return out


def lock_out(out: pathlib.Path):
    """Lock `--out` for this command (`jarc.io.DirectoryLock`, in process 0 of a
    multi-process run; the others write under its lock): a second command writing into the
    same directory is refused, naming the process that holds it. Returns the lock (release it
    when done) or None."""
    import jax

    import jarc

    if jax.process_index() != 0:
        return None
    return jarc.io.DirectoryLock(out).acquire()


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


def positive_int(value, flag: str, unit: str, minimum: int = 1) -> int:
    if value < minimum:
        raise ValueError(f"{flag} must be an integer >= {minimum}, got {value} {unit}")
    return value


#: JAX's integer seeds: a signed 64-bit integer (`jax.random.key`); the commands take the
#: non-negative ones.
MAX_SEED = 2**63 - 1


def check_seed(value: int, flag: str = "--seed") -> int:
    if not 0 <= value <= MAX_SEED:
        raise ValueError(
            f"{flag} must be an integer in [0, 2^63 - 1 = {MAX_SEED}] (a JAX key's seed), got "
            f"{value}"
        )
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


def check_runtime(args) -> None:
    """The runtime flags, before any JAX work: `--devices` between 1 and the CPU cores this
    process may use (more devices than cores measured no faster, and thousands make XLA's
    start hang), `--num-processes` >= 1, `--process-id` in [0, --num-processes), and a
    `--coordinator` as host:port."""
    import jarc

    cores = jarc.runtime.usable_cores()
    if args.devices is not None and not 1 <= args.devices <= cores:
        raise ValueError(
            f"--devices must be an integer in [1, {cores}] (the CPU cores this process may "
            f"use), got {args.devices} devices"
        )
    if args.num_processes is not None:
        positive_int(args.num_processes, "--num-processes", "processes")
    if args.process_id is not None:
        if args.process_id < 0 or (
            args.num_processes is not None and args.process_id >= args.num_processes
        ):
            raise ValueError(
                f"--process-id must be an integer in [0, --num-processes), got "
                f"{args.process_id} (with --num-processes {args.num_processes})"
            )
    if args.coordinator:
        host, _, port = args.coordinator.rpartition(":")
        if not host or not port.isdigit() or not 1 <= int(port) <= 65535:
            raise ValueError(
                f"--coordinator must be host:port (process 0's host and a free port in "
                f"[1, 65535]), got {args.coordinator!r}"
            )


def physical_memory() -> int | None:
    """This machine's memory, bytes (None where the OS does not say)."""
    try:
        return os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def shape_bytes(fn, *args) -> int:
    """The bytes of `fn(*args)`'s outputs, from the shapes alone (`jax.eval_shape`: nothing is
    compiled or run)."""
    import math

    import jax

    shape = jax.eval_shape(fn, *args)
    return sum(math.prod(x.shape) * x.dtype.itemsize for x in jax.tree_util.tree_leaves(shape))


def record_bytes(scenario, gains) -> int:
    """The bytes of one rollout's record of `scenario` (its states, measurements, commands
    and signals at every sample), from the shapes alone (`shape_bytes`)."""
    import jax

    return shape_bytes(lambda g: scenario.rollout(g, jax.random.key(0)), gains)


def check_memory(flags: str, what: str, needed: float) -> None:
    """Refuse a run whose records alone (`needed` bytes: a lower bound of what it holds at
    once) exceed this machine's memory: one line naming the flags, before any compile."""
    total = physical_memory()
    if total is not None and needed > total:
        raise ValueError(
            f"{flags}: {what} needs at least {needed / 1e9:.3g} GB for its records, more than "
            f"this machine's {total / 1e9:.3g} GB of memory; shorten the horizon or use fewer "
            "members per call"
        )


def parse_network(spec: str, sample_period: float) -> str:
    """`--network`: `ideal`, `ratecap:R` (R updates/s) or `congestion`, optionally followed by
    `@T`, the network's sample period in s, which must equal the controller's. Returns the
    name without the period (`jarc.studies.cylinder.make_network`'s)."""
    from jarc.studies import cylinder

    name, _, period = spec.partition("@")
    if period:
        try:
            value = float(period)
        except ValueError:
            raise ValueError(
                f"--network {spec}: the sample period after '@' must be a number of s, got "
                f"{period!r}"
            ) from None
        if not math.isclose(value, sample_period, rel_tol=1e-9, abs_tol=0.0):
            raise ValueError(
                f"--network {spec}: the network's sample period {value:g} s differs from the "
                f"controller's {sample_period:g} s (the trigger and the network run at the "
                "controller's rate)"
            )
    if name.startswith("ratecap:"):
        rate = name.split(":", 1)[1]
        try:
            float(rate)
        except ValueError:
            raise ValueError(
                f"--network {spec}: the rate cap must be a number of updates/s, got {rate!r}"
            ) from None
    try:
        cylinder.make_network(name, sample_period)
    except ValueError as err:
        raise ValueError(f"--network {spec}: {err}") from err
    return name


def whole_samples(horizon: float, flag: str, sample_period: float) -> float:
    """`horizon` (s) as `--horizon`-like flag `flag`: finite, > 0 and a whole number of the
    controller's sample periods."""
    import jarc

    positive_float(horizon, flag, "s")
    try:
        jarc.extend.num_samples(horizon, 1.0 / sample_period)
    except ValueError as err:
        raise ValueError(f"{flag} {horizon:g} s: {err}") from None
    return horizon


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
