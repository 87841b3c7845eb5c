"""Does the event's score lead to its failures? A measured check of the score's quality, read
from an estimate's own flights (issue 32: "a poor score").

The samplers that follow the score select, level after level, the top ``rho`` of their flights
by it (the cross-entropy levels of ``importance`` and of ``mixture``'s adaptation, by the score
and by its smoothed trend over ``z``; subset simulation's levels). That leads to the failures
only where the score's level sets nest toward the event: where its upper tail rises toward the
parameter points that fail. A score whose upper tail is made of terms that never fail (a
noise-level drift, an extrapolated time to a limit) ranks the failing points anywhere.

**The measure.** Fit the score's trend over the parameters, ``s~(z)``: the least-squares
quadratic of :func:`mfsmc_jax.analysis.rare.smoothed_scores` (the trend the samplers' smoothed
elites follow, an estimate of a point's mean score over the noise) over the flights that did
NOT fail: the levels below the event, which are what leads a sampler to it before it has seen a
failure (a fit that included the failures would rise toward them whatever the score). Then

    share = sum_{i failed, s~(z_i) >= t} w_i / sum_{i failed} w_i,

the share of the failure probability whose parameter points lie in the top ``rho`` of the trend
under the parameters' law, with ``t`` the ``w``-weighted ``1 - rho`` quantile of ``s~`` over
every flight (a self-normalised estimate of the quantile under the law) and ``w_i = phi / q`` the
flights' importance weights (1 for prior draws; subset simulation's chains carry none, so only
its first level, prior draws, is read). A trend flat in ``z`` gives a share near ``rho``; a score
whose level sets nest toward every failure region, near 1.

**The rule** (fixed before it was computed on any case): the score is *poor* when fewer than
half of the failure probability lies in the trend's top ``rho`` (``share < 0.5``, midway between
a flat trend's ``rho = 0.1`` and a nesting score's 1), judged where at least ``MIN_FAILURES``
(10) failures are behind it. It is a reason not to trust the estimate of a method that followed
the score to the failures (``importance``, ``subset``, ``mixture``'s importance sampling; not
crude Monte Carlo, whose estimate does not use the score): the failure regions it found were
found against the score, by the defensive and wide shares or by chance, so regions it did not
find cannot be ruled out.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

from mfsmc_jax.analysis.rare import MIN_FAILURES, smoothed_scores

POOR_SHARE = 0.5  # the rule above, fixed before any case was measured
TOP = 0.1  # rho: the samplers' elite fraction (the ``rho`` setting's default)


def _weighted_quantile(x: np.ndarray, w: np.ndarray, q: float) -> float:
    """The smallest ``x_i`` with at least a share ``q`` of the total weight at or below it."""
    order = np.argsort(x, kind="stable")
    cum = np.cumsum(w[order])
    return float(x[order][np.searchsorted(cum, q * cum[-1], side="left")])


def score_share(flights: pd.DataFrame, d: int, top: float = TOP) -> dict[str, Any]:
    """The measure above from an estimate's flights (``z0 .. z{d-1}``, ``score``, ``failed``,
    ``weight``; subset's ``level``): ``{"share", "failures", "top", "poor", "judged"}``
    (``share`` None, ``judged`` false where fewer than ``MIN_FAILURES`` failures were flown)."""
    z = flights[[f"z{j}" for j in range(d)]].to_numpy(dtype=float)
    score = flights["score"].to_numpy(dtype=float)
    failed = flights["failed"].to_numpy(dtype=bool)
    w = flights["weight"].to_numpy(dtype=float)
    if "level" in flights and np.isnan(w).all():  # subset: its prior draws only
        w = np.where(flights["level"].to_numpy() == 0, 1.0, np.nan)
    keep = np.isfinite(w)
    z, score, failed, w = z[keep], score[keep], failed[keep], w[keep]
    k = int(failed.sum())
    out: dict[str, Any] = {"share": None, "failures": k, "top": top, "poor": False, "judged": False}
    if k < MIN_FAILURES:
        return out
    held = ~failed
    if held.sum() <= (d + 1) * (d + 2) // 2:
        return out
    trend = smoothed_scores(z[held], score[held], z)
    t = _weighted_quantile(trend, w, 1.0 - top)
    share = float(np.sum(w[failed & (trend >= t)]) / np.sum(w[failed]))
    out.update(share=share, poor=share < POOR_SHARE, judged=True)
    return out


def poor_score_reason(check: dict[str, Any]) -> str | None:
    """The reason not to trust an estimate that followed a poor score, or None."""
    if not check["poor"]:
        return None
    return (
        f"a poor score: only {100 * check['share']:.0f}% of the failure probability lies in the top "
        f"{100 * check['top']:.0f}% of the score's trend over the parameters (a score that leads to "
        "the failures puts nearly all of it there), so failure regions the levels did not lead to "
        "cannot be ruled out"
    )
