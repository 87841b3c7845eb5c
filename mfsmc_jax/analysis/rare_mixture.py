"""The default estimator of ``mfsmc-jax estimate``: a crude pilot, then adaptive importance
sampling with a Gaussian-mixture proposal (cross-entropy, several failure regions), stopped on the
c.o.v., the effective sample size and the failures seen, and marked untrustworthy (its
``reasons``) when it stops short of them (no JAX; the problem and the conventions are those of
:mod:`mfsmc_jax.analysis.rare`).

**The proposal.** ``q(z) = alpha phi(z) + (1 - alpha) sum_k pi_k N(z; mu_k, C_k)`` in the
standard-normal space of the parameters (``phi`` the prior ``N(0, I_d)``; the defensive share
``alpha`` bounds every weight ``w = phi / q <= 1 / alpha``). The noise is drawn from its own law
(a fresh id per evaluation) and carries no weight: the estimators below are exact because the
proposal changes only ``z``'s law.

**The mixture fit** (:func:`fit_mixture`): weighted EM (Geyer, Papaioannou & Straub 2019) on
points ``z_i`` with weights ``v_i``, ``K = 1 .. components`` components started at weighted
farthest points (deterministic), ``K`` chosen by the weighted BIC
``-2 n_e sum_i v~_i ln g(z_i) + (K - 1 + K d + K d (d + 1) / 2) ln n_e`` (``v~`` the normalised
weights, ``n_e = (sum v)^2 / sum v^2``). Each component's covariance is then cleaned: its
eigenvalues at or below the Marchenko-Pastur edge ``(1 + sqrt(d / n_k))^2`` of its effective
count ``n_k`` (indistinguishable from sampling noise around the prior's 1) are set to 1, and all
are floored at ``min_std^2`` (>= 1: a component never narrower than the prior, so the weights do
not grow into the failure domain, and never wider than the data show, so that in many dimensions
the weights do not degenerate).

**The wide component** (``wide``, 0.2 by default): the fits to failures add one component of
share ``wide``, the failures' weighted mean and cleaned covariance times ``widen^2 = 1.5^2``.
Where the noise makes failure possible but rare over a wide region of parameters (P(fail | z)
small and smooth), the fitted components, concentrated where failure is likely, leave that
region to the defensive prior share and the estimate's variance to a few heavy weights; the wide
component samples it at a rate the weights can see. It only adds density, so the weights stay
at most ``1 / alpha`` (the other components' shares shrink by ``1 - wide``).

**The levels' components** (``explore``, 0.2 by default): every estimating proposal keeps, at
the total share ``explore``, the mixtures fitted to the elites of the cross-entropy levels below
the event's (equal shares per level). A level below the event still sees every region whose
score rises there; the failures found first may come from one region only, and a proposal fitted
to them alone would never sample the others (its interval then misses by their share, with no
sign in its weights). The share keeps sampling them, so that their failures join the fits.

**The stages.**

1. *Pilot*: ``n`` prior draws (``k_0`` failures). When ``k_0 >= 10`` and crude Monte Carlo's
   flights to the target, ``n_c = (1 - p_0) / (p_0 c^2)`` (``p_0 = k_0 / n``, ``c`` the target
   c.o.v.), with margin, fit within the budget, the run is crude Monte Carlo on ``N_2 =
   max(n, ceil(CRUDE_MARGIN n_c))`` fresh prior draws (``n + N_2 <= budget``): ``p = k_2 / N_2``
   from them alone, the exact (Clopper-Pearson) interval of ``(k_2, N_2)``. The pilot only
   chooses ``N_2``: given the pilot, the fresh draws are a fixed-n sample, so ``p`` is unbiased
   (the pilot's flights, which chose both the route and ``N``, counted in ``k / N`` with
   ``N = 1.1 n_c`` in all, biased it up by 6.8% at p = 1e-2 and 2.2% at 2e-2: exact binomial
   sums). ``CRUDE_MARGIN`` (1.5) makes the c.o.v. reach the target in 82% of such runs at
   p = 1e-2, 95% at 2e-2 and 98-100% at 5e-2 to 0.1 (that first version: 42%, 75%, 100%).
2. *Adaptation* (cross-entropy, each generation ``n`` draws from the current ``q``): the level
   ``b_t = min(1, (1 - rho) quantile of the generation's scores)``; the elites are the points
   with ``s >= b_t`` and (``smooth``) the top ``rho`` by :func:`~mfsmc_jax.analysis.rare.
   smoothed_scores`, the least-squares quadratic (linear in many dimensions) of the scores over
   ``z`` from every generation so far, an estimate of a point's mean score over the noise that
   sees through noise-level terms filling the score's upper tail; the next mixture is fitted to
   the elites weighted ``phi / q``. The adaptation ends as soon as the failures of all
   generations, each weighted ``phi / q`` by the proposal that drew it (a consistent estimate
   of ``z``'s law given failure, the cross-entropy optimum) have an effective number of at least
   ``min_refit``, or when half the budget is spent (then a reason).
3. *Estimation*: batches of ``n``, batch ``t`` drawn from the mixture fitted to every failure
   seen before it (weights ``phi / q_{t'}`` of the proposals that drew them), with the levels'
   components at the share ``explore``, so the proposal keeps improving as failures
   accumulate; ``y_i = w_i 1{s_i >= 1}`` with ``w_i = phi / q_t`` of its own batch's proposal;
   ``p = sum_t n_t ybar_t / N`` (each ``ybar_t`` unbiased given the past, so ``p`` is
   unbiased), ``Var p = sum_t n_t s_t^2 / N^2`` (``s_t^2`` the batch's
   sample variance: the martingale-difference variance), the normal 95% interval. Stops when
   the c.o.v. is at most the target, the effective sample size ``(sum y)^2 / sum y^2`` is at
   least ``min_ess`` and ``min_failures`` failures were seen, or at the budget.

**Reasons** (``Estimate.reasons``, :func:`~mfsmc_jax.analysis.rare.trust_reasons`; empty: the
result can be trusted): fewer than 10 failures in the estimating flights; the effective sample
size below ``min_ess``; the target c.o.v. not met within the budget; no failure seen at all (the
failure level never reached); crude: fewer than 10 failures, or the target not met in the
fixed ``N``.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
from scipy.special import logsumexp

from mfsmc_jax.analysis.rare import (
    MIN_FAILURES,
    THRESHOLD,
    Draws,
    Estimate,
    Recorder,
    binomial_cov,
    clopper_pearson,
    smoothed_scores,
    trust_reasons,
)

LOG_2PI = math.log(2 * math.pi)


# --------------------------------------------------------------------------------------------
# The Gaussian mixture


@dataclasses.dataclass
class Mixture:
    """``alpha N(0, I) + (1 - alpha) sum_k pi_k N(mu_k, L_k L_k^T)``: ``pi`` ``(K,)``, ``mu``
    ``(K, d)``, ``chol`` ``(K, d, d)`` (lower triangular)."""

    pi: np.ndarray
    mu: np.ndarray
    chol: np.ndarray
    alpha: float

    @classmethod
    def prior(cls, d: int, alpha: float) -> Mixture:
        return cls(np.ones(1), np.zeros((1, d)), np.eye(d)[None], alpha)

    def sample(self, draws: Draws, n: int) -> np.ndarray:
        """``n`` draws ``(n, d)``: three calls of ``draws`` whatever the mixture."""
        d = self.mu.shape[1]
        u = draws.uniform((n, 2))
        xi = draws.normal((n, d))
        comp = np.minimum(np.searchsorted(np.cumsum(self.pi), u[:, 1] * np.sum(self.pi)), len(self.pi) - 1)
        z = self.mu[comp] + np.einsum("nij,nj->ni", self.chol[comp], xi)
        return np.where((u[:, 0] < self.alpha)[:, None], xi, z)

    def log_components(self, z: np.ndarray) -> np.ndarray:
        """``ln N(z_i; mu_k, C_k)`` ``(n, K)``."""
        return _log_gauss_k(z, self.mu, self.chol)

    def weights(self, z: np.ndarray) -> np.ndarray:
        """``phi(z) / q(z)`` (at most ``1 / alpha``)."""
        d = z.shape[1]
        lp = -0.5 * np.sum(z * z, axis=1) - 0.5 * d * LOG_2PI
        lg = _lse(self.log_components(z) + np.log(self.pi)[None])
        lq = np.logaddexp(math.log(self.alpha) + lp, math.log1p(-self.alpha) + lg)
        return np.exp(lp - lq)

    def describe(self) -> dict[str, Any]:
        std = np.sqrt(np.einsum("kij,kij->ki", self.chol, self.chol))
        return {"weights": self.pi.tolist(), "means": self.mu.tolist(), "stds": std.tolist()}


def _log_gauss_k(z: np.ndarray, mu: np.ndarray, chol: np.ndarray) -> np.ndarray:
    out = np.empty((len(z), len(mu)))
    d = z.shape[1]
    for k in range(len(mu)):
        y = np.linalg.solve(chol[k], (z - mu[k]).T).T
        logdet = 2 * np.sum(np.log(np.diag(chol[k])))
        out[:, k] = -0.5 * np.sum(y * y, axis=1) - 0.5 * logdet - 0.5 * d * LOG_2PI
    return out


def _lse(a: np.ndarray) -> np.ndarray:
    """``ln sum_k exp(a_ik)`` over the last axis."""
    return np.asarray(logsumexp(a, axis=1), dtype=np.float64)


def _ess(v: np.ndarray) -> float:
    s2 = float(np.sum(v * v))
    return float(np.sum(v)) ** 2 / s2 if s2 > 0 else 0.0


def _em(
    z: np.ndarray, v: np.ndarray, k: int, iters: int = 100
) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """Weighted EM of ``k`` components: ``(pi, mu, cov, mean log-likelihood)`` (weights ``v``
    normalised). Started at weighted farthest points: the heaviest point, then each next the
    point maximising ``v_i min_j |z_i - m_j|^2``."""
    n, d = z.shape
    v = v / np.sum(v)
    starts = [int(np.argmax(v))]
    dist = np.sum((z - z[starts[0]]) ** 2, axis=1)
    for _ in range(1, k):
        starts.append(int(np.argmax(v * dist)))
        dist = np.minimum(dist, np.sum((z - z[starts[-1]]) ** 2, axis=1))
    mu = z[starts].copy()
    mean = v @ z
    base = ((v[:, None] * (z - mean)).T @ (z - mean)) / max(k, 1) + 1e-6 * np.eye(d)
    cov = np.repeat(base[None], k, axis=0)
    pi = np.full(k, 1.0 / k)
    ll_old = -math.inf
    ll = -math.inf
    for _ in range(iters):
        chol = np.linalg.cholesky(cov)
        lg = _log_gauss_k(z, mu, chol) + np.log(pi)[None]
        lse = _lse(lg)
        ll = float(v @ lse)
        r = np.exp(lg - lse[:, None]) * v[:, None]  # (n, k), sums to 1 overall
        nk = np.sum(r, axis=0)
        keep = nk > 1e-10
        r, nk = r[:, keep], nk[keep]
        pi = nk / np.sum(nk)
        mu = (r.T @ z) / nk[:, None]
        cov = np.empty((len(nk), d, d))
        for j in range(len(nk)):
            dz = z - mu[j]
            cov[j] = (r[:, j, None] * dz).T @ dz / nk[j] + 1e-6 * np.eye(d)
        if abs(ll - ll_old) < 1e-8 * max(1.0, abs(ll)):
            break
        ll_old = ll
    return pi, mu, cov, ll


def fit_mixture(
    z: np.ndarray,
    v: np.ndarray,
    components: int,
    min_std: float,
    alpha: float,
    wide: float = 0.0,
    widen: float = 1.5,
) -> Mixture:
    """The mixture of :class:`Mixture` fitted to the points ``z`` ``(m, d)`` weighted ``v``
    ``(m,)`` (module docstring: weighted EM, BIC over ``K``, covariances cleaned and floored);
    ``wide > 0``: one more component of share ``wide``, the points' weighted mean and their
    cleaned covariance times ``widen^2`` (the module docstring's wide component)."""
    ok = v > 0
    z, v = z[ok], v[ok]
    d = z.shape[1] if z.ndim == 2 else 0
    if len(z) == 0:
        return Mixture.prior(d, alpha)
    n_e = _ess(v)
    best = None
    for k in range(1, components + 1):
        if k > 1 and n_e < 5 * k:  # too few points for another component
            break
        pi, mu, cov, ll = _em(z, v, k)
        params = (len(pi) - 1) + len(pi) * d + len(pi) * d * (d + 1) / 2
        bic = -2 * n_e * ll + params * math.log(max(n_e, 2.0))
        if best is None or bic < best[0]:
            best = (bic, pi, mu, cov)
    assert best is not None
    _, pi, mu, cov = best
    if len(z) == 1 or n_e < 2:
        cov = np.repeat(np.eye(d)[None], len(pi), axis=0)
    # each component's effective count, for the noise edge of its covariance's eigenvalues
    lg = _log_gauss_k(z, mu, np.linalg.cholesky(cov)) + np.log(pi)[None]
    r = np.exp(lg - _lse(lg)[:, None]) * v[:, None]
    chols = np.empty_like(cov)
    for j in range(len(pi)):
        n_k = max(_ess(r[:, j]), 1.0)
        edge = (1 + math.sqrt(d / n_k)) ** 2
        vals, vecs = np.linalg.eigh((cov[j] + cov[j].T) / 2)
        vals = np.maximum(np.where(vals > edge, vals, 1.0), min_std**2)
        chols[j] = np.linalg.cholesky((vecs * vals) @ vecs.T)
    if wide > 0:
        _, mu1, cov1, _ = _em(z, v, 1)
        n_e1 = max(n_e, 1.0)
        edge = (1 + math.sqrt(d / n_e1)) ** 2
        vals, vecs = np.linalg.eigh((cov1[0] + cov1[0].T) / 2)
        vals = np.maximum(np.where(vals > edge, vals, 1.0), min_std**2) * widen**2
        pi = np.append((1 - wide) * pi, wide)
        mu = np.vstack([mu, mu1])
        chols = np.concatenate([chols, np.linalg.cholesky((vecs * vals) @ vecs.T)[None]])
    return Mixture(pi, mu, chols, alpha)


# --------------------------------------------------------------------------------------------
# The estimator


def _estimate_of(batches: list[np.ndarray]) -> tuple[float, float, float, float, float]:
    """``(p, lo, hi, cov, ess)`` of the batches of weighted indicators (module docstring)."""
    y = np.concatenate(batches) if batches else np.zeros(0)
    n = len(y)
    p = float(np.mean(y)) if n else 0.0
    if not p > 0:
        return 0.0, 0.0, 1.0, math.inf, 0.0
    var = sum(len(b) * float(np.var(b, ddof=1)) for b in batches if len(b) > 1) / n**2
    se = math.sqrt(var)
    z95 = 1.959963984540054
    return p, max(0.0, p - z95 * se), min(1.0, p + z95 * se), se / p, _ess(y)


def mixture(
    rec: Recorder,
    draws: Draws,
    *,
    budget: int,
    target_cov: float,
    n: int = 1000,
    rho: float = 0.1,
    alpha: float = 0.1,
    components: int = 4,
    min_ess: float = 200.0,
    min_failures: int = 30,
    min_std: float = 1.0,
    min_refit: float = 20.0,
    smooth: bool = True,
    pilot_crude: bool = True,
    wide: float = 0.2,
    explore: float = 0.2,
) -> Estimate:
    """The pilot, the mixture cross-entropy adaptation and the adaptive importance-sampling
    estimate (module docstring), ``n`` flights per batch."""
    d = rec.d
    history: list[dict[str, float]] = []
    nan = math.nan

    def note(p: float = nan, lo: float = nan, hi: float = nan, cov: float = math.inf) -> None:
        history.append({"flights": rec.flights, "p": p, "ci_low": lo, "ci_high": hi, "cov": cov})

    # 1. the pilot: prior draws (the first cross-entropy generation too)
    prop = Mixture.prior(d, alpha)
    z = prop.sample(draws, min(n, budget))
    s = rec.evaluate(z, stage=0, weight=1.0, used=False)
    k0 = int(np.sum(s >= THRESHOLD))
    p0 = k0 / len(s)
    note(p0, *clopper_pearson(k0, len(s)), binomial_cov(k0, len(s)))
    if pilot_crude and k0 >= MIN_FAILURES:
        n_2 = max(len(s), math.ceil(CRUDE_MARGIN * (1 - p0) / (p0 * target_cov**2)))
        if len(s) + n_2 <= budget:
            return _crude_after_pilot(rec, draws, k0, target_cov, n, n_2, history)

    # 2. the cross-entropy adaptation with the mixture
    seen_z, seen_s, seen_w = [z], [s], [np.ones(len(s))]
    levels: list[float] = []
    level_fits: list[Mixture] = []  # the fits to the elites of the levels below the event's
    generation = 0
    while True:
        zs, ss, ws = (np.concatenate(x) for x in (seen_z, seen_s, seen_w))
        failed = ss >= THRESHOLD
        found = _ess(ws[failed])
        if found >= min_refit:
            break
        level = min(THRESHOLD, float(np.quantile(s, 1 - rho)))
        levels.append(level)
        elite = s >= level
        if smooth and len(zs) >= 2 * (1 + d):
            fit = (
                smoothed_scores(zs, ss, z)
                if len(zs) >= 3 * (1 + d) * (d + 2) // 2
                else _linear_fit(zs, ss, z)
            )
            elite |= fit >= np.quantile(fit, 1 - rho)
        w = seen_w[-1]
        if failed.any() and level >= THRESHOLD:  # the level reached: the failures of all so far
            prop = fit_mixture(zs[failed], ws[failed], components, min_std, alpha, wide)
        else:
            prop = fit_mixture(z[elite], w[elite], components, min_std, alpha)
            level_fits.append(prop)
        note()
        if rec.flights + n > budget // 2:
            break
        generation += 1
        z = prop.sample(draws, n)
        w = prop.weights(z)
        s = rec.evaluate(z, stage=generation, weight=w, used=False)
        seen_z.append(z)
        seen_s.append(s)
        seen_w.append(w)
    adapt_flights = rec.flights
    zs, ss, ws = (np.concatenate(x) for x in (seen_z, seen_s, seen_w))
    failed = ss >= THRESHOLD
    found = _ess(ws[failed])
    adapt_note = (
        ""
        if found >= min_refit
        else f"the adaptation ended at half the budget ({adapt_flights} flights) with an effective "
        f"{found:.1f} failures (< {min_refit:g}); the estimating batches went on refitting"
    )

    # 3. the estimate: every batch from the mixture fitted to every failure seen before it
    batches: list[np.ndarray] = []
    failures = 0
    est = (0.0, 0.0, 1.0, math.inf, 0.0)
    stage = generation + 1
    while rec.flights < budget:
        if failed.any():
            prop = _with_levels(
                fit_mixture(zs[failed], ws[failed], components, min_std, alpha, wide), level_fits, explore
            )
        m = min(n, budget - rec.flights)
        z = prop.sample(draws, m)
        w = prop.weights(z)
        s = rec.evaluate(z, stage=stage, weight=w, used=True)
        stage += 1
        hit = s >= THRESHOLD
        failures += int(np.sum(hit))
        batches.append(np.where(hit, w, 0.0))
        zs, ss, ws = np.vstack([zs, z]), np.concatenate([ss, s]), np.concatenate([ws, w])
        failed = ss >= THRESHOLD
        est = _estimate_of(batches)
        note(*est[:4])
        if est[3] <= target_cov and est[4] >= min_ess and failures >= min_failures:
            break
    p, lo, hi, cov, ess = est
    info = {
        "ess": ess,
        "failures": failures,
        "estimate_flights": int(sum(len(b) for b in batches)),
        "pilot_failures": k0,
        "adapt_flights": adapt_flights,
        "levels": levels,
        "reached_threshold": bool(np.any(ss >= THRESHOLD)),  # a failure seen: fits on failures
        "last_level": float(np.max(ss)),
        "found_failures_ess": found,
        "adaptation": adapt_note,
        "proposal": prop.describe(),
        "components": len(prop.pi),
        "defensive": alpha,
        "interval": "normal (batch variances of the weighted indicators)",
        "degenerate": bool(ess < min_ess),
    }
    out = Estimate(p, lo, hi, cov, rec.flights, "mixture", history, info)
    out.reasons = trust_reasons(out, target_cov=target_cov, min_ess=min_ess)
    return out


def _with_levels(fit: Mixture, level_fits: list[Mixture], share: float) -> Mixture:
    """``fit`` with the level fits' components added at the total share ``share`` (each level
    ``share / L``, its components by their own shares; ``fit``'s shrink by ``1 - share``); the
    defensive share is ``fit``'s. No level fits or ``share = 0``: ``fit``."""
    if not level_fits or share <= 0:
        return fit
    pis = [(1 - share) * fit.pi] + [share / len(level_fits) * m.pi for m in level_fits]
    return Mixture(
        np.concatenate(pis),
        np.vstack([fit.mu] + [m.mu for m in level_fits]),
        np.concatenate([fit.chol] + [m.chol for m in level_fits]),
        fit.alpha,
    )


def _linear_fit(z_fit: np.ndarray, s_fit: np.ndarray, z: np.ndarray) -> np.ndarray:
    """The least-squares linear fit of the capped scores (as :func:`smoothed_scores`), for too
    few points to fit a quadratic in ``d`` dimensions."""
    y = np.minimum(np.nan_to_num(s_fit, nan=2.0, posinf=2.0), 2.0)
    a = np.hstack([np.ones((len(z_fit), 1)), z_fit])
    coef = np.linalg.lstsq(a, y, rcond=None)[0]
    return np.hstack([np.ones((len(z), 1)), z]) @ coef


CRUDE_MARGIN = 1.5  # N_2 over crude's flights to the target at the pilot's p_0 (stage 1 above)


def _crude_after_pilot(
    rec: Recorder,
    draws: Draws,
    k0: int,
    target_cov: float,
    n: int,
    n_2: int,
    history: list[dict[str, float]],
) -> Estimate:
    """Crude Monte Carlo on ``n_2`` fresh prior draws, fixed after the pilot (its ``k0`` failures
    chose ``n_2`` and are not counted): ``p = k / n_2``, the Clopper-Pearson interval."""
    k = m = 0
    stage = 1
    while m < n_2:
        b = min(n, n_2 - m)
        s = rec.evaluate(draws.normal((b, rec.d)), stage=stage, weight=1.0, used=True)
        k, m, stage = k + int(np.sum(s >= THRESHOLD)), m + b, stage + 1
        history.append(
            {
                "flights": rec.flights,
                "p": k / m,
                **dict(zip(("ci_low", "ci_high"), clopper_pearson(k, m))),
                "cov": binomial_cov(k, m),
            }
        )
    lo, hi = clopper_pearson(k, m)
    cov = binomial_cov(k, m)
    info = {
        "failures": k,
        "pilot_failures": k0,
        "interval": "Clopper-Pearson",
        "stage": "crude after the pilot",
        "fixed_n": m,
    }
    out = Estimate(k / m, lo, hi, cov, rec.flights, "mixture", history, info)
    out.reasons = trust_reasons(out, target_cov=target_cov)
    return out
