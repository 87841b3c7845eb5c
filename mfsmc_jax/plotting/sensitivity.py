"""The bar figure of a sensitivity run (``sobol.parquet`` of ``mfsmc-jax sensitivity``).

:func:`sobol_bars` draws one panel per metric, side by side sharing the inputs' axis: for each
uncertain parameter (and the noise, last) a bar of its first-order index ``S1`` and one of its
total index ``ST``, each with its 95% bootstrap interval as an error bar. An index whose interval
is too wide to rank it (``*_resolved`` false: :func:`mfsmc_jax.engine.sensitivity.resolution`) is
not drawn as a bar: a dashed line spans its interval and a label gives the flights that would
resolve it. A metric without indices (NaN: constant over the design, or not finite) keeps an
empty panel that says so. It returns a :class:`SobolBars`: the figure and the table it drew.

:func:`failure_shift_bars` draws the failures' regional sensitivity
(:func:`mfsmc_jax.analysis.regional.failure_shift`): each input's Kolmogorov-Smirnov distance
between its law and its distribution among the failures, with its 95% interval, one panel per
source of failures; an input whose interval reaches 0 is drawn hollow (not shown to drive failure).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pandas as pd

from mfsmc_jax.config import ConfigError
from mfsmc_jax.plotting.common import Plot, label, new_figure

S1_COLOUR, ST_COLOUR = "#92c5de", "#2166ac"
NOISE_LABEL = "noise realisation (the key)"
_COLUMNS = ("parameter", "metric", "S1", "S1_lo", "S1_hi", "ST", "ST_lo", "ST_hi")


@dataclasses.dataclass(frozen=True, eq=False)
class SobolBars(Plot):
    """What :func:`sobol_bars` draws.

    Attributes:
        figure: the figure.
        table: the indices drawn (the rows of the metrics shown, in the given order).
        metrics: the metrics, one panel each, left to right.
    """

    table: pd.DataFrame
    metrics: tuple[str, ...]


def sobol_bars(table: pd.DataFrame, metrics: list[str] | None = None, title: str = "") -> SobolBars:
    """S1 and ST bars with their intervals, one panel per metric (module docstring).

    Args:
        table: a ``sobol.parquet`` table (``parameter, metric, S1, S1_lo, S1_hi, ST, ST_lo,
            ST_hi``).
        metrics: the metrics to show, in order (default: every metric of the table).
        title: figure title (none when empty).
    """
    missing = [c for c in _COLUMNS if c not in table.columns]
    if missing:
        raise ConfigError(
            f"sobol table: no column {missing[0]!r}; allowed: a table with {', '.join(_COLUMNS)}"
        )
    present = list(dict.fromkeys(table["metric"].to_numpy(dtype=object)))
    shown = present if metrics is None else list(metrics)
    for m in shown:
        if m not in present:
            raise ConfigError(f"metric {m!r}: not in the sobol table; allowed: {', '.join(present)}")
    inputs = list(dict.fromkeys(table["parameter"].to_numpy(dtype=object)))
    fig, axes = new_figure(max(1, len(shown)), width=3.2, height=0.9 + 0.45 * len(inputs))
    y = np.arange(len(inputs))
    for ax, m in zip(axes, shown):
        g = table[table["metric"] == m].set_index("parameter").reindex(inputs)
        if np.isnan(g["ST"].to_numpy(dtype=float)).all():
            ax.text(
                0.5,
                0.5,
                "no indices\n(constant or not finite)",
                ha="center",
                va="center",
                transform=ax.transAxes,
            )
        per_row = len(inputs) + 2  # flights per design row: A, B and one AB per input
        for k, (name, colour, dy) in enumerate((("S1", S1_COLOUR, 0.2), ("ST", ST_COLOUR, -0.2))):
            v = g[name].to_numpy(dtype=float)
            lo, hi = g[f"{name}_lo"].to_numpy(dtype=float), g[f"{name}_hi"].to_numpy(dtype=float)
            ok = (
                g[f"{name}_resolved"].to_numpy(dtype=bool)
                if f"{name}_resolved" in g
                else np.ones(len(v), dtype=bool)
            )
            err = np.vstack([np.maximum(v - lo, 0.0), np.maximum(hi - v, 0.0)])
            shown_v = np.where(ok, np.nan_to_num(v), 0.0)
            ax.barh(y + dy, shown_v, height=0.38, color=colour, label=name if k < 2 else None)
            ax.errorbar(
                np.where(ok, v, np.nan),
                y + dy,
                xerr=err,
                fmt="none",
                ecolor="black",
                elinewidth=0.8,
                capsize=2,
            )
            for j in np.flatnonzero(~ok & np.isfinite(v)):
                ax.hlines(y[j] + dy, lo[j], hi[j], colors=colour, linestyles="dashed", lw=1.2)
                need = g[f"{name}_rows_needed"].to_numpy()[j] * per_row
                ax.text(0.02, y[j] + dy, f"{name} unresolved: ~{need:,} flights", fontsize=6, va="center")
        ax.axvline(0.0, color="grey", lw=0.6)
        ends = g[["S1_lo", "ST_lo", "S1_hi", "ST_hi"]].to_numpy(float)
        if "S1_resolved" in g and "ST_resolved" in g:  # an unresolved interval does not set the scale
            ok = g[["S1_resolved", "ST_resolved", "S1_resolved", "ST_resolved"]].to_numpy(dtype=bool)
            ends = np.where(ok, ends, np.nan)
        ends = ends[np.isfinite(ends)]
        ax.set_xlim(
            min(-0.05, float(ends.min(initial=0.0)) - 0.05), max(1.05, float(ends.max(initial=1.0)) + 0.05)
        )
        ax.set_title(label(m) if m != "unstable" else "failure (status unstable)", fontsize=9)
        ax.set_xlabel("Sobol' index")
        ax.grid(True, axis="x", alpha=0.3)
    axes[0].set_yticks(y, [NOISE_LABEL if p == "noise" else label(p) for p in inputs], fontsize=8)
    axes[0].invert_yaxis()
    axes[0].legend(loc="lower right", fontsize=8)
    if title:
        fig.suptitle(title)
    rows = pd.DataFrame(table[table["metric"].isin(shown)]).reset_index(drop=True)
    return SobolBars(fig, rows, tuple(shown))


KS_COLOUR = "#b2182b"


@dataclasses.dataclass(frozen=True, eq=False)
class ShiftBars(Plot):
    """What :func:`failure_shift_bars` draws: the figure and the table drawn."""

    table: pd.DataFrame


def failure_shift_bars(table: pd.DataFrame, title: str = "") -> ShiftBars:
    """Each input's Kolmogorov-Smirnov distance among the failures (module docstring), one panel
    per ``source``; filled when its interval excludes 0 (``drives``), hollow otherwise."""
    sources = list(dict.fromkeys(table["source"].to_numpy(dtype=object)))
    inputs = list(dict.fromkeys(table["parameter"].to_numpy(dtype=object)))
    fig, axes = new_figure(max(1, len(sources)), width=3.4, height=0.9 + 0.45 * len(inputs))
    y = np.arange(len(inputs))
    for ax, src in zip(axes, sources):
        g = table[table["source"] == src].set_index("parameter").reindex(inputs)
        v = g["ks"].to_numpy(dtype=float)
        lo, hi = g["ks_lo"].to_numpy(dtype=float), g["ks_hi"].to_numpy(dtype=float)
        drives = g["drives"].to_numpy(dtype=bool)
        ax.barh(y, np.where(drives, np.nan_to_num(v), 0.0), height=0.5, color=KS_COLOUR)
        ax.barh(y, np.where(drives, 0.0, np.nan_to_num(v)), height=0.5, color="none", edgecolor=KS_COLOUR)
        err = np.vstack([np.maximum(v - lo, 0.0), np.maximum(hi - v, 0.0)])
        ax.errorbar(v, y, xerr=err, fmt="none", ecolor="black", elinewidth=0.8, capsize=2)
        k, m = int(g["failures"].iloc[0]), float(g["m_eff"].iloc[0])
        ax.set_title(f"{src}\n{k} failures (effective {m:.0f})", fontsize=8)
        ax.set_xlim(0.0, 1.0)
        ax.set_xlabel("KS distance: law vs failures")
        ax.grid(True, axis="x", alpha=0.3)
    axes[0].set_yticks(y, [label(p) for p in inputs], fontsize=8)
    axes[0].invert_yaxis()
    if title:
        fig.suptitle(title)
    return ShiftBars(fig, table.reset_index(drop=True))
