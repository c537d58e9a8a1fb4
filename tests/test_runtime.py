"""`jarc.use_cpu_cores`, `jarc.use_cpu_devices` and `jarc.batch_map`: the process runs on the
cores asked for and results do not change; a batch split over two CPU devices computes the same
and sums the gains' gradient once; bad input and a late call are clear errors."""

import json
import os
import re
import socket
import subprocess
import sys
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jarc
from jarc.cli import main


linux_only = pytest.mark.skipif(
    not hasattr(os, "sched_setaffinity"), reason="CPU affinity is Linux-only"
)

_ROLLOUT = """
import jax
jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp
import jarc
plant = jarc.QuarterCar()
controller = jarc.OneStateARC.from_plant(plant)
keys = jax.random.split(jax.random.PRNGKey(3), 4)
def cost(gains):
    e1 = jax.vmap(lambda key: jarc.force_error(jarc.simulate(
        plant, controller, gains, jarc.SineRoad(), horizon=0.05, key=key)))(keys)
    return jnp.mean(e1**2)
loss, grad = jax.jit(jax.value_and_grad(cost))(controller.default_gains())
result = [float(loss)] + [float(x) for x in jax.tree_util.tree_leaves(grad)[1:]]
"""


@pytest.mark.slow  # ~40 s on 2 cores
@linux_only
def test_one_core_runs_on_one_core_and_computes_the_same_bits(tmp_path):
    available = sorted(os.sched_getaffinity(0))
    # `jarc --cpu-cores 1 simulate quarter-car` first (it calls `jarc.use_cpu_cores(1)`), then
    # the rollout on the one-thread runtime that started with it
    child = (
        "import json, os, sys\nfrom jarc.cli import main\n"
        f"code = main(['--cpu-cores', '1', 'simulate', 'quarter-car', '--horizon', '0.05', "
        f"'--out', {str(tmp_path)!r}])\n"
        + _ROLLOUT
        + "print(json.dumps({'code': code, 'affinity': sorted(os.sched_getaffinity(0)), "
        "'result': result}))"
    )
    out = subprocess.run(
        [sys.executable, "-c", child], capture_output=True, text=True, timeout=300, check=True
    )
    res = json.loads(out.stdout.strip().splitlines()[-1])
    assert res["code"] == 0
    assert json.loads((tmp_path / "metrics.json").read_text())["metrics"]["ok"] == 1.0
    assert res["affinity"] == available[:1]
    here = {}
    exec(_ROLLOUT, here)
    # the loss and the scalar gains' gradients, bit for bit: kernels split over two threads
    # compute the same as one thread, and the batch sums are not split here
    assert res["result"] == here["result"]
    assert len(here["result"]) == 8 and all(np.isfinite(here["result"]))


@pytest.mark.parametrize("cores", [0, -1, 1.5, True, "2", None])
def test_bad_core_count_is_a_clear_error(cores):
    with pytest.raises(ValueError, match=r"cores must be an integer >= 1, got .* cores"):
        jarc.use_cpu_cores(cores)


@linux_only
def test_more_cores_than_the_process_may_use_is_a_clear_error():
    n = len(os.sched_getaffinity(0))
    with pytest.raises(ValueError, match=rf"at most the {n} CPU cores .* got {n + 1} cores"):
        jarc.use_cpu_cores(n + 1)


@linux_only
def test_after_the_backend_started_it_raises_and_changes_nothing(tmp_path, capsys):
    jnp.zeros(1).block_until_ready()
    before = os.sched_getaffinity(0)
    with pytest.raises(RuntimeError, match="before the first JAX computation"):
        jarc.use_cpu_cores(1)
    code = main(
        ["--cpu-cores", "1", "simulate", "quarter-car", "--horizon", "0.05", "--out", str(tmp_path)]
    )
    assert code == 2
    assert "--cpu-cores: use_cpu_cores must be called before" in capsys.readouterr().err
    assert os.sched_getaffinity(0) == before
    assert jax.devices()  # the backend is untouched


_SHARDED = """
import json
import jax
import jarc
jarc.use_cpu_devices(2)
jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp
from jax.sharding import Mesh, NamedSharding, PartitionSpec
plant = jarc.QuarterCar()
controller = jarc.OneStateARC.from_plant(plant)
gains = controller.default_gains()
keys = jax.random.split(jax.random.PRNGKey(3), 4)
def e1(g, key):
    return jarc.force_error(
        jarc.simulate(plant, controller, g, jarc.SineRoad(), horizon=0.05, key=key)
    )
def loss(g, k):  # one device: the plain vmap runs where its inputs are, on the first
    e = jax.vmap(e1, in_axes=(None, 0))(g, k)
    return jnp.mean(e**2), e
def loss_split(g, k):
    e = jarc.batch_map(e1, g, k)
    return jnp.mean(e**2), e
def summed_in_a_loop(x):  # a batch sum at every step of a loop: what the check must see
    return jax.lax.scan(lambda c, _: (c + jnp.sum(jnp.sin(x * c)), None), 1.0, None, length=3)[0]
(_, a), ga = jax.jit(jax.value_and_grad(loss, has_aux=True))(gains, keys)
split = jax.jit(jax.value_and_grad(loss_split, has_aux=True)).lower(gains, keys).compile()
(_, b), gb = split(gains, keys)
spread = NamedSharding(Mesh(jax.devices(), ("batch",)), PartitionSpec("batch"))
control = jax.jit(summed_in_a_loop).lower(jax.device_put(jnp.ones(4), spread)).compile()
hlo = {"batch_map": split.as_text(), "control": control.as_text()}
rel = lambda x, y: float(jnp.max(jnp.abs(x - y)) / (jnp.max(jnp.abs(x)) + 1e-300))
print(json.dumps({
    "devices": len(jax.devices()),
    "spread": len(b.sharding.device_set),
    "forward": rel(a, b),
    "gradient": [rel(x, y) for x, y in zip(jax.tree_util.tree_leaves(ga),
                                             jax.tree_util.tree_leaves(gb))],
    "hlo": hlo,
}))
"""


def _loop_computations(hlo: str) -> dict[str, str]:
    """The computations of an optimised HLO module that run inside a while loop: the bodies and
    conditions, and what they call, transitively."""
    blocks = dict(re.findall(r"^(?:ENTRY )?%(\S+) .*?\{\n(.*?)^\}", hlo, flags=re.M | re.S))
    calls = re.compile(r"(?:calls|to_apply|body|condition)=%([\w.\-]+)")
    pending = re.findall(r"(?:body|condition)=%([\w.\-]+)", hlo)
    inside = {}
    while pending:
        name = pending.pop()
        if name not in inside and name in blocks:
            inside[name] = blocks[name]
            pending.extend(calls.findall(blocks[name]))
    return inside


def test_batch_map_over_two_cpu_devices_computes_the_same_without_a_sum_per_sample():
    out = subprocess.run(
        [sys.executable, "-c", _SHARDED], capture_output=True, text=True, timeout=300, check=True
    )
    res = json.loads(out.stdout.strip().splitlines()[-1])
    assert res["devices"] == 2 and res["spread"] == 2
    # the two halves run as batches of 2 instead of 4: the same arithmetic up to round-off
    assert res["forward"] <= 1e-12
    assert len(res["gradient"]) == 8 and max(res["gradient"]) <= 1e-10

    def sums_in_loops(hlo):
        return sum(body.count("all-reduce(") for body in _loop_computations(hlo).values())

    # gains broadcast per member: the cross-device sum happens once, after the loops (with the
    # gains unbatched it happens in the backward loop at every sample, 3.8x slower, measured);
    # the control shows the check sees a sum inside a loop
    assert "all-reduce(" in res["hlo"]["batch_map"]
    assert sums_in_loops(res["hlo"]["batch_map"]) == 0
    assert sums_in_loops(res["hlo"]["control"]) >= 1


def test_batch_map_on_one_device_is_the_plain_vmap():
    # the rollout itself is checked on two devices above; here the one-device path, values and
    # gradients, on a function cheap to compile
    def fn(shared, member):
        return jnp.sin(shared["a"] * member["x"]) + shared["b"] * member["y"] ** 2

    shared = {"a": jnp.array(1.3), "b": jnp.array([0.5, -2.0])}
    members = {"x": jnp.linspace(0.0, 1.0, 5), "y": jnp.arange(10.0).reshape(5, 2)}
    plain = jax.vmap(fn, in_axes=(None, 0))

    def loss(run):
        return lambda s: jnp.sum(run(s, members) ** 2)

    assert len(jax.devices()) == 1
    np.testing.assert_array_equal(jarc.batch_map(fn, shared, members), plain(shared, members))
    g_split = jax.grad(loss(partial(jarc.batch_map, fn)))(shared)
    g_plain = jax.grad(loss(plain))(shared)
    for x, y in zip(jax.tree_util.tree_leaves(g_split), jax.tree_util.tree_leaves(g_plain)):
        np.testing.assert_array_equal(x, y)


@pytest.mark.parametrize(
    "members, message",
    [
        ({}, "at least one array"),
        ({"a": jnp.zeros(3), "b": jnp.zeros(4)}, r"got leading sizes \[3, 4\] members"),
        ({"a": jnp.zeros(())}, "needs a leading .batch. axis, got a scalar leaf"),
        ({"a": jnp.zeros((0, 2))}, r"at least 1 member, got leading sizes \[0\] members"),
    ],
)
def test_batch_map_bad_members_are_a_clear_error(members, message):
    with pytest.raises(ValueError, match=message):
        jarc.batch_map(lambda s, m: m, None, members)


_SPLIT = """
import json
import jax
import jax.numpy as jnp
import jarc
jarc.use_cpu_devices(4)
cases = [(256, 2), (255, 2), (6, 4), (1, 2), (7, 1), (8, 4), (9, 4)]
used = []
for size, available in cases:
    out = jarc.batch_map(lambda s, m: m + s, 1.0, jnp.zeros(size), devices=jax.devices()[:available])
    used.append(len(out.sharding.device_set))
print(json.dumps(used))
"""


def test_batch_map_splits_over_the_most_devices_that_divide_the_batch():
    """The batch goes to the largest device count <= the devices given that divides it."""
    out = subprocess.run(
        [sys.executable, "-c", _SPLIT], capture_output=True, text=True, timeout=300, check=True
    )
    assert json.loads(out.stdout.strip().splitlines()[-1]) == [2, 1, 3, 1, 1, 4, 3]


@pytest.mark.parametrize("devices", [0, -1, 1.5, True, "2"])
def test_bad_device_count_is_a_clear_error(devices):
    with pytest.raises(ValueError, match=r"devices must be an integer >= 1, got .* devices"):
        jarc.use_cpu_devices(devices)


def test_devices_after_the_backend_started_raise_and_change_nothing():
    jnp.zeros(1).block_until_ready()
    before = len(jax.devices())
    with pytest.raises(RuntimeError, match="use_cpu_devices must be called before the first"):
        jarc.use_cpu_devices(2)
    assert len(jax.devices()) == before


_PROCESSES = """
import json
import sys
import jax
import jarc
jarc.use_cpu_devices(2)
jax.config.update("jax_cpu_collectives_implementation", "gloo")
jax.distributed.initialize(f"127.0.0.1:{sys.argv[2]}", num_processes=2, process_id=int(sys.argv[1]))
import jax.numpy as jnp
split = jax.jit(lambda m: jarc.batch_map(lambda s, x: x * s, 2.0, m))
total = jax.jit(lambda m: jnp.sum(jarc.batch_map(lambda s, x: x * s, 2.0, m)))
found = {}
for size in (2, 3, 4, 5):
    members = jnp.arange(size, dtype=jnp.float32)
    devices = split(members).sharding.device_set
    found[size] = [len(devices), sorted({d.process_index for d in devices}), float(total(members))]
print(json.dumps(found))
"""


def test_batch_map_over_two_processes_gives_each_a_share_or_runs_unsplit():
    """Under `jax.distributed` (2 processes of 2 CPU devices on localhost) the devices are taken
    in turns over the processes: a batch of 2 goes to one device of each, not to process 0's
    two; a batch no split of which reaches both processes (5) runs whole in each. Every process
    gets the replicated sum."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = str(s.getsockname()[1])
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", _PROCESSES, str(i), port],
            text=True,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
        )
        for i in (0, 1)
    ]
    try:
        outputs = [proc.communicate(timeout=300) for proc in procs]
    finally:
        for proc in procs:
            if proc.poll() is None:
                proc.kill()
                proc.communicate()
    for i, (proc, (out, err)) in enumerate(zip(procs, outputs)):
        assert proc.returncode == 0, err
        found = json.loads(out.strip().splitlines()[-1])
        assert found == {
            "2": [2, [0, 1], 2.0],
            "3": [3, [0, 1], 6.0],
            "4": [4, [0, 1], 12.0],
            "5": [1, [i], 20.0],
        }
