"""Sweeps past one machine: every chunk of a sweep is one task on a ``dask.distributed`` cluster.

:class:`DaskEngine` is a :class:`~mfsmc_jax.engine.sweep.ChunkEngine`: :func:`~mfsmc_jax.engine.sweep.run_sweep`
computes the missing chunks as for the local engine and hands them over; each becomes one Dask task
that computes :func:`~mfsmc_jax.engine.sweep.run_chunk` on a worker and returns the chunk's rows. The
client (this process) writes the chunk files and the merged table exactly as the local engine does,
so the workers need no shared filesystem, and ``--resume`` works across engines (start locally,
finish on a cluster, or the other way round).

**Why the table is the same.** ``run_chunk`` is a pure function of (sweep, law, first flight, end,
chunk size, device count) and its rows do not depend on the chunk size or the device count
(flight ids, noise keys and random draws are per flight; :mod:`mfsmc_jax.engine.parallel` pads
batches so that XLA compiles the same code whatever the split, and runs one one-device program
on every device, so that a worker's one device computes what each of the local engine's does). A worker rebuilds the sweep from
the config as read (``Sweep.raw`` and ``Sweep.overrides``, :func:`~mfsmc_jax.config.sweep.sweep_from_table`)
and checks its digest, and every task checks that the worker runs the client's versions of
mfsmc-jax, jax and jaxlib. The rows are then bit for bit those of the local engine on the same kind
of machine (float results may differ between CPU models or between a CPU and a GPU, as they would
between two local runs on those machines).

**Plugins.** A worker imports the plugin laws a task flies before it traces its kernel: a chunk's
from the config it rebuilds (its ``plugins``, paths made absolute by the client), a margin batch's
from the specs the task carries (:func:`mfsmc_jax.controllers.plugins.provenance`); so a plugin
must be importable on every worker (the same path, or installed there).

**Workers.** Each worker runs a chunk on one JAX device of its own (``n_devices=1``: its CPU
device, or the first GPU it sees), so a cluster has one worker process per CPU core or per GPU,
with one thread each. Each worker compiles each law's kernel on its first chunk of that law, or
loads it from JAX's persistent compilation cache: workers turn that cache on in the folder
:func:`mfsmc_jax.runtime.cache_dir` names on the worker (``$MFSMC_JAX_CACHE``, else
``~/.cache/mfsmc_jax``), which is one folder for all workers that share a home directory.

**Failures.** A worker that dies costs only the chunks it had not returned: the scheduler hands
them to other workers (up to ``distributed.scheduler.allowed-failures`` deaths per task), and a
task that raises is retried ``retries`` times. Chunks already returned are written, so a client
that dies loses nothing written either; ``--resume`` continues. Ctrl-C cancels the outstanding
tasks and raises KeyboardInterrupt (the chunks in flight are given up; those written are kept).

**Throughput.** A task costs a few milliseconds of scheduling and a round trip of its rows; a
chunk of a few hundred flights or more keeps that negligible, and flights/s then grows with the
number of workers until they outnumber the chunks (``benchmarks/cluster_scale.py``).
"""

from __future__ import annotations

import gc
import os
import threading
import time
import uuid
from collections.abc import Callable, Iterator, Mapping, Sequence
from concurrent.futures import CancelledError
from typing import TYPE_CHECKING, Any, cast

from mfsmc_jax.config import ConfigError
from mfsmc_jax.config.sweep import sweep_from_table
from mfsmc_jax.controllers.plugins import provenance as plugin_provenance
from mfsmc_jax.engine.parallel import run_batch
from mfsmc_jax.engine.sweep import run_chunk
from mfsmc_jax.runtime import build_versions, enable_compilation_cache

if TYPE_CHECKING:
    import pandas as pd
    from distributed import Client, LocalCluster

    from mfsmc_jax.config.sweep import Sweep
    from mfsmc_jax.engine.sweep import Progress

DEFAULT_CONNECT_TIMEOUT = 10.0  # [s] to reach a scheduler before giving up with a ConfigError
DEFAULT_RETRIES = 2  # re-runs of a task that raised (a dead worker is handled by the scheduler)
WORKER_COUNT_EVERY = 1.0  # [s] between two asks for the number of workers (for the progress line)
INSTALL_HINT = "pip install 'mfsmc-jax[cluster]' (or: pip install 'distributed>=2024.1')"


class WorkerMismatch(RuntimeError):
    """A worker runs other versions of mfsmc-jax or JAX than the client, or rebuilt another sweep."""


# --------------------------------------------------------------------------------------------
# Worker side: what one task runs


_worker_lock = threading.Lock()
_worker_sweeps: dict[str, Sweep] = {}  # digest -> the sweep rebuilt on this worker
_worker_cache_on = False


def _worker_name() -> str:
    from distributed import get_worker

    try:
        return f"worker {get_worker().address}"
    except ValueError:  # not inside a worker (a test calling compute_chunk directly)
        return "this process"


def _prepare_worker(expected: Mapping[str, str]) -> None:
    """Check the versions and turn on the persistent compilation cache, once per worker process."""
    global _worker_cache_on

    mine = build_versions()
    if dict(mine) != dict(expected):
        theirs = ", ".join(f"{k} {v}" for k, v in mine.items())
        wanted = ", ".join(f"{k} {v}" for k, v in expected.items())
        raise WorkerMismatch(
            f"{_worker_name()} runs {theirs} but the client runs {wanted}: install the same versions "
            f"on every worker (the table is only identical with them)"
        )
    with _worker_lock:
        if not _worker_cache_on:
            enable_compilation_cache()
            _worker_cache_on = True


def _worker_sweep(raw: Mapping[str, Any], overrides: Sequence[str], digest: str) -> Sweep:
    """The sweep rebuilt from its config on this worker, memoised by digest."""
    with _worker_lock:
        sw = _worker_sweeps.get(digest)
        if sw is None:
            sw = sweep_from_table(raw, tuple(overrides))
            if sw.digest() != digest:
                raise WorkerMismatch(
                    f"{_worker_name()} rebuilt the sweep with digest {sw.digest()}, the client's is {digest}"
                )
            if len(_worker_sweeps) >= 8:  # a long-lived worker serving many sweeps
                _worker_sweeps.clear()
            _worker_sweeps[digest] = sw
    return sw


def compute_chunk(
    law: str,
    start: int,
    stop: int,
    *,
    raw: Mapping[str, Any],
    overrides: Sequence[str],
    digest: str,
    chunk_size: int,
    n_devices: int,
    expected: Mapping[str, str],
) -> pd.DataFrame:
    """One Dask task: the rows of flights ``start..stop-1`` of ``law`` (see ``run_chunk``)."""
    _prepare_worker(expected)
    sw = _worker_sweep(raw, overrides, digest)
    return run_chunk(sw, law, start, stop, chunk_size, n_devices)


def compute_batch(
    params: Any,
    flight_ids: Any,
    master_seed: Any,
    config: Any,
    *,
    n_devices: int,
    expected: Mapping[str, str],
    plugins: Sequence[str] = (),
) -> Any:
    """One Dask task of a margin search: the metrics of one padded batch (``run_batch``), after
    importing the plugins whose laws the batch may fly (``plugins``: their specs)."""
    _prepare_worker(expected)
    _load_plugins(plugins)
    return run_batch(params, flight_ids, master_seed, config, n_devices)


def _load_plugins(specs: Sequence[str]) -> None:
    """Import plugin laws on this worker (once per process): a task's kernel is traced here."""
    if specs:
        from mfsmc_jax.controllers import plugins

        try:
            plugins.load_all(specs)
        except plugins.PluginError as e:
            raise WorkerMismatch(f"{_worker_name()}: {e}") from None


# --------------------------------------------------------------------------------------------
# Client side: the engine


def _distributed():
    """The ``distributed`` module, or a ConfigError saying how to install it."""
    try:
        import distributed
    except ImportError:
        raise ConfigError(
            f"--engine dask: needs the 'distributed' package; install it with {INSTALL_HINT}"
        ) from None
    return distributed


def connect(address: str, timeout: float = DEFAULT_CONNECT_TIMEOUT) -> Client:
    """A client of the running scheduler at ``address``, or a ConfigError within ``timeout`` s."""
    distributed = _distributed()
    allowed = (
        "the address of a running Dask scheduler, e.g. tcp://HOST:8786 (start one with `dask scheduler`)"
    )
    try:
        return distributed.Client(address, timeout=timeout, set_as_default=False)
    except (OSError, TimeoutError) as e:  # nothing listens there, or it is not a Dask scheduler
        detail = "" if "Timed out" in str(e) else f" ({e})"
        problem = f"no Dask scheduler answered within {timeout:g} s{detail}"
    except (ValueError, TypeError) as e:  # not an address at all
        problem = str(e)
    # The half-made Client sits in the failed call's traceback: collect it now, while Dask's event
    # loop runs, or its __del__ waits 20 s for that loop at interpreter exit and prints a traceback.
    gc.collect()
    raise ConfigError(f"--scheduler {address}: {problem}; allowed: {allowed}")


class DaskEngine:
    """Runs a sweep's chunks as tasks on a ``dask.distributed`` cluster (see the module docstring).

    Give at most one of ``scheduler`` (join the running cluster at that address), ``workers``
    (start a local cluster of that many worker processes, one thread each; default: one per CPU
    core) and ``client`` (an existing client, e.g. of a ``dask_jobqueue.SLURMCluster``; it is not
    closed here). The engine connects when it is made, so that a bad address is a ConfigError
    before anything is written; :meth:`close` (or ``with``) shuts down what it started.
    ``n_devices``: the JAX devices a worker splits each chunk over (1: one worker per GPU or core).
    """

    def __init__(
        self,
        *,
        scheduler: str | None = None,
        workers: int | None = None,
        client: Client | None = None,
        n_devices: int = 1,
        retries: int = DEFAULT_RETRIES,
        connect_timeout: float = DEFAULT_CONNECT_TIMEOUT,
    ):
        given = [
            name
            for name, v in (("scheduler", scheduler), ("workers", workers), ("client", client))
            if v is not None
        ]
        if len(given) > 1:
            raise ConfigError(
                f"DaskEngine: {' and '.join(given)} given; allowed: one of them (join a running cluster, "
                f"start a local one, or use a client)"
            )
        if workers is not None and workers < 1:
            raise ConfigError(f"--workers {workers}: allowed: an integer >= 1")
        if n_devices < 1:
            raise ConfigError(f"DaskEngine n_devices {n_devices}: allowed: an integer >= 1")
        distributed = _distributed()
        self.n_devices, self.retries = n_devices, retries
        self.cluster: LocalCluster | None = None
        self._owns_client = client is None
        if client is not None:
            self.client = client
        elif scheduler is not None:
            self.client = connect(scheduler, connect_timeout)
        else:
            n = workers or os.cpu_count() or 1
            self.cluster = distributed.LocalCluster(
                n_workers=n, threads_per_worker=1, processes=True, dashboard_address=":0"
            )
            self.client = distributed.Client(self.cluster, set_as_default=False)
        self._count, self._counted_at = 0, -float("inf")

    # -- the cluster

    @property
    def scheduler_address(self) -> str:
        return str(self.client.scheduler.address) if self.client.scheduler else "?"

    def n_workers(self) -> int:
        """Workers connected to the scheduler now."""
        return len(cast(dict, self.client.nthreads()))  # a dict here: this client is synchronous

    def describe(self) -> str:
        """Where the chunks run, for a log line."""
        kind = "a local cluster" if self.cluster is not None else "the cluster"
        return f"{kind} at {self.scheduler_address} ({_plural(self.n_workers(), 'worker')})"

    def _workers_now(self) -> int:
        """The number of workers, asked at most once per WORKER_COUNT_EVERY seconds."""
        now = time.monotonic()
        if now - self._counted_at >= WORKER_COUNT_EVERY:
            self._count, self._counted_at = self.n_workers(), now
        return self._count

    def close(self) -> None:
        """Close the client and the local cluster if this engine made them (their processes end)."""
        if self._owns_client:
            self.client.close()
        if self.cluster is not None:
            self.cluster.close()

    def __enter__(self) -> DaskEngine:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- the ChunkEngine protocol

    def run(
        self,
        sweep: Sweep,
        todo: list[tuple[str, int, int]],
        chunk_size: int,
        log: Callable[[str], None],
        bar: Progress,
    ) -> Iterator[tuple[tuple[str, int, int], pd.DataFrame]]:
        """Submit every chunk of ``todo`` as one task; yield ``(chunk, rows)`` as tasks finish."""
        from distributed import KilledWorker, as_completed

        if not todo:
            return
        token = uuid.uuid4().hex[:12]  # keys unique to this run: a resubmitted chunk is computed anew
        keys = [f"mfsmc-chunk-{law}-{a}-{b}-{token}" for law, a, b in todo]
        chunk_of = dict(zip(keys, todo))
        n = self._workers_now()
        bar.pause()
        log(
            f"dask: {len(todo)} chunks of up to {chunk_size} flights on {self.describe()}; each worker "
            f"compiles each law's kernel on its first chunk of it (or loads it from its compilation cache)"
        )
        if n == 0:
            log("dask: no worker has joined the scheduler yet; the chunks wait for one")
        futures = self.client.map(
            compute_chunk,
            [law for law, _, _ in todo],
            [a for _, a, _ in todo],
            [b for _, _, b in todo],
            key=keys,
            pure=False,
            retries=self.retries,
            raw=sweep.raw,
            overrides=list(sweep.overrides),
            digest=sweep.digest(),
            chunk_size=chunk_size,
            n_devices=self.n_devices,
            expected=build_versions(),
        )
        pending = {f.key: f for f in futures}
        finished = as_completed(futures, loop=self.client.loop)
        del futures  # only `pending` holds them: a yielded chunk's rows are freed on the worker
        try:
            for future in finished:
                law, a, b = chunk = chunk_of[future.key]
                try:
                    rows = future.result()
                except KilledWorker as e:
                    raise RuntimeError(
                        f"chunk {law} flights {a}..{b - 1}: the workers running it died too often ({e}); "
                        f"the chunks finished so far are saved: fix the workers (memory?) and --resume"
                    ) from e
                except CancelledError as e:
                    raise RuntimeError(
                        f"chunk {law} flights {a}..{b - 1} was cancelled (lost the scheduler at "
                        f"{self.scheduler_address}?); the chunks finished so far are saved: --resume"
                    ) from e
                except WorkerMismatch as e:
                    raise ConfigError(str(e)) from None
                del pending[future.key]
                del future
                workers = self._workers_now()
                if workers != n:
                    bar.pause()
                    log(f"dask: {_plural(workers, 'worker')} now (was {n})")
                    n = workers
                bar.note = f", {_plural(workers, 'worker')}"
                yield chunk, rows
        finally:  # Ctrl-C, an error, or the caller stopped early: give up what is still queued
            if pending:
                try:
                    self.client.cancel(list(pending.values()))
                except Exception:  # noqa: BLE001 - best effort while unwinding; keep the original error
                    pass


def map_batches(engine: DaskEngine, jobs: Sequence[tuple[Any, Any, Any, Any]]) -> list[Any]:
    """Metrics of each ``(params, flight_ids, master_seed, config)`` batch (``master_seed``: an int
    or a :class:`~mfsmc_jax.streams.Stream`, as ``run_batch`` takes), one task per batch,
    in the order given (a margin search's bisection step: every batch of a law's step at once)."""
    from distributed import KilledWorker

    if not jobs:
        return []
    token = uuid.uuid4().hex[:12]
    futures = [
        engine.client.submit(
            compute_batch,
            params,
            ids,
            seed,
            config,
            key=f"mfsmc-batch-{i}-{token}",
            pure=False,
            retries=engine.retries,
            n_devices=engine.n_devices,
            expected=build_versions(),
            plugins=[p["spec"] for p in plugin_provenance(params)],
        )
        for i, (params, ids, seed, config) in enumerate(jobs)
    ]
    try:
        return cast(list, engine.client.gather(futures))  # a list here: this client is synchronous
    except (KilledWorker, CancelledError) as e:
        raise RuntimeError(
            f"a batch of the search was lost ({type(e).__name__}: {e}); a margin search keeps no "
            f"partial results: fix the workers and run it again"
        ) from e
    except WorkerMismatch as e:
        raise ConfigError(str(e)) from None
    finally:
        engine.client.cancel([f for f in futures if not f.done()])


def _plural(n: int, word: str) -> str:
    return f"{n} {word}{'' if n == 1 else 's'}"
