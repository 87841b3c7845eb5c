"""Figures of sweep results: stability maps, RMS heat maps, error distributions, time series.

Every function takes a results table (one row per flight, as :func:`mfsmc_jax.results.load_results`
returns it) and returns a matplotlib :class:`~matplotlib.figure.Figure` built on the object API
with an Agg canvas: no pyplot, no global backend change, the same output with or without a
display. The numbers behind a figure ride on it as attributes, so a test or a notebook can read
what was drawn instead of its pixels:

* :func:`stability_map`: ``fig.grids`` (controller -> fraction of seeds stable, a DataFrame with
  the y values as index and the x values as columns, what :func:`stability_fraction` returns),
  ``fig.dominant`` (controller -> the most frequent status per cell, :func:`dominant_status`);
* :func:`rms_map`: ``fig.grids`` (controller -> the statistic per cell, :func:`cell_statistic`);
* :func:`rms_distribution`: ``fig.included`` and ``fig.excluded`` (group -> number of flights);
* :func:`status_bars`: ``fig.fractions`` (group x status);
* :func:`time_series`: ``fig.traces`` (label -> trace DataFrame).

Each also sets ``fig.colorbars`` (its colour bars, possibly none).

Axes. A heat-map axis is any column of the table: a sweep axis by its dotted path
(``delay.input``), ``seed``, or the categorical ``controller``. A numeric axis with at most
:data:`MAX_LEVELS` distinct values is drawn at its values (on a log scale when they are evenly
spaced in log, as a ``logspace`` grid axis is); one with more distinct values (a random axis,
drawn afresh per flight) is binned into ``bins`` equal-width bins, each cell at its bin centre. A
non-numeric column is categorical, one cell per value in the order of first appearance.

Cells of a map are the groups of flights that share an (x, y) value, i.e. the seeds of one grid
point (and, when neither axis is ``controller``, one map per controller).

Labels come from :data:`LABELS` and :func:`label` (name and unit, falling back to the column
name). A name that is not a column raises :class:`~mfsmc_jax.config.ConfigError` listing the
columns that would do.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from pathlib import Path

import matplotlib
import matplotlib.colors as mcolors
import numpy as np
import pandas as pd
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib import patheffects
from matplotlib.lines import Line2D
from matplotlib.patches import Patch, Rectangle
from matplotlib.ticker import FuncFormatter

from mfsmc_jax.config import ConfigError
from mfsmc_jax.names import CHANNEL_NAME, CHANNEL_UNIT, CHANNELS, DOF_NAME, DOF_UNIT
from mfsmc_jax.stability import STATUSES, majority

MAX_LEVELS = 25  # a numeric axis with more distinct values than this is binned
STATUS_COLOURS = {"stable": "#1a9850", "marginal": "#fdae61", "unstable": "#d73027"}
HATCHES = {"marginal": "..", "unstable": "///"}
LINEAR_COLOUR = "#2b83ba"  # the linearised loop's boundary, dashed over the Monte Carlo map
HATCH_COLOUR = "0.55"  # mid grey: visible on both ends of the colour map
ANNOTATE_MAX_CELLS = 60  # write the percentage in each cell up to this many cells per panel
MAX_POINTS = 400  # a violin shows its flights as jittered points up to this many

_OUTLINE = [patheffects.withStroke(linewidth=3.5, foreground="black")]


_DOF_NAMES, _DOF_UNITS = DOF_NAME, DOF_UNIT
_CHANNELS = {c: (CHANNEL_NAME[c], CHANNEL_UNIT[c]) for c in CHANNELS}


def _metric_labels() -> dict[str, str]:
    out = {}
    for d, name in _DOF_NAMES.items():
        u = _DOF_UNITS[d]
        out[f"rms_{d}"] = f"RMS {name} error [{u}]"
        out[f"rms_est_{d}"] = f"RMS estimated {name} error [{u}]"
        out[f"max_{d}"] = f"max |{name} error| [{u}]"
        out[f"final_{d}"] = f"final {name} error [{u}]"
        out[f"osc_{d}"] = f"{name} oscillation index [{u}/s]"
        out[f"bl_width_{d}"] = f"{name} boundary-layer width (mean)"
        out[f"in_layer_{d}"] = f"{name}: fraction of ticks in the boundary layer [-]"
    for c, (name, u) in _CHANNELS.items():
        out[f"effort_{c}"] = f"RMS effort, {name} [{u}]"
        out[f"chatter_{c}"] = f"chattering, {name} [{u}/s]"
    return out


#: Axis label (name and unit) of a column: sweep axes by dotted path, metrics by field name.
LABELS: dict[str, str] = {
    "controller": "controller",
    "seed": "noise seed",
    "flight": "flight id",
    "delay.input": "input delay [s]",
    "sensors.noise_scale": "sensor noise [x datasheet sigma]",
    "sensors.gyro_bias_scale": "gyro bias [x 0.01 rad/s]",
    "sensors.gyro_bias_phi": "roll gyro bias [rad/s]",
    "sensors.gyro_bias_theta": "pitch gyro bias [rad/s]",
    "sensors.gyro_bias_psi": "yaw gyro bias [rad/s]",
    "sensors.gyro_sigma": "gyro noise sigma [rad/s]",
    "sensors.sonar_sigma": "ultrasonic noise sigma [m]",
    "sensors.gyro_rate": "gyro rate [Hz]",
    "sensors.sonar_rate": "ultrasonic rate [Hz]",
    "actuator.tau": "rotor lag time constant [s]",
    "plant.mass": "true mass [kg]",
    "plant.mass_scale": "true / nominal mass [-]",
    "plant.inertia_scale": "true / nominal inertia [-]",
    "plant.kt": "translational drag kt [kg/s]",
    "plant.kr": "rotational drag kr [N m s^2]",
    "plant.t_max": "rotor thrust limit [N]",
    "model.tau": "modelled rotor lag [s]",
    "model.delay": "modelled input delay [s]",
    "model.uncertainty": "model uncertainty bound [-]",
    "model.mass": "nominal mass [kg]",
    "mfsmc.lam": r"sliding-surface slope $\lambda$ [1/s]",
    "mfsmc.sigma": r"MFSMC $\sigma$ [-]",
    "mfsmc.eta": r"MFSMC $\eta$",
    "smc.lam": r"SMC $\lambda$ [1/s]",
    "estimator.cf_tau": "complementary filter tau [s]",
    "estimator.alt_tau": "altitude low-pass tau [s]",
    "sat_frac": "fraction of ticks saturated [-]",
    "t_fail": "time of divergence [s]",
    **_metric_labels(),
}


def label(name: str) -> str:
    """Axis label of a column: :data:`LABELS`, else the name itself."""
    return LABELS.get(name, name)


# --------------------------------------------------------------------------------------------
# Columns


def axis_columns(table: pd.DataFrame) -> list[str]:
    """Columns that can serve as a map axis: controller, seed and the sweep axes."""
    from mfsmc_jax.metrics import FlightMetrics

    metrics = set(FlightMetrics._fields)
    return [c for c in table.columns if c not in metrics and c not in ("status", "diverged", "flight")]


def metric_columns(table: pd.DataFrame) -> list[str]:
    """Numeric metric columns of the table (the FlightMetrics fields it has, but ``diverged``)."""
    from mfsmc_jax.metrics import FlightMetrics

    return [c for c in FlightMetrics._fields if c in table.columns and c != "diverged"]


def require_column(table: pd.DataFrame, name: str, role: str, allowed: Sequence[str] | None = None) -> None:
    """Raise ConfigError unless ``name`` is a column (and one of ``allowed`` when given)."""
    choices = list(allowed) if allowed is not None else list(table.columns)
    if name not in table.columns or name not in choices:
        raise ConfigError(f"{role} {name!r}: not a column of the results table; "
                          f"allowed: {', '.join(choices) or '(none)'}")  # fmt: skip


def _require_controllers(table: pd.DataFrame, controllers: Iterable[str] | None) -> list[str]:
    present = list(pd.unique(table["controller"])) if "controller" in table.columns else []
    if controllers is None:
        return present
    names = [controllers] if isinstance(controllers, str) else list(controllers)
    for n in names:
        if n not in present:
            raise ConfigError(f"controller {n!r}: not in the results table; "
                              f"allowed: {', '.join(present) or '(none)'}")  # fmt: skip
    return names


class _Axis:
    """How one map axis is drawn: its levels, their plot coordinates, ticks and scale."""

    def __init__(self, table: pd.DataFrame, name: str, role: str, bins: int):
        require_column(table, name, role, axis_columns(table))
        col = table[name]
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
            self.log = bool(np.allclose(ratios, ratios[0], rtol=1e-6) and ratios[0] > 1.5
                            and not np.allclose(steps, steps[0], rtol=1e-6))  # fmt: skip
        self.coords = np.log10(lv) if self.log else lv

    def edges(self) -> np.ndarray:
        """Cell edges in plot coordinates: midway between levels, half a step beyond the ends."""
        c = self.coords
        if len(c) == 1:
            return np.array([c[0] - 0.5, c[0] + 0.5]) if self.categorical or c[0] == 0 else (
                np.array([c[0] - 0.5 * abs(c[0]), c[0] + 0.5 * abs(c[0])]))  # fmt: skip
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


def _cells(table: pd.DataFrame, ax_x: _Axis, ax_y: _Axis, values: pd.Series, func) -> pd.DataFrame:
    """``func`` of ``values`` over each (y, x) cell, as a DataFrame (y levels x x levels)."""
    keys = pd.DataFrame({"y": ax_y.values.loc[table.index], "x": ax_x.values.loc[table.index]})
    grouped = values.groupby([keys["y"], keys["x"]], sort=False).agg(func)
    grid = grouped.unstack("x") if len(grouped) else pd.DataFrame()
    grid = grid.reindex(index=ax_y.levels, columns=ax_x.levels)
    grid.index.name, grid.columns.name = ax_y.name, ax_x.name
    return grid.astype(float) if func != majority else grid


def stability_fraction(table: pd.DataFrame, x: str, y: str, *, bins: int = 8) -> pd.DataFrame:
    """Fraction of the flights of each (x, y) cell whose status is ``stable``.

    Returns a DataFrame with the y levels as index and the x levels as columns (NaN where a cell
    has no flight). Computed over every row given: filter to one controller first, or make
    ``controller`` one of the axes.
    """
    ax_x, ax_y = _Axis(table, x, "x", bins), _Axis(table, y, "y", bins)
    require_column(table, "status", "status")
    return _cells(table, ax_x, ax_y, (table["status"] == "stable").astype(float), "mean")


def dominant_status(table: pd.DataFrame, x: str, y: str, *, bins: int = 8) -> pd.DataFrame:
    """The majority status of each (x, y) cell (:func:`mfsmc_jax.stability.majority`: ties go to
    the worse status)."""
    ax_x, ax_y = _Axis(table, x, "x", bins), _Axis(table, y, "y", bins)
    require_column(table, "status", "status")
    return _cells(table, ax_x, ax_y, table["status"].astype(object), majority)


def _check_statuses(statuses: Sequence[str]) -> None:
    for s in statuses:
        if s not in STATUSES:
            raise ConfigError(f"statuses {s!r}: allowed: {', '.join(STATUSES)}")


def _p95(s: pd.Series) -> float:
    return float(np.nanpercentile(s, 95)) if s.notna().any() else math.nan


STATS = {"median": "median", "mean": "mean", "p95": _p95, "max": "max"}


def cell_statistic(table: pd.DataFrame, x: str, y: str, metric: str, stat: str = "median", *,
                   bins: int = 8) -> pd.DataFrame:  # fmt: skip
    """``stat`` (median, mean, p95 or max) of ``metric`` over the flights of each (x, y) cell."""
    if stat not in STATS:
        raise ConfigError(f"stat {stat!r}: allowed: {', '.join(STATS)}")
    require_column(table, metric, "metric", metric_columns(table))
    ax_x, ax_y = _Axis(table, x, "x", bins), _Axis(table, y, "y", bins)
    return _cells(table, ax_x, ax_y, table[metric].astype(float), STATS[stat])


# --------------------------------------------------------------------------------------------
# Maps


def _new_figure(n_panels: int, width: float = 4.2, height: float = 3.6) -> tuple[Figure, list]:
    fig = Figure(figsize=(0.6 + width * n_panels, height), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, n_panels, sharey=True, squeeze=False)[0]
    return fig, list(axes)


def _panels(table: pd.DataFrame, x: str, y: str, controllers) -> list[tuple[str, pd.DataFrame]]:
    """(title, rows) of each panel: one per controller, or one when controller is an axis."""
    names = _require_controllers(table, controllers) if "controller" in table.columns else []
    if "controller" in (x, y) or "controller" not in table.columns:
        rows = table[table["controller"].isin(names)] if names else table
        return [("", rows)]
    return [(n, table[table["controller"] == n]) for n in names]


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
            ax.text(xc, yc, fmt(v), ha="center", va="center", fontsize=7, color=colour)


def stability_map(table: pd.DataFrame, x: str, y: str, controllers: Iterable[str] | None = None,
                  *, bins: int = 8, cmap: str = "viridis", title: str | None = None) -> Figure:  # fmt: skip
    """Fraction of seeds stable per (x, y) cell, one panel per controller.

    All panels share the colour scale [0, 1] and one labelled colour bar. The 50 % boundary is
    drawn as a white contour of the cell fractions (linear interpolation between cell centres,
    in the plot coordinates: log10 of a log-scaled axis); there is none along a categorical
    axis. Where the table has the linear analysis (``lin_growth``, a sweep with ``linear =
    true``), the linearised loop's boundary ``lin_growth = 0`` is drawn over it, dashed blue. Cells whose most frequent status is ``marginal`` or ``unstable`` are hatched (``..``
    and ``//``); cells without flights are grey. Up to :data:`ANNOTATE_MAX_CELLS` cells per
    panel, each cell shows its percentage.

    Args:
        table: results table with ``status``, ``x`` and ``y`` columns.
        x, y: columns for the axes (a sweep axis, ``seed`` or ``controller``).
        controllers: the laws to show, in this order (default: all, in table order).
        bins: bins of a numeric axis with more than :data:`MAX_LEVELS` distinct values.

    Returns:
        The figure, with ``fig.grids`` and ``fig.dominant`` (panel -> DataFrame, see
        :func:`stability_fraction` and :func:`dominant_status`; the panel of a map with
        ``controller`` as an axis is ``"all"``) and ``fig.colorbars``.
    """
    if x == y:
        raise ConfigError(f"y {y!r}: must differ from x")
    require_column(table, "status", "status")
    panels = _panels(table, x, y, controllers)
    shown = pd.concat([rows for _, rows in panels])
    ax_x, ax_y = _Axis(shown, x, "x", bins), _Axis(shown, y, "y", bins)
    fig, axes = _new_figure(len(panels))
    norm = mcolors.Normalize(0.0, 1.0)
    fig.grids, fig.dominant = {}, {}
    mesh, contoured, hatched, linear_drawn = None, False, set(), False
    for ax, (name, rows) in zip(axes, panels):
        frac = _cells(rows, ax_x, ax_y, (rows["status"] == "stable").astype(float), "mean")
        dom = _cells(rows, ax_x, ax_y, rows["status"].astype(object), majority)
        fig.grids[name or "all"], fig.dominant[name or "all"] = frac, dom
        mesh = _draw_cells(ax, ax_x, ax_y, frac, cmap, norm, first=ax is axes[0])
        xe, ye = ax_x.edges(), ax_y.edges()
        for i in range(len(ax_y.levels)):
            for j in range(len(ax_x.levels)):
                status = dom.iat[i, j]
                if status in HATCHES:
                    hatched.add(status)
                    ax.add_patch(Rectangle((xe[j], ye[i]), xe[j + 1] - xe[j], ye[i + 1] - ye[i],
                                           fill=False, hatch=HATCHES[status], lw=0,
                                           edgecolor=HATCH_COLOUR))  # fmt: skip
        _annotate(ax, ax_x, ax_y, frac, lambda v: f"{v:.0%}", norm, cmap)
        values = frac.to_numpy(dtype=float)
        if (not ax_x.categorical and not ax_y.categorical and min(values.shape) >= 2
                and np.nanmin(values) < 0.5 < np.nanmax(values)):  # fmt: skip
            ax.contour(ax_x.coords, ax_y.coords, np.ma.masked_invalid(values), levels=[0.5],
                       colors="white", linewidths=2.0, path_effects=_OUTLINE)  # fmt: skip
            contoured = True
        if "lin_growth" in rows and not ax_x.categorical and not ax_y.categorical:
            lin = _cells(rows, ax_x, ax_y, rows["lin_growth"].astype(float), "mean")
            lv = lin.to_numpy(dtype=float)
            fig.linear = getattr(fig, "linear", {})
            fig.linear[name or "all"] = lin
            if min(lv.shape) >= 2 and np.nanmin(lv) < 0.0 < np.nanmax(lv):
                ax.contour(ax_x.coords, ax_y.coords, np.ma.masked_invalid(lv), levels=[0.0],
                           colors=LINEAR_COLOUR, linewidths=1.8, linestyles="--")  # fmt: skip
                linear_drawn = True
        n = rows.groupby([ax_y.values.loc[rows.index], ax_x.values.loc[rows.index]]).size()
        per = f"{n.min()}" if len(n) and n.min() == n.max() else (f"{n.min()}-{n.max()}" if len(n) else "0")
        ax.set_title(f"{name + ': ' if name else ''}{per} flights per cell", fontsize=10)
    cb = fig.colorbar(mesh, ax=axes, label="fraction of seeds stable", shrink=0.9)
    fig.colorbars = [cb]
    handles = []
    if contoured:
        handles.append(Line2D([], [], color="white", lw=2, path_effects=_OUTLINE, label="50 % stable"))
    if linear_drawn:
        handles.append(Line2D([], [], color=LINEAR_COLOUR, lw=1.8, ls="--",
                              label="linear boundary (lin_growth = 0)"))  # fmt: skip
    handles += [Patch(facecolor="white", edgecolor=HATCH_COLOUR, hatch=HATCHES[s], label=f"mostly {s}")
                for s in HATCHES if s in hatched]  # fmt: skip
    if handles:
        fig.legend(handles=handles, loc="outside lower center", ncols=3, fontsize=8, frameon=False)
    if title:
        fig.suptitle(title)
    return fig


def rms_map(table: pd.DataFrame, x: str, y: str, metric: str = "rms_phi", stat: str = "median",
            controllers: Iterable[str] | None = None, *, statuses: Sequence[str] = ("stable",),
            log: bool | None = None, bins: int = 8, cmap: str = "magma_r",
            title: str | None = None) -> Figure:  # fmt: skip
    """Heat map of ``stat`` (median or p95, also mean or max) of ``metric`` over the seeds.

    Only flights whose status is in ``statuses`` count (default: stable; the errors of a diverged
    flight are accumulated only until it diverged); a cell with none is grey. Panels (one per
    controller) share one colour scale, logarithmic when ``log`` or, by default, when the values
    span more than a factor of 20.

    Returns:
        The figure, with ``fig.grids`` (panel -> :func:`cell_statistic` of the counted flights)
        and ``fig.colorbars``.
    """
    if stat not in STATS:
        raise ConfigError(f"stat {stat!r}: allowed: {', '.join(STATS)}")
    require_column(table, metric, "metric", metric_columns(table))
    if x == y:
        raise ConfigError(f"y {y!r}: must differ from x")
    _check_statuses(statuses)
    panels = _panels(table, x, y, controllers)
    shown = pd.concat([rows for _, rows in panels])
    ax_x, ax_y = _Axis(shown, x, "x", bins), _Axis(shown, y, "y", bins)
    grids = {}
    for name, rows in panels:
        rows = rows[rows["status"].isin(statuses)]
        grids[name or "all"] = _cells(rows, ax_x, ax_y, rows[metric].astype(float), STATS[stat])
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
    fig, axes = _new_figure(len(panels))
    mesh = None
    for ax, (name, _) in zip(axes, panels):
        grid = grids[name or "all"]
        mesh = _draw_cells(ax, ax_x, ax_y, grid, cmap, norm, first=ax is axes[0])
        _annotate(ax, ax_x, ax_y, grid, lambda v: f"{v:.2g}", norm, cmap)
        ax.set_title(name or "", fontsize=10)
    which = ", ".join(statuses)
    cb = fig.colorbar(mesh, ax=axes, label=f"{stat} of {label(metric)}", shrink=0.9)
    fig.colorbars = [cb]
    fig.grids = grids
    fig.text(0.5, 0.0, f"{stat} over the {which} flights of each cell; grey: none", ha="center",
             va="bottom", fontsize=8)  # fmt: skip
    fig.get_layout_engine().set(rect=(0, 0.04, 1, 0.96))
    if title:
        fig.suptitle(title)
    return fig


# --------------------------------------------------------------------------------------------
# Distributions


def _groups(table: pd.DataFrame, by: str) -> list:
    require_column(table, by, "by", axis_columns(table))
    col = table[by]
    if pd.api.types.is_numeric_dtype(col) and not pd.api.types.is_bool_dtype(col):
        return sorted(pd.unique(col.dropna()))
    return list(pd.unique(col.dropna()))


def rms_distribution(table: pd.DataFrame, metric: str = "rms_phi", by: str = "controller",
                     kind: str = "violin", *, statuses: Sequence[str] = ("stable",),
                     log: bool | None = None, title: str | None = None) -> Figure:  # fmt: skip
    """Distribution of ``metric`` over the stable flights of each group of ``by``.

    ``kind`` is ``violin`` (one violin per group, median marked) or ``ecdf`` (one empirical CDF
    per group). Flights whose status is not in ``statuses`` (default: all but stable) are left
    out; how many, per group and in all, is written on the figure (in the tick labels or legend
    and in a note at the bottom). The value axis is logarithmic when ``log`` or, by default, when
    the 95th percentile exceeds 30 times the 5th.

    Returns:
        The figure, with ``fig.included`` and ``fig.excluded`` (group -> number of flights).
    """
    if kind not in ("violin", "ecdf"):
        raise ConfigError(f"kind {kind!r}: allowed: violin, ecdf")
    require_column(table, metric, "metric", metric_columns(table))
    _check_statuses(statuses)
    groups = _groups(table, by)
    keep = table["status"].isin(statuses)
    data, included, excluded = {}, {}, {}
    for g in groups:
        rows = table[table[by] == g]
        v = rows.loc[keep.loc[rows.index], metric].to_numpy(dtype=float)
        data[g] = v[np.isfinite(v)]
        included[g] = int(len(data[g]))
        excluded[g] = int(len(rows) - len(data[g]))
    pooled = np.concatenate(list(data.values())) if data else np.array([])
    if log is None:
        log = bool(len(pooled) and pooled.min() > 0
                   and np.percentile(pooled, 95) > 30 * np.percentile(pooled, 5))  # fmt: skip
    if log and len(pooled) and not pooled.min() > 0:
        log = False
    fig = Figure(figsize=(max(5.0, 1.3 * len(groups) + 2.0), 4.2), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    names = [f"{g:.3g}" if isinstance(g, float) else str(g) for g in groups]
    if kind == "violin":
        pos = np.arange(len(groups), dtype=float)
        filled = [i for i, g in enumerate(groups) if included[g] > 1 and np.ptp(data[g]) > 0]
        tr = np.log10 if log else (lambda a: a)
        if filled:
            parts = ax.violinplot([tr(data[groups[i]]) for i in filled], positions=pos[filled],
                                  showmedians=True, showextrema=True, widths=0.8)  # fmt: skip
            del parts
        rng = np.random.default_rng(0)  # fixed jitter: the same figure every time
        for i, g in enumerate(groups):
            if included[g] and (included[g] <= MAX_POINTS or i not in filled):
                jitter = rng.uniform(-0.12, 0.12, included[g]) if i in filled else 0.0
                ax.plot(pos[i] + jitter, tr(data[g]), "o", color="0.2", ms=2.5, alpha=0.5, lw=0)
            if not included[g]:
                ax.text(pos[i], 0.5, "no stable\nflights" if tuple(statuses) == ("stable",) else "none",
                        transform=ax.get_xaxis_transform(), ha="center", fontsize=8)  # fmt: skip
        ticks = [f"{n}\nn = {included[g]}\n({excluded[g]} excluded)" for n, g in zip(names, groups)]
        ax.set_xticks(pos, ticks)
        ax.set_xlabel(label(by))
        ax.set_ylabel(label(metric))
        if log:
            ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{10 ** v:.3g}"))
            ax.set_ylabel(label(metric) + " (log scale)")
    else:
        for i, (n, g) in enumerate(zip(names, groups)):
            text = f"{n}: n = {included[g]}, {excluded[g]} excluded"
            if included[g]:
                ax.ecdf(data[g], label=text, color=f"C{i % 10}")
            else:
                ax.plot([], [], color=f"C{i % 10}", label=text)
        ax.set_xlabel(label(metric))
        ax.set_ylabel("fraction of flights at or below")
        ax.set_ylim(0, 1.02)
        if log:
            ax.set_xscale("log")
        ax.legend(fontsize=8, title=label(by), title_fontsize=8)
    ax.grid(alpha=0.3)
    total_ex, total = sum(excluded.values()), sum(excluded.values()) + sum(included.values())
    which = " or ".join(statuses)
    fig.text(0.5, 0.0, f"{total_ex} of {total} flights excluded (status not {which})",
             ha="center", va="bottom", fontsize=8)  # fmt: skip
    fig.get_layout_engine().set(rect=(0, 0.04, 1, 0.96))
    fig.included, fig.excluded, fig.colorbars = included, excluded, []
    if title:
        fig.suptitle(title)
    return fig


def status_bars(table: pd.DataFrame, by: str = "controller", *, title: str | None = None) -> Figure:
    """Stacked bars of the fraction of flights per status in each group of ``by``.

    Returns:
        The figure, with ``fig.fractions`` (a DataFrame, groups x statuses).
    """
    groups = _groups(table, by)
    counts = table.groupby(by, sort=False)["status"].value_counts().unstack(fill_value=0)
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
    fig.legend(loc="outside right upper", fontsize=8)
    fig.fractions, fig.colorbars = frac, []
    if title:
        fig.suptitle(title)
    return fig


# --------------------------------------------------------------------------------------------
# Time series


def _parse_flight(item) -> tuple[str, int]:
    if isinstance(item, str):
        law, sep, fid = item.partition(":")
        if not sep or not fid.strip().isdigit():
            raise ConfigError(f"flight {item!r}: allowed: LAW:ID, e.g. pid:3")
        return law.strip(), int(fid)
    law, fid = item
    return str(law), int(fid)


def trace_flights(
    results_dir: str | Path, flights: Sequence, trace_every: int = 4
) -> dict[str, pd.DataFrame]:
    """Re-simulate flights of a sweep with a trace: label -> trace DataFrame.

    Sweeps store no traces; each flight is rebuilt from the manifest
    (:func:`mfsmc_jax.sweep.flight_setup`: its parameters, axis values and noise key) and flown
    again with ``trace_every`` (control ticks per trace row). ``flights`` holds
    ``(controller, flight_id)`` pairs or ``"law:id"`` strings. The label is ``"law #id"``, with
    the flight's status from the results table when there is one.
    """
    import jax

    from mfsmc_jax import results, sweep
    from mfsmc_jax.closed_loop import simulate_jit, trace_columns

    results_dir = Path(results_dir)
    if not (results_dir / "manifest.json").exists():
        raise ConfigError(f"results_dir {str(results_dir)!r}: no manifest.json there; "
                          "allowed: a folder written by run_sweep or mfsmc-jax sweep")  # fmt: skip
    if not flights:
        raise ConfigError("flights = []: allowed: one or more (controller, flight id) pairs")
    sw = sweep.sweep_from_manifest(results.load_manifest(results_dir))
    try:
        table = results.load_results(results_dir)
    except FileNotFoundError:
        table = None
    traces = {}
    for item in flights:
        law, fid = _parse_flight(item)
        params, config, key = sweep.flight_setup(sw, law, fid)
        if trace_every < 1 or trace_every > config.n_ticks:
            raise ConfigError(f"trace_every {trace_every}: allowed 1..{config.n_ticks}")
        out = simulate_jit(params, key, config, trace_every)
        jax.block_until_ready(out)
        name = f"{law} #{fid}"
        if table is not None:
            row = table[(table["controller"] == law) & (table["flight"] == fid)]
            if len(row):
                axes = ", ".join(f"{a.path}={row[a.path].iloc[0]:.3g}" for a in sw.grid)
                name += f" ({row['status'].iloc[0]}{'; ' + axes if axes else ''})"
        traces[name] = pd.DataFrame({k: np.asarray(v) for k, v in trace_columns(out.trace).items()})
    return traces


def time_series(results_dir: str | Path, flights: Sequence, trace_every: int = 4,
                title: str | None = None) -> Figure:  # fmt: skip
    """True vs desired vs estimated z, phi, theta, psi of re-simulated sweep flights.

    See :func:`trace_flights` for ``flights``; the figure is
    :func:`mfsmc_jax.figures.flight_figure` (the paper's Fig. 1 layout), with ``fig.traces``.
    """
    from mfsmc_jax.figures import flight_figure

    traces = trace_flights(results_dir, flights, trace_every)
    fig = flight_figure(traces, title=title or f"re-simulated flights of {Path(results_dir).name}")
    fig.traces, fig.colorbars = traces, []
    return fig


def save(fig: Figure, path: str | Path, formats: Sequence[str] = ("png",), dpi: int = 150) -> list[Path]:
    """Write ``fig`` as ``path`` with each suffix of ``formats``; returns the files written."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    out = []
    for fmt in formats:
        file = path.with_name(f"{path.name}.{fmt}")
        fig.savefig(file, dpi=dpi)
        out.append(file)
    return out


__all__ = [
    "LABELS",
    "axis_columns",
    "cell_statistic",
    "dominant_status",
    "label",
    "metric_columns",
    "require_column",
    "rms_distribution",
    "rms_map",
    "save",
    "stability_fraction",
    "stability_map",
    "status_bars",
    "time_series",
    "trace_flights",
]
