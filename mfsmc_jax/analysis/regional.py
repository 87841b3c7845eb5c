"""Which inputs drive failure, read from the failures themselves (regional sensitivity, Monte
Carlo filtering): each input's distribution among the failing flights against its law.

Each input ``X_i`` has a continuous law with CDF ``F_i``, so ``U_i = F_i(X_i)`` is uniform on
``(0, 1)`` over the distribution. Among the failures, ``U_i`` has the CDF ``G_i``, the law of
``X_i`` given failure. An input that does not drive failure has ``G_i(u) = u``; its
Kolmogorov-Smirnov distance

    D_i = sup_u |G_i(u) - u|

is 0, and 1 for an input whose failures all lie beyond any quantile of its law. ``D_i`` is
estimated by the empirical (or importance-weighted) CDF of ``U_i`` over the failures, ``G^_i``:
``D^_i = sup_u |G^_i(u) - u|``. With ``m`` independent failures the Dvoretzky-Kiefer-Wolfowitz
inequality with Massart's constant gives ``P(sup |G^_i - G_i| > eps) <= 2 exp(-2 m eps^2)``, so
with ``eps = sqrt(ln(2 / alpha) / (2 m))`` the interval ``[max(D^ - eps, 0), min(D^ + eps, 1)]``
holds ``D_i`` with probability at least ``1 - alpha`` (the triangle inequality), whatever
``G_i``: a conservative, distribution-free 95% interval. An input **drives failure** when the
interval excludes 0 (``D^ > eps``: the one-sample KS test rejects ``G_i = u`` at level
``alpha``). For failures weighted by importance sampling (``w = phi / q`` of the draws the
estimate rests on), ``G^_i`` is the weighted CDF and ``m`` the weights' effective number
``(sum w)^2 / sum w^2`` (Kish), an approximation where the weights are uneven.

Beside ``D``: where in its law the failures sit, the weighted median of ``U_i`` among them
(0.5: no shift; 0.05: the failures lie in the input's lowest 5 %), and the weighted mean of
``Phi^-1(U_i)``, the failures' mean in standard-normal units (the direction of the design
point). And the failures that would resolve an unresolved ``D^`` (``D^ <= eps``): the ``m``
with ``eps(m) = D^ / 2``, ``2 ln(2 / alpha) / D^2`` (enough to exclude 0 if the distance is
real and about ``D^``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import pandas as pd
from scipy.special import ndtri

REGIONAL_COLUMNS = (
    "parameter",
    "failures",
    "m_eff",
    "ks",
    "ks_lo",
    "ks_hi",
    "drives",
    "u_median",
    "z_mean",
    "failures_needed",
)
ALPHA = 0.05


def dkw_eps(m: float, alpha: float = ALPHA) -> float:
    """``sqrt(ln(2 / alpha) / (2 m))``: the DKW band of an empirical CDF of ``m`` draws (inf at 0)."""
    return math.sqrt(math.log(2.0 / alpha) / (2.0 * m)) if m > 0 else math.inf


def ks_to_uniform(u: np.ndarray, w: np.ndarray | None = None) -> float:
    """``sup_u |G^(u) - u|`` of the (weighted) empirical CDF ``G^`` of ``u`` in ``(0, 1)``,
    taken on both sides of every jump."""
    u = np.asarray(u, dtype=np.float64)
    if u.size == 0:
        return math.nan
    w = np.ones_like(u) if w is None else np.asarray(w, dtype=np.float64)
    order = np.argsort(u, kind="stable")
    u, w = u[order], w[order]
    after = np.cumsum(w) / np.sum(w)
    before = after - w / np.sum(w)
    return float(max(np.max(after - u), np.max(u - before), 0.0))


def _weighted_median(u: np.ndarray, w: np.ndarray) -> float:
    order = np.argsort(u, kind="stable")
    c = np.cumsum(w[order]) / np.sum(w)
    return float(u[order][np.searchsorted(c, 0.5)])


def failure_shift(
    u: np.ndarray,
    failed: np.ndarray,
    names: Sequence[str],
    weights: np.ndarray | None = None,
    alpha: float = ALPHA,
) -> pd.DataFrame:
    """The regional sensitivity of each input (module docstring), one row per input
    (:data:`REGIONAL_COLUMNS`).

    Args:
        u: ``(N, d)``, each draw's inputs through their laws' CDFs, in ``(0, 1)``.
        failed: ``(N,)`` bool, the draws that failed.
        names: the ``d`` inputs' names.
        weights: ``(N,)`` importance weights of the draws (None: all 1, draws of the law).
        alpha: 1 - the intervals' confidence.
    """
    u = np.asarray(u, dtype=np.float64)
    failed = np.asarray(failed, dtype=bool)
    w = np.ones(len(failed)) if weights is None else np.asarray(weights, dtype=np.float64)
    if u.ndim != 2 or u.shape != (len(failed), len(names)) or w.shape != failed.shape:
        raise ValueError(f"u {u.shape}, failed {failed.shape}, weights {w.shape}: shapes disagree")
    wf, uf = w[failed], u[failed]
    k = int(failed.sum())
    m = float(wf.sum() ** 2 / np.sum(wf * wf)) if k and np.sum(wf) > 0 else 0.0
    eps = dkw_eps(m, alpha)
    rows = []
    for j, name in enumerate(names):
        if k == 0:
            d = med = zm = math.nan
        else:
            d = ks_to_uniform(uf[:, j], wf)
            med = _weighted_median(uf[:, j], wf)
            zm = float(np.sum(wf * ndtri(uf[:, j])) / np.sum(wf))
        lo = max(d - eps, 0.0) if k else 0.0
        hi = min(d + eps, 1.0) if k else 1.0
        drives = bool(k and lo > 0.0)
        need = (
            0.0
            if drives
            else (float(math.ceil(2.0 * math.log(2.0 / alpha) / d**2)) if k and d > 0 else math.nan)
        )
        rows.append((name, k, m, d, lo, hi, drives, med, zm, need))
    return pd.DataFrame(rows, columns=list(REGIONAL_COLUMNS))
