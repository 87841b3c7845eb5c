"""Batches of flights: padding a batch to a kernel's size, and a batch's metrics as table rows.

Every engine pads the same way: a batch of ``n`` flights becomes ``size >= n`` flights by copies
of its LAST flight (its parameters, flight id and table row), and the copies' results are dropped
again. A compiled kernel has one batch size, so padding lets batches of any length share it; a
flight's metrics do not depend on the other flights of its batch, so padding changes no result.

The rows: a batch's :class:`~mfsmc_jax.flight.metrics.FlightMetrics` become float64 columns of its
flight table (:func:`add_metrics`), then its classes (:func:`add_status`: the ``status`` and
``cause`` of :func:`mfsmc_jax.analysis.stability.classify_causes`).
"""

from __future__ import annotations

from typing import Any

import jax
import numpy as np
import pandas as pd

from mfsmc_jax.analysis.stability import classify_causes
from mfsmc_jax.flight.metrics import FlightMetrics


def padding_index(n: int, size: int) -> np.ndarray:
    """Positions of a batch of ``n`` flights padded to ``size`` (``size >= n >= 1``):
    ``0, 1, ..., n - 1`` then ``n - 1`` repeated, shape ``(size,)``."""
    if not 1 <= n <= size:
        raise ValueError(f"a batch of {n} flights cannot be padded to {size}")
    return np.minimum(np.arange(size), n - 1)


def pad_ids(ids: Any, size: int) -> np.ndarray:
    """Flight ids ``(n,)`` padded to ``(size,)`` with copies of the last one."""
    ids = np.asarray(ids)
    return ids[padding_index(len(ids), size)]


def pad_flights(params: Any, ids: Any, size: int) -> tuple[Any, np.ndarray]:
    """A batch (a ``Params`` tree with leaves of shape ``(n, ...)`` and its flight ids ``(n,)``)
    padded to ``size`` flights with copies of its last flight; NumPy leaves."""
    index = padding_index(len(ids), size)
    return jax.tree.map(lambda x: np.asarray(x)[index], params), np.asarray(ids)[index]


def pad_table(table: pd.DataFrame, size: int) -> pd.DataFrame:
    """A flight table padded to ``size`` rows with copies of its last row (index 0..size-1)."""
    if len(table) == size:
        return table
    return table.iloc[padding_index(len(table), size)].reset_index(drop=True)


def add_metrics(rows: pd.DataFrame, metrics: FlightMetrics) -> pd.DataFrame:
    """``rows`` (a flight table of ``n`` rows, modified in place and returned) with one float64
    column per field of ``metrics``, whose leaves hold ``n`` or more flights (padding: the first
    ``n`` are kept)."""
    for name in FlightMetrics._fields:
        rows[name] = np.asarray(getattr(metrics, name))[: len(rows)].astype(np.float64)
    return rows


def add_status(rows: pd.DataFrame, classify: Any, *, before_diverged: bool = True) -> pd.DataFrame:
    """``rows`` (with the metric columns; modified in place and returned) with ``diverged`` as bool
    and the ``status`` and ``cause`` columns by the thresholds ``classify``: just before
    ``diverged`` (a sweep's table), or last (``before_diverged=False``: a search's flights)."""
    rows["diverged"] = rows["diverged"].astype(bool)
    status, cause = classify_causes(rows, classify)
    if before_diverged:
        rows.insert(list(rows.columns).index("diverged"), "status", status)
        rows.insert(list(rows.columns).index("diverged"), "cause", cause)
    else:
        rows["status"], rows["cause"] = status, cause
    return rows
