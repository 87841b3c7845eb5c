"""Failure probabilities with confidence: crude Monte Carlo, cross-entropy importance sampling and
subset simulation, on a generic score in the standard-normal space (no JAX, no flights).

The problem every method solves: inputs ``z ~ N(0, I_d)`` (the uncertain parameters, mapped to
their distributions by the caller: ``x_j = F_j^-1(Phi(z_j))``, the inverse CDF of the axis'
truncated law) and a noise realisation ``omega`` named by an integer id (each evaluation gets a
fresh id: a fresh, independent draw of the noise); a score ``s = score(z, ids)`` (``(n, d)``,
``(n,)`` -> ``(n,)``, float64, ``+inf`` allowed) whose event ``s >= 1`` (:data:`THRESHOLD`) is the
failure. The estimate is ``p = P(s >= 1)`` over ``z`` AND ``omega``.

* :func:`crude`: ``n`` draws from the prior; ``p = k / n``, the exact (Clopper-Pearson) 95%
  interval of a binomial; sequential stop once the c.o.v. ``sqrt((1 - p) / (n p))`` is at most
  the target (checked after every batch), or at the budget.
* :func:`importance`: the cross-entropy method (Rubinstein; multilevel, elite fraction ``rho``)
  adapts a Gaussian ``N(mu, C)`` (full covariance) in z-space, each generation one batch; the
  proposal is the defensive mixture ``q = alpha N(0, I) + (1 - alpha) N(mu, C)``, so the weight
  ``w = phi(z) / q(z) <= 1 / alpha`` (the guard against a degenerate proposal: bounded weights,
  finite variance whatever the proposal). Once a generation's elite level reaches the threshold
  the proposal is frozen and only the draws from the frozen proposal estimate
  ``p = mean(w 1{s >= 1})``, with variance ``var(w 1{s >= 1}) / n`` and the normal 95% interval;
  the effective sample size ``(sum y)^2 / sum y^2`` of ``y = w 1{s >= 1}`` is reported and the
  sequential stop also waits for it to reach ``min_ess``. The noise is drawn nominally (fresh
  ids) and carries no weight: the weights are those of ``z`` alone, which is exact because the
  proposal changes only ``z``'s law.
* :func:`subset`: subset simulation (Au & Beck 2001) with ``n`` samples per level and level
  probability ``p0``: thresholds ``b_1 < b_2 < ...`` at the ``1 - p0`` quantile of the level's
  scores, the samples at or above it seed Markov chains (each seed the first state of its chain,
  chain lengths summing to ``n``) that explore the conditional law; the last level counts the
  failures: ``p = P_1 ... P_m``. The chains move by conditional sampling (Papaioannou et al. 2015):
  the candidate ``z' = r z + sqrt(1 - r^2) xi``, ``xi ~ N(0, I)``, and a fresh noise id
  (an independence redraw of the noise from its own law); both proposals are reversible with
  respect to the prior (``N(0, I)`` times the noise law), so the Metropolis acceptance is just
  ``1{s(z', id') >= b}``, valid for the product measure over parameters and noise. The c.o.v. is
  Au & Beck's ``delta^2 = sum_l (1 - P_l) / (n P_l) (1 + gamma_l)`` with the chain-correlation
  factor ``gamma_l`` from the indicator's autocorrelation along the chains (0 for level 1, whose
  samples are independent), the interval log-normal: ``p exp(-+1.96 sqrt(ln(1 + delta^2)))``.
  Several independent runs may be made (``runs`` or a target c.o.v.): the estimate is their mean,
  its variance the mean of their variances over the number of runs.

Every method draws its randomness from :class:`Draws` (Threefry-2x32 counters under one key, so a
run is reproducible bit for bit and replays exactly) and evaluates through :class:`Recorder`,
which numbers the evaluations (their noise ids), keeps every one (:meth:`Recorder.table`) and
answers re-asked batches from a cache: an interrupted run resumes by replaying the algorithm on
the flights already flown, which reproduces its state exactly, then goes on flying.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np
import pandas as pd
from scipy import stats
from scipy.special import ndtri

from mfsmc_jax.analysis.stability import Classify
from mfsmc_jax.names import DOFS
from mfsmc_jax.streams import standard_normal, threefry2x32_numpy, unit_uniform

THRESHOLD = 1.0  # failure: score >= THRESHOLD
Z95 = float(ndtri(0.975))  # 1.95996...
METHODS = ("mixture", "crude", "importance", "subset")  # the first is the default

Score = Callable[[np.ndarray, np.ndarray], np.ndarray]  # z (n, d), noise ids (n,) -> scores (n,)


# --------------------------------------------------------------------------------------------
# The failure event and its continuous score


@dataclasses.dataclass(frozen=True)
class Event:
    """The failure event of a flight: ``"unstable"`` (its growth-aware status), ``"diverged"``
    (a divergence limit hit), or ``"threshold"``: ``metric > threshold``."""

    kind: str
    metric: str = ""
    threshold: float = math.nan

    def describe(self) -> str:
        return f"{self.metric} > {self.threshold:g}" if self.kind == "threshold" else self.kind


ALMOST = float(np.nextafter(THRESHOLD, 0.0))  # the largest score of a flight that did not fail


def event_scores(
    rows: pd.DataFrame,
    event: Event,
    z_limit: float,
    tilt_limit: float,
    c: Classify,
    dofs: Sequence[str] = DOFS,
) -> np.ndarray:
    """The continuous score of each flight (rows with the metric columns, ``status``), whose
    event ``score >= 1`` is exactly the failure event.

    ``threshold``: ``metric / x`` (a non-finite metric: inf). ``diverged``: the peak normalised
    errors ``max_z / z_limit``, ``max_phi / tilt_limit``, ``max_theta / tilt_limit`` (peak true
    errors over their divergence limits). ``unstable``: those and, per DOF, one ratio per rule of
    :func:`mfsmc_jax.analysis.stability.classify_causes` that reaches 1 where the rule fires:
    ``min(growth / growth_rate, tail_std / floor)`` (growing), ``limit_horizon / t_limit`` and
    ``tail_frac / near_limit`` (drifting), with the thresholds ``c`` (``[sweep.classify]``). The
    ratios are combined as their root sum of squares ``r`` (why not their maximum:
    ``docs/reliability.md``, "The event and its score"). ``dofs``: the degrees of
    freedom whose terms (peak error and rules) enter ``r`` (``[estimate] score_dofs``; default
    all four): a law known to fail in one DOF gets a score that orders the flights by their
    distance to that failure instead of the other DOFs' noise-level terms. Then ``max(r, 1)`` for
    a flight of the event and ``min(r, 1 - 2^-53)`` for the others, so that ``score >= 1`` is the
    event itself whatever ``dofs`` (subset simulation's levels nest inside it; the estimators stay
    unbiased, only their efficiency depends on the score)."""
    if event.kind == "threshold":
        v = rows[event.metric].to_numpy(dtype=np.float64)
        return np.where(np.isfinite(v), v / event.threshold, np.inf)

    def col(name: str) -> np.ndarray:
        return rows[name].to_numpy(np.float64) if name in rows else np.zeros(len(rows))

    peaks = {"z": ("max_z", z_limit), "phi": ("max_phi", tilt_limit), "theta": ("max_theta", tilt_limit)}
    parts = [col(peaks[dof][0]) / peaks[dof][1] for dof in dofs if dof in peaks]
    if event.kind == "unstable":
        with np.errstate(divide="ignore", invalid="ignore"):
            for dof in dofs:
                floor = c.floor_z if dof == "z" else c.floor_att
                growing = np.minimum(
                    np.nan_to_num(col(f"growth_{dof}"), nan=0.0) / c.growth_rate,
                    col(f"tail_std_{dof}") / floor,
                )
                t_lim = np.nan_to_num(
                    col(f"t_limit_{dof}") if f"t_limit_{dof}" in rows else np.full(len(rows), np.inf),
                    nan=np.inf,
                )
                parts += [growing, c.limit_horizon / t_lim, col(f"tail_frac_{dof}") / c.near_limit]
        failed = (rows["status"] == "unstable").to_numpy()
    else:
        failed = rows["diverged"].to_numpy(bool)
    ratios = np.maximum(np.nan_to_num(np.vstack(parts), nan=0.0, posinf=np.inf), 0.0)
    r = np.sqrt(np.sum(ratios * ratios, axis=0))
    return np.where(failed, np.maximum(r, THRESHOLD), np.minimum(r, ALMOST))


# --------------------------------------------------------------------------------------------
# Random numbers and evaluations


class Draws:
    """Uniforms and standard normals from Threefry-2x32 counters under the key ``(k1, k2)``.

    Call ``b`` (0, 1, 2, ... in the order of the calls) draws its ``m`` numbers from the counters
    ``(b, 0 .. m - 1)``: :func:`~mfsmc_jax.streams.unit_uniform` of the two cipher words, normals
    by :func:`~mfsmc_jax.streams.standard_normal`. The numbers of a call depend only on the key and
    its position in the run, so a replayed run draws the same numbers.
    """

    def __init__(self, k1: int, k2: int):
        self.k1, self.k2, self.block = np.uint32(k1), np.uint32(k2), 0

    def uniform(self, shape: tuple[int, ...]) -> np.ndarray:
        m = int(np.prod(shape))
        block = np.full(m, self.block, dtype=np.uint32)
        w1, w2 = threefry2x32_numpy(self.k1, self.k2, block, np.arange(m, dtype=np.uint32))
        self.block += 1
        return unit_uniform(w1, w2).reshape(shape)

    def normal(self, shape: tuple[int, ...]) -> np.ndarray:
        return standard_normal(self.uniform(shape))


class Recorder:
    """Evaluates batches of ``z`` through ``score``, numbering them (noise ids 0, 1, 2, ... in
    the order flown) and keeping every evaluation with its labels.

    ``cache``: ``{id: score}`` of evaluations already made (a resumed run): a batch whose ids are
    all in it is answered from it (the algorithm replays to where it stopped). ``on_batch(rows)``
    is called with each newly evaluated batch (a DataFrame of :meth:`table`'s columns).
    """

    def __init__(
        self,
        score: Score,
        d: int,
        cache: Mapping[int, float] | None = None,
        on_batch: Callable[[pd.DataFrame], None] | None = None,
    ):
        self.score, self.d, self.cache, self.on_batch = score, d, dict(cache or {}), on_batch
        self.next_id = 0
        self.rows: list[dict[str, Any]] = []  # one dict of (n,) arrays per batch
        self.flown = 0  # evaluations made in this process (not from the cache)

    @property
    def flights(self) -> int:
        return self.next_id

    def evaluate(self, z: np.ndarray, **labels: Any) -> np.ndarray:
        """Scores ``(n,)`` of ``z`` ``(n, d)``; ``labels`` (scalars or ``(n,)`` arrays: ``stage``,
        ``level``, ``weight``, ``used``, ...) are kept beside each evaluation."""
        z = np.asarray(z, dtype=np.float64).reshape(-1, self.d)
        n = len(z)
        ids = np.arange(self.next_id, self.next_id + n, dtype=np.int64)
        if n and all(int(i) in self.cache for i in ids):
            s = np.array([self.cache[int(i)] for i in ids], dtype=np.float64)
            fresh = False
        else:
            s = np.asarray(self.score(z, ids), dtype=np.float64).reshape(n)
            fresh = True
        s = np.where(np.isnan(s), np.inf, s)  # no number: counted as failed
        self.next_id += n
        rows: dict[str, Any] = {"id": ids}
        for j in range(self.d):
            rows[f"z{j}"] = z[:, j]
        rows["score"] = s
        rows["failed"] = s >= THRESHOLD
        for name, value in labels.items():
            rows[name] = np.broadcast_to(np.asarray(value), (n,)).copy()
        self.rows.append(rows)
        if fresh:
            self.flown += n
            if self.on_batch is not None:
                self.on_batch(pd.DataFrame(rows))
        return s

    def set_last(self, name: str, value: Any) -> None:
        """Set a label of the latest batch (e.g. whether each candidate was accepted)."""
        self.rows[-1][name] = np.asarray(value)

    def label(self, ids: np.ndarray, name: str, value: Any) -> None:
        """Set the label ``name`` of the evaluations ``ids`` already recorded (NaN elsewhere)."""
        for rows in self.rows:
            mask = np.isin(rows["id"], ids)
            if mask.any():
                col = rows.setdefault(name, np.full(len(mask), np.nan))
                col[mask] = value

    def table(self) -> pd.DataFrame:
        """Every evaluation: ``id``, ``z0 .. z{d-1}``, ``score``, ``failed`` and the labels."""
        if not self.rows:
            return pd.DataFrame()
        return pd.concat([pd.DataFrame(r) for r in self.rows], ignore_index=True)


@dataclasses.dataclass
class Estimate:
    """A failure probability with its 95% interval.

    ``cov``: the estimator's coefficient of variation (its standard error over ``p``; inf when
    ``p = 0``); ``flights``: evaluations spent; ``history``: one row per batch or level
    (``flights``, ``p``, ``ci_low``, ``ci_high``, ``cov``); ``info``: the method's own numbers
    (effective sample size, levels, ...); ``reasons``: why the result cannot be trusted (empty:
    it can).
    """

    p: float
    ci_low: float
    ci_high: float
    cov: float
    flights: int
    method: str
    history: list[dict[str, float]] = dataclasses.field(default_factory=list)
    info: dict[str, Any] = dataclasses.field(default_factory=dict)
    reasons: list[str] = dataclasses.field(default_factory=list)

    @property
    def trustworthy(self) -> bool:
        return not self.reasons

    def half_width(self) -> float:
        """The larger side of the interval relative to ``p`` (0.3: "within +-30%")."""
        if not self.p > 0:
            return math.inf
        return max(self.p - self.ci_low, self.ci_high - self.p) / self.p

    def as_dict(self) -> dict[str, Any]:
        return {
            "p_fail": self.p,
            "ci_low": self.ci_low,
            "ci_high": self.ci_high,
            "cov": self.cov,
            "flights": self.flights,
            "method": self.method,
            **self.info,
        }


def clopper_pearson(k: int, n: int) -> tuple[float, float]:
    """The exact 95% interval of a binomial proportion ``k / n`` (beta quantiles)."""
    if n == 0:
        return (0.0, 1.0)
    lo = 0.0 if k == 0 else float(stats.beta.ppf(0.025, k, n - k + 1))
    hi = 1.0 if k == n else float(stats.beta.ppf(0.975, k + 1, n - k))
    return lo, hi


def binomial_cov(k: int, n: int) -> float:
    """C.o.v. of ``k / n``: ``sqrt((1 - p) / (n p))`` (inf for ``k = 0``)."""
    return math.sqrt((1 - k / n) / k) if k > 0 else math.inf


def lognormal_interval(p: float, cov: float) -> tuple[float, float]:
    """``p exp(-+1.96 s)``, ``s^2 = ln(1 + cov^2)``: a positive, skewed 95% interval."""
    if not p > 0 or not math.isfinite(cov):
        return (0.0, 1.0) if not p > 0 else (0.0, min(1.0, p * math.exp(10)))
    s = math.sqrt(math.log1p(cov * cov))
    return p * math.exp(-Z95 * s), min(1.0, p * math.exp(Z95 * s))


# --------------------------------------------------------------------------------------------
# Crude Monte Carlo


def crude(rec: Recorder, draws: Draws, *, budget: int, target_cov: float, batch: int = 1000) -> Estimate:
    """Crude Monte Carlo (module docstring): batches of ``batch`` prior draws until the c.o.v. is
    at most ``target_cov`` (with at least one failure) or ``budget`` evaluations are spent."""
    d, n, k, history = rec.d, 0, 0, []
    while n < budget:
        m = min(batch, budget - n)
        s = rec.evaluate(draws.normal((m, d)), stage=len(history), weight=1.0, used=True)
        n, k = n + m, k + int(np.sum(s >= THRESHOLD))
        lo, hi = clopper_pearson(k, n)
        cov = binomial_cov(k, n)
        history.append({"flights": rec.flights, "p": k / n, "ci_low": lo, "ci_high": hi, "cov": cov})
        if cov <= target_cov:
            break
    lo, hi = clopper_pearson(k, n)
    info = {"failures": k, "interval": "Clopper-Pearson"}
    return Estimate(k / n if n else math.nan, lo, hi, binomial_cov(k, n), rec.flights, "crude", history, info)


# --------------------------------------------------------------------------------------------
# Cross-entropy importance sampling


def _log_phi(z: np.ndarray) -> np.ndarray:
    """Log density of ``N(0, I)`` at the rows of ``z``."""
    return -0.5 * np.sum(z * z, axis=1) - 0.5 * z.shape[1] * math.log(2 * math.pi)


def _log_gauss(z: np.ndarray, mu: np.ndarray, chol: np.ndarray) -> np.ndarray:
    """Log density of ``N(mu, L L^T)`` at the rows of ``z`` (``chol`` = L, lower triangular)."""
    y = np.linalg.solve(chol, (z - mu).T).T
    logdet = 2 * np.sum(np.log(np.diag(chol)))
    return -0.5 * np.sum(y * y, axis=1) - 0.5 * logdet - 0.5 * z.shape[1] * math.log(2 * math.pi)


@dataclasses.dataclass
class Proposal:
    """The defensive mixture ``alpha N(0, I) + (1 - alpha) N(mu, L L^T)`` in z-space."""

    mu: np.ndarray
    chol: np.ndarray
    alpha: float

    def sample(self, draws: Draws, n: int) -> np.ndarray:
        d = len(self.mu)
        pick = draws.uniform((n,)) < self.alpha
        xi = draws.normal((n, d))
        return np.where(pick[:, None], xi, self.mu + xi @ self.chol.T)

    def weights(self, z: np.ndarray) -> np.ndarray:
        """``phi(z) / q(z)`` (at most ``1 / alpha``)."""
        lp = _log_phi(z)
        lg = _log_gauss(z, self.mu, self.chol)
        lq = np.logaddexp(math.log(self.alpha) + lp, math.log1p(-self.alpha) + lg)
        return np.exp(lp - lq)


def importance(
    rec: Recorder,
    draws: Draws,
    *,
    budget: int,
    target_cov: float,
    n: int = 1000,
    rho: float = 0.1,
    alpha: float = 0.1,
    max_adapt: int = 15,
    min_ess: float = 30.0,
    min_std: float = 1.0,
    smooth: bool = False,
    min_refit: float = 10.0,
) -> Estimate:
    """Cross-entropy adaptive importance sampling (module docstring), ``n`` draws per
    generation. Adaptation: at most ``max_adapt`` generations (and never more than half the
    budget); the proposal's standard deviations are kept at ``min_std`` or more (an eigenvalue
    floor of its covariance).

    ``smooth``: a generation's elites are its top ``rho`` by the score's least-squares fit over
    ``z`` (:func:`smoothed_scores`, from every generation so far) instead of by the scores. With
    noise per flight the score is random given ``z``, and where the noise moves a score term that
    has little to do with the failure a generation's top scores are mostly lucky noise: the
    levels stall (measured: ``docs/reliability.md``). The levels, and so the end of the
    adaptation (a generation with ``rho n`` failures or more), stay the real scores'; then the
    proposal is fitted once to the real failures of all generations, each weighted ``phi / q`` by
    the proposal that drew it (a consistent estimate of ``z``'s law given failure, the
    cross-entropy optimum), when their effective number is at least ``min_refit``. The fit only
    steers the adaptation: the estimate uses the frozen proposal's flights' own failures, so it
    stays unbiased either way."""
    d = rec.d
    prop = Proposal(np.zeros(d), np.eye(d), alpha)
    history: list[dict[str, float]] = []
    levels: list[float] = []
    seen_z: list[np.ndarray] = []
    seen_s: list[np.ndarray] = []
    seen_w: list[np.ndarray] = []
    stage = 0
    while stage < max_adapt and rec.flights + n <= budget // 2:
        z = prop.sample(draws, n)
        w = prop.weights(z)
        s = rec.evaluate(z, stage=stage, weight=w, used=False)
        seen_z.append(z)
        seen_s.append(s)
        seen_w.append(w)
        level = min(THRESHOLD, float(np.quantile(s, 1 - rho)))
        levels.append(level)
        elite = s >= level
        if smooth and level < THRESHOLD:  # the elites by the fit; the level stays the scores'
            fit = smoothed_scores(np.concatenate(seen_z), np.concatenate(seen_s), z)
            elite = fit >= np.quantile(fit, 1 - rho)
        prop = _fitted_proposal(z[elite], w[elite], min_std, alpha)
        history.append(
            {"flights": rec.flights, "p": math.nan, "ci_low": math.nan, "ci_high": math.nan, "cov": math.inf}
        )
        stage += 1
        if level >= THRESHOLD:
            break
    refit = False
    if smooth:  # the last step on the real failures of every generation, weighted to the prior
        zs, ss, ws = (np.concatenate(x) for x in (seen_z, seen_s, seen_w))
        failed = ss >= THRESHOLD
        y = ws[failed]
        if failed.any() and np.sum(y) ** 2 / np.sum(y * y) >= min_refit:
            prop, refit = _fitted_proposal(zs[failed], y, min_std, alpha), True
    adapt_flights = rec.flights
    ys: list[np.ndarray] = []
    est = (math.nan, 0.0, 1.0, math.inf, 0.0)
    while rec.flights < budget:
        m = min(n, budget - rec.flights)
        z = prop.sample(draws, m)
        w = prop.weights(z)
        s = rec.evaluate(z, stage=stage, weight=w, used=True)
        ys.append(np.where(s >= THRESHOLD, w, 0.0))
        stage += 1
        est = _is_estimate(np.concatenate(ys))
        p, lo, hi, cov, ess = est
        history.append({"flights": rec.flights, "p": p, "ci_low": lo, "ci_high": hi, "cov": cov})
        if cov <= target_cov and ess >= min_ess:
            break
    p, lo, hi, cov, ess = est
    info = {
        "ess": ess,
        "failures": int(sum(int(np.sum(y > 0)) for y in ys)),
        "adapt_flights": adapt_flights,
        "levels": levels,
        "reached_threshold": bool(levels and levels[-1] >= THRESHOLD),
        "refit_on_failures": refit,
        "proposal_mean": prop.mu.tolist(),
        "proposal_std": np.sqrt(np.diag(prop.chol @ prop.chol.T)).tolist(),
        "defensive": alpha,
        "interval": "normal (weights' variance)",
        "degenerate": bool(ess < min_ess),
    }
    return Estimate(p, lo, hi, cov, rec.flights, "importance", history, info)


SMOOTH_CAP = 2.0 * THRESHOLD  # scores above it count as it in the fit (a failure's size)


def smoothed_scores(z_fit: np.ndarray, s_fit: np.ndarray, z: np.ndarray) -> np.ndarray:
    """The least-squares quadratic in ``z`` (constant, ``z_i``, ``z_i z_j`` for ``i <= j``) of
    the scores ``min(s, SMOOTH_CAP)`` of the points ``z_fit``, evaluated at ``z``: an estimate of
    a point's mean score over the noise (capped, so that how far a flight overshot the failure
    does not outweigh whether it failed). ``z_fit`` ``(m, d)``, ``s_fit`` ``(m,)``, ``z``
    ``(n, d)`` -> ``(n,)``."""

    def features(x: np.ndarray) -> np.ndarray:
        i, j = np.triu_indices(x.shape[1])
        return np.hstack([np.ones((len(x), 1)), x, x[:, i] * x[:, j]])

    y = np.minimum(np.nan_to_num(s_fit, nan=SMOOTH_CAP, posinf=SMOOTH_CAP), SMOOTH_CAP)
    coef = np.linalg.lstsq(features(z_fit), y, rcond=None)[0]
    return features(z) @ coef


def _fitted_proposal(z: np.ndarray, w: np.ndarray, min_std: float, alpha: float) -> Proposal:
    """The defensive mixture whose Gaussian has the ``w``-weighted mean and covariance of the
    rows of ``z`` (the cross-entropy update), its eigenvalues floored at ``min_std^2``."""
    we = w / np.sum(w)
    mu = we @ z
    dz = z - mu
    cov = (we[:, None] * dz).T @ dz
    vals, vecs = np.linalg.eigh((cov + cov.T) / 2)
    cov = (vecs * np.maximum(vals, min_std**2)) @ vecs.T
    return Proposal(mu, np.linalg.cholesky(cov), alpha)


def _is_estimate(y: np.ndarray) -> tuple[float, float, float, float, float]:
    """``(p, lo, hi, cov, ess)`` of the weighted indicators ``y``."""
    m = len(y)
    p = float(np.mean(y))
    if not p > 0:
        return 0.0, 0.0, 1.0, math.inf, 0.0
    se = float(np.std(y, ddof=1)) / math.sqrt(m) if m > 1 else math.inf
    ess = float(np.sum(y) ** 2 / np.sum(y * y))
    return p, max(0.0, p - Z95 * se), min(1.0, p + Z95 * se), se / p, ess


# --------------------------------------------------------------------------------------------
# Subset simulation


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
        prod = sum(
            float(np.sum(ind[j, : lengths[j] - k] * ind[j, k : lengths[j]])) for j in np.flatnonzero(ok)
        )
        gamma += 2 * (1 - k / L) * (prod / pairs - p * p) / r0
    return max(gamma, 0.0)


def _subset_run(
    rec: Recorder, draws: Draws, run: int, n: int, p0: float, r: float, max_levels: int
) -> dict[str, Any]:
    """One subset-simulation run: ``{"p", "cov", "levels": [...], "flights"}``."""
    d = rec.d
    start = rec.flights
    z = draws.normal((n, d))
    s = rec.evaluate(z, stage=run, level=0, chain=-1, weight=math.nan, used=True, accepted=True)
    ids = np.arange(rec.flights - n, rec.flights)
    chain_of = np.full(n, -1)
    step_of = np.zeros(n, dtype=int)
    lengths = np.ones(n, dtype=int)
    levels: list[dict[str, float]] = []
    p, delta2 = 1.0, 0.0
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
        delta2 += (1 - P) / (n * P) * (1 + gamma) if P > 0 else math.inf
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
    cov = math.sqrt(delta2) if p > 0 else math.inf
    return {"p": p, "cov": cov, "levels": levels, "flights": rec.flights - start}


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
    run complete; another run starts while the combined c.o.v. is above ``target_cov`` and the
    budget has room for one more run as long as the first (or ``runs`` runs exactly)."""
    results: list[dict[str, Any]] = []
    history: list[dict[str, float]] = []
    while True:
        results.append(_subset_run(rec, draws, len(results), n, p0, r, max_levels))
        p, cov = _combine(results)
        lo, hi = lognormal_interval(p, cov)
        history.append({"flights": rec.flights, "p": p, "ci_low": lo, "ci_high": hi, "cov": cov})
        if runs is not None:
            if len(results) >= runs:
                break
        elif cov <= target_cov or rec.flights + results[0]["flights"] > budget:
            break
    p, cov = _combine(results)
    lo, hi = lognormal_interval(p, cov)
    info = {
        "runs": len(results),
        "levels": [len(x["levels"]) for x in results],
        "run_p": [x["p"] for x in results],
        "run_cov": [x["cov"] for x in results],
        "level_table": [x["levels"] for x in results],
        "p0": p0,
        "n_per_level": n,
        "correlation": r,
        "interval": "log-normal, Au & Beck c.o.v. with chain correlation",
    }
    return Estimate(p, lo, hi, cov, rec.flights, "subset", history, info)


def _combine(results: Sequence[Mapping[str, Any]]) -> tuple[float, float]:
    """Mean of the runs' estimates and its c.o.v. (variance: sum of ``(p_r cov_r)^2`` / R^2)."""
    ps = np.array([x["p"] for x in results])
    var = np.array([(x["p"] * x["cov"]) ** 2 if x["p"] > 0 else 0.0 for x in results])
    p = float(np.mean(ps))
    if not p > 0:
        return 0.0, math.inf
    return p, float(math.sqrt(np.sum(var)) / len(ps) / p)


def estimate(
    method: str, rec: Recorder, draws: Draws, *, budget: int, target_cov: float, **settings: Any
) -> Estimate:
    """Run ``method`` (one of :data:`METHODS`) with its ``settings``."""
    from mfsmc_jax.analysis.rare_mixture import mixture  # it builds on this module

    fn = {"mixture": mixture, "crude": crude, "importance": importance, "subset": subset}[method]
    return fn(rec, draws, budget=budget, target_cov=target_cov, **settings)
