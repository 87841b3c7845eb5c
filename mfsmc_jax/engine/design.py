"""Flights at given parameter points, each with its own noise key: the engine of a designed
experiment (``mfsmc-jax sensitivity``; the probability estimators can fly their samples the same way).

A *point table* has one row per flight: ``flight`` (its position, 0..N-1), ``noise_id`` (its noise
key is ``fold_in(root, noise_id)`` under the root of a :class:`~mfsmc_jax.streams.Stream`; two rows
with the same id fly the same noise: common random numbers) and one float64 column per uncertain
parameter path. Flight ``i`` flies the config's base scenario with those columns written in
(rounded to float32, as a sweep's random axes). :func:`fly_points` flies a table as one batch;
:func:`fly_table` flies it in chunks of ``chunk_size`` flights (each padded to that size, so one
kernel serves every chunk), writes each finished chunk as a file (:mod:`mfsmc_jax.engine.results`)
and skips the files already there (``--resume``). A flight's metrics depend on its parameters and
noise key only: not on the chunk size, the batch or the device count (bit for bit,
:func:`~mfsmc_jax.engine.parallel.run_batch`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from mfsmc_jax.config.sweep import Sweep
from mfsmc_jax.engine import results, uncertain
from mfsmc_jax.engine.batches import add_metrics, add_status, pad_table
from mfsmc_jax.engine.parallel import run_batch
from mfsmc_jax.params import Params
from mfsmc_jax.runtime import Interrupted, run_interruptibly
from mfsmc_jax.streams import Stream


def point_params(sweep: Sweep, table: pd.DataFrame, paths: Sequence[str]) -> Params:
    """The sweep's base params broadcast to the table's flights (float32 leaves of shape ``(N,)``)
    with each of ``paths`` written in from its column
    (:func:`mfsmc_jax.engine.uncertain.point_params` of the columns)."""
    return uncertain.point_params(sweep, {path: table[path].to_numpy() for path in paths}, len(table))


def fly_points(
    sweep: Sweep,
    controller: str,
    table: pd.DataFrame,
    paths: Sequence[str],
    stream: Stream,
    n_devices: int = 1,
) -> pd.DataFrame:
    """The table's rows with every metric column and the ``status`` and ``cause`` of each flight
    (``[sweep.classify]``'s thresholds), flown as one batch of ``controller`` flights whose noise
    keys are ``fold_in(stream's root, noise_id)``."""
    ids = table["noise_id"].to_numpy(dtype=np.int64)
    m = run_batch(point_params(sweep, table, paths), ids, stream, sweep.config_for(controller), n_devices)
    rows = add_metrics(table.reset_index(drop=True).copy(), m)
    return add_status(rows, sweep.classify)


@dataclasses.dataclass(frozen=True)
class Flown:
    """What :func:`fly_table` has on disk: every finished chunk's rows (in flight order),
    ``flown_now`` of them flown by this call, whether all of the table is there, and whether a
    Ctrl-C stopped it (``abandoned``: a second one gave up the chunk in flight, whose kernel may
    still run in its worker thread)."""

    rows: pd.DataFrame
    flown_now: int
    complete: bool
    interrupted: bool = False
    abandoned: bool = False


def chunk_spans(n: int, chunk_size: int) -> list[tuple[int, int]]:
    """``(start, stop)`` of each chunk of ``n`` flights."""
    return [(a, min(a + chunk_size, n)) for a in range(0, n, chunk_size)]


def fly_table(
    sweep: Sweep,
    controller: str,
    table: pd.DataFrame,
    paths: Sequence[str],
    stream: Stream,
    out: Path,
    chunk_size: int,
    n_devices: int = 1,
    log: Callable[[str], None] = lambda _: None,
    on_chunk: Callable[[int], None] = lambda _: None,
    max_chunks: int | None = None,
) -> Flown:
    """Fly every chunk of ``table`` whose file is not in ``out/chunks/<controller>/`` yet.

    Each chunk (``chunk_size`` flights, the last one padded to that size with copies of its last
    flight, dropped again) is flown and written by a worker thread
    (:func:`~mfsmc_jax.runtime.run_interruptibly`); ``on_chunk(flights)`` follows. Ctrl-C: the chunk in
    flight is finished and saved (a second Ctrl-C gives it up), then the flights on disk are
    returned with ``complete`` false. ``max_chunks`` stops after that many new chunks (tests).
    """
    chunk_size = max(1, min(chunk_size, len(table)))
    spans = chunk_spans(len(table), chunk_size)
    todo = [s for s in spans if not results.chunk_path(out, controller, *s).exists()]
    if max_chunks is not None:
        todo = todo[:max_chunks]
    flown, interrupted, abandoned = 0, False, False
    try:
        for a, b in todo:
            part = pad_table(table.iloc[a:b].reset_index(drop=True), chunk_size)

            def compute(part=part, a=a, b=b):  # the worker writes its chunk: a Ctrl-C waits for both
                rows = fly_points(sweep, controller, part, paths, stream, n_devices).iloc[: b - a]
                results.write_table(results.chunk_path(out, controller, a, b), rows)
                return rows

            describe = lambda a=a, b=b: f"the chunk in flight (flights {a}..{b - 1})"  # noqa: E731
            try:
                run_interruptibly(compute, describe, log)
            except Interrupted as e:
                flown += (b - a) if e.finished else 0
                raise
            flown += b - a
            on_chunk(b - a)
    except KeyboardInterrupt as e:  # what is on disk is returned, incomplete
        interrupted, abandoned = True, not (isinstance(e, Interrupted) and e.finished)
    rows = results.read_chunks(out)
    complete = len(rows) == len(table)
    if len(rows):
        rows = rows.sort_values("flight").reset_index(drop=True)
    return Flown(rows, flown, complete, interrupted, abandoned)
