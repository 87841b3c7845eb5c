"""Subset simulation of :mod:`mfsmc_jax.analysis.rare` (its module docstring gives the method,
Au & Beck 2001 with conditional sampling, Papaioannou et al. 2015): levels, chains, the
independent-levels c.o.v. beside the fully correlated bound, and several runs combined by the
larger of that bound and their spread (:func:`combine_runs`)."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from mfsmc_jax.analysis.rare import (
    THRESHOLD,
    Draws,
    Estimate,
    Recorder,
    lognormal_interval,
    trust_reasons,
)


def _correlation_factor(ind: np.ndarray, lengths: np.ndarray, p: float) -> float:
    """Au & Beck's ``gamma = 2 sum_k (1 - k / L) rho(k)`` of the indicators ``ind`` (chains as
    rows, padded past their ``lengths``), ``rho(k) = R(k) / R(0)``, ``R(k)`` the indicator's
    covariance at lag ``k`` along the chains."""
    r0 = p * (1 - p)
    if not r0 > 0:
        return 0.0
    L = int(lengths.max())
    gamma = 0.0
    for k in range(1, L):
        ok = lengths > k
        pairs = int(np.sum(lengths[ok] - k))
        if pairs == 0:
            break
        # the lag-k products of 0/1 indicators over all chains at once (zero past a chain's end,
        # so the padding adds nothing; a sum of integers, exact whatever the order)
        prod = float(np.sum(ind[:, : L - k] * ind[:, k:]))
        gamma += 2 * (1 - k / L) * (prod / pairs - p * p) / r0
    return max(gamma, 0.0)


def _subset_run(
    rec: Recorder, draws: Draws, run: int, n: int, p0: float, r: float, max_levels: int
) -> dict[str, Any]:
    """One subset-simulation run: ``{"p", "cov_independent", "cov_correlated", "cov" (the
    correlated one), "levels": [...], "flights", "reached", "stalled", "failures"}``; ``p`` is
    P(failure) when ``reached`` (the last level's threshold is the failure's), else only an
    upper bound of it (``P(s >= b_last)``)."""
    d = rec.d
    start = rec.flights
    z = draws.normal((n, d))
    s = rec.evaluate(z, stage=run, level=0, chain=-1, weight=math.nan, used=True, accepted=True)
    ids = np.arange(rec.flights - n, rec.flights)
    chain_of = np.full(n, -1)
    step_of = np.zeros(n, dtype=int)
    lengths = np.ones(n, dtype=int)
    levels: list[dict[str, float]] = []
    p, deltas = 1.0, []
    for level in range(max_levels):
        n_fail = int(np.sum(s >= THRESHOLD))
        last = n_fail >= p0 * n or level == max_levels - 1
        b = THRESHOLD if last else float(np.sort(s)[::-1][max(int(p0 * n), 1) - 1])
        hit = s >= b
        P = float(np.mean(hit))
        if level == 0:
            gamma = 0.0
        else:  # the indicator of this level's threshold along the chains that made the samples
            ind = np.zeros((len(lengths), int(lengths.max())))
            ind[chain_of, step_of] = hit
            gamma = _correlation_factor(ind, lengths, P)
        deltas.append(math.sqrt((1 - P) / (n * P) * (1 + gamma)) if P > 0 else math.inf)
        p *= P
        levels.append({"level": level, "threshold": b, "P": P, "gamma": gamma})
        if last or P == 0 or P == 1.0:  # P = 1: ties at the threshold, no progress (stalled)
            levels[-1]["stalled"] = (not last) and P == 1.0
            break
        # Markov chains from the seeds (s >= b), each seed its chain's first state.
        seeds = np.flatnonzero(hit)
        rec.label(ids[seeds], "seed_of", level + 1)
        n_c = len(seeds)
        lengths = np.full(n_c, n // n_c) + (np.arange(n_c) < n % n_c)
        cz, cs, cid = z[seeds].copy(), s[seeds].copy(), ids[seeds].copy()
        zs, ss, idl = [cz.copy()], [cs.copy()], [cid.copy()]
        chains, steps = [np.arange(n_c)], [np.zeros(n_c, dtype=int)]
        for step in range(1, int(lengths.max())):
            act = np.flatnonzero(lengths > step)
            cand = r * cz[act] + math.sqrt(1 - r * r) * draws.normal((len(act), d))
            sc = rec.evaluate(cand, stage=run, level=level + 1, chain=act, weight=math.nan, used=False)
            acc = sc >= b
            rec.set_last("accepted", acc)
            take = act[acc]
            cz[take], cs[take] = cand[acc], sc[acc]
            cid[take] = np.arange(rec.flights - len(act), rec.flights)[acc]
            zs.append(cz[act].copy())
            ss.append(cs[act].copy())
            idl.append(cid[act].copy())
            chains.append(act)
            steps.append(np.full(len(act), step))
        z, s, ids = np.concatenate(zs), np.concatenate(ss), np.concatenate(idl)
        chain_of, step_of = np.concatenate(chains), np.concatenate(steps)
    ok = p > 0
    top = levels[-1]
    return {
        "p": p,
        "cov_independent": math.sqrt(sum(x * x for x in deltas)) if ok else math.inf,
        "cov_correlated": sum(deltas) if ok else math.inf,
        "cov": sum(deltas) if ok else math.inf,
        "levels": levels,
        "flights": rec.flights - start,
        "reached": top["threshold"] >= THRESHOLD,
        "stalled": bool(top.get("stalled", False)),
        "failures": int(round(top["P"] * n)) if top["threshold"] >= THRESHOLD else 0,
    }


def subset(
    rec: Recorder,
    draws: Draws,
    *,
    budget: int,
    target_cov: float,
    n: int = 1000,
    p0: float = 0.1,
    r: float = 0.8,
    max_levels: int = 20,
    runs: int | None = None,
) -> Estimate:
    """Subset simulation (module docstring): independent runs of ``n`` samples per level, each
    run complete; another run starts while the combined c.o.v. (:func:`combine_runs`: the
    fully correlated bound, or the spread between runs where larger) is above ``target_cov`` and the budget has room for one more run as long
    as the first (or ``runs`` runs exactly). A run that stalls ends the runs: its levels do not
    lead to the failure.

    Reached (every run's last level at the failure's threshold): ``p`` the runs' mean, the
    log-normal interval of the conservative c.o.v. When a run did not reach it, there is no
    estimate: ``p`` NaN, ``info["upper_bound"]`` the runs' mean of what they reached (each at
    least P(failure)), the interval ``[0, its upper end]``, and the reasons say so."""
    results: list[dict[str, Any]] = []
    history: list[dict[str, float]] = []
    while True:
        results.append(_subset_run(rec, draws, len(results), n, p0, r, max_levels))
        c = combine_runs(results)
        lo, hi = lognormal_interval(c["p"], c["cov"])
        history.append({"flights": rec.flights, "p": c["p"], "ci_low": lo, "ci_high": hi, "cov": c["cov"]})
        if results[-1]["stalled"]:
            break
        if runs is not None:
            if len(results) >= runs:
                break
        elif c["cov"] <= target_cov or rec.flights + results[0]["flights"] > budget:
            break
    c = combine_runs(results)
    reached = all(x["reached"] for x in results)
    p, cov = c["p"], c["cov"]
    lo, hi = lognormal_interval(p, cov)
    info = {
        "runs": len(results),
        "levels": [len(x["levels"]) for x in results],
        "run_p": [x["p"] for x in results],
        "run_cov": [x["cov"] for x in results],
        "run_reached": [x["reached"] for x in results],
        "level_table": [x["levels"] for x in results],
        "cov_independent": c["cov_independent"],
        "cov_correlated": c["cov_correlated"],
        "cov_between_runs": c["cov_between_runs"],
        "failures": int(sum(x["failures"] for x in results)),
        "reached_threshold": reached,
        "stalled_levels": int(sum(x["stalled"] for x in results)),
        "last_level": min(float(x["levels"][-1]["threshold"]) for x in results),
        "p0": p0,
        "n_per_level": n,
        "correlation": r,
        "interval": "log-normal: Au & Beck's bound for fully correlated levels, or the spread "
        "between the runs where larger",
    }
    if not reached:  # no P(failure): what the levels reached bounds it from above
        info["upper_bound"] = p
        history[-1].update(p=math.nan, ci_low=0.0)
        p, lo = math.nan, 0.0
    est = Estimate(p, lo, hi, cov, rec.flights, "subset", history, info)
    est.reasons = trust_reasons(est, target_cov=target_cov)
    return est


def combine_runs(results: Sequence[Mapping[str, Any]]) -> dict[str, float]:
    """Independent runs' estimates ``p_r`` pooled: ``p`` their mean, and its c.o.v.:

    * ``cov_independent``, ``cov_correlated``: from the runs' own Au & Beck c.o.v. (the levels
      taken as independent, ``sqrt(sum delta_l^2)``, a lower bound; fully correlated,
      ``sum delta_l``, an upper bound), ``var = sum (p_r cov_r)^2 / R^2``;
    * ``cov_between_runs``: from their spread, ``std(p_r, ddof=1) / sqrt(R)`` (NaN for one
      run), which sees what the model cannot (heavy-tailed runs, a biased level);
    * ``cov``, what the interval and the stop rest on: one run, ``cov_correlated``; two or more,
      the larger of ``cov_correlated`` and the spread between them. The spread alone, with
      Student's t for its ``R - 1`` degrees of freedom, would be the textbook interval, but
      with two or three runs it is mostly the t quantile's (12.7 at two runs), wider than the
      bound; and a spread that happens to be small (one pair of runs in four shows under a
      third of the true standard deviation) is caught by the bound.
    """
    ps = np.array([x["p"] for x in results], dtype=float)
    p = float(np.mean(ps))
    out = {"p": p, "cov_independent": math.inf, "cov_correlated": math.inf, "cov_between_runs": math.nan}
    if not p > 0:
        out["cov"] = math.inf
        return out
    for key in ("cov_independent", "cov_correlated"):
        var = [(x["p"] * x[key]) ** 2 if x["p"] > 0 else 0.0 for x in results]
        out[key] = float(math.sqrt(np.sum(var)) / len(ps) / p)
    out["cov"] = out["cov_correlated"]
    if len(ps) >= 2:
        out["cov_between_runs"] = float(np.std(ps, ddof=1) / math.sqrt(len(ps)) / p)
        out["cov"] = max(out["cov_correlated"], out["cov_between_runs"])
    return out
