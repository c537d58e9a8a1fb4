"""A batch of rollouts as one `vmap`, spread over the devices JAX has."""

from collections.abc import Callable, Sequence
from typing import Any

import jax
import jax.numpy as jnp
import jax.tree_util as jtu
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec


def batch_map(
    fn: Callable[[Any, Any], Any],
    shared: Any,
    members: Any,
    *,
    devices: Sequence[jax.Device] | None = None,
) -> Any:
    """`fn(shared, member)` for every member of a batch, as one `jax.vmap` whose batch is split
    over `devices`.

    On one device this is `jax.vmap(fn, in_axes=(None, 0))(shared, members)`. On several (for
    example the CPU devices made by `jarc.use_cpu_devices`), the members are split evenly
    between the devices and each device runs its part of the batch as its own program, so a
    batch of rollouts uses every core. `shared` (the gains, a plant) is then broadcast to one
    copy per member first: in a reverse-mode gradient with respect to `shared`, each member's
    cotangent then stays on its device through the whole backward loop and the batch sum
    happens once, after it. With `shared` unbatched instead, the per-member cotangents are
    summed inside the loop, which across devices is an all-reduce at every controller sample
    (3.8x slower than one device, measured at batch 64; `benchmarks/README.md`).

    Measured on a 2-core machine (quarter car, 2 kHz, 3 s, batch 256 and 1024, two full runs of
    `benchmarks/bench_quarter_car.py`): over two CPU devices the forward took 0.70-0.75x and the
    gradient 0.35-0.44x the wall time of one device.

    The results are those of the plain `vmap` up to round-off: each device runs the same
    arithmetic on a smaller batch (forward within 1e-12, gradients within 1e-10 relative in
    `tests/test_runtime.py`). Works inside and outside `jax.jit`, and under `jax.grad`.

    **Arguments:**

    - `fn`: one member's computation, `fn(shared, member) -> PyTree` (e.g. a `jarc.simulate`
        rollout or a metric of one).
    - `shared`: a PyTree of arrays that every member uses (not batched).
    - `members`: a PyTree of arrays whose leaves all have the batch as their leading axis
        (PRNG keys, per-member parameters, roads).
    - `devices`: the devices to split over; default `jax.devices()`. The batch goes to the
        largest number of them that divides it evenly (a batch of 255 on 2 devices runs on 1).

    Under `jax.distributed.initialize`, `jax.devices()` holds every process's devices, and a
    split over them is one program across the processes: each process runs its devices' part
    of the batch and a reduction of the outputs (a loss, its gradient) is a collective, so every
    process gets the same replicated result. Every process must then call `batch_map` alike,
    with the same `shared` and `members`. The devices are taken in turn from each process (the
    first device of every process, then the second, ...), and a split that would leave a
    process out runs unsplit instead, in every process (a batch of 2 over 2 processes of 2
    devices each goes to one device of each process; a batch of 3 over 2 processes runs whole in
    each).

    **Returns:** `fn`'s outputs with a leading batch axis, laid out over the devices used.
    """
    leaves = jtu.tree_leaves(members)
    if not leaves:
        raise ValueError("members must hold at least one array with a leading batch axis")
    if any(jnp.ndim(x) == 0 for x in leaves):
        raise ValueError("every leaf of members needs a leading (batch) axis, got a scalar leaf")
    sizes = sorted({jnp.shape(x)[0] for x in leaves})
    if len(sizes) != 1 or sizes[0] < 1:
        raise ValueError(
            "every leaf of members must have the same leading (batch) axis of at least 1 "
            f"member, got leading sizes {sizes} members"
        )
    size = sizes[0]
    devices = _by_process(list(jax.devices() if devices is None else devices))
    used = _devices_used(size, len(devices), len({d.process_index for d in devices}))
    if used == 1:
        return jax.vmap(fn, in_axes=(None, 0))(shared, members)

    spread = NamedSharding(Mesh(np.array(devices[:used]), ("batch",)), PartitionSpec("batch"))

    def place(x):
        return jax.lax.with_sharding_constraint(x, spread)

    members = jtu.tree_map(place, members)
    shared = jtu.tree_map(lambda x: place(jnp.broadcast_to(x, (size,) + jnp.shape(x))), shared)
    return jtu.tree_map(place, jax.vmap(fn)(shared, members))


def _by_process(devices: list) -> list:
    """`devices` in turns over their processes: the first device of each process, then the
    second, ... (the order given, where they are all of one process)."""
    rank, seen = {}, {}
    for d in devices:
        rank[d] = seen.get(d.process_index, 0)
        seen[d.process_index] = rank[d] + 1
    return sorted(devices, key=lambda d: (rank[d], d.process_index))


def _devices_used(size: int, available: int, processes: int = 1) -> int:
    """The largest device count <= `available` that splits `size` members evenly and, over
    several processes, gives each of them at least one device (1: unsplit)."""
    counts = range(max(2, processes), min(available, size) + 1)
    return max([1] + [n for n in counts if size % n == 0])
