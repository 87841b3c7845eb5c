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
# Crude Monte Carlo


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
