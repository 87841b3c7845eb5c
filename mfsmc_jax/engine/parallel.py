"""Batches of flights on all local devices: CPU cores as JAX devices, or GPUs when present.

A batch is a ``Params`` tree whose leaves have a leading flight axis plus an int32 array of
flight ids; flight i's noise key is ``fold_in(key(master_seed), flight_id[i])``, so results
depend on neither the batch layout nor the device count. :func:`flight_kernel` compiles one
kernel per (config, batch size, device count) and shards the flight axis over a 1-D mesh.

The number of CPU devices must be chosen before JAX starts its backend:
:func:`use_cpu_devices` does that (the CLI calls it first thing).
"""

from __future__ import annotations

import functools
import os
import time

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from mfsmc_jax.flight.closed_loop import simulate
from mfsmc_jax.params import Params, SimConfig

# XLA compiles a batch of one flight per device to other code (its size-1 axis is squeezed away)
# whose float32 results differ from the same flight in a wider batch (seen: max_phi 5.3918e-4 vs
# 5.3915e-4 for chunks of 2 on 2 devices); two or more per device agree bit for bit.
MIN_PER_DEVICE = 2

# The kernels run_batch compiled ahead of time in this process, by (config, devices, batch size,
# parameter tree structure), and how long each compile took [s].
_COMPILED: dict = {}
COMPILE_SECONDS: dict = {}


def use_cpu_devices(n: int | None = None) -> None:
    """Split the host CPU into ``n`` JAX devices (default: one per core). Call before any JAX work."""
    n = n or os.cpu_count() or 1
    jax.config.update("jax_num_cpu_devices", int(n))


def flight_key(master_seed: int, flight_id):
    """The noise key of one flight of a sweep (see the module docstring)."""
    return jax.random.fold_in(jax.random.key(master_seed), flight_id)


def _run_flights(params: Params, flight_ids, master_seed, config: SimConfig):
    def one(p, fid):
        return simulate(p, flight_key(master_seed, fid), config).metrics

    return jax.vmap(one)(params, flight_ids)


@functools.cache
def flight_kernel(config: SimConfig, n_devices: int):
    """A jitted ``kernel(params, flight_ids, master_seed) -> FlightMetrics`` over ``n_devices``.

    The batch size must be a multiple of ``n_devices``. Compiles once per batch size.
    """
    devices = np.array(jax.local_devices()[:n_devices])
    if len(devices) < n_devices:
        raise ValueError(f"asked for {n_devices} devices, JAX has {len(jax.local_devices())}")
    mesh = Mesh(devices, ("flights",))
    split = NamedSharding(mesh, PartitionSpec("flights"))
    whole = NamedSharding(mesh, PartitionSpec())
    return jax.jit(
        functools.partial(_run_flights, config=config),
        in_shardings=(split, split, whole),
        out_shardings=split,
    )


def run_batch(params: Params, flight_ids, master_seed: int, config: SimConfig, n_devices: int = 1):
    """Metrics (NumPy arrays, one entry per flight) of a batch, sharded over ``n_devices``.

    The batch is padded to a multiple of ``n_devices``, and to at least ``MIN_PER_DEVICE`` flights
    per device, with copies of its last flight; the padding is dropped again, so any batch size
    works.
    """
    ids = np.asarray(flight_ids, dtype=np.int32)
    n = ids.shape[0]
    pad = max(n, MIN_PER_DEVICE * n_devices) - n
    pad += (-(n + pad)) % n_devices
    if pad:
        ids = np.concatenate([ids, np.repeat(ids[-1:], pad)])
        params = jax.tree.map(lambda x: np.concatenate([x, np.repeat(x[-1:], pad)]), params)
    args = (params, jnp.asarray(ids), jnp.asarray(master_seed, dtype=jnp.uint32))
    # The tree's structure is part of the key: trajectories with other numbers of steps, ramps or
    # sines are other programs under one SimConfig.
    key = (config, n_devices, ids.shape[0], jax.tree.structure(params))
    if key not in _COMPILED:  # compiled ahead of time, so that the compile can be timed apart
        started = time.perf_counter()
        _COMPILED[key] = flight_kernel(config, n_devices).lower(*args).compile()
        COMPILE_SECONDS[key] = time.perf_counter() - started
    out = _COMPILED[key](*args)
    return jax.tree.map(lambda x: np.asarray(x)[:n], out)


def compile_seconds(config: SimConfig, n_devices: int, batch: int) -> float | None:
    """How long this process took to compile (or load from the persistent cache) the kernel of
    ``run_batch`` for this batch size, None if it has not (the latest, if several parameter
    trees had one)."""
    padded = max(batch, MIN_PER_DEVICE * n_devices)
    padded += (-padded) % n_devices
    times = [t for k, t in COMPILE_SECONDS.items() if k[:3] == (config, n_devices, padded)]
    return times[-1] if times else None
