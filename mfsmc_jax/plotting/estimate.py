"""The figures of ``mfsmc-jax estimate``: how the estimate converged, and where the failures lie.

* :func:`convergence_figure`: what the method did: the estimate against the flights spent,
  with its 95% interval (crude and importance: one point per batch; importance also its
  cross-entropy levels), or subset simulation's level thresholds and products of level
  probabilities per run; "not trustworthy: <reasons>" on its face when so.
* :func:`failures_figure`: pairwise marginals of the uncertain parameters: below the diagonal
  the flights flown (grey) and those that failed (red); on the diagonal the distribution's density
  (the truncated law, from its quantiles) against the failing flights' histogram, weighted by
  their importance weights where the method has them (the law of the parameters GIVEN failure,
  as far as the flights tell it).
"""

from __future__ import annotations

import dataclasses
import textwrap
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import pandas as pd
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from mfsmc_jax.plotting.common import Plot, label

FAILED = "#d73027"
FLOWN = "#9e9e9e"


@dataclasses.dataclass(frozen=True, eq=False)
class ConvergencePlot(Plot):
    """``flights``, ``p``, ``ci_low``, ``ci_high``: the estimate's points drawn (crude and
    importance: one per batch); ``levels``: the level thresholds drawn, one array per subset run
    (importance: one array, its cross-entropy generations' levels); ``level_p``: subset's
    products ``P_1 ... P_l`` per run; ``verdict``: the text on the figure's face, ``""`` for a
    result to trust, else ``"not trustworthy: ..."``."""

    flights: np.ndarray
    p: np.ndarray
    ci_low: np.ndarray
    ci_high: np.ndarray
    levels: tuple[np.ndarray, ...] = ()
    level_p: tuple[np.ndarray, ...] = ()
    verdict: str = ""


def verdict_text(reasons: Sequence[str], width: int = 95) -> str:
    """``"not trustworthy: <reason>; <reason>"`` (each reason up to its first colon), wrapped;
    ``""`` without reasons."""
    if not reasons:
        return ""
    short = "; ".join(r.split(": ")[0] for r in reasons)
    return textwrap.fill(f"not trustworthy: {short}", width)


def convergence_figure(
    history: Sequence[Mapping[str, float]],
    title: str = "",
    *,
    method: str = "",
    info: Mapping[str, Any] | None = None,
    reasons: Sequence[str] = (),
) -> ConvergencePlot:
    """What the method did. Crude and importance: the estimate and its 95% interval against
    the flights spent (``history`` rows of :class:`mfsmc_jax.analysis.rare.Estimate`; rows
    without an estimate, e.g. importance sampling's adaptation, are left out), and for
    importance a second panel with the cross-entropy generations' levels against the failure's
    (``info["levels"]``). Subset (``info["level_table"]``): per run, each level's threshold
    against the failure's, and the product of the level probabilities ``P_1 ... P_l`` with the
    estimate's interval (or the upper bound, when the failure level was not reached). With
    ``reasons``, "not trustworthy: ..." on the figure's face."""
    info = dict(info or {})
    h = pd.DataFrame(list(history), columns=["flights", "p", "ci_low", "ci_high", "cov"])
    keep = np.isfinite(np.asarray(h["p"], dtype=float))
    x, p = np.asarray(h["flights"], dtype=float)[keep], np.asarray(h["p"], dtype=float)[keep]
    lo, hi = np.asarray(h["ci_low"], dtype=float)[keep], np.asarray(h["ci_high"], dtype=float)[keep]
    table = info.get("level_table") if method == "subset" else None
    ce = list(info.get("levels", [])) if method == "importance" else []
    two = bool(table) or bool(ce)
    fig = Figure(figsize=(10.0 if two else 6.0, 4.2), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, 2 if two else 1, squeeze=False)[0]
    levels: list[np.ndarray] = []
    level_p: list[np.ndarray] = []
    if table:
        ax_b, ax_p = axes
        for r, run in enumerate(table):
            b = np.array([lv["threshold"] for lv in run], dtype=float)
            P = np.cumprod([lv["P"] for lv in run])
            lv_x = np.arange(1, len(b) + 1)
            levels.append(b)
            level_p.append(P)
            style = {"marker": "o", "ms": 4, "label": f"run {r + 1}"}
            ax_b.plot(lv_x, b, **style)
            ax_p.plot(lv_x, P, **style)
            stalled = [i for i, lv in enumerate(run) if lv.get("stalled")]
            if stalled:
                ax_b.plot(lv_x[stalled], b[stalled], "x", color=FAILED, ms=10, mew=2, label="stalled")
        ax_b.axhline(1.0, color=FAILED, ls="--", lw=1, label="failure (score 1)")
        ax_b.set_xlabel("level")
        ax_b.set_ylabel("threshold (score)")
        ax_b.set_title("level thresholds", fontsize=9)
        ax_p.set_yscale("log")
        ax_p.set_xlabel("level")
        ax_p.set_ylabel("P_1 ... P_l")
        final_p = info.get("upper_bound") if "upper_bound" in info else (p[-1] if len(p) else None)
        if final_p is not None and final_p > 0 and len(h):
            last = h.iloc[-1]
            what = "upper bound (not reached)" if "upper_bound" in info else "estimate (mean of runs)"
            ax_p.axhline(final_p, color="#4575b4", lw=1.5, label=what)
            top = float(last["ci_high"])
            bottom = float(last["ci_low"]) if float(last["ci_low"]) > 0 else final_p / 100
            ax_p.axhspan(bottom, top, color="#4575b4", alpha=0.2, label="95% interval")
        ax_p.set_title("product of the level probabilities", fontsize=9)
        for ax in axes:
            ax.xaxis.set_major_locator(MaxNLocator(integer=True))
            ax.grid(True, which="both", alpha=0.3)
            ax.legend(loc="best", fontsize=7)
    else:
        ax = axes[0]
        if len(x):
            floor = max(float(np.min(p[p > 0])) / 100, 1e-12) if (p > 0).any() else 1e-12
            ax.fill_between(x, np.maximum(lo, floor), hi, color="#4575b4", alpha=0.25, label="95% interval")
            pos = p > 0
            err = [np.where(pos, p - np.maximum(lo, floor), 0.0), np.where(pos, hi - p, 0.0)]
            ax.errorbar(
                x, np.where(pos, p, np.nan), yerr=err, fmt="o-", color="#4575b4", capsize=3, label="estimate"
            )
            ax.set_yscale("log")
        ax.set_xlabel("flights spent")
        ax.set_ylabel("P(failure)")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(loc="best", fontsize=8)
        if ce:
            ax_l = axes[1]
            lv = np.array(ce, dtype=float)
            levels.append(lv)
            ax_l.plot(np.arange(1, len(lv) + 1), lv, "o-", color="#4575b4", label="elite level")
            ax_l.axhline(1.0, color=FAILED, ls="--", lw=1, label="failure (score 1)")
            ax_l.xaxis.set_major_locator(MaxNLocator(integer=True))
            ax_l.set_xlabel("cross-entropy generation")
            ax_l.set_ylabel("level (score)")
            ax_l.set_title("adaptation", fontsize=9)
            ax_l.grid(True, alpha=0.3)
            ax_l.legend(loc="best", fontsize=7)
    verdict = verdict_text(reasons)
    if title or verdict:
        head = title + ("\n" if title and verdict else "")
        fig.suptitle(head + verdict, fontsize=9, color=FAILED if verdict else "black")
    return ConvergencePlot(fig, x, p, lo, hi, tuple(levels), tuple(level_p), verdict)


@dataclasses.dataclass(frozen=True, eq=False)
class FailuresPlot(Plot):
    """``paths``: the parameters drawn; ``failed``: how many failing flights are shown."""

    paths: tuple[str, ...]
    failed: int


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
                        label="failed",
                    )
                ax.set_yticks([])
                if i == 0:
                    ax.legend(fontsize=7, loc="best")
            else:
                ax.plot(shown[aj.path], shown[ai.path], ".", ms=1.5, color=FLOWN, alpha=0.4)
                ax.plot(bad[aj.path], bad[ai.path], ".", ms=3, color=FAILED)
            if i == d - 1:
                ax.set_xlabel(label(aj.path), fontsize=8)
            if j == 0 and i != j:
                ax.set_ylabel(label(ai.path), fontsize=8)
    if title:
        fig.suptitle(title, fontsize=10)
    return FailuresPlot(fig, paths, int(len(bad)))
