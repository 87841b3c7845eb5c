"""Heat maps of sweep results: stability fraction and class, RMS statistics per cell.

Every function takes a results table (one row per flight, as
:func:`mfsmc_jax.engine.results.load_results` returns it). The maps return the figure with the
numbers they draw (see :mod:`mfsmc_jax.plotting.common`):

* :func:`stability_map` -> :class:`StabilityMap`: per panel the fraction of seeds stable
  (:func:`stability_fraction`) with its 95% Wilson interval, the cell's class
  (:func:`dominant_status`, the rule of :func:`mfsmc_jax.analysis.stability.group_class`) and the
  linear analysis' growth rates per cell (attitude, and the altitude stand-in);
* :func:`rms_map` -> :class:`RmsMap`: per panel the statistic per cell (:func:`cell_statistic`).

A grid of cells is a DataFrame with the y levels as index and the x levels as columns (NaN where
a cell has no flight). A map has one panel per controller, keyed by its name, or, when
``controller`` is one of the axes, one panel keyed ``"all"``.

Axes. A heat-map axis is any column of the table: a sweep axis by its dotted path
(``delay.input``), ``seed``, or the categorical ``controller``. A numeric axis with at most
:data:`MAX_LEVELS` distinct values is drawn at its values (on a log scale when they are evenly
spaced in log, as a ``logspace`` grid axis is); one with more distinct values (a random axis,
drawn afresh per flight) is binned into ``bins`` equal-width bins, each cell at its bin centre. A
non-numeric column is categorical, one cell per value in the order of first appearance.

Cells of a map are the groups of flights that share an (x, y) value, i.e. the seeds of one grid
point (and, when neither axis is ``controller``, one map per controller).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable, Sequence
from typing import cast

import matplotlib
import matplotlib.colors as mcolors
import numpy as np
import pandas as pd
from matplotlib import patheffects
from matplotlib.colorbar import Colorbar
from matplotlib.layout_engine import ConstrainedLayoutEngine
from matplotlib.lines import Line2D
from matplotlib.patches import Patch, Rectangle

from mfsmc_jax.analysis.stability import (
    MIXED,
    STABLE_SIDE,
    group_class,
    rms_population,
    stable_fractions,
    stable_wilson,
)
from mfsmc_jax.config import ConfigError
from mfsmc_jax.plotting.common import (
    Plot,
    axis_columns,
    check_statuses,
    label,
    metric_columns,
    new_figure,
    require_column,
    require_controllers,
)

MAX_LEVELS = 25  # a numeric axis with more distinct values than this is binned
HATCHES = {"marginal": "..", "unstable": "///", MIXED: "xx"}
HATCH_LABELS = {
    "marginal": "more than half marginal",
    "unstable": "more than half unstable",
    MIXED: "mixed (no class over half)",
}
LINEAR_COLOUR = "#2b83ba"  # the linearised loop's attitude boundary, dashed over the Monte Carlo map
STAND_IN_COLOUR = "#fdae61"  # the altitude describing-function stand-in's boundary, dotted
LINEAR_LINES = {  # growth-rate column -> (colour, line style, legend label)
    "lin_growth_att": (LINEAR_COLOUR, "--", "attitude linear boundary (lin_growth_att = 0)"),
    "lin_growth_z": (STAND_IN_COLOUR, ":", "altitude: describing-function stand-in (lin_growth_z = 0)"),
}
HATCH_COLOUR = "0.55"  # mid grey: visible on both ends of the colour map
ANNOTATE_MAX_CELLS = 60  # write the percentage in each cell up to this many cells per panel

_OUTLINE = [patheffects.withStroke(linewidth=3.5, foreground="black")]


class _Axis:
    """How one map axis is drawn: its levels, their plot coordinates, ticks and scale."""

    def __init__(self, table: pd.DataFrame, name: str, role: str, bins: int):
        require_column(table, name, role, axis_columns(table))
        col = cast(pd.Series, table[name])
        self.name = name
        self.categorical = not pd.api.types.is_numeric_dtype(col) or pd.api.types.is_bool_dtype(col)
        self.binned = False
        self.log = False
        if self.categorical:
            self.levels = list(pd.unique(col.dropna()))
            self.coords = np.arange(len(self.levels), dtype=float)
            self.values = col
            return
        values = col.to_numpy(dtype=float)
        levels = np.unique(values[np.isfinite(values)])
        if len(levels) > MAX_LEVELS:
            self.binned = True
            edges = np.linspace(levels[0], levels[-1], bins + 1)
            idx = np.clip(np.searchsorted(edges, values, side="right") - 1, 0, bins - 1)
            centres = 0.5 * (edges[:-1] + edges[1:])
            self.values = pd.Series(np.where(np.isfinite(values), centres[idx], np.nan), index=table.index)
            levels = centres
        else:
            self.values = col.astype(float)
        self.levels = [float(v) for v in levels]
        lv = np.asarray(self.levels)
        if len(lv) >= 3 and lv[0] > 0:
            ratios = lv[1:] / lv[:-1]
            steps = np.diff(lv)
            self.log = bool(
                np.allclose(ratios, ratios[0], rtol=1e-6)
                and ratios[0] > 1.5
                and not np.allclose(steps, steps[0], rtol=1e-6)
            )
        self.coords = np.log10(lv) if self.log else lv

    def edges(self) -> np.ndarray:
        """Cell edges in plot coordinates: midway between levels, half a step beyond the ends."""
        c = self.coords
        if len(c) == 1:
            return (
                np.array([c[0] - 0.5, c[0] + 0.5])
                if self.categorical or c[0] == 0
                else (np.array([c[0] - 0.5 * abs(c[0]), c[0] + 0.5 * abs(c[0])]))
            )
        mid = 0.5 * (c[1:] + c[:-1])
        return np.concatenate([[c[0] - (mid[0] - c[0])], mid, [c[-1] + (c[-1] - mid[-1])]])

    def style(self, ax, which: str) -> None:
        """Ticks at the levels (thinned to about 8), labelled by value; the axis label."""
        n = len(self.levels)
        step = max(1, math.ceil(n / 8))
        ticks = self.coords[::step]
        names = [self.text(v) for v in self.levels[::step]]
        getattr(ax, f"set_{which}ticks")(ticks, names)
        text = label(self.name) + (" (binned)" if self.binned else "")
        getattr(ax, f"set_{which}label")(text)
        if which == "y" and self.categorical and not ax.yaxis_inverted():
            ax.invert_yaxis()  # first category on top, as a table reads
        if which == "x" and not self.categorical and n > 5:
            ax.tick_params(axis="x", labelrotation=45)

    def text(self, v) -> str:
        return str(v) if self.categorical else f"{v:.3g}"


def _keys(table: pd.DataFrame, ax_x: _Axis, ax_y: _Axis) -> pd.DataFrame:
    """The cell of each row of ``table``: columns ``y`` and ``x``, the levels of its axis values."""
    return pd.DataFrame({"y": ax_y.values.loc[table.index], "x": ax_x.values.loc[table.index]})


def _grid(grouped: pd.Series, ax_x: _Axis, ax_y: _Axis) -> pd.DataFrame:
    """A Series indexed by (y, x) cells as a grid (y levels x x levels; NaN for a missing cell)."""
    grid = cast(pd.DataFrame, grouped.unstack("x")) if len(grouped) else pd.DataFrame()
    grid = grid.reindex(index=ax_y.levels, columns=ax_x.levels)
    grid.index.name, grid.columns.name = ax_y.name, ax_x.name
    return grid


def _cells(table: pd.DataFrame, ax_x: _Axis, ax_y: _Axis, values: pd.Series, func) -> pd.DataFrame:
    """``func`` of ``values`` over each (y, x) cell, as a grid (float, but for :func:`group_class`)."""
    keys = _keys(table, ax_x, ax_y)
    grouped = cast(pd.Series, values.groupby([keys["y"], keys["x"]], sort=False).agg(func))
    grid = _grid(grouped, ax_x, ax_y)
    return grid.astype(float) if func is not group_class else grid


def _stable_cells(table: pd.DataFrame, ax_x: _Axis, ax_y: _Axis) -> pd.DataFrame:
    """Fraction of each cell's flights classed stable
    (:func:`~mfsmc_jax.analysis.stability.stable_fractions` per cell), as a float grid."""
    keyed = _keys(table, ax_x, ax_y).assign(status=cast(pd.Series, table["status"]))
    return _grid(stable_fractions(keyed, ["y", "x"]), ax_x, ax_y).astype(float)


def _wilson_cells(table: pd.DataFrame, ax_x: _Axis, ax_y: _Axis) -> tuple[pd.DataFrame, pd.DataFrame]:
    """The 95% Wilson interval ``(lo, hi)`` of each cell's stable fraction
    (:func:`~mfsmc_jax.analysis.stability.stable_wilson`), as two float grids."""
    keyed = _keys(table, ax_x, ax_y).assign(status=cast(pd.Series, table["status"]))
    w = stable_wilson(keyed, ["y", "x"])
    lo = _grid(cast(pd.Series, w["lo"]), ax_x, ax_y).astype(float)
    hi = _grid(cast(pd.Series, w["hi"]), ax_x, ax_y).astype(float)
    return lo, hi


def stability_fraction(table: pd.DataFrame, x: str, y: str, *, bins: int = 8) -> pd.DataFrame:
    """Fraction [-] of the flights of each (x, y) cell whose status is ``stable``.

    Returns a grid (module docstring). Computed over every row given: filter to one controller
    first, or make ``controller`` one of the axes.
    """
    ax_x, ax_y = _Axis(table, x, "x", bins), _Axis(table, y, "y", bins)
    require_column(table, "status", "status")
    return _stable_cells(table, ax_x, ax_y)


def dominant_status(table: pd.DataFrame, x: str, y: str, *, bins: int = 8) -> pd.DataFrame:
    """The class of each (x, y) cell (:func:`mfsmc_jax.analysis.stability.group_class`: stable when
    more than half its flights are, else the class more than half have, else ``mixed``), as a
    grid of strings (NaN where a cell has no flight)."""
    ax_x, ax_y = _Axis(table, x, "x", bins), _Axis(table, y, "y", bins)
    require_column(table, "status", "status")
    return _cells(table, ax_x, ax_y, cast(pd.Series, table["status"]).astype(object), group_class)


def _p95(s: pd.Series) -> float:
    return float(np.nanpercentile(s, 95)) if s.notna().any() else math.nan


STATS = {"median": "median", "mean": "mean", "p95": _p95, "max": "max"}


P95_MIN_FLIGHTS = 20  # below this many flights per cell a 95th percentile is just the largest one


def cell_counts(table: pd.DataFrame, x: str, y: str, *, bins: int = 8) -> pd.DataFrame:
    """Number of flights in each (x, y) cell (0.0 where none), over every row given, as a grid."""
    ax_x, ax_y = _Axis(table, x, "x", bins), _Axis(table, y, "y", bins)
    ones = pd.Series(1.0, index=table.index)
    return _cells(table, ax_x, ax_y, ones, "sum").fillna(0.0)


def cell_statistic(
    table: pd.DataFrame, x: str, y: str, metric: str, stat: str = "median", *, bins: int = 8
) -> pd.DataFrame:
    """``stat`` (median, mean, p95 or max) of ``metric`` over the flights of each (x, y) cell, as a
    grid in the metric's unit."""
    if stat not in STATS:
        raise ConfigError(f"stat {stat!r}: allowed: {', '.join(STATS)}")
    require_column(table, metric, "metric", metric_columns(table))
    ax_x, ax_y = _Axis(table, x, "x", bins), _Axis(table, y, "y", bins)
    return _cells(table, ax_x, ax_y, cast(pd.Series, table[metric]).astype(float), STATS[stat])


# --------------------------------------------------------------------------------------------
# Maps


@dataclasses.dataclass(frozen=True, eq=False)
class StabilityMap(Plot):
    """What :func:`stability_map` draws; each mapping goes from panel (module docstring) to grid.

    Attributes:
        figure: the figure.
        fractions: fraction [-] of the cell's flights stable, in [0, 1] (:func:`stability_fraction`).
        dominant: the cell's class (:func:`dominant_status`).
        linear: fraction [-] of the cell's flights whose linearised loop decays in attitude
            (``lin_growth_att < 0``, exact; NaN counts as not decaying), the rule of
            ``margin --linear``; the boundary is drawn where it crosses one half; only panels of
            a table with that column and two numeric axes.
        colorbar: the colour bar of ``fractions``, shared by the panels.
        lo, hi: the 95% Wilson interval of ``fractions``, per cell (NaN where no flight).
        linear_z: the same fraction for ``lin_growth_z``, the altitude channel's rate: the
            describing-function stand-in of the differentiator for the sliding laws (exact for
            ``pid``).
    """

    fractions: dict[str, pd.DataFrame]
    dominant: dict[str, pd.DataFrame]
    linear: dict[str, pd.DataFrame]
    colorbar: Colorbar
    lo: dict[str, pd.DataFrame] = dataclasses.field(default_factory=dict)
    hi: dict[str, pd.DataFrame] = dataclasses.field(default_factory=dict)
    linear_z: dict[str, pd.DataFrame] = dataclasses.field(default_factory=dict)


@dataclasses.dataclass(frozen=True, eq=False)
class RmsMap(Plot):
    """What :func:`rms_map` draws.

    Attributes:
        figure: the figure.
        grids: panel (module docstring) -> :func:`cell_statistic` of the counted flights, in the
            metric's unit (NaN for a cell without any).
        colorbar: the colour bar of ``grids``, shared by the panels.
    """

    grids: dict[str, pd.DataFrame]
    colorbar: Colorbar


def _panels(table: pd.DataFrame, x: str, y: str, controllers) -> list[tuple[str, pd.DataFrame]]:
    """(title, rows) of each panel: one per controller, or one when controller is an axis."""
    names = require_controllers(table, controllers) if "controller" in table.columns else []
    if "controller" in (x, y) or "controller" not in table.columns:
        rows = cast(pd.DataFrame, table[table["controller"].isin(names)]) if names else table
        return [("", rows)]
    return [(n, cast(pd.DataFrame, table[table["controller"] == n])) for n in names]


def _draw_cells(ax, ax_x: _Axis, ax_y: _Axis, grid: pd.DataFrame, cmap, norm, first: bool = True):
    cmap = (matplotlib.colormaps[cmap] if isinstance(cmap, str) else cmap).with_extremes(bad="#d9d9d9")
    z = np.ma.masked_invalid(grid.to_numpy(dtype=float))
    mesh = ax.pcolormesh(ax_x.edges(), ax_y.edges(), z, cmap=cmap, norm=norm, shading="flat")
    ax_x.style(ax, "x")
    ax_y.style(ax, "y")
    if not first:
        ax.set_ylabel("")  # the panels share y: label the first only
    return mesh


def _annotate(ax, ax_x: _Axis, ax_y: _Axis, grid: pd.DataFrame, fmt, norm, cmap) -> None:
    if grid.size > ANNOTATE_MAX_CELLS:
        return
    cm = matplotlib.colormaps[cmap] if isinstance(cmap, str) else cmap
    for i, yc in enumerate(ax_y.coords):
        for j, xc in enumerate(ax_x.coords):
            v = grid.iat[i, j]
            if not np.isfinite(v):
                continue
            r, g, b, _ = cm(norm(v))
            colour = "black" if 0.299 * r + 0.587 * g + 0.114 * b > 0.5 else "white"
            ax.text(xc, yc, fmt(v), ha="center", va="center", fontsize=8, color=colour)


def stability_map(
    table: pd.DataFrame,
    x: str,
    y: str,
    controllers: Iterable[str] | None = None,
    *,
    bins: int = 8,
    cmap: str = "viridis",
    title: str | None = None,
) -> StabilityMap:
    """Fraction of seeds stable per (x, y) cell, one panel per controller.

    All panels share the colour scale [0, 1] and one labelled colour bar. The boundary of the
    stable side (a fraction of :data:`~mfsmc_jax.analysis.stability.STABLE_SIDE`, 50 %) is drawn
    as a white contour of the cell fractions (linear interpolation between cell centres, in the
    plot coordinates: log10 of a log-scaled axis); there is none along a categorical axis. Where
    the table has the linear analysis (a sweep with ``linear = true``), the linearised loop's
    attitude boundary ``lin_growth_att = 0`` (exact, checked against an independent model) is
    drawn over it, dashed blue, and the altitude channel's ``lin_growth_z = 0`` dotted orange,
    labelled as the describing-function stand-in it is for the sliding laws. Cells whose class
    (:func:`dominant_status`) is ``marginal``, ``unstable`` or ``mixed`` are hatched (``..``,
    ``//`` and ``xx``); cells without flights are grey. Up to :data:`ANNOTATE_MAX_CELLS` cells per panel, each cell shows its
    percentage.

    Args:
        table: results table with ``status``, ``x`` and ``y`` columns.
        x, y: columns for the axes (a sweep axis, ``seed`` or ``controller``).
        controllers: the laws to show, in this order (default: all, in table order).
        bins: bins of a numeric axis with more than :data:`MAX_LEVELS` distinct values.
        cmap: matplotlib colour map of the fractions.
        title: figure title.
    """
    if x == y:
        raise ConfigError(f"y {y!r}: must differ from x")
    require_column(table, "status", "status")
    panels = _panels(table, x, y, controllers)
    shown = pd.concat([rows for _, rows in panels])
    ax_x, ax_y = _Axis(shown, x, "x", bins), _Axis(shown, y, "y", bins)
    fig, axes = new_figure(len(panels))
    norm = mcolors.Normalize(0.0, 1.0)
    fractions: dict[str, pd.DataFrame] = {}
    dominant: dict[str, pd.DataFrame] = {}
    linear: dict[str, pd.DataFrame] = {}
    linear_z: dict[str, pd.DataFrame] = {}
    lo: dict[str, pd.DataFrame] = {}
    hi: dict[str, pd.DataFrame] = {}
    mesh, contoured, hatched, linear_drawn = None, False, set(), set()
    for ax, (name, rows) in zip(axes, panels):
        frac = _stable_cells(rows, ax_x, ax_y)
        dom = _cells(rows, ax_x, ax_y, cast(pd.Series, rows["status"]).astype(object), group_class)
        fractions[name or "all"], dominant[name or "all"] = frac, dom
        lo[name or "all"], hi[name or "all"] = _wilson_cells(rows, ax_x, ax_y)
        mesh = _draw_cells(ax, ax_x, ax_y, frac, cmap, norm, first=ax is axes[0])
        xe, ye = ax_x.edges(), ax_y.edges()
        for i in range(len(ax_y.levels)):
            for j in range(len(ax_x.levels)):
                status = dom.iat[i, j]
                if status in HATCHES:
                    hatched.add(status)
                    ax.add_patch(
                        Rectangle(
                            (xe[j], ye[i]),
                            xe[j + 1] - xe[j],
                            ye[i + 1] - ye[i],
                            fill=False,
                            hatch=HATCHES[status],
                            lw=0,
                            edgecolor=HATCH_COLOUR,
                        )
                    )
        _annotate(ax, ax_x, ax_y, frac, lambda v: f"{v:.0%}", norm, cmap)
        values = frac.to_numpy(dtype=float)
        if (
            not ax_x.categorical
            and not ax_y.categorical
            and min(values.shape) >= 2
            and np.nanmin(values) < STABLE_SIDE < np.nanmax(values)
        ):
            ax.contour(
                ax_x.coords,
                ax_y.coords,
                np.ma.masked_invalid(values),
                levels=[STABLE_SIDE],
                colors="white",
                linewidths=2.0,
                path_effects=_OUTLINE,
            )
            contoured = True
        for column, (colour, ls, _) in LINEAR_LINES.items():
            if column not in rows or ax_x.categorical or ax_y.categorical:
                continue
            # the margin search's rule (engine.margin): the share of seeds whose linearised
            # loop is stable, NaN (not analysed) counted as not stable, on the stable side above half
            decays = (np.nan_to_num(rows[column].to_numpy(dtype=float), nan=np.inf) < 0).astype(float)
            lin = _cells(rows, ax_x, ax_y, pd.Series(decays, index=rows.index), "mean")
            lv = lin.to_numpy(dtype=float)
            (linear if column == "lin_growth_att" else linear_z)[name or "all"] = lin
            if min(lv.shape) >= 2 and np.nanmin(lv) < STABLE_SIDE < np.nanmax(lv):
                ax.contour(
                    ax_x.coords,
                    ax_y.coords,
                    np.ma.masked_invalid(lv),
                    levels=[STABLE_SIDE],
                    colors=colour,
                    linewidths=1.8,
                    linestyles=ls,
                )
                linear_drawn.add(column)
        n = cast(pd.Series, rows.groupby([ax_y.values.loc[rows.index], ax_x.values.loc[rows.index]]).size())
        per = f"{n.min()}" if len(n) and n.min() == n.max() else (f"{n.min()}-{n.max()}" if len(n) else "0")
        ax.set_title(f"{name + ': ' if name else ''}{per} flights per cell", fontsize=10)
    assert mesh is not None  # one mesh per panel, and there is at least one panel
    cb = fig.colorbar(mesh, ax=axes, label="fraction of seeds stable", shrink=0.9)
    handles = []
    if contoured:
        side = f"{100 * STABLE_SIDE:g} % stable"
        handles.append(Line2D([], [], color="white", lw=2, path_effects=_OUTLINE, label=side))
    handles += [
        Line2D([], [], color=colour, lw=1.8, ls=ls, label=text)
        for column, (colour, ls, text) in LINEAR_LINES.items()
        if column in linear_drawn
    ]
    handles += [
        Patch(facecolor="white", edgecolor=HATCH_COLOUR, hatch=HATCHES[s], label=HATCH_LABELS[s])
        for s in HATCHES
        if s in hatched
    ]
    if handles:
        fig.legend(handles=handles, loc="outside lower center", ncols=3, fontsize=8, frameon=False)
    if title:
        fig.suptitle(title)
    return StabilityMap(fig, fractions, dominant, linear, cb, lo, hi, linear_z)


def rms_map(
    table: pd.DataFrame,
    x: str,
    y: str,
    metric: str = "rms_phi",
    stat: str = "median",
    controllers: Iterable[str] | None = None,
    *,
    statuses: Sequence[str] | None = None,
    log: bool | None = None,
    bins: int = 8,
    cmap: str = "magma_r",
    title: str | None = None,
) -> RmsMap:
    """Heat map of ``stat`` (median or p95, also mean or max) of ``metric`` over the seeds.

    The flights that did not diverge count (the package's RMS population,
    :func:`mfsmc_jax.analysis.stability.rms_population`: a diverged flight's errors are
    accumulated only until it diverged), or those whose status is in ``statuses``; a cell with
    none is grey. Panels (one per
    controller) share one colour scale, logarithmic when ``log`` or, by default, when the values
    span more than a factor of 20. Axes, ``controllers``, ``bins`` and ``title`` as for
    :func:`stability_map`; ``cmap`` is the colour map of the statistic.
    """
    if stat not in STATS:
        raise ConfigError(f"stat {stat!r}: allowed: {', '.join(STATS)}")
    require_column(table, metric, "metric", metric_columns(table))
    if x == y:
        raise ConfigError(f"y {y!r}: must differ from x")
    if statuses is not None:
        check_statuses(statuses)
    panels = _panels(table, x, y, controllers)
    shown = pd.concat([rows for _, rows in panels])
    ax_x, ax_y = _Axis(shown, x, "x", bins), _Axis(shown, y, "y", bins)
    grids: dict[str, pd.DataFrame] = {}
    for name, rows in panels:
        keep = rms_population(rows).mask if statuses is None else rows["status"].isin(statuses).to_numpy()
        rows = cast(pd.DataFrame, rows[keep])
        grids[name or "all"] = _cells(
            rows, ax_x, ax_y, cast(pd.Series, rows[metric]).astype(float), STATS[stat]
        )
    finite = np.concatenate([g.to_numpy(dtype=float).ravel() for g in grids.values()])
    finite = finite[np.isfinite(finite)]
    lo, hi = (finite.min(), finite.max()) if len(finite) else (0.0, 1.0)
    if log is None:
        log = bool(lo > 0 and hi / lo > 20)
    if log and not lo > 0:
        positive = finite[finite > 0]
        lo = positive.min() if len(positive) else 1e-6
    if log:
        norm = mcolors.LogNorm(lo, max(hi, lo * 1.0001))
    else:
        norm = mcolors.Normalize(lo, hi if hi > lo else lo + 1.0)
    fig, axes = new_figure(len(panels))
    mesh = None
    for ax, (name, _) in zip(axes, panels):
        grid = grids[name or "all"]
        mesh = _draw_cells(ax, ax_x, ax_y, grid, cmap, norm, first=ax is axes[0])
        _annotate(ax, ax_x, ax_y, grid, lambda v: f"{v:.2g}", norm, cmap)
        ax.set_title(name or "", fontsize=10)
    which = "not diverged" if statuses is None else ", ".join(statuses)
    assert mesh is not None  # one mesh per panel, and there is at least one panel
    cb = fig.colorbar(mesh, ax=axes, label=f"{stat} of {label(metric)}", shrink=0.9)
    fig.text(
        0.5,
        0.0,
        f"{stat} over the {which} flights of each cell; grey: none",
        ha="center",
        va="bottom",
        fontsize=8,
    )
    cast(ConstrainedLayoutEngine, fig.get_layout_engine()).set(rect=(0, 0.04, 1, 0.96))
    if title:
        fig.suptitle(title)
    return RmsMap(fig, grids, cb)
