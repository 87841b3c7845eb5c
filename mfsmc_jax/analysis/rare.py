"""Failure probabilities with confidence: crude Monte Carlo, cross-entropy importance sampling and
subset simulation, on a generic score in the standard-normal space (no JAX, no flights).

The problem every method solves: inputs ``z ~ N(0, I_d)`` (the uncertain parameters, mapped to
their distributions by the caller: ``x_j = F_j^-1(Phi(z_j))``, the inverse CDF of the axis'
truncated law) and a noise realisation ``omega`` named by an integer id (each evaluation gets a
fresh id: a fresh, independent draw of the noise); a score ``s = score(z, ids)`` (``(n, d)``,
``(n,)`` -> ``(n,)``, float64, ``+inf`` allowed) whose event ``s >= 1`` (:data:`THRESHOLD`) is the
failure. The estimate is ``p = P(s >= 1)`` over ``z`` AND ``omega``.

* :func:`crude`: prior draws, counted in the order flown until the ``K``-th failure (inverse
  binomial sampling, ``K`` from the target c.o.v.) or the budget: ``p = (K - 1) / (N - 1)``
  with the exact negative-binomial interval, or ``k / B`` with the exact (Clopper-Pearson)
  interval at the budget; both unbiased for this stop (``k / n`` at a stop on the c.o.v. is not).
* :func:`importance`: the cross-entropy method (Rubinstein; multilevel, elite fraction ``rho``)
  adapts a Gaussian ``N(mu, C)`` (full covariance) in z-space, each generation one batch; the
  proposal is the defensive mixture ``q = alpha N(0, I) + (1 - alpha) N(mu, C)``, so the weight
  ``w = phi(z) / q(z) <= 1 / alpha`` (the guard against a degenerate proposal: bounded weights,
  finite variance whatever the proposal). Once a generation's elite level reaches the threshold
  the proposal is frozen and only the draws from the frozen proposal estimate
  ``p = mean(w 1{s >= 1})``, with variance ``var(w 1{s >= 1}) / n`` (the stop's c.o.v.) and a
  BCa bootstrap 95% interval over those draws (:func:`bca_interval`: skewed weights give a
  skewed interval); the effective sample size ``(sum y)^2 / sum y^2`` of ``y = w 1{s >= 1}``
  is reported and the sequential stop also waits for it to reach ``min_ess``. The noise is drawn nominally (fresh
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
  samples are independent): the levels taken as independent, a lower bound; beside it Au &
  Beck's bound for fully correlated levels, ``delta = sum_l delta_l``, which gives one run's
  interval, log-normal: ``p exp(-+1.96 sqrt(ln(1 + delta^2)))``. Several independent runs may
  be made (``runs`` or a target c.o.v.): the estimate is their mean, its c.o.v. the spread
  between the runs where it is larger than the bound (:func:`combine_runs`): never the runs'
  model variances alone. A run whose levels stall
  or never reach the failure gives an upper bound of P(failure), not an estimate of it.

Each method ends by filling the :class:`Estimate`'s ``reasons`` not to trust it
(:func:`trust_reasons`, one small check per reason; :func:`advice` says what to do).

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

    def words(self, m: int) -> np.ndarray:
        """``m`` raw cipher words (uint32) of the next call (e.g. to seed another generator)."""
        block = np.full((m + 1) // 2, self.block, dtype=np.uint32)
        w1, w2 = threefry2x32_numpy(self.k1, self.k2, block, np.arange(len(block), dtype=np.uint32))
        self.block += 1
        return np.concatenate([w1, w2])[:m]

    def substream(self, tag: int) -> Draws:
        """Draws of their own under a key derived from this one and ``tag`` (the counters
        ``(2^32 - 1, tag)``, a call this stream never reaches): another role's numbers, which
        neither take from nor shift this stream's calls."""
        w1, w2 = threefry2x32_numpy(
            self.k1, self.k2, np.array([0xFFFFFFFF], dtype=np.uint32), np.array([tag], dtype=np.uint32)
        )
        return Draws(int(w1[0]), int(w2[0]))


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
        ids = np.asarray(ids)
        for rows in self.rows:  # a batch's ids are consecutive: select by their range
            first, n = int(rows["id"][0]) if len(rows["id"]) else 0, len(rows["id"])
            inside = ids[(ids >= first) & (ids < first + n)]
            if len(inside):
                col = rows.setdefault(name, np.full(n, np.nan))
                col[inside - first] = value

    def table(self) -> pd.DataFrame:
        """Every evaluation: ``id``, ``z0 .. z{d-1}``, ``score``, ``failed`` and the labels."""
        if not self.rows:
            return pd.DataFrame()
        return pd.concat([pd.DataFrame(r) for r in self.rows], ignore_index=True)


MIN_FAILURES = 10  # fewer failures seen than this: the interval rests on too few (trust_reasons)
CRUDE_30 = (Z95 / 0.3) ** 2  # crude's flights to a +-30% 95% interval, times p / (1 - p)


@dataclasses.dataclass
class Estimate:
    """A failure probability with its 95% interval, and the reasons not to trust it.

    ``p``: the estimate (NaN where the method has none, e.g. a subset run that never reached the
    failure level: then ``[ci_low, ci_high]`` bounds P(failure) and ``info["upper_bound"]`` is
    what the levels reached); ``cov``: the estimator's coefficient of variation (its standard
    error over ``p``; inf when ``p = 0``); ``flights``: evaluations spent; ``history``: one row
    per batch or level (``flights``, ``p``, ``ci_low``, ``ci_high``, ``cov``); ``info``: the
    method's own numbers (effective sample size, levels, ...); ``reasons``: why the result is not
    to be trusted, one sentence each (:func:`trust_reasons`; empty: a result to trust).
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
        """No reason not to trust it (``reasons`` is empty)."""
        return not self.reasons

    def half_width(self) -> float:
        """The larger side of the interval relative to ``p`` (0.3: "within +-30%")."""
        if not self.p > 0:
            return math.inf
        return max(self.p - self.ci_low, self.ci_high - self.p) / self.p

    def sides(self) -> tuple[float, float]:
        """The interval's two sides relative to ``p``: ``(p - ci_low, ci_high - p) / p`` (inf, inf
        without a positive ``p``); an asymmetric interval has two different sides."""
        if not self.p > 0:
            return math.inf, math.inf
        return (self.p - self.ci_low) / self.p, (self.ci_high - self.p) / self.p

    def sides_text(self) -> str:
        """``"-45%/+261%"`` (:meth:`sides`), ``"+-20%"`` when both round the same."""
        lo, hi = self.sides()
        if not (math.isfinite(lo) and math.isfinite(hi)):
            return "no relative interval"
        a, b = f"{100 * lo:.0f}", f"{100 * hi:.0f}"
        return f"+-{a}%" if a == b else f"-{a}%/+{b}%"

    def as_dict(self) -> dict[str, Any]:
        return {
            "p_fail": self.p,
            "ci_low": self.ci_low,
            "ci_high": self.ci_high,
            "cov": self.cov,
            "flights": self.flights,
            "method": self.method,
            "trustworthy": self.trustworthy,
            "reasons": list(self.reasons),
            **self.info,
        }


# --------------------------------------------------------------------------------------------
# When not to trust an estimate: one small check per reason, then all of them


def check_failures(failures: int, min_failures: int = MIN_FAILURES) -> str | None:
    """A reason when fewer than ``min_failures`` failing flights were seen."""
    if failures >= min_failures:
        return None
    return (
        f"{failures} failing flight(s) seen, fewer than {min_failures}: the interval rests on too "
        f"few failures to be sure of"
    )


def check_ess(ess: float, min_ess: float) -> str | None:
    """A reason when the effective sample size ``(sum y)^2 / sum y^2`` of the weighted failures
    is below ``min_ess``."""
    if ess >= min_ess:
        return None
    return (
        f"effective sample size {ess:.1f} below its floor {min_ess:g}: a few heavy weights carry the "
        f"estimate, and the interval cannot see the weights it missed"
    )


def check_cov(cov: float, target_cov: float) -> str | None:
    """A reason when the c.o.v. (the conservative one, where a method has two) is above the
    target: the budget ran out first."""
    if cov <= target_cov:
        return None
    if not math.isfinite(cov):
        return f"no c.o.v. (no positive estimate), so not the target {target_cov:g}: the budget ran out first"
    return f"c.o.v. {cov:.3g} above the target {target_cov:g}: the budget ran out before the target was met"


def check_reached(reached: bool, last_level: float | None = None) -> str | None:
    """A reason when the method's levels never reached the failure event ``score >= 1``."""
    if reached:
        return None
    at = f" (the last level at score {last_level:.3g}, the failure at 1)" if last_level is not None else ""
    return f"the failure level was never reached{at}: the samples may have missed where failures lie"


def check_stalled(stalled: int) -> str | None:
    """A reason when ``stalled`` levels made no progress (every sample at or above the threshold)."""
    if not stalled:
        return None
    return (
        f"{stalled} level(s) stalled (every sample at or above its threshold): the score does not "
        f"lead to the failure from there, and the product of the levels is only an upper bound"
    )


def trust_reasons(
    estimate: Estimate,
    *,
    target_cov: float,
    min_ess: float | None = None,
    min_failures: int = MIN_FAILURES,
) -> list[str]:
    """Every reason not to trust ``estimate`` (empty: trust it), from its ``cov`` and the
    ``info`` keys any method may fill: ``failures`` (failing flights behind the estimate),
    ``ess`` (checked when ``min_ess`` is given), ``reached_threshold`` (with ``last_level``),
    ``stalled_levels``. Each reason is one of :func:`check_failures`, :func:`check_ess`,
    :func:`check_cov`, :func:`check_reached`, :func:`check_stalled`, in that order."""
    info = estimate.info
    found = []
    if "reached_threshold" in info:
        found.append(check_reached(bool(info["reached_threshold"]), info.get("last_level")))
    found.append(check_stalled(int(info.get("stalled_levels", 0))))
    if "failures" in info:
        found.append(check_failures(int(info["failures"]), min_failures))
    if min_ess is not None and "ess" in info:
        found.append(check_ess(float(info["ess"]), min_ess))
    found.append(check_cov(estimate.cov if estimate.p > 0 else math.inf, target_cov))
    return [r for r in found if r is not None]


def advice(estimate: Estimate, *, target_cov: float) -> list[str]:
    """What to do about an untrustworthy ``estimate``, one line each: a larger budget (the
    flights the target needs if the c.o.v. falls as ``1 / sqrt(flights)``, from the current
    c.o.v.), another method, and a crude run of ``42.7 (1 - p) / p`` flights (a +-30% interval;
    from the interval's upper end when there is no positive estimate: then at least that)."""
    out = []
    if estimate.p > 0 and math.isfinite(estimate.cov) and estimate.cov > target_cov:
        need = _round_up(estimate.flights * (estimate.cov / target_cov) ** 2)
        out.append(
            f"a larger budget: about {need:,} flights for the target c.o.v. {target_cov:g} "
            f"(--budget {need}; from the c.o.v. {estimate.cov:.3g} after {estimate.flights:,})"
        )
    elif estimate.info.get("reached_threshold") is False:
        more = _round_up(2 * estimate.flights)
        out.append(
            f"a larger budget (e.g. --budget {more}), so that the levels can go on to the failure "
            f"(importance sampling adapts on at most half the budget)"
        )
    others = [m for m in METHODS if m != estimate.method]
    out.append("another method: " + " or ".join(f"--method {m}" for m in others))
    ref = estimate.p if estimate.p > 0 else estimate.ci_high
    if 0 < ref < 1:
        n = _round_up(CRUDE_30 * (1 - ref) / ref)
        near = "" if estimate.p > 0 else "at least "
        out.append(
            f"a crude run of {near}{n:,} flights (--method crude --budget {n} --target-cov 0.15): "
            f"a +-30% interval at p = {ref:.3g}, with no score, proposal or levels to go wrong"
        )
    return out


def _round_up(n: float) -> int:
    """``n`` rounded up to two significant digits (at least 1,000)."""
    n = max(float(n), 1000.0)
    step = 10 ** max(int(math.floor(math.log10(n))) - 1, 0)
    return int(math.ceil(n / step) * step)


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
    y_all = np.concatenate(ys) if ys else np.zeros(0)
    if p > 0:  # the reported interval: BCa bootstrap over the frozen proposal's draws
        lo, hi = bca_interval(y_all, draws.substream(BOOTSTRAP_TAG))
        history[-1].update(ci_low=lo, ci_high=hi)
    info = {
        "ess": ess,
        "failures": int(np.sum(y_all > 0)),
        "estimate_flights": int(len(y_all)),
        "adapt_flights": adapt_flights,
        "levels": levels,
        "reached_threshold": bool(levels and levels[-1] >= THRESHOLD),
        "refit_on_failures": refit,
        "proposal_mean": prop.mu.tolist(),
        "proposal_std": np.sqrt(np.diag(prop.chol @ prop.chol.T)).tolist(),
        "defensive": alpha,
        "interval": f"BCa bootstrap ({BOOTSTRAP_RESAMPLES} resamples of the frozen proposal's draws)",
        "degenerate": bool(ess < min_ess),
        "last_level": levels[-1] if levels else None,
    }
    # the proposal steers the estimate only; one fitted on real failures (``smooth``) has reached them
    info["reached_threshold"] = bool(info["reached_threshold"] or refit)
    est_ = Estimate(p, lo, hi, cov, rec.flights, "importance", history, info)
    est_.reasons = trust_reasons(est_, target_cov=target_cov, min_ess=min_ess)
    return est_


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


BOOTSTRAP_TAG = 0xB007  # the bootstrap's own stream under the sampler's key (Draws.substream)
BOOTSTRAP_RESAMPLES = 2000


def bca_interval(y: np.ndarray, draws: Draws, resamples: int = BOOTSTRAP_RESAMPLES) -> tuple[float, float]:
    """The 95% BCa bootstrap interval (Efron 1987) of ``mean(y)``, ``y`` ``(m,)`` the weighted
    failure indicators ``w 1{s >= 1}`` of the frozen proposal's draws: their mean's law is skewed
    when a few heavy weights carry it, which the normal interval ignores.

    Resamples: ``resamples`` multinomial draws of the ``m`` indices; only the ``k`` nonzero
    ``y`` move a resample's mean, so each draws how many of its ``m`` picks fall on them,
    ``T ~ Binomial(m, k / m)``, then those ``T`` picks uniformly among them (the same law). Bias correction ``z0 = Phi^-1(#{t* < t} + #{t* = t}/2) / B``;
    acceleration of the mean from the jackknife, ``a = sum d^3 / (6 (sum d^2)^1.5)``,
    ``d = y - mean(y)``; the ends are the resamples' quantiles at
    ``Phi(z0 + (z0 + z) / (1 - a (z0 + z)))``, ``z = -+1.96``. ``draws`` seeds the resampling
    (a stream of its own: :meth:`Draws.substream`)."""
    m = len(y)
    t = float(np.mean(y)) if m else 0.0
    nz = y[y != 0]
    if not t > 0 or m < 2:
        return (0.0, 1.0)
    k = len(nz)
    rng = np.random.default_rng([int(w) for w in draws.words(4)])
    picks = rng.binomial(m, k / m, size=resamples)
    sums = np.zeros(resamples)
    for start in range(0, resamples, 250):  # chunks: bounded memory for large k
        t_c = picks[start : start + 250]
        vals = nz[rng.integers(0, k, size=int(t_c.sum()))]
        owner = np.repeat(np.arange(len(t_c)), t_c)
        sums[start : start + len(t_c)] = np.bincount(owner, weights=vals, minlength=len(t_c))
    tb = np.sort(sums / m)
    frac = (np.sum(tb < t) + 0.5 * np.sum(tb == t)) / len(tb)
    z0 = float(ndtri(min(max(frac, 0.5 / len(tb)), 1 - 0.5 / len(tb))))
    dev = y - t
    s2 = float(np.sum(dev * dev))
    a = float(np.sum(dev**3)) / (6 * s2**1.5) if s2 > 0 else 0.0
    ends = []
    for z in (-Z95, Z95):
        q = float(stats.norm.cdf(z0 + (z0 + z) / (1 - a * (z0 + z))))
        ends.append(float(np.quantile(tb, min(max(q, 0.0), 1.0))))
    return max(0.0, ends[0]), min(1.0, ends[1])


def pool(estimates: Sequence[Estimate], *, target_cov: float) -> Estimate:
    """Independent estimates of one probability (e.g. runs on other ``--seed`` s) pooled by the
    spread between them, not by their own variances (which each method may get wrong): ``p``
    their mean, the c.o.v. and log-normal interval of :func:`combine_runs` (the runs' spread, at
    least their own c.o.v. pooled: a guard against few runs that agree by chance);
    ``reasons``: every run's, prefixed by its number, then :func:`trust_reasons` of the pooled
    estimate (its failures in all, its c.o.v.)."""
    runs = [{"p": e.p, "cov_independent": e.cov, "cov_correlated": e.cov} for e in estimates if e.p == e.p]
    reasons = [f"run {i + 1}: {r}" for i, e in enumerate(estimates) for r in e.reasons]
    if len(runs) < len(estimates):
        reasons.append(f"{len(estimates) - len(runs)} run(s) without an estimate, left out")
    c = combine_runs(runs) if runs else {"p": math.nan, "cov": math.inf, "cov_between_runs": math.nan}
    lo, hi = lognormal_interval(c["p"], c["cov"])
    info = {
        "runs": len(runs),
        "run_p": [x["p"] for x in runs],
        "cov_between_runs": c["cov_between_runs"],
        "failures": int(sum(int(e.info.get("failures", 0)) for e in estimates)),
        "interval": "log-normal, the spread between the runs (at least their own c.o.v. pooled)",
    }
    flights = int(sum(e.flights for e in estimates))
    methods = sorted({e.method for e in estimates})
    est = Estimate(c["p"], lo, hi, c["cov"], flights, "+".join(methods), [], info)
    est.reasons = reasons + trust_reasons(est, target_cov=target_cov)
    return est


def estimate(
    method: str, rec: Recorder, draws: Draws, *, budget: int, target_cov: float, **settings: Any
) -> Estimate:
    """Run ``method`` (one of :data:`METHODS`) with its ``settings``."""
    from mfsmc_jax.analysis.rare_mixture import mixture  # it builds on this module

    fn = {"mixture": mixture, "crude": crude, "importance": importance, "subset": subset}[method]
    return fn(rec, draws, budget=budget, target_cov=target_cov, **settings)


# The methods of their own modules, named here too (``rare.crude``, ``rare.subset``): imported
# last, since they build on the names above.
from mfsmc_jax.analysis.rare_crude import (  # noqa: E402, F401
    binomial_estimate,
    crude,
    crude_failures_to_stop,
    inverse_binomial_estimate,
    inverse_binomial_interval,
)
from mfsmc_jax.analysis.rare_subset import _correlation_factor, _subset_run, combine_runs, subset  # noqa: E402, F401
