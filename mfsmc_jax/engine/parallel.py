"""Batches of flights on all local devices: CPU cores as JAX devices, or GPUs when present.

A batch is a ``Params`` tree whose leaves have a leading flight axis plus an int32 array of
flight ids; flight i's noise key is ``fold_in(root, flight_id[i])``, ``root`` the sensor-noise
root of the master seed (:mod:`mfsmc_jax.streams`). Every device runs the same one-device program
on its share of the batch (:func:`device_kernels`: one jitted function, compiled once per device,
not one program sharded over a mesh): XLA's programs sharded over several devices (``jit`` over a
mesh, ``shard_map``, ``pmap``) round float32 differently from the one-device program, so a
flight's metrics would depend on the device count. With one program per device they depend on
neither the batch layout nor the device count nor the process (a Dask worker with one device),
bit for bit.

The number of CPU devices must be chosen before JAX starts its backend:
:func:`use_cpu_devices` does that (the CLI calls it first thing).
"""

from __future__ import annotations

import contextlib
import functools
import os
import threading
import time
from pathlib import Path
from typing import NamedTuple

import jax
import numpy as np

from mfsmc_jax import streams
from mfsmc_jax.engine import timing
from mfsmc_jax.engine.batches import pad_flights
from mfsmc_jax.flight.closed_loop import initial_carry, simulate
from mfsmc_jax.params import Params, SimConfig
from mfsmc_jax.streams import NOISE, Stream

# XLA compiles a batch of one flight per device to other code (its size-1 axis is squeezed away)
# whose float32 results differ from the same flight in a wider batch; two or more per device
# agree bit for bit.
MIN_PER_DEVICE = 2
# The fewest flights per device in one kernel call when a batch is split: smaller calls cost more
# in per-call overhead than keeping their state in the cache saves.
MIN_SUB_BATCH = 512
# A search's generation of at most this many flights runs on one device (devices_for): split over
# two, its calls cost more in dispatch and synchronisation than the second core gives back.
ONE_DEVICE_BATCH = 64
# XLA options of the flight kernels on CPU: copy insertion with region-based live-range analysis
# leaves out buffer copies that XLA's default analysis adds to the tick's loop (the pid kernel:
# 230 copies instead of 259). The same arithmetic, so the same numbers bit for bit, and a tick
# takes 0.84-0.87 of the time (pid, 8 to 4,096 flights; docs/performance.md, "The tick's fixed
# cost").
CPU_COMPILER_OPTIONS = {"xla_cpu_copy_insertion_use_region_analysis": True}

# A call's time per tick on one device is about a + b n for n flights, with a/b about this many
# flights (a = 20 us of fixed cost, b = 0.21 us a flight: benchmarks/small_batch.py). A one-call
# batch runs on a wider kernel compiled already when that call costs at most twice its own
# (n_wide <= 2 n + this, per device), instead of compiling its own: a search's smaller batches
# (the margin search's bisection as its points settle, tune's held-out flights after its
# generations) then pay no compile. The padding is copies of the batch's last flight, dropped.
FIXED_COST_FLIGHTS = 96

# The kernels run_batch compiled ahead of time in this process, by (config, devices, batch size,
# parameter tree structure), how long each compile took [s], and whether it was a load from the
# persistent cache (timing.CacheWatch).
_COMPILED: dict = {}
COMPILE_SECONDS: dict = {}
COMPILE_WATCH: dict = {}


def use_cpu_devices(n: int | None = None) -> None:
    """Split the host CPU into ``n`` JAX devices (default: one per core). Call before any JAX work."""
    n = n or os.cpu_count() or 1
    jax.config.update("jax_num_cpu_devices", int(n))


def flight_key(master_seed: int, flight_id, tag: int = NOISE):
    """The noise key of one flight: ``fold_in(fold_in(key(master_seed), tag), flight_id)``
    (:func:`mfsmc_jax.streams.flight_key`; ``tag``: the sensor noise, or tune's held-out noise)."""
    return streams.flight_key(master_seed, flight_id, tag)


def _run_flights(params: Params, flight_ids, root, config: SimConfig):
    def one(p, fid):
        return simulate(
            p, jax.random.fold_in(jax.random.wrap_key_data(root, impl="threefry2x32"), fid), config
        ).metrics

    return jax.vmap(one)(params, flight_ids)


def compiler_options() -> dict:
    """The XLA options the flight kernels compile with: :data:`CPU_COMPILER_OPTIONS` on CPU, none
    on another backend."""
    return dict(CPU_COMPILER_OPTIONS) if jax.default_backend() == "cpu" else {}


@functools.cache
def flight_kernel(config: SimConfig):
    """The jitted one-device ``kernel(params, flight_ids, root) -> FlightMetrics`` (``root``: the
    uint32[2] key data of the batch's noise root, :meth:`mfsmc_jax.streams.Stream.root_data`): a
    vmap of :func:`~mfsmc_jax.flight.closed_loop.simulate` over the batch, compiled with
    :func:`compiler_options`; it compiles for the device its arguments are committed to."""
    return jax.jit(functools.partial(_run_flights, config=config), compiler_options=compiler_options())


def device_kernels(config: SimConfig, n_devices: int, args) -> list:
    """``kernel`` (:func:`flight_kernel`) compiled ahead of time for each of the first
    ``n_devices`` local devices, for one device's share ``args = (params, flight_ids, root)``
    (shapes and dtypes only are read). One program per device: on CPU an executable is bound to
    the device it was compiled for. XLA compiles it once: with the persistent compilation cache
    on (:func:`mfsmc_jax.runtime.enable_compilation_cache`), the other devices load device 0's
    executable from it (:func:`_one_program_for_all_devices`); without the cache each device
    compiles its own (XLA's compile already uses every core, so one after the other)."""
    devices = jax.local_devices()[:n_devices]
    if len(devices) < n_devices:
        raise ValueError(f"asked for {n_devices} devices, JAX has {len(jax.local_devices())}")
    kernel = flight_kernel(config)
    out = []
    with _one_program_for_all_devices():
        for d in devices:
            sharding = jax.sharding.SingleDeviceSharding(d)
            spec = jax.tree.map(lambda x: jax.ShapeDtypeStruct(np.shape(x), x.dtype, sharding=sharding), args)
            out.append(kernel.lower(*spec).compile())
    return out


@contextlib.contextmanager
def _one_program_for_all_devices():
    """Within: the persistent cache's key of a CPU program leaves out which device it runs on, as
    JAX's own key does on GPU (``jax._src.cache_key``, ``strip_device_assignment``), so device
    1's compile of the one-device kernel is a cache hit on device 0's executable, loaded for
    device 1 (the same machine code, so the same numbers: tests/test_streams.py compares devices
    bit for bit). Halves a 2-device sweep's compile (docs/performance.md). A JAX without that
    private function: no change (each device compiles)."""
    try:
        from jax._src import cache_key
    except ImportError:  # pragma: no cover - another JAX
        yield
        return
    original = getattr(cache_key, "_hash_serialized_compile_options", None)
    if original is None or jax.default_backend() != "cpu":  # pragma: no cover
        yield
        return

    def stripped(hash_obj, options, strip_device_assignment=False):
        return original(hash_obj, options, strip_device_assignment=True)

    with _KEY_LOCK:
        cache_key._hash_serialized_compile_options = stripped
        try:
            yield
        finally:
            cache_key._hash_serialized_compile_options = original


_KEY_LOCK = threading.Lock()


def devices_for(n: int, n_devices: int) -> int:
    """The devices a batch of ``n`` flights is split over: one for at most ``ONE_DEVICE_BATCH``
    flights, else ``n_devices`` (a flight's metrics do not depend on the device count)."""
    return 1 if n <= ONE_DEVICE_BATCH else n_devices


def cache_bytes() -> int:
    """The per-core L2 cache of this machine [bytes] (Linux sysfs; 1 MiB where it cannot be read)."""
    try:
        for index in sorted(Path("/sys/devices/system/cpu/cpu0/cache").glob("index*")):
            if (index / "level").read_text().strip() == "2":
                text = (index / "size").read_text().strip().upper()
                scale = {"K": 1024, "M": 1024 * 1024}.get(text[-1], 1)
                return int(text.rstrip("KM")) * scale
    except (OSError, ValueError):
        pass
    return 1024 * 1024


_FLIGHT_BYTES: dict = {}  # (config, parameter tree structure) -> bytes


def flight_bytes(params: Params, config: SimConfig) -> int:
    """Bytes of one flight's state that every tick reads and writes: its scan carry and its
    parameters (float32 leaves). Depends on the config and the tree's structure only (cached:
    tracing the carry's shape costs tens of milliseconds)."""
    key = (config, jax.tree.structure(params))
    if key not in _FLIGHT_BYTES:
        one = jax.tree.map(lambda x: np.asarray(x)[0] if np.ndim(x) else np.asarray(x), params)
        carry = jax.eval_shape(lambda p: initial_carry(p, config), one)
        leaves = jax.tree.leaves(carry) + jax.tree.leaves(one)
        _FLIGHT_BYTES[key] = sum(4 * max(1, int(np.prod(np.shape(x)))) for x in leaves)
    return _FLIGHT_BYTES[key]


@functools.cache
def _sub_batch(config: SimConfig, nbytes: int) -> int:
    """Flights per device per kernel call: the largest power of two whose flights' state fits the
    L2 cache (``cache_bytes() // nbytes`` rounded down to a power of two), clipped to
    ``[MIN_SUB_BATCH, 16384]`` (CPU); no limit on other platforms."""
    if jax.default_backend() != "cpu":
        return 1 << 30
    n = max(1, cache_bytes() // max(nbytes, 1))
    return int(min(16384, max(MIN_SUB_BATCH, 1 << (n.bit_length() - 1))))


def sub_batch(params: Params, config: SimConfig) -> int:
    """Flights per device in one kernel call of :func:`run_batch` (:func:`_sub_batch`)."""
    return _sub_batch(config, flight_bytes(params, config))


def run_batch(params: Params, flight_ids, master_seed: int | Stream, config: SimConfig, n_devices: int = 1):
    """Metrics (NumPy arrays, one entry per flight) of a batch, split over ``n_devices``.

    ``master_seed``: the flights' noise stream, a master seed (a sweep's flights:
    ``Stream(master_seed, NOISE)``) or a :class:`~mfsmc_jax.streams.Stream` (tune's held-out
    flights: ``Stream(seed, HOLDOUT_NOISE)``).

    The batch is padded to a multiple of ``n_devices``, and to at least ``MIN_PER_DEVICE`` flights
    per device, with copies of its last flight; the padding is dropped again, so any batch size
    works. Each device runs its contiguous share of every kernel call with its own compiled copy
    of one one-device program (:func:`device_kernels`). A batch larger than :func:`sub_batch`
    flights per device runs as several calls of a kernel of that size (the last one padded): the
    flights' state then stays in the cache, where one wide call would stream it through memory
    every tick. A batch of one call runs on a wider kernel that this process compiled already
    when that costs little (:func:`_reusable_size`), so a search's batches that are not much
    smaller than one it flew already compile nothing. A flight's metrics do not depend on the batch it is in, nor on the device count,
    so neither do the results (bit for bit).

    ``run_batch(...) == collect_batch(dispatch_batch(...))``: :func:`dispatch_batch` returns as
    soon as the calls are queued on the devices, so a caller can do host work meanwhile.
    """
    return collect_batch(dispatch_batch(params, flight_ids, master_seed, config, n_devices))


class Dispatched(NamedTuple):
    """A batch queued on the devices (:func:`dispatch_batch`): ``outs``, each kernel call's
    metrics (device arrays, in flight order), and ``n``, the batch's flights before padding."""

    outs: list
    n: int


def dispatch_batch(
    params: Params, flight_ids, master_seed: int | Stream, config: SimConfig, n_devices: int = 1
) -> Dispatched:
    """Queue a batch's kernel calls (:func:`run_batch`) and return without waiting for them
    (compiling the kernel first, if this process has not)."""
    ids = np.asarray(flight_ids, dtype=np.int32)
    n = ids.shape[0]
    # a sub-batch holds at least MIN_SUB_BATCH flights per device: smaller batches need no look
    per_call = n if n <= MIN_SUB_BATCH * n_devices else sub_batch(params, config) * n_devices
    size = n if n <= per_call else per_call
    pad = max(size, MIN_PER_DEVICE * n_devices) - size
    pad += (-(size + pad)) % n_devices
    size += pad
    # The tree's structure is part of the key: trajectories with other numbers of steps, ramps or
    # sines are other programs under one SimConfig.
    structure = jax.tree.structure(params)
    if n <= per_call:  # one call: a wider kernel compiled already may serve it
        size = _reusable_size(config, n_devices, structure, size)
    total = -(-n // size) * size
    if total > n:
        params, ids = pad_flights(params, ids, total)
    stream = master_seed if isinstance(master_seed, Stream) else Stream(int(master_seed), NOISE)
    root = np.asarray(stream.root_data())
    params = jax.tree.map(np.asarray, params)
    share = size // n_devices
    devices = jax.local_devices()[:n_devices]
    key = (config, n_devices, size, structure)
    outs = []
    for a in range(0, total, share):  # one device's share of one kernel call after another
        part = jax.tree.map(lambda x, a=a: x[a : a + share], params)
        args = (part, ids[a : a + share], root)
        if key not in _COMPILED:  # compiled ahead of time, so that the compile can be timed apart
            started = time.perf_counter()
            with timing.CacheWatch() as watch:
                _COMPILED[key] = device_kernels(config, n_devices, args)
            COMPILE_SECONDS[key] = time.perf_counter() - started
            COMPILE_WATCH[key] = watch
        d = (a // share) % n_devices
        outs.append(_COMPILED[key][d](*jax.device_put(args, devices[d])))  # asynchronous: calls queue up
    return Dispatched(outs, n)


def _reusable_size(config: SimConfig, n_devices: int, structure, size: int) -> int:
    """The kernel size a one-call batch of ``size`` flights (padded already) runs at: the smallest
    kernel of the same program that this process compiled for between ``size`` and
    ``2 size + FIXED_COST_FLIGHTS n_devices`` flights, else ``size`` itself (a compile)."""
    widest = 2 * size + FIXED_COST_FLIGHTS * n_devices
    wider = [
        k[2]
        for k in _COMPILED
        if k[0] == config and k[1] == n_devices and k[3] == structure and size <= k[2] <= widest
    ]
    return min(wider, default=size)


def collect_batch(batch: Dispatched):
    """The metrics of a dispatched batch as NumPy arrays (waits for its kernel calls)."""
    outs, n = batch
    out = outs[0] if len(outs) == 1 else jax.tree.map(lambda *xs: np.concatenate(xs), *outs)
    return jax.tree.map(lambda x: np.asarray(x)[:n], out)


def _compiled_key(config: SimConfig, n_devices: int, batch: int):
    """The key of the kernel ``run_batch`` compiled for this batch size (the latest, if several
    parameter trees had one), None if it has not."""
    padded = max(batch, MIN_PER_DEVICE * n_devices)
    padded += (-padded) % n_devices
    keys = [k for k in COMPILE_SECONDS if k[:3] == (config, n_devices, padded)]
    if not keys:  # a batch split into calls of a smaller kernel (sub_batch)
        keys = sorted(
            (k for k in COMPILE_SECONDS if k[:2] == (config, n_devices) and k[2] < padded), key=lambda k: k[2]
        )
    return keys[-1] if keys else None


def compile_seconds(config: SimConfig, n_devices: int, batch: int) -> float | None:
    """How long this process took to compile (or load from the persistent cache) the kernel of
    ``run_batch`` for this batch size, None if it has not (the latest, if several parameter
    trees had one)."""
    key = _compiled_key(config, n_devices, batch)
    return None if key is None else COMPILE_SECONDS[key]


def compile_watch(config: SimConfig, n_devices: int, batch: int) -> timing.CacheWatch | None:
    """The cache's part in that kernel's compile (:class:`~mfsmc_jax.engine.timing.CacheWatch`:
    loaded or compiled, and a loaded kernel's original compile time), None if it has none."""
    key = _compiled_key(config, n_devices, batch)
    return None if key is None else COMPILE_WATCH.get(key)
