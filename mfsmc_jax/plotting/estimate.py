"""The figures of ``mfsmc-jax estimate``: how the estimate converged, and where the failures lie.

* :func:`convergence_figure`: the estimate against the flights spent, with its 95% interval
  (one point per batch, importance generation or subset run; log scale).
* :func:`failures_figure`: pairwise marginals of the uncertain parameters: below the diagonal
  the flights flown (grey) and those that failed (red); on the diagonal the distribution's density
  (the truncated law, from its quantiles) against the failing flights' histogram, weighted by
  their importance weights where the method has them (the law of the parameters GIVEN failure,
  as far as the flights tell it), both as densities on a y scale. The figure says on its face
  whether the histograms are weighted and their effective sample size
  ``(sum w)^2 / sum w^2`` (Kish's; the number of failing flights when unweighted), and, when that
  is below :data:`FEW_FAILURES`, that the red marks are too few to read as a distribution.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import pandas as pd
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from mfsmc_jax.plotting.common import Plot, label

FAILED = "#d73027"
FLOWN = "#9e9e9e"
FEW_FAILURES = 10  # an effective sample below this: the figure says it shows too few failures


@dataclasses.dataclass(frozen=True, eq=False)
class ConvergencePlot(Plot):
    """``flights``, ``p``, ``ci_low``, ``ci_high``: the points drawn."""

    flights: np.ndarray
    p: np.ndarray
    ci_low: np.ndarray
    ci_high: np.ndarray


def convergence_figure(history: Sequence[Mapping[str, float]], title: str = "") -> ConvergencePlot:
    """The estimate and its 95% interval against the flights spent (``history`` rows of
    :class:`mfsmc_jax.analysis.rare.Estimate`; rows without an estimate, e.g. importance
    sampling's adaptation, are left out)."""
    h = pd.DataFrame(list(history), columns=["flights", "p", "ci_low", "ci_high", "cov"])
    keep = np.isfinite(np.asarray(h["p"], dtype=float))
    fig = Figure(figsize=(6.0, 3.8), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    x, p = np.asarray(h["flights"], dtype=float)[keep], np.asarray(h["p"], dtype=float)[keep]
    lo, hi = np.asarray(h["ci_low"], dtype=float)[keep], np.asarray(h["ci_high"], dtype=float)[keep]
    if len(x):
        floor = max(float(np.min(p[p > 0])) / 100, 1e-12) if (p > 0).any() else 1e-12
        ax.fill_between(x, np.maximum(lo, floor), hi, color="#4575b4", alpha=0.25, label="95% interval")
        ax.plot(x, np.where(p > 0, p, np.nan), "o-", color="#4575b4", label="estimate")
        ax.set_yscale("log")
    ax.set_xlabel("flights spent")
    ax.set_ylabel("P(failure)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    if title:
        ax.set_title(title, fontsize=10)
    return ConvergencePlot(fig, x, p, lo, hi)


@dataclasses.dataclass(frozen=True, eq=False)
class FailuresPlot(Plot):
    """``paths``: the parameters drawn; ``failed``: how many failing flights are shown; ``ess``:
    the effective sample size of their histograms (``failed`` when unweighted, 0 when none);
    ``weighted``: whether the histograms carry importance weights; ``note``: what the figure says
    of them under its title."""

    paths: tuple[str, ...]
    failed: int
    ess: float = 0.0
    weighted: bool = False
    note: str = ""


def failures_figure(
    flights: pd.DataFrame, axes: Sequence[Any], title: str = "", most: int = 4000
) -> FailuresPlot:
    """Pairwise marginals of the parameters of ``axes`` (random axes,
    :class:`mfsmc_jax.config.sweep.Axis`) over ``flights`` (columns of the paths, ``failed`` and,
    optionally, ``weight`` and ``used``); at most ``most`` grey points (every failing one)."""
    paths = tuple(a.path for a in axes)
    d = len(paths)
    fig = Figure(figsize=(2.4 * d + 1.0, 2.2 * d + 0.6), layout="constrained")
    FigureCanvasAgg(fig)
    grid = fig.subplots(d, d, squeeze=False)
    failed = flights["failed"].to_numpy(bool) if len(flights) else np.zeros(0, bool)
    bad = flights[failed]
    values = {a.path: np.asarray(bad[a.path], dtype=float) for a in axes} if len(bad) else {}
    step = max(1, len(flights) // most)
    shown = flights.iloc[::step]
    w = np.asarray(bad["weight"], dtype=float) if "weight" in bad else np.ones(len(bad))
    w = np.where(np.isfinite(w) & (w > 0), w, 1.0)
    weighted = bool(len(w)) and bool(np.ptp(w) > 0)  # crude's weights are all 1, subset's NaN
    ess = float(w.sum() ** 2 / (w**2).sum()) if len(w) else 0.0
    note = _failures_note(len(bad), ess, weighted)
    grid_u = (np.arange(2000) + 0.5) / 2000
    for i, ai in enumerate(axes):
        for j, aj in enumerate(axes):
            ax = grid[i][j]
            if j > i:
                ax.set_visible(False)
                continue
            if i == j:
                prior = ai.quantile(grid_u)
                lo, hi = float(np.min(prior)), float(np.max(prior))
                if len(bad):
                    lo, hi = min(lo, float(values[ai.path].min())), max(hi, float(values[ai.path].max()))
                bins = np.linspace(lo, hi, 31)
                ax.hist(prior, bins=bins, density=True, color=FLOWN, alpha=0.6, label="distribution")
                if len(bad):
                    ax.hist(
                        bad[ai.path],
                        bins=bins,
                        weights=w,
                        density=True,
                        histtype="step",
                        color=FAILED,
                        lw=1.5,
                        label="failed, weighted" if weighted else "failed",
                    )
                ax.yaxis.tick_right()  # the density's scale, clear of the scatter's labels on the left
                ax.yaxis.set_label_position("right")
                ax.tick_params(axis="y", labelsize=7)
                ax.set_ylabel("density", fontsize=7)
                if i == 0:
                    ax.legend(fontsize=7, loc="best")
            else:
                ax.plot(shown[aj.path], shown[ai.path], ".", ms=1.5, color=FLOWN, alpha=0.4)
                ax.plot(bad[aj.path], bad[ai.path], ".", ms=3, color=FAILED)
            if i == d - 1:
                ax.set_xlabel(label(aj.path), fontsize=8)
            if j == 0 and i != j:
                ax.set_ylabel(label(ai.path), fontsize=8)
    few = ess < FEW_FAILURES
    fig.suptitle(f"{title}\n{note}" if title else note, fontsize=9, color=FAILED if few else "black")
    return FailuresPlot(fig, paths, int(len(bad)), ess, weighted, note)


def _failures_note(failed: int, ess: float, weighted: bool) -> str:
    """What the failures figure says of its red marks (the module docstring)."""
    if failed == 0:
        return "no failing flight: nothing in red"
    flights = f"{failed} failing flight{'s' if failed != 1 else ''}"
    if weighted:
        text = f"{flights}; red histograms importance-weighted, effective sample size {ess:.1f}"
    else:
        text = f"{flights}; red histograms unweighted"
    if ess < FEW_FAILURES:
        text += f"\nfewer than {FEW_FAILURES} effective failures: single flights, not a distribution"
    return text
