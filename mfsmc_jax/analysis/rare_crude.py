"""Crude Monte Carlo of :mod:`mfsmc_jax.analysis.rare` (its module docstring gives the method):
prior draws until the K-th failure (inverse binomial sampling, the unbiased ``(K - 1) / (N - 1)``
with its exact negative-binomial interval) or the budget (``k / n``, Clopper-Pearson)."""

from __future__ import annotations

import math

import numpy as np
from scipy import stats

from mfsmc_jax.analysis.rare import (
    MIN_FAILURES,
    THRESHOLD,
    Draws,
    Estimate,
    Recorder,
    binomial_cov,
    clopper_pearson,
    trust_reasons,
)


def inverse_binomial_interval(k: int, n: int) -> tuple[float, float]:
    """The exact 95% interval of ``p`` when the ``k``-th failure came at flight ``n`` (inverse
    binomial sampling: ``N`` negative binomial, ``P(N <= n) = P(Binomial(n, p) >= k)``):
    ``[Beta(k, n - k + 1)_{0.025}, Beta(k, n - k)_{0.975}]``."""
    lo = float(stats.beta.ppf(0.025, k, n - k + 1))
    hi = 1.0 if n == k else float(stats.beta.ppf(0.975, k, n - k))
    return lo, hi


def inverse_binomial_estimate(K: int, n: int) -> tuple[float, float, float, float]:
    """``(p, lo, hi, cov)`` when the ``K``-th failure came at flight ``n``: the unbiased
    ``(K - 1) / (n - 1)``, the exact interval (:func:`inverse_binomial_interval`) and the c.o.v.
    ``sqrt((1 - p) / (K - 2))`` (the estimator's variance is below ``p^2 (1 - p) / (K - 2)``)."""
    p = (K - 1) / (n - 1)
    lo, hi = inverse_binomial_interval(K, n)
    return p, lo, hi, math.sqrt((1 - p) / (K - 2)) if K > 2 else math.inf


def binomial_estimate(k: int, n: int) -> tuple[float, float, float, float]:
    """``(p, lo, hi, cov)`` of ``k`` failures in a fixed ``n`` flights: ``k / n``, the exact
    (Clopper-Pearson) interval and :func:`binomial_cov`."""
    lo, hi = clopper_pearson(k, n)
    return k / n, lo, hi, binomial_cov(k, n)


def crude_failures_to_stop(target_cov: float, min_failures: int = MIN_FAILURES) -> int:
    """The failures ``K`` crude Monte Carlo stops at: ``(K - 1) / (N - 1)``'s c.o.v. is about
    ``sqrt((1 - p) / (K - 2))``, at most the target for ``K = ceil(1 / target^2) + 2``; at least
    ``min_failures``."""
    return max(int(math.ceil(1.0 / target_cov**2 - 1e-9)) + 2, min_failures)


def crude(rec: Recorder, draws: Draws, *, budget: int, target_cov: float, batch: int = 1000) -> Estimate:
    """Crude Monte Carlo by inverse binomial sampling, truncated at the budget: batches of
    ``batch`` prior draws, the flights counted in the order flown (their ids) until the
    ``K``-th failure (:func:`crude_failures_to_stop`), at flight ``N``, or ``budget`` flights.

    At the ``K``-th failure: ``p = (K - 1) / (N - 1)``, the exact negative-binomial interval
    (:func:`inverse_binomial_interval`), c.o.v. ``sqrt((1 - p) / (K - 2))``; the flights of the
    last batch after the ``N``-th are flown but not counted (``used`` false). At the budget
    (fewer than ``K`` failures ``k`` in ``B`` flights): ``k / B``, Clopper-Pearson. Both are
    unbiased for this stopping rule (Girshick, Mosteller & Savage 1946: the paths to the
    boundary point that start with a failure over all paths to it); ``k / N`` at a stop on the
    c.o.v. is not (biased up by about ``1 / (K - 2)``), and the exact coverage of the pair of
    intervals is at least 0.95 over the whole boundary (``tests/test_estimate.py``)."""
    d, n, k, history = rec.d, 0, 0, []
    K = crude_failures_to_stop(target_cov)
    stop_at = 0  # the flight (1-based, among those counted) of the K-th failure; 0: not reached
    while n < budget:
        m = min(batch, budget - n)
        s = rec.evaluate(draws.normal((m, d)), stage=len(history), weight=1.0, used=True)
        hits = np.flatnonzero(s >= THRESHOLD)
        if k + len(hits) >= K:
            j = int(hits[K - k - 1])  # the K-th failure's index in this batch
            rec.set_last("used", np.arange(m) <= j)
            n, k, stop_at = n + j + 1, K, n + j + 1
        else:
            n, k = n + m, k + len(hits)
        p, lo, hi, cov = inverse_binomial_estimate(K, n) if stop_at else binomial_estimate(k, n)
        history.append({"flights": rec.flights, "p": p, "ci_low": lo, "ci_high": hi, "cov": cov})
        if stop_at:
            break
    info = {
        "failures": k,
        "flights_used": n,
        "stop": f"inverse binomial: the {K}th failure"
        if stop_at
        else f"the budget, before the {K}th failure",
        "failures_to_stop": K,
        "interval": "exact negative binomial" if stop_at else "Clopper-Pearson",
    }
    h = history[-1] if history else {"p": math.nan, "ci_low": 0.0, "ci_high": 1.0, "cov": math.inf}
    est = Estimate(h["p"], h["ci_low"], h["ci_high"], h["cov"], rec.flights, "crude", history, info)
    est.reasons = trust_reasons(est, target_cov=target_cov)
    return est
