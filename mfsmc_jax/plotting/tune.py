"""The convergence figure of a tuning run (``history.parquet`` of ``mfsmc-jax tune``).

:func:`convergence_figure` draws, as the other figures of :mod:`mfsmc_jax.plotting` do (object API,
Agg canvas, no pyplot), two panels against the flights used: the cost (best so far, the
population's mean and minimum of each generation; log scale when every cost is positive), and the
best gains so far in the search's normalised coordinates (0 and 1 are the bounds; a log scale for
gains with positive bounds, as the search uses), so gains of different magnitudes share one axis.
It returns a :class:`ConvergencePlot`: the figure and the history it drew.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np
import pandas as pd
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from mfsmc_jax.analysis.search import Box
from mfsmc_jax.plotting.common import Plot


@dataclasses.dataclass(frozen=True, eq=False)
class ConvergencePlot(Plot):
    """What :func:`convergence_figure` draws.

    Attributes:
        figure: the figure.
        history: the history table drawn (the one given): one row per generation with
            ``flights`` (flights used so far), ``best_cost``, ``pop_mean``, ``pop_min`` and the
            best gains so far, one column per gain path.
    """

    history: pd.DataFrame


def convergence_figure(
    history: pd.DataFrame,
    gains: Sequence[str],
    lo: Sequence[float],
    hi: Sequence[float],
    title: str = "",
) -> ConvergencePlot:
    """Cost and best gains per generation against the flights used (module docstring).

    Args:
        history: the tuning history (:attr:`ConvergencePlot.history`).
        gains: the gain paths tuned, columns of ``history``.
        lo, hi: their bounds, one per gain: the search box
            (:class:`~mfsmc_jax.analysis.search.Box`), whose unit coordinates are drawn.
        title: figure title (none when empty).
    """
    fig = Figure(figsize=(8.0, 6.0), layout="constrained")
    FigureCanvasAgg(fig)
    ax_cost, ax_gain = fig.subplots(2, 1, sharex=True)
    x = history["flights"].to_numpy(dtype=float)
    ax_cost.plot(x, history["best_cost"], "o-", color="#1b7837", label="best so far")
    ax_cost.plot(x, history["pop_mean"], "s--", color="#762a83", alpha=0.8, label="population mean")
    ax_cost.plot(x, history["pop_min"], ".:", color="#2166ac", label="population min")
    costs = history[["best_cost", "pop_mean", "pop_min"]].to_numpy(dtype=float)
    if len(costs) and np.all(costs > 0):
        ax_cost.set_yscale("log")
    ax_cost.set_ylabel("mean cost per flight")
    ax_cost.grid(True, alpha=0.3)
    ax_cost.legend(loc="upper right", fontsize=8)
    box = Box.of(lo, hi)
    if len(history):
        u = box.to_unit(history[list(gains)].to_numpy(dtype=float))
        for j, path in enumerate(gains):
            ax_gain.plot(x, u[:, j], ".-", label=path)
    ax_gain.set_ylim(-0.05, 1.05)
    ax_gain.set_ylabel("best gains, normalised\n(0 = lower bound, 1 = upper)")
    ax_gain.set_xlabel("flights used (tuning effort)")
    ax_gain.grid(True, alpha=0.3)
    if len(gains) <= 12:
        ax_gain.legend(loc="center left", bbox_to_anchor=(1.01, 0.5), fontsize=8)
    if title:
        fig.suptitle(title)
    return ConvergencePlot(fig, history)
