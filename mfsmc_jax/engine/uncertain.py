"""Flights at given points of the uncertain parameters, each on its own noise key: the one path
by which ``estimate`` (and any other sampler of ``[sweep.random]``'s distribution) flies.

A caller holds points ``u`` in ``(0, 1)^d`` (or standard normals ``z``, ``u = Phi(z)``) of the
``d`` random axes of a sweep, and one flight id per point; :func:`values_at` maps them to the
parameter values by each axis' inverse CDF (:meth:`mfsmc_jax.config.sweep.Axis.quantile`: the
law truncated to its ``min``/``max``), :func:`fly_points` flies them: flight ``i`` with the
values of point ``i`` written over the sweep's base scenario (float32, as every batch flies) and
the noise key ``fold_in(root(seed, tag), id_i)`` of its ``stream``
(:class:`~mfsmc_jax.streams.Stream`; ``estimate`` uses :data:`~mfsmc_jax.streams.ESTIMATE_NOISE`
and never reuses an id, so every flight draws fresh noise). The batch is one vmapped call of
:func:`~mfsmc_jax.engine.parallel.run_batch`, padded to a power of two (:func:`padded_size`) so
that the few batch sizes a sampler asks for share a handful of compiled kernels; with a Dask
engine it is split into one task per worker (as tune's generations). A flight's numbers do not
depend on the batch it flies in, the padding, the devices or the engine.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import jax
import numpy as np
import pandas as pd
from scipy.special import ndtr

from mfsmc_jax.config.sweep import Axis, Sweep
from mfsmc_jax.engine import cluster
from mfsmc_jax.engine.batches import add_metrics, add_status, pad_flights
from mfsmc_jax.engine.parallel import run_batch
from mfsmc_jax.params import Params, replace_path
from mfsmc_jax.streams import Stream

MIN_BATCH = 16  # the smallest padded batch


def values_at(axes: Sequence[Axis], u: np.ndarray) -> dict[str, np.ndarray]:
    """``{path: values}`` (float64, ``(n,)``) of the points ``u`` ``(n, d)`` in ``(0, 1)``."""
    u = np.asarray(u, dtype=np.float64).reshape(-1, len(axes))
    return {a.path: a.quantile(u[:, j]) for j, a in enumerate(axes)}


def values_from_normal(axes: Sequence[Axis], z: np.ndarray) -> dict[str, np.ndarray]:
    """:func:`values_at` of ``u = Phi(z)``: standard normals ``z`` ``(n, d)``, the space the
    rare-event samplers work in (:mod:`mfsmc_jax.analysis.rare`)."""
    return values_at(axes, ndtr(np.asarray(z, dtype=np.float64)))


def padded_size(n: int) -> int:
    """The batch size a batch of ``n`` flights is padded to: the next power of two, at least
    :data:`MIN_BATCH`."""
    return max(MIN_BATCH, 1 << max(0, int(n - 1).bit_length()))


def point_params(sweep: Sweep, values: Mapping[str, np.ndarray], n: int | None = None) -> Params:
    """The sweep's base params broadcast to ``n`` points (default: as many as each path has
    values), each path's values written in (float32). The one place a point's values enter its
    flight (:func:`mfsmc_jax.engine.design.point_params` writes a design's table in through it)."""
    n = len(next(iter(values.values()))) if n is None else n
    p = jax.tree.map(lambda x: np.full((n,), x, dtype=np.float32), sweep.params)
    for path, v in values.items():
        p = replace_path(p, path, np.asarray(v, dtype=np.float32))
    return p


def fly_points(
    sweep: Sweep,
    controller: str,
    values: Mapping[str, np.ndarray],
    flight_ids: np.ndarray,
    stream: Stream,
    n_devices: int = 1,
    engine: Any = None,
) -> pd.DataFrame:
    """One row per point: ``flight`` (its id), each path's value as flown (float32, as float64),
    the metric columns, ``status`` and ``cause`` (``[sweep.classify]``). ``engine``: a
    :class:`~mfsmc_jax.engine.cluster.DaskEngine`, or None for this process's ``n_devices``."""
    ids = np.asarray(flight_ids, dtype=np.int64)
    n = len(ids)
    params = point_params(sweep, values)
    size = padded_size(n)
    pparams, pids = pad_flights(params, ids.astype(np.int32), size)
    config = sweep.config_for(controller)
    if engine is None:
        m = run_batch(pparams, pids, stream, config, n_devices)
    else:
        m = _on_cluster(engine, pparams, pids, stream, config)
    rows = pd.DataFrame({"flight": ids})
    for path, v in values.items():
        rows[path] = np.asarray(v, dtype=np.float32).astype(np.float64)
    add_metrics(rows, jax.tree.map(lambda x: np.asarray(x)[:n], m))
    return add_status(rows, sweep.classify, before_diverged=False)


def _on_cluster(engine: Any, params: Any, ids: np.ndarray, stream: Stream, config: Any) -> Any:
    """The batch as equal parts, one task per worker (equal sizes: one kernel per worker)."""
    n = len(ids)
    parts = max(1, min(engine.n_workers(), n // 2))
    size = -(-n // parts)
    if parts * size > n:
        params, ids = pad_flights(params, ids, parts * size)
    jobs = [
        (
            jax.tree.map(lambda x, i=i: x[i * size : (i + 1) * size], params),
            ids[i * size : (i + 1) * size],
            stream,
            config,
        )
        for i in range(parts)
    ]
    metrics = cluster.map_batches(engine, jobs)
    return jax.tree.map(lambda *xs: np.concatenate(xs)[:n], *metrics)
