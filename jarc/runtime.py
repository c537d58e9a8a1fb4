"""The process's JAX runtime for batch work: a batch split over one CPU device per core, and the
cores XLA's CPU runtime may use."""

from ._engine import (
    batch_map as batch_map,
    usable_cores as usable_cores,
    use_cpu_cores as use_cpu_cores,
    use_cpu_devices as use_cpu_devices,
)


__all__ = [
    "batch_map",
    "usable_cores",
    "use_cpu_cores",
    "use_cpu_devices",
]
