"""Distributions of a metric over flights (violin, ECDF) and the share of each stability class.

Both take a results table (one row per flight) and group its flights by the values of one axis
column ``by`` (numeric values in ascending order, others in order of first appearance).
:func:`rms_distribution` returns an :class:`RmsDistribution`, :func:`status_bars` a
:class:`StatusBars` (see :mod:`mfsmc_jax.plotting.common`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import cast

import numpy as np
import pandas as pd
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.layout_engine import ConstrainedLayoutEngine
from matplotlib.ticker import FuncFormatter

from mfsmc_jax.analysis.stability import STATUSES, rms_population
from mfsmc_jax.config import ConfigError
from mfsmc_jax.plotting.common import (
    STATUS_COLOURS,
    Plot,
    axis_columns,
    check_statuses,
    label,
    law_style,
    metric_columns,
    require_column,
)

MAX_POINTS = 400  # a violin shows its flights as jittered points up to this many

# --------------------------------------------------------------------------------------------
# Distributions


@dataclasses.dataclass(frozen=True, eq=False)
class RmsDistribution(Plot):
    """What :func:`rms_distribution` draws.

    Attributes:
        figure: the figure.
        included: group (a value of ``by``) -> number of flights drawn (status counted, metric
            finite), in the order drawn.
        excluded: group -> number of its other flights, left out.
    """

    included: dict
    excluded: dict


@dataclasses.dataclass(frozen=True, eq=False)
class StatusBars(Plot):
    """What :func:`status_bars` draws.

    Attributes:
        figure: the figure.
        fractions: fraction [-] of each group's flights per stability class: a DataFrame indexed
            by the groups (values of ``by``) with one column per class of
            :data:`~mfsmc_jax.analysis.stability.STATUSES`; rows sum to 1 (0 for a group of none).
    """

    fractions: pd.DataFrame


def _groups(table: pd.DataFrame, by: str) -> list:
    """The groups of ``by`` (module docstring); ConfigError unless it is an axis column."""
    require_column(table, by, "by", axis_columns(table))
    col = cast(pd.Series, table[by])
    if pd.api.types.is_numeric_dtype(col) and not pd.api.types.is_bool_dtype(col):
        return sorted(pd.unique(col.dropna()))
    return list(pd.unique(col.dropna()))


def _population(table: pd.DataFrame, statuses: Sequence[str] | None) -> tuple[pd.Series, str]:
    """``(mask of the flights kept, what the left-out ones are)``: the RMS population (flights
    that did not diverge) when ``statuses`` is None, else the flights with those statuses."""
    if statuses is None:
        return pd.Series(rms_population(table).mask, index=table.index), "diverged"
    check_statuses(statuses)
    return cast(pd.Series, table["status"].isin(statuses)), f"status not {' or '.join(statuses)}"


def rms_distribution(
    table: pd.DataFrame,
    metric: str = "rms_phi",
    by: str = "controller",
    kind: str = "violin",
    *,
    statuses: Sequence[str] | None = None,
    log: bool | None = None,
    title: str | None = None,
) -> RmsDistribution:
    """Distribution of ``metric`` over the flights of each group of ``by`` that did not diverge
    (the package's RMS population, :func:`mfsmc_jax.analysis.stability.rms_population`), or over
    the flights whose status is in ``statuses``.

    ``kind`` is ``violin`` (one violin per group, median marked) or ``ecdf`` (one empirical CDF
    per group). The other flights are left out; how many, per group and in all, is written on the figure (in the tick labels or legend
    and in a note at the bottom). The value axis is logarithmic when ``log`` or, by default, when
    the 95th percentile exceeds 30 times the 5th.
    """
    if kind not in ("violin", "ecdf"):
        raise ConfigError(f"kind {kind!r}: allowed: violin, ecdf")
    require_column(table, metric, "metric", metric_columns(table))
    groups = _groups(table, by)
    keep, left_out = _population(table, statuses)
    data, included, excluded = {}, {}, {}
    for g in groups:
        rows = table[table[by] == g]
        v = rows.loc[keep.loc[rows.index], metric].to_numpy(dtype=float)
        data[g] = v[np.isfinite(v)]
        included[g] = int(len(data[g]))
        excluded[g] = int(len(rows) - len(data[g]))
    pooled = np.concatenate(list(data.values())) if data else np.array([])
    if log is None:
        log = bool(
            len(pooled) and pooled.min() > 0 and np.percentile(pooled, 95) > 30 * np.percentile(pooled, 5)
        )
    if log and len(pooled) and not pooled.min() > 0:
        log = False
    width = max(5.0, 1.3 * len(groups) + 2.0) + (2.5 if kind == "ecdf" else 0.0)  # the legend's room
    fig = Figure(figsize=(width, 4.2), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    names = [f"{g:.3g}" if isinstance(g, float) else str(g) for g in groups]
    if kind == "violin":
        pos = np.arange(len(groups), dtype=float)
        filled = [i for i, g in enumerate(groups) if included[g] > 1 and np.ptp(data[g]) > 0]
        tr = np.log10 if log else (lambda a: a)
        if filled:
            parts = ax.violinplot(
                [tr(data[groups[i]]) for i in filled],
                positions=pos[filled],
                showmedians=True,
                showextrema=True,
                widths=0.8,
            )
            del parts
        rng = np.random.default_rng(0)  # fixed jitter: the same figure every time
        for i, g in enumerate(groups):
            if included[g] and (included[g] <= MAX_POINTS or i not in filled):
                jitter = rng.uniform(-0.12, 0.12, included[g]) if i in filled else 0.0
                ax.plot(pos[i] + jitter, tr(data[g]), "o", color="0.2", ms=2.5, alpha=0.5, lw=0)
            if not included[g]:
                ax.text(
                    pos[i],
                    0.5,
                    "none",
                    transform=ax.get_xaxis_transform(),
                    ha="center",
                    fontsize=8,
                )
        ticks = [f"{n}\nn = {included[g]}\n({excluded[g]} excluded)" for n, g in zip(names, groups)]
        ax.set_xticks(pos, ticks)
        ax.set_xlabel(label(by))
        ax.set_ylabel(label(metric))
        if log:
            ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{10**v:.3g}"))
            ax.set_ylabel(label(metric) + " (log scale)")
    else:
        for i, (n, g) in enumerate(zip(names, groups)):
            text = f"{n}: n = {included[g]}, {excluded[g]} excluded"
            style = law_style(i, len(groups))  # near-equal laws: each its own dash and marker
            if included[g]:
                ax.ecdf(data[g], label=text, **style)
            else:
                ax.plot([], [], label=text, **style)
        ax.set_xlabel(label(metric))
        ax.set_ylabel("fraction of flights at or below")
        ax.set_ylim(0, 1.02)
        if log:
            ax.set_xscale("log")
        fig.legend(
            loc="outside right center", fontsize=8, title=label(by), title_fontsize=8
        )  # off the curves
    ax.grid(alpha=0.3)
    total_ex, total = sum(excluded.values()), sum(excluded.values()) + sum(included.values())
    fig.text(
        0.5,
        0.0,
        f"{total_ex} of {total} flights excluded ({left_out})",
        ha="center",
        va="bottom",
        fontsize=8,
    )
    cast(ConstrainedLayoutEngine, fig.get_layout_engine()).set(rect=(0, 0.04, 1, 0.96))
    if title:
        fig.suptitle(title)
    return RmsDistribution(fig, included, excluded)


def status_bars(table: pd.DataFrame, by: str = "controller", *, title: str | None = None) -> StatusBars:
    """Stacked bars of the fraction of flights per status in each group of ``by``, each labelled
    with its number of flights."""
    groups = _groups(table, by)
    counts = cast(pd.DataFrame, table.groupby(by, sort=False)["status"].value_counts().unstack(fill_value=0))
    counts = counts.reindex(index=groups, columns=list(STATUSES), fill_value=0)
    frac = counts.div(counts.sum(axis=1).where(lambda s: s > 0, 1), axis=0)
    fig = Figure(figsize=(max(4.5, 1.1 * len(groups) + 2.5), 3.8), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    pos = np.arange(len(groups))
    bottom = np.zeros(len(groups))
    for s in STATUSES:
        ax.bar(pos, frac[s].to_numpy(), bottom=bottom, color=STATUS_COLOURS[s], label=s, width=0.7)
        bottom += frac[s].to_numpy()
    names = [f"{g:.3g}" if isinstance(g, float) else str(g) for g in groups]
    ax.set_xticks(pos, [f"{n}\nn = {int(counts.loc[g].sum())}" for n, g in zip(names, groups)])
    ax.set_xlabel(label(by))
    ax.set_ylabel("fraction of flights [-]")
    ax.set_ylim(0, 1)
    fig.legend(loc="outside right center", fontsize=8)  # not beside a long title
    if title:
        fig.suptitle(title)
    return StatusBars(fig, frac)
