"""The report's statistics: estimates with 95% intervals (numbers only, no Markdown).

* A mean is given with the half-width of its 95% confidence interval over the flights (Student
  t with n - 1 degrees of freedom): ``mean`` and ``±`` (:func:`mean_ci`). The flights of a grid
  point differ only in their noise seed (and in any random axis).
* Paired differences (the two MFSMC laws, claim (b)) are per flight id: flight i of every law of a
  sweep flies the same noise (:mod:`mfsmc_jax.engine.sweep`); the claim takes :func:`mean_ci` of the
  per-flight differences.
* Differences between grid points are unpaired (Welch t interval, :func:`welch_ci`).
* A fraction is given as k/n with its 95% Wilson interval
  (:func:`mfsmc_jax.analysis.stability.wilson`).
* Ratios of mean RMS errors (claim (f)) get a 95% percentile bootstrap interval over paired flight
  ids (:func:`ratio_ci`: 2000 resamples, fixed seed, so the report is reproducible).
* The stability class of a flight is the ``status`` column of the results (stable, marginal,
  unstable; thresholds in the sweep's ``[sweep.classify]``, see :class:`mfsmc_jax.engine.sweep.Classify`).
  The class of a grid point is :func:`mfsmc_jax.analysis.stability.group_class` (stable when more
  than half its seeds are stable, else the class more than half have, else mixed), shown with the
  Wilson interval of the stable fraction; a check that a grid point "is mostly X" needs the Wilson
  lower bound of X's fraction above 0.5 (:meth:`~mfsmc_jax.analysis.stability.GroupStability.surely`).
* RMS and final-error statistics use the flights that did not diverge
  (:func:`mfsmc_jax.analysis.stability.rms_population`, the package's one RMS population; a
  diverged flight's metrics stop at its divergence); the number left out is shown.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from mfsmc_jax.analysis.stability import wilson  # noqa: F401 - the one Wilson interval, re-exported

BOOTSTRAP = 2000
BOOTSTRAP_SEED = 0


@dataclasses.dataclass(frozen=True)
class Est:
    mean: float
    half: float  # half-width of the 95% CI (nan for n < 2)
    n: int

    @property
    def lo(self) -> float:
        return self.mean - self.half

    @property
    def hi(self) -> float:
        return self.mean + self.half

    def excludes_zero(self) -> bool:
        return bool(np.isfinite(self.half) and abs(self.mean) > self.half)


def _t95(dof: float) -> float:
    from scipy import stats

    return float(stats.t.ppf(0.975, dof))


def mean_ci(x) -> Est:
    """Mean and the half-width of its 95% Student t interval."""
    x = np.asarray(x, dtype=np.float64)
    x = x[np.isfinite(x)]
    n = x.size
    if n == 0:
        return Est(math.nan, math.nan, 0)
    if n == 1:
        return Est(float(x[0]), math.nan, 1)
    return Est(float(x.mean()), _t95(n - 1) * float(x.std(ddof=1)) / math.sqrt(n), n)


def welch_ci(a, b) -> Est:
    """mean(a) - mean(b) with a 95% Welch interval."""
    a, b = (np.asarray(v, dtype=np.float64) for v in (a, b))
    a, b = a[np.isfinite(a)], b[np.isfinite(b)]
    if a.size < 2 or b.size < 2:
        d = a.mean() - b.mean() if a.size and b.size else math.nan
        return Est(float(d), math.nan, int(min(a.size, b.size)))
    va, vb = a.var(ddof=1) / a.size, b.var(ddof=1) / b.size
    se = math.sqrt(va + vb)
    if se == 0:
        return Est(float(a.mean() - b.mean()), 0.0, int(min(a.size, b.size)))
    dof = (va + vb) ** 2 / (va**2 / (a.size - 1) + vb**2 / (b.size - 1))
    return Est(float(a.mean() - b.mean()), _t95(dof) * se, int(min(a.size, b.size)))


def ratio_ci(num, den) -> tuple[float, float, float]:
    """mean(num) / mean(den) and its 95% percentile bootstrap interval (paired rows)."""
    num, den = np.asarray(num, np.float64), np.asarray(den, np.float64)
    n = num.size
    if n == 0:
        return (math.nan, math.nan, math.nan)
    ratio = float(num.mean() / den.mean())
    if n == 1:
        return (ratio, math.nan, math.nan)
    rng = np.random.default_rng(BOOTSTRAP_SEED)
    idx = rng.integers(0, n, size=(BOOTSTRAP, n))
    r = num[idx].mean(axis=1) / den[idx].mean(axis=1)
    lo, hi = np.percentile(r, [2.5, 97.5])
    return (ratio, float(lo), float(hi))
