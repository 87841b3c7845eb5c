"""Monte Carlo sweeps: a validated sweep (:mod:`mfsmc_jax.config.sweep`) -> one table row per flight.

Flights: the grid points times ``seeds``, for each controller; flight ``i`` of a controller is
grid point ``i // seeds``, seed ``i % seeds``. The flight id does not depend on the controller, so
every law flies the same noise and the same random draws. Noise key: ``fold_in(root, i)`` under
the sensor-noise root of ``seed``; random axis values: :func:`random_values`, from the random-axes
root (:mod:`mfsmc_jax.streams`). Neither depends on the chunk size or the device count. Chunks of flights are compiled calls; each
finished chunk is a file (:mod:`mfsmc_jax.engine.results`), so an interrupted sweep resumes.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import math
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import NamedTuple, Protocol, cast

import jax
import numpy as np
import pandas as pd

from mfsmc_jax import __version__, streams
from mfsmc_jax.analysis import linear
from mfsmc_jax.analysis.stability import STATUSES, rms_population
from mfsmc_jax.config import ConfigError
from mfsmc_jax.config.sweep import (  # noqa: F401 - the sweep's names, for callers of the engine
    Axis,
    Sweep,
    load_sweep,
    sweep_from_manifest,
    sweep_from_table,
)
from mfsmc_jax.controllers import plugins
from mfsmc_jax.engine import folders, results, timing
from mfsmc_jax.engine.batches import add_metrics, add_status, pad_ids, pad_table
from mfsmc_jax.engine.parallel import (
    Dispatched,
    collect_batch,
    compile_seconds,
    compile_watch,
    dispatch_batch,
    flight_key,
)
from mfsmc_jax.flight.trajectory import reference
from mfsmc_jax.names import METRIC_NAMES
from mfsmc_jax.params import DEFAULT_VEHICLE, Params, replace_path
from mfsmc_jax.runtime import Interrupted, build_versions, finished_value, run_interruptibly

# --------------------------------------------------------------------------------------------
# Flight table


def grid_points(sweep: Sweep) -> list[tuple[float, ...]]:
    return list(itertools.product(*(a.values for a in sweep.grid)))


def axis_words(sweep: Sweep, path: str, flight_ids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The two 32-bit words of each flight's draw of random axis ``path``: Threefry-2x32 of the
    counter ``(0, 0)`` under the key ``fold_in(axis_root, flight_id)``
    (:func:`mfsmc_jax.streams.axis_root` of the sweep's seed, its axes tag and the path). Drawn
    in NumPy (:func:`mfsmc_jax.streams.threefry2x32_numpy`, the same words as JAX's): a JAX call
    would queue behind the kernel calls already running on the devices."""
    k = streams.axis_root_data(sweep.seed, path, sweep.axes_tag)
    ids = np.asarray(flight_ids).astype(np.uint32)
    f1, f2 = streams.fold_in_numpy(k[0], k[1], ids)
    zero = np.zeros_like(ids)
    return streams.threefry2x32_numpy(f1, f2, zero, zero)


def random_values(sweep: Sweep, flight_ids: np.ndarray) -> dict[str, np.ndarray]:
    """Draws of every random axis for the given flights (float64; independent of chunking, of the
    other axes and of JAX's flags).

    From each flight's two words (:func:`axis_words`), :func:`mfsmc_jax.streams.unit_uniform`
    makes ``u`` in ``(0, 1)`` from 52 bits and the axis' inverse CDF maps it
    (:meth:`mfsmc_jax.config.sweep.Axis.quantile`: ``uniform = [lo, hi]``, ``normal = [mean, std]``,
    ``lognormal = [mu, sigma]``, each TRUNCATED to ``min``/``max``: a draw never leaves them and
    a bound has no probability mass of its own). The flights fly the values rounded to float32.
    """
    out = {}
    for ax in sweep.random:
        u = streams.unit_uniform(*axis_words(sweep, ax.path, flight_ids))
        out[ax.path] = ax.quantile(u)
    return out


def flight_table(sweep: Sweep, flight_ids: np.ndarray) -> pd.DataFrame:
    """Axis values and seed of the given flight ids (one controller's flights)."""
    ids = np.asarray(flight_ids, dtype=np.int64)
    table = pd.DataFrame({"flight": ids, "seed": ids % sweep.seeds})
    points = np.array(grid_points(sweep), dtype=np.float64).reshape(sweep.n_grid, len(sweep.grid))
    for j, ax in enumerate(sweep.grid):
        table[ax.path] = points[ids // sweep.seeds, j]
    for path, v in random_values(sweep, ids).items():
        table[path] = v
    return table


def flight_setup(sweep: Sweep, controller: str, flight_id: int):
    """``(params, config, key)`` that reproduce one flight of the table, e.g. to trace it.

    ``closed_loop.simulate(params, key, config, trace_every=n)`` then gives the same metrics as
    the table's row (to float32 round-off of the batched kernel) plus a trace.
    """
    if controller not in sweep.controllers:
        raise ConfigError(f"controller {controller!r}: not in this sweep ({', '.join(sweep.controllers)})")
    if not 0 <= flight_id < sweep.flights_per_controller:
        raise ConfigError(f"flight {flight_id}: allowed 0..{sweep.flights_per_controller - 1}")
    row = flight_table(sweep, np.array([flight_id]))
    p = sweep.params
    for ax in sweep.axes:
        p = replace_path(p, ax.path, float(np.float32(row[ax.path].iloc[0])))
    return p, sweep.config_for(controller), flight_key(sweep.seed, flight_id, sweep.noise_tag)


def batched_params(sweep: Sweep, table: pd.DataFrame) -> Params:
    """The base params broadcast to the table's flights, with each axis column written in."""
    n = len(table)
    p = jax.tree.map(lambda x: np.full((n,), x, dtype=np.float32), sweep.params)
    for ax in sweep.axes:
        p = replace_path(p, ax.path, table[ax.path].to_numpy(dtype=np.float32))
    return p


# --------------------------------------------------------------------------------------------
# Engine


def final_window_warning(sweep: Sweep) -> str | None:
    """A warning when the reference still moves during the oscillation index's final window."""
    t_end = sweep.config.duration
    t0 = max(0.0, t_end - float(sweep.params.metrics.final_window))
    times = np.linspace(t0, t_end, 41)
    moving = []
    for name in ("z", "phi", "theta", "psi"):
        values = np.array([float(getattr(reference(sweep.params.trajectory, t), name).x) for t in times])
        if np.ptp(values) > 1e-6:
            moving.append(name)
    if not moving:
        return None
    return (
        f"warning: the reference of {', '.join(moving)} still changes in the final window "
        f"[{t0:g}, {t_end:g}] s, so oscillation-based 'marginal' classes mix in tracking; "
        f"lengthen duration or shorten metrics.final_window"
    )


def effective_chunk_size(sweep: Sweep, chunk_size: int) -> int:
    """The chunk size actually used: never more flights than one law has (no wasted padding)."""
    return max(1, min(chunk_size, sweep.flights_per_controller))


def chunks(sweep: Sweep, chunk_size: int) -> list[tuple[str, int, int]]:
    """(controller, first flight, end) of every chunk, controller by controller."""
    f = sweep.flights_per_controller
    return [(c, a, min(a + chunk_size, f)) for c in sweep.controllers for a in range(0, f, chunk_size)]


class StartedChunk(NamedTuple):
    """A chunk whose kernel calls are queued (:func:`start_chunk`): its law, flight table (``n``
    rows), padded parameters and the dispatched batch."""

    controller: str
    table: pd.DataFrame
    params: Params
    batch: Dispatched


def start_chunk(
    sweep: Sweep, controller: str, start: int, stop: int, chunk_size: int, n_devices: int
) -> StartedChunk:
    """Draw flights ``start..stop-1`` of one law (padded to ``chunk_size``) and queue their kernel
    calls; returns without waiting for them (:func:`~mfsmc_jax.engine.parallel.dispatch_batch`)."""
    ids = np.arange(start, stop)
    table = flight_table(sweep, ids)
    padded = pad_ids(ids, chunk_size)  # the padding's rows: copies of the last flight's
    p = batched_params(sweep, pad_table(table, chunk_size))
    batch = dispatch_batch(p, padded, sweep.noise, sweep.config_for(controller), n_devices)
    return StartedChunk(controller, table, p, batch)


def finish_chunk(sweep: Sweep, started: StartedChunk) -> pd.DataFrame:
    """The results rows of a started chunk (waits for its kernel calls)."""
    m = collect_batch(started.batch)
    rows = started.table.copy()
    rows.insert(0, "controller", started.controller)
    add_metrics(rows, m)
    if sweep.linear:
        lin = linear.analyse(started.params, sweep.config_for(started.controller))
        for name, values in lin.items():
            rows[name] = np.asarray(values)[: len(rows)].astype(np.float64)
    return add_status(rows, sweep.classify)


def run_chunk(sweep: Sweep, controller: str, start: int, stop: int, chunk_size: int, n_devices: int):
    """The results rows of flights ``start..stop-1`` of one law (padded to ``chunk_size``)."""
    return finish_chunk(sweep, start_chunk(sweep, controller, start, stop, chunk_size, n_devices))


class Progress:
    """A one-line progress bar on stderr with flights/s and ETA.

    ``note`` is added to every label: an engine's own facts (a cluster's ", 3 workers"). On a
    terminal the bar redraws its line; elsewhere (a log file, a pipe) each update is a line.
    """

    def __init__(self, total: int, done: int = 0, enabled: bool = True):
        self.total, self.done, self.enabled, self.note = total, done, enabled, ""
        self.start_done, self.t0, self.out = done, time.perf_counter(), sys.stderr
        isatty = getattr(self.out, "isatty", None)
        self.redraw = bool(isatty and isatty())
        self.drawn = False  # a bar line is on screen without its newline

    def update(self, n: int, label: str) -> None:
        self.done += n
        if not self.enabled:
            return
        dt = time.perf_counter() - self.t0
        rate = (self.done - self.start_done) / dt if dt > 0 else 0.0
        eta = (self.total - self.done) / rate if rate > 0 else float("nan")
        eta_s = "--" if math.isnan(eta) else f"{int(eta) // 60}:{int(eta) % 60:02d}"
        width = 30
        fill = int(width * self.done / max(self.total, 1))
        line = (
            f"[{'#' * fill}{'.' * (width - fill)}] {self.done}/{self.total} flights"
            f"  {rate:,.1f} flights/s  ETA {eta_s}  ({label}{self.note})"
        )
        self.out.write(f"\r{line}   " if self.redraw else f"{line}\n")
        self.drawn = self.redraw
        self.out.flush()

    def pause(self) -> None:
        """End the bar's line so that a message can follow (the next update redraws)."""
        if self.enabled and self.drawn:
            self.out.write("\n")
            self.drawn = False

    def close(self) -> None:
        self.pause()


def kernel_digest(sweep: Sweep, law: str, n_devices: int, chunk_size: int) -> str:
    """:func:`mfsmc_jax.engine.timing.kernel_digest` of the kernel that flies ``law``'s chunks."""
    return timing.kernel_digest(
        sweep.config_for(law), n_devices, chunk_size, str(jax.tree.structure(sweep.params))
    )


def _expected_setup(sweep: Sweep, law: str, n_devices: int, chunk_size: int) -> str:
    """``"; about N s ..."``: what the compile announcement expects, from the rates on record."""
    known = timing.lookup(law, chunk_size)
    if known is None:
        return ""
    kernel = kernel_digest(sweep, law, n_devices, chunk_size)
    if kernel in known.kernels and timing.cache_dir() is not None:
        return f"; about {known.setup_s(kernel):.0f} s: it is in the compile cache"
    return f"; {known.setup_s(None):.0f} s last time on this machine" if known.compile_s is not None else ""


def dry_run_summary(sweep: Sweep, chunk_size: int, n_devices: int) -> str:
    """What a sweep would do: flights, kernels, chunks, and time and memory estimates.

    The time comes from the rates measured by earlier sweeps on this machine
    (:mod:`mfsmc_jax.engine.timing`), law by law; a law never run here is estimated from a
    laptop-class figure, and the line says which.
    """
    chunk_size = effective_chunk_size(sweep, chunk_size)
    n_chunks = len(chunks(sweep, chunk_size))
    ticks = {law: sweep.flights_per_controller * sweep.config.n_ticks for law in sweep.controllers}
    kernels = {law: kernel_digest(sweep, law, max(n_devices, 1), chunk_size) for law in sweep.controllers}
    est = timing.estimate(ticks, max(n_devices, 1), chunk_size, kernels)
    if not est.guessed:
        basis = "from the rates measured on this machine"
    elif not est.measured:
        basis = (
            f"a rough figure: no sweep of {', '.join(est.guessed)} has run on this machine yet (a first small sweep measures it; "
            f"assumed {timing.FALLBACK_TICKS_PER_S:.0e} ticks/s per device and {timing.FALLBACK_COMPILE_S:g} s "
            "of compile per law)"
        )
    else:
        basis = f"measured here for {', '.join(est.measured)}; a rough figure for {', '.join(est.guessed)}"
    row_bytes = 8 * (60 + len(sweep.axes))
    mem = 350e6 + chunk_size * 16e3 + sweep.n_flights * row_bytes
    axes = ", ".join(f"{a.path} ({len(a.values)} values)" for a in sweep.grid) or "none"
    rnd = ", ".join(f"{a.path} ~ {a.dist}{list(a.args)}" for a in sweep.random) or "none"
    return "\n".join(
        [
            f"controllers : {', '.join(sweep.controllers)}  ({len(sweep.controllers)} compiled kernels)",
            f"grid axes   : {axes}  -> {sweep.n_grid} grid points",
            f"random axes : {rnd}",
            f"seeds       : {sweep.seeds} per grid point (master seed {sweep.seed})",
            f"flights     : {sweep.n_flights} ({sweep.flights_per_controller} per controller), "
            f"{sweep.config.duration:g} s each = {sweep.config.n_ticks} ticks",
            f"chunks      : {n_chunks} of up to {chunk_size} flights on {n_devices} device(s)",
            f"kernels     : {_kernel_note(sweep, kernels, chunk_size)}",
            f"estimate    : about {_minutes(est.seconds)}, peak memory about {mem / 2**20:.0f} MiB ({basis})",
        ]
    )


def _kernel_note(sweep: Sweep, kernels: dict[str, str], chunk_size: int) -> str:
    """Which laws' kernels this host's compile cache holds (loaded, not compiled)."""
    cached = [
        law
        for law in sweep.controllers
        if (r := timing.lookup(law, chunk_size)) is not None and kernels[law] in r.kernels
    ]
    if timing.cache_dir() is None:
        return "each compiled (the compile cache is off)"
    if not cached:
        return "each compiled (none is in the compile cache yet)"
    rest = [law for law in sweep.controllers if law not in cached]
    return f"in the compile cache: {', '.join(cached)}" + (f"; compiled: {', '.join(rest)}" if rest else "")


def _minutes(seconds: float) -> str:
    return f"{seconds:.0f} s" if seconds < 90 else f"{seconds / 60:.1f} min"


@dataclasses.dataclass(frozen=True)
class SavedFlights:
    """What an interrupted sweep has on disk: ``flights_done`` of ``n_flights`` in ``out``."""

    out: Path
    flights_done: int
    n_flights: int


class SweepInterrupted(Interrupted):
    """Ctrl-C during a sweep (the :class:`~mfsmc_jax.runtime.Interrupted` protocol); the chunks
    finished before it are on disk and ``value`` is their :class:`SavedFlights`.

    ``finished``: the sweep stopped after saving the chunk in flight; false (``abandoned``): a
    chunk was in flight and was given up (a second Ctrl-C).
    """

    def __init__(self, saved: SavedFlights, finished: bool):
        super().__init__(finished, saved)
        self.args = (f"{saved.flights_done} of {saved.n_flights} flights saved in {saved.out}",)

    @property
    def saved(self) -> SavedFlights:
        return self.value

    @property
    def abandoned(self) -> bool:
        return not self.finished


class ChunkEngine(Protocol):
    """What carries a sweep's chunks: ``run`` yields ``((law, start, stop), rows)`` as each chunk
    finishes, in any order; :func:`run_sweep` writes them. An :class:`~mfsmc_jax.runtime.Interrupted`
    raised by ``run`` whose call finished means the chunks yielded so far are all there is (stop
    cleanly); any other Ctrl-C means work in flight was given up."""

    def run(
        self,
        sweep: Sweep,
        todo: list[tuple[str, int, int]],
        chunk_size: int,
        log: Callable[[str], None],
        bar: Progress,
    ) -> Iterator[tuple[tuple[str, int, int], pd.DataFrame]]: ...

    def describe(self) -> str:
        """Where the flights run, for the manifest and the last line of the run."""
        ...


class LocalEngine:
    """This process's devices, in a worker thread (so that Ctrl-C is heard while a kernel runs);
    announces each law's compile and records the speed it measured
    (:mod:`mfsmc_jax.engine.timing`) for later estimates.

    Pipelined: each step queues the next chunk's kernel calls (:func:`start_chunk`) before it
    waits for the last chunk's and turns them into rows (:func:`finish_chunk`), so the devices
    never wait for the host's drawing, classifying and writing. A Ctrl-C lets the step in flight
    finish, then waits for the chunk it queued too, and both are saved."""

    def __init__(self, n_devices: int = 1):
        self.n_devices = n_devices

    def describe(self) -> str:
        return f"{self.n_devices} x {jax.local_devices()[0].device_kind} ({jax.default_backend()})"

    def run(
        self,
        sweep: Sweep,
        todo: list[tuple[str, int, int]],
        chunk_size: int,
        log: Callable[[str], None],
        bar: Progress,
    ) -> Iterator[tuple[tuple[str, int, int], pd.DataFrame]]:
        n_ticks, n_devices = sweep.config.n_ticks, self.n_devices
        first: dict[str, float] = {}  # law -> seconds its kernel took to compile (or load) in this run
        setup: dict[str, dict] = {}  # law -> timing.record's compile_s, load_s and kernel
        steady: dict[str, list[float]] = {}  # law -> ticks/s per device of its chunks (no compile)
        pending: tuple[tuple[str, int, int], StartedChunk] | None = None  # queued on the devices
        last = time.perf_counter()  # when the previous chunk finished (or the run began)
        steps: list[tuple[str, int, int] | None] = [*todo, None]  # None: only finish the last
        try:
            for step in steps:
                compiling = step is not None and step[0] not in first
                if step is not None and compiling:
                    was = _expected_setup(sweep, step[0], n_devices, chunk_size)
                    bar.pause()
                    log(
                        f"compiling the {step[0]} kernel for chunks of {chunk_size} flights "
                        f"(its first chunk includes it{was})"
                    )
                in_flight = ([pending[0]] if pending else []) + ([step] if step else [])

                def describe(in_flight=in_flight, last=last, compiling=compiling) -> str:
                    law, a, b = in_flight[0]
                    rate = steady.get(law)
                    left = ""
                    if rate:
                        need = chunk_size * n_ticks / (rate[-1] * n_devices) - (time.perf_counter() - last)
                        left = f", about {max(0.0, need):.0f} s more"
                    elif law not in first or (len(in_flight) == 1 and compiling):
                        left = ", compiling its kernel first"
                    more = ""
                    if len(in_flight) > 1:
                        more = f" and the next, flights {in_flight[1][1]}..{in_flight[1][2] - 1}"
                    return f"the chunk in flight ({law} flights {a}..{b - 1}{left}){more}"

                def compute(step=step, pending=pending):
                    nxt = start_chunk(sweep, *step, chunk_size, n_devices) if step else None
                    rows = finish_chunk(sweep, pending[1]) if pending else None
                    return nxt, rows

                try:
                    nxt, rows = run_interruptibly(compute, describe, log)
                except Interrupted as e:
                    if e.finished:
                        nxt, rows = e.value
                        if pending and rows is not None:
                            yield pending[0], rows
                        # the chunk the interrupted step queued: save it too
                        if step is not None and nxt is not None:
                            yield step, run_interruptibly(lambda n=nxt: finish_chunk(sweep, n), describe, log)
                    raise
                now = time.perf_counter()
                spent_compiling = 0.0
                if step is not None and compiling:
                    law = step[0]
                    spent_compiling = compile_seconds(sweep.config_for(law), n_devices, chunk_size) or 0.0
                    first[law] = spent_compiling
                    watch = compile_watch(sweep.config_for(law), n_devices, chunk_size)
                    loaded = watch is not None and watch.loaded
                    setup[law] = {
                        "compile_s": (watch.original_s or None) if loaded and watch else spent_compiling,
                        "load_s": spent_compiling if loaded else None,
                        "kernel": kernel_digest(sweep, law, n_devices, chunk_size),
                    }
                    bar.pause()
                    how = (
                        "loaded the {} kernel from the compile cache" if loaded else "compiled the {} kernel"
                    )
                    log(f"{how.format(law)} in {spent_compiling:.1f} s")
                if pending and rows is not None:
                    # the time since the last chunk finished, less a compile made meanwhile
                    seconds = now - last - spent_compiling
                    law = pending[0][0]
                    steady.setdefault(law, []).append(chunk_size * n_ticks / (max(seconds, 1e-6) * n_devices))
                    yield pending[0], rows
                last = time.perf_counter()
                pending = (step, nxt) if step is not None and nxt is not None else None
        finally:
            for law in first:  # what this machine did, for later estimates
                rates = steady.get(law)
                if rates:
                    timing.record(
                        law, float(np.median(rates)), devices=n_devices, chunk_size=chunk_size, **setup[law]
                    )


def build_record(sweep: Sweep) -> dict:
    """What made a folder's flights, beyond its config: the versions of mfsmc-jax, jax and jaxlib
    (:func:`~mfsmc_jax.runtime.build_versions`) and the resolved values the flights read
    (:meth:`Sweep.resolved` and its digest). ``--resume`` continues a folder only when its
    manifest records the same; also the rules that turn flights into rows
    (:func:`rules_digest`)."""
    return {
        "versions": build_versions(),
        "resolved_digest": sweep.resolved_digest(),
        "resolved": sweep.resolved(),
        "rules_digest": rules_digest(sweep),
    }


def rules_digest(sweep: Sweep) -> str:
    """A digest of what makes a row beside the flights' values: the metric columns
    (:data:`~mfsmc_jax.names.METRIC_NAMES`), the stability thresholds in force (the config's and the
    package defaults) and a probe of the random-axis draw rule (the first flights' draws)."""
    probe = {path: [float(v) for v in vals] for path, vals in random_values(sweep, np.arange(4)).items()}
    rules = {"metrics": list(METRIC_NAMES), "classify": sweep.classify.as_dict(), "draws": probe}
    return hashlib.sha256(json.dumps(rules, sort_keys=True).encode()).hexdigest()[:16]


def build_changes(old: dict, new: dict, most: int = 4) -> list[str]:
    """What differs between the build record of a folder's manifest (``old``, the manifest
    itself) and this build's (``new``, :func:`build_record`): ``"name old -> new"`` items, at most
    ``most`` changed values listed by name. An empty list: the same build."""
    record = old.get("build")
    if not isinstance(record, dict):  # a manifest of a build that recorded none
        return ["the folder records no build (versions and resolved defaults)"]
    changes = []
    if record.get("rules_digest") != new["rules_digest"]:
        changes.append("the metric columns, stability thresholds or random-axis draw rule")
    versions = record.get("versions", {})
    for name, value in new["versions"].items():
        if versions.get(name) != value:
            changes.append(f"{name} {versions.get(name, '?')} -> {value}")
    if record.get("resolved_digest") != new["resolved_digest"]:
        was, now = record.get("resolved", {}), new["resolved"]
        diff = []
        for path in sorted(set(was.get("params", {})) | set(now["params"])):
            a, b = was.get("params", {}).get(path, "absent"), now["params"].get(path, "absent")
            if a != b:
                diff.append(f"{path} {a} -> {b}")
        for law in sorted(set(was.get("config", {})) | set(now["config"])):
            a, b = was.get("config", {}).get(law, {}), now["config"].get(law, {})
            for key in sorted(set(a) | set(b)):
                if a.get(key, "absent") != b.get(key, "absent"):
                    diff.append(f"{law} {key} {a.get(key, 'absent')} -> {b.get(key, 'absent')}")
        more = f" and {len(diff) - most} more" if len(diff) > most else ""
        changes.append(
            "the resolved values the flights read: "
            + (
                ", ".join(diff[:most]) + more
                if diff
                else f"digest {record.get('resolved_digest')} -> {new['resolved_digest']}"
            )
        )
    return changes


def run_sweep(
    sweep: Sweep,
    out: str | Path,
    *,
    resume: bool = False,
    chunk_size: int | None = None,
    n_devices: int = 1,
    progress: bool = True,
    max_chunks: int | None = None,
    source: str | Path | None = None,
    engine: ChunkEngine | None = None,
) -> pd.DataFrame:
    """Run every missing chunk of ``sweep`` into ``out`` and return the merged results table.

    Each chunk is written as soon as it finishes, atomically; with ``resume`` the chunks already
    on disk are kept (the config hash must match, and so must the build: :func:`build_changes`;
    the chunk size defaults to the one that started the sweep and must equal it), so an interrupted sweep loses only the chunk in flight. Ctrl-C
    (:class:`SweepInterrupted`) waits for the chunk in flight and saves it; a second Ctrl-C gives it
    up. ``max_chunks`` stops after that many new chunks (for tests). With ``progress``, compiles
    are announced and a progress line shows flights/s and the ETA on stderr. ``engine`` carries
    the chunks (default: :class:`LocalEngine` on ``n_devices`` local devices); whatever carries
    them, the chunk files and the table are the same.
    """

    def log(text: str) -> None:
        if progress:
            print(text, file=sys.stderr, flush=True)

    out = Path(out)
    folders.refuse_other_kind(out, "sweep")  # before anything is written
    manifest_path = out / "manifest.json"
    old = results.load_manifest(out) if resume and manifest_path.exists() else None
    if out.exists() and any(out.iterdir()):
        if not resume:
            raise ConfigError(
                f"--out {out}: directory is not empty (use --resume to continue it, or another --out)"
            )
        if old is None:
            raise ConfigError(
                f"--resume {out}: the folder holds no manifest.json, so nothing says which sweep and "
                f"build made what is in it; allowed: a folder a sweep started, or a new --out"
            )
        if old is not None:
            if old.get("config_hash") != sweep.digest():
                described = {"config": sweep.raw, "overrides": list(sweep.overrides)}
                changes = folders.setting_changes(old, described) or ["the sweep config differs"]
                raise ConfigError(folders.changes_message(out, changes, old))
            moved = plugins.provenance_changes(old.get("plugins", []), plugins.provenance(sweep.params))
            if moved:
                raise ConfigError(
                    f"--resume {out}: a plugin law changed since the sweep started ({'; '.join(moved)}), "
                    f"and one table must not mix two versions of a law; allowed: resume with the plugin "
                    f"source that started it, or start anew in another folder (--out NEW_DIR)"
                )
            changed = build_changes(old, build_record(sweep))
            if changed:
                raise ConfigError(
                    f"--resume {out}: its flights were made by another build ({'; '.join(changed)}), "
                    f"and one table must not mix the flights of two builds; allowed: resume with the "
                    f"build that started it, or start the sweep anew in another folder (--out NEW_DIR)"
                )
            if chunk_size is None:
                chunk_size = int(old["chunk_size"])
            elif effective_chunk_size(sweep, chunk_size) != old.get("chunk_size"):
                raise ConfigError(
                    f"--chunk-size {chunk_size}: the sweep in {out} was started with "
                    f"--chunk-size {old.get('chunk_size')}; leave --chunk-size out to resume with that"
                )
    chunk_size = effective_chunk_size(sweep, chunk_size or sweep.chunk_size)
    out.mkdir(parents=True, exist_ok=True)
    if source is not None:
        text = Path(source).read_text(encoding="utf-8")
        results.write_atomic(out / "sweep.toml", lambda tmp: tmp.write_text(text, encoding="utf-8"))
    manifest = {
        "kind": "sweep",  # mfsmc_jax.engine.folders
        "config": sweep.raw,
        "overrides": list(sweep.overrides),
        "config_hash": sweep.digest(),
        "chunk_size": chunk_size,
        "controllers": list(sweep.controllers),
        "n_flights": sweep.n_flights,
        "axes": [a.path for a in sweep.axes],
        "classify": dataclasses.asdict(sweep.classify),  # the thresholds behind `status`
        "growth_fit": {  # how the growth_* columns were measured (metrics.py)
            k: float(getattr(sweep.params.metrics, k))
            for k in ("growth_window", "growth_span", "growth_min_windows", "final_window")
        },
        "linear": sweep.linear,
        "source": str(source) if source is not None else (old or {}).get("source"),
        "package_version": __version__,
        "jax_version": jax.__version__,
        "build": build_record(sweep),  # what --resume checks beside config_hash
        "device": (engine or LocalEngine(n_devices)).describe(),
        "finished": False,
    }
    if sweep.params.laws != ():  # only with plugins: a folder without keeps its manifest's layout
        manifest["plugins"] = plugins.provenance(sweep.params)
    if sweep.config.vehicle != DEFAULT_VEHICLE:  # likewise: the AR.Drone's folders keep their layout
        manifest["vehicle"] = sweep.config.vehicle
    results.write_json(manifest_path, manifest)
    todo = [c for c in chunks(sweep, chunk_size) if not results.chunk_path(out, *c).exists()]
    done = sweep.n_flights - sum(b - a for _, a, b in todo)
    if resume and done:
        log(
            f"resuming {out}: {done} of {sweep.n_flights} flights already done, {sweep.n_flights - done} to fly"
        )
    bar = Progress(sweep.n_flights, done, progress)
    t0 = time.perf_counter()
    todo = todo if max_chunks is None else todo[:max_chunks]
    engine = engine or LocalEngine(n_devices)
    interrupted: SweepInterrupted | None = None
    try:
        for (law, a, b), rows in engine.run(sweep, todo, chunk_size, log, bar):
            results.write_table(results.chunk_path(out, law, a, b), rows)
            bar.update(b - a, law)
    except KeyboardInterrupt as e:
        finished = finished_value(e)[0]
        interrupted = SweepInterrupted(SavedFlights(out, bar.done, sweep.n_flights), finished)
    bar.close()
    if interrupted is not None and interrupted.abandoned:
        raise interrupted
    elapsed = time.perf_counter() - t0
    ran = bar.done - done
    table = results.read_chunks(out)
    complete = len(table) == sweep.n_flights
    if complete:
        order = {c: i for i, c in enumerate(sweep.controllers)}
        table = table.sort_values(
            ["controller", "flight"], key=lambda s: s.map(order) if s.name == "controller" else s
        )
        table = table.reset_index(drop=True)
        results.write_table(out / "results.parquet", table)
    counts = table["status"].value_counts().to_dict() if len(table) else {}
    manifest.update(
        finished=complete,
        flights_done=len(table),
        seconds_this_run=round(elapsed, 3),
        flights_this_run=ran,
        flights_per_second_this_run=round(ran / elapsed, 1) if elapsed > 0 else None,
        counts={s: int(counts.get(s, 0)) for s in STATUSES},
    )
    results.write_json(manifest_path, manifest)
    if interrupted is not None and not complete:
        raise interrupted
    if interrupted is not None:  # Ctrl-C during the last chunk, which finished: nothing is missing
        log("interrupted during the last chunk, which finished and was saved: the sweep is complete")
    return table


def summary(table: pd.DataFrame) -> pd.DataFrame:
    """Per controller: flights by status, ``diverged`` (flights), ``RMS over`` (the flights the
    medians cover: :func:`mfsmc_jax.analysis.stability.rms_population`, those that did not
    diverge) and the median RMS errors of those flights."""
    counts = cast(
        pd.DataFrame, table.groupby(["controller", "status"], sort=False).size().unstack(fill_value=0)
    )
    counts = counts.reindex(columns=list(STATUSES), fill_value=0)
    pops = {law: rms_population(g) for law, g in table.groupby("controller", sort=False)}
    counts["diverged"] = pd.Series({law: p.diverged for law, p in pops.items()})
    counts["RMS over"] = pd.Series({law: p.text for law, p in pops.items()})
    kept = table[rms_population(table).mask]
    med = kept.groupby("controller", sort=False)[["rms_z", "rms_phi", "rms_theta", "rms_psi"]]
    out = counts.join(med.median().add_prefix("median "), how="left")
    return out.reindex(table["controller"].unique())
