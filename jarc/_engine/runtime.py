"""How many CPU cores XLA's CPU runtime runs on, and as how many devices."""

import operator
import os


def _require_fresh_backend(caller: str, why: str) -> None:
    """RuntimeError if XLA's backend has started (JAX has no public query: the private one is
    used, and the check is skipped where it has moved)."""
    try:
        from jax._src import xla_bridge
    except ImportError:
        return
    if xla_bridge.backends_are_initialized():
        raise RuntimeError(
            f"{caller} must be called before the first JAX computation: XLA's CPU backend has "
            f"already started {why}"
        )


def _count(value, name: str) -> int:
    """`value` as an integer >= 1; otherwise a ValueError in units of `name` (bools refused)."""
    try:
        count = None if isinstance(value, bool) else operator.index(value)
    except TypeError:
        count = None
    if count is None or count < 1:
        raise ValueError(f"{name} must be an integer >= 1, got {value!r} {name}")
    return count


def usable_cores() -> int:
    """The number of CPU cores this process may run on (its affinity mask where the OS has
    one): the default device count of `jarc.use_cpu_devices`."""
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1


def use_cpu_devices(devices: int | None = None) -> int:
    """Make XLA's CPU backend `devices` devices (default: one per core this process may use),
    for `jarc.batch_map` to split a batch over.

    Each CPU device runs its own programs; the devices share the backend's thread pool, one
    thread per core. A batch split over them (`jarc.batch_map`) runs as independent programs on
    the cores, which on a 2-core machine measured the fastest for both passes (quarter car,
    2 kHz, batch 256 and 1024; `benchmarks/README.md`): forward 0.70-0.75x and gradient
    0.35-0.44x the wall time of XLA's default single device, where the gradient's many small
    concurrent kernels cost more in hand-offs between the two threads than the second core
    gives. More devices than cores measured no faster (4 devices on 2 cores: forward 1.1x,
    gradient 1.1x the time of 2). Programs that are not split run on the first device as
    before.

    This is `jax.config.update("jax_num_cpu_devices", devices)`, which must come before the
    first JAX computation (importing `jax` and `jarc` is fine): once the backend has started
    this raises `RuntimeError` and changes nothing.

    **Returns:** the number of CPU devices the backend will have.
    """
    count = usable_cores() if devices is None else _count(devices, "devices")
    _require_fresh_backend("use_cpu_devices", "with its devices")
    import jax

    jax.config.update("jax_num_cpu_devices", count)
    return count


def use_cpu_cores(cores: int) -> tuple[int, ...]:
    """Run this process, and XLA's CPU runtime with it, on `cores` CPU cores (Linux).

    XLA's CPU backend sizes its runtime thread pool from the cores the process may run on when
    the backend starts, and runs independent kernels of one program on that pool concurrently.
    jarc's programs are chains of many small kernels (about 10 per RK4 substep, each over a
    `(state, batch)` block). With two threads, handing kernels between them costs more than it
    saves, most in the gradient, whose backward pass has the most independent kernels. The pool
    is the cause, not the compiled code: a program compiled for one core but run on the
    two-thread pool was slower than both.

    Measured on a 2-core VM (quarter car, 2 kHz, back-to-back runs; `benchmarks/README.md`),
    one core against two: the gradient 1.15-1.7x faster at batch 256-1024 and 2-2.7x at batch
    1-16; the forward as fast or faster at batch 1 and 5-34 % slower at batch 64-1024; the
    cylinder's gradient 1.4x faster. Faster still, for both, is a batch split over one CPU device
    per core (`jarc.use_cpu_devices` and `jarc.batch_map`): the devices' programs keep the
    pool busy with independent work. With more cores the balance may differ;
    `benchmarks/bench_quarter_car.py` measures all three settings on the machine at hand.

    Call it before the first JAX computation (importing `jax` and `jarc` is fine): once the
    backend has started, its thread pool is fixed and this raises `RuntimeError`. It sets the
    CPU affinity of the process (`os.sched_setaffinity`) to the first `cores` of the cores it
    may use now, so NumPy and every thread started later run on them too. `jarc --cpu-cores N`
    does the same for the command line.

    **Returns:** the CPU ids the process now runs on.
    """
    count = _count(cores, "cores")
    if not hasattr(os, "sched_setaffinity"):
        raise RuntimeError(
            "use_cpu_cores needs os.sched_setaffinity (Linux); on this platform start the "
            "process under the operating system's own CPU-affinity tool instead"
        )
    available = sorted(os.sched_getaffinity(0))
    if count > len(available):
        raise ValueError(
            f"cores must be at most the {len(available)} CPU cores this process may use, got "
            f"{count} cores"
        )
    _require_fresh_backend("use_cpu_cores", "and sized its thread pool")
    chosen = available[:count]
    os.sched_setaffinity(0, chosen)
    return tuple(chosen)
