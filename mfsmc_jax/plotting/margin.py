"""The margin figure: critical value of the search axis per law (``margins.parquet``).

:func:`margin_figure` draws, as the figures of :mod:`mfsmc_jax.plotting` do (object API, Agg canvas,
no pyplot), the critical value against one of the other grid axes, one line per law, with error
bars spanning its 95% confidence interval ``[critical_ci_low, critical_ci_high]`` (the final
bisection bracket ``[critical_lo, critical_hi]`` where the table has no interval: fewer than 6
seeds, or a table written before the interval existed); the linear prediction ``lin_critical``
(the attitude channels', when the table has it) as a dashed line of the same colour, and the
altitude's ``lin_critical_z_stand_in`` (the describing-function stand-in for the sliding laws)
dotted. Points without a
crossing in ``[lo, hi]`` are drawn as open markers on the edge of the range: a triangle up at
``hi`` for "stable throughout", a triangle down at ``lo`` for "unstable throughout" (for an
axis that destabilises as it grows, as a delay does, the margin is then beyond ``hi`` or below
``lo``). A law that does not read the x axis (NaN in its column: PID and ``mfsmc.lam``) is a
horizontal line with its interval as a band. When a table has more than one other axis, each
combination of the remaining axes gets a panel; with none, each law is one point with its bar.

It returns a :class:`MarginPlot`: the figure, the table it drew and its x axis.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Sequence
from typing import cast

import numpy as np
import pandas as pd
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from mfsmc_jax.plotting.common import Plot, label

RESULT_COLUMNS = (
    "critical",
    "critical_lo",
    "critical_hi",
    "critical_ci_low",
    "critical_ci_high",
    "crossing",
    "stable_lo",
    "stable_hi",
    "flights",
    "lin_critical",
    "lin_crossing",
    "lin_critical_z_stand_in",
    "lin_crossing_z_stand_in",
)
LINEAR_STYLES = {  # column -> (line style, legend label)
    "lin_critical": ("--", "linear prediction (attitude, lin_growth_att = 0)"),
    "lin_critical_z_stand_in": (":", "altitude: describing-function stand-in (lin_growth_z = 0)"),
}
COLOURS = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b")
MARKERS = ("o", "s", "D", "P", "X", "*")
DODGE = 0.012  # laws are shifted sideways by this fraction of the x range, so that equal
# margins (the two MFSMC laws) stay visible side by side
MAX_PANELS = 12


@dataclasses.dataclass(frozen=True, eq=False)
class MarginPlot(Plot):
    """What :func:`margin_figure` draws.

    Attributes:
        figure: the figure.
        margins: the margins table drawn (the one given, one row per law and grid point).
        x: the column along the x axis, or ``"controller"`` when the table has no other axis
            (one point per law).
    """

    margins: pd.DataFrame
    x: str


def other_axes(table: pd.DataFrame) -> list[str]:
    """The grid-axis columns of a margins table (all but controller and the result columns)."""
    return [c for c in table.columns if c != "controller" and c not in RESULT_COLUMNS]


def _x_axis(table: pd.DataFrame, axes: Sequence[str], x: str | None) -> str | None:
    if x is not None:
        return x
    if not axes:
        return None
    # The axis with the most distinct values: the one a line over it says most about.
    return max(axes, key=lambda a: table[a].nunique())


def error_bar(part: pd.DataFrame) -> tuple[np.ndarray, np.ndarray]:
    """``(low, high)`` of each row's bar: the 95% interval where the row has one, else the
    bisection bracket (module docstring)."""
    lo, hi = part["critical_lo"].to_numpy(float), part["critical_hi"].to_numpy(float)
    if "critical_ci_low" in part:
        ci_lo, ci_hi = part["critical_ci_low"].to_numpy(float), part["critical_ci_high"].to_numpy(float)
        has = np.isfinite(ci_lo) & np.isfinite(ci_hi)
        lo, hi = np.where(has, ci_lo, lo), np.where(has, ci_hi, hi)
    return lo, hi


def _draw_found(ax, xs, part: pd.DataFrame, colour: str, marker: str = "o") -> None:
    found = cast(pd.Series, part["crossing"] == "found")
    y = part["critical"].to_numpy(float)
    low, high = error_bar(part)
    err = np.vstack([y - low, high - y])
    if found.any():
        ax.errorbar(
            np.asarray(xs)[found],
            y[found],
            yerr=err[:, found.to_numpy()],
            color=colour,
            marker=marker,
            ms=5,
            capsize=3,
            lw=1.6,
            ls="none",
        )
    if found.sum() > 1:  # the line joins found points only; gaps where there is none
        ax.plot(np.asarray(xs), np.where(found, y, np.nan), color=colour, lw=1.6)


def _draw_edges(ax, xs, part: pd.DataFrame, colour: str, lo: float | None, hi: float | None) -> None:
    xs = np.asarray(xs)
    for kind, y, marker in (("stable throughout", hi, "^"), ("unstable throughout", lo, "v")):
        sel = (part["crossing"] == kind).to_numpy()
        if sel.any() and y is not None and math.isfinite(y):
            ax.plot(
                xs[sel],
                np.full(sel.sum(), y),
                ls="none",
                marker=marker,
                ms=8,
                mfc="none",
                mec=colour,
                mew=1.5,
            )


def _draw_linear(ax, xs, part: pd.DataFrame, colour: str) -> None:
    for column, (ls, _) in LINEAR_STYLES.items():
        if column not in part:
            continue
        y = part[column].to_numpy(float)
        if np.isfinite(y).any():
            ax.plot(np.asarray(xs), y, color=colour, ls=ls, lw=1.2, marker="x", ms=5)


def margin_figure(
    table: pd.DataFrame,
    axis: str,
    *,
    x: str | None = None,
    lo: float | None = None,
    hi: float | None = None,
    title: str | None = None,
) -> MarginPlot:
    """The margin figure of a margins table (module docstring).

    Args:
        table: ``margins.parquet`` as a DataFrame.
        axis: the search axis (the y label).
        x: the other axis to draw along (default: the one with the most values).
        lo, hi: the search range, for the markers of rows without a crossing and the y limits.
        title: figure title.
    """
    laws = list(dict.fromkeys(table["controller"]))
    colours = {law: COLOURS[i % len(COLOURS)] for i, law in enumerate(laws)}
    axes_cols = other_axes(table)
    xcol = _x_axis(table, axes_cols, x)
    rest = [a for a in axes_cols if a != xcol]
    combos = list(itertools.product(*(sorted(table[a].dropna().unique()) for a in rest)))[:MAX_PANELS] or [()]
    fig = Figure(figsize=(3.2 + 4.6 * len(combos), 3.9), layout="constrained")
    FigureCanvasAgg(fig)
    panels = fig.subplots(1, len(combos), sharey=True, squeeze=False)[0]
    handles = {}
    span = (
        np.ptp(table[xcol].dropna().to_numpy(float))
        if xcol is not None and cast(pd.Series, table[xcol]).notna().any()
        else 0.0
    )
    dodge = DODGE * span
    for ax, combo in zip(panels, combos):
        sel = np.ones(len(table), dtype=bool)
        for a, v in zip(rest, combo):
            sel &= (table[a] == v).to_numpy() | table[a].isna().to_numpy()
        shown = cast(pd.DataFrame, table[sel])
        for i, law in enumerate(laws):
            part = cast(pd.DataFrame, shown[shown["controller"] == law])
            if part.empty:
                continue
            c, mk = colours[law], MARKERS[i % len(MARKERS)]
            if xcol is None:
                xs = np.full(len(part), i, dtype=float)
            elif cast(pd.Series, part[xcol]).isna().all():  # the law does not read the x axis
                r = part.iloc[0]
                name = f"{law} (does not read {xcol})"
                if r["crossing"] == "found":
                    ax.axhline(r["critical"], color=c, lw=1.6, ls="-.")
                    handles.setdefault(name, Line2D([], [], color=c, lw=1.6, ls="-.", label=name))
                    band = error_bar(part.iloc[:1])
                    ax.axhspan(band[0][0], band[1][0], color=c, alpha=0.15, lw=0)
                else:
                    edge = hi if r["crossing"] == "stable throughout" else lo
                    if edge is not None:
                        ax.axhline(edge, color=c, lw=1.0, ls=":")
                        lab = f"{name}: {r['crossing']}"
                        handles.setdefault(lab, Line2D([], [], color=c, lw=1.0, ls=":", label=lab))
                for column, (ls, _) in LINEAR_STYLES.items():
                    if column in part and math.isfinite(r[column]):
                        ax.axhline(r[column], color=c, lw=1.0, ls=ls)
                continue
            else:
                part = cast(pd.DataFrame, part.sort_values(xcol))
                xs = part[xcol].to_numpy(float) + dodge * (i - (len(laws) - 1) / 2)
            handles.setdefault(law, Line2D([], [], color=c, marker=mk, ms=5, lw=1.6, label=law))
            _draw_found(ax, xs, part, c, mk)
            _draw_edges(ax, xs, part, c, lo, hi)
            _draw_linear(ax, xs, part, c)
        if xcol is None:
            ax.set_xticks(range(len(laws)), laws)
            ax.set_xlim(-0.6, len(laws) - 0.4)
            ax.set_xlabel("controller")
        else:
            ax.set_xlabel(label(xcol))
        if lo is not None and hi is not None:
            pad = 0.04 * (hi - lo)
            ax.set_ylim(lo - pad, hi + pad)
        if rest:
            ax.set_title(", ".join(f"{a} = {v:g}" for a, v in zip(rest, combo)), fontsize=9)
        ax.grid(True, alpha=0.3)
    panels[0].set_ylabel(f"critical {label(axis)}")
    for kind, marker, where in (("stable throughout", "^", "hi"), ("unstable throughout", "v", "lo")):
        if cast(pd.Series, table["crossing"] == kind).any():
            name = f"no crossing: {kind} (at {where})"
            handles.setdefault(
                name, Line2D([], [], color="0.3", ls="none", marker=marker, mfc="none", label=name)
            )
    for column, (ls, text) in LINEAR_STYLES.items():
        if column in table and np.isfinite(table[column].to_numpy(float)).any():
            handles.setdefault(text, Line2D([], [], color="0.3", ls=ls, marker="x", label=text))
    if handles:
        fig.legend(list(handles.values()), list(handles.keys()), loc="outside right center", fontsize=8)
    if title:
        fig.suptitle(title, fontsize=10)
    return MarginPlot(fig, table, xcol or "controller")
