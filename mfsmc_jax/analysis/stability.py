"""Stability classes of flights and grid points: the one place that says "stable" (no JAX here).

A flight's class comes from its metrics columns (:mod:`mfsmc_jax.flight.metrics`), by the first rule that
applies, with the thresholds of :class:`Classify` (a sweep's ``[sweep.classify]`` table):

1. ``unstable``, cause ``diverged``: the flight hit a divergence limit (non-finite state,
   ``|phi|`` or ``|theta|`` beyond ``metrics.tilt_limit``, an Euler rate beyond
   ``metrics.rate_limit``, ``|z - z_ref|`` beyond ``metrics.z_error_limit``); ``t_fail`` says when.
2. ``unstable``, cause ``growing <dof>``: the envelope of a DOF's true error grows. The growth
   rate ``growth_<dof>`` [1/s] is the slope of the log of the error's standard deviation over
   successive windows of ``metrics.growth_window`` seconds in the last ``metrics.growth_span``
   (a fraction) of the flight, counting only windows in which that DOF's reference is constant
   and needing ``metrics.growth_min_windows`` of them (else NaN, and this rule does not apply);
   ``growth_se_<dof>`` is the slope's standard error: see :mod:`mfsmc_jax.flight.metrics`. A flight counts as growing when that rate exceeds
   ``growth_rate`` by more than ``growth_sigmas`` (2) standard errors of the fit
   (``growth_<dof> - 2 growth_se_<dof> > growth_rate``) and the spread in the last window,
   ``tail_std_<dof>``, is above the noise floor (``floor_z`` [m], ``floor_att`` [rad]), so that
   noise-level wander never counts. A rate above the threshold by less than that is not resolved
   by the fit (a mode too slow for the span, or noise): rule 4.
3. ``unstable``, cause ``drifting <dof>``: the error is heading for its divergence limit: at the
   trend of its last two windows it would reach the limit within ``limit_horizon`` seconds
   (``t_limit_<dof>``, inf when not approaching; yaw has no limit), or the RMS error of the last
   window is already ``near_limit`` of the limit or more (``tail_frac_<dof>``): a flight that
   ends 4.7 m off in altitude, with a 5 m limit, is not stable, whatever its last trend.
4. ``marginal``, cause ``growth unresolved <dof>``: the fitted rate is above ``growth_rate``
   and the spread above the floor, but within ``growth_sigmas`` standard errors of the threshold:
   the flight may grow; a longer flight would tell.
5. ``marginal``, cause ``oscillating <dof>``: bounded and not growing, but the oscillation index
   of a DOF over the last ``metrics.final_window`` seconds exceeds ``osc_att`` [rad/s] (angles)
   or ``osc_z`` [m/s]. The index is the excess total variation of the true error per second:
   0 for a monotone settle, about ``4 A f`` for a sustained oscillation of amplitude A and
   frequency f, ``2 A / final_window`` for one overshoot of size A. The default 0.1 marks a
   sustained 0.025 rad (1.4 deg) or 2.5 cm oscillation at 1 Hz, not a 5 cm or 0.05 rad overshoot
   left from the last manoeuvre.
6. ``stable`` otherwise.

The class of a group of flights (the seeds of a grid point) is :func:`group_class`, the one rule
of the maps, margins, report and page: ``stable`` when MORE than half of its flights are stable
(:data:`STABLE_SIDE`, the side the margin search and the maps' 50 % contour draw); otherwise the
class that more than half of its flights have; ``mixed`` where no class has more than half (an even
split included: a coin toss is not called stable). Beside a class goes the 95% Wilson interval of
the stable fraction (:func:`wilson`, :func:`group_stability`); a verdict that a group "is mostly X"
reads the interval (:meth:`GroupStability.surely`): more than half at 95% confidence.

The RMS errors of a group are summarised over one population, :func:`rms_population`: the flights
that did not diverge (a diverged flight's RMS covers only the ticks before it diverged), with the
number of diverged flights said beside it.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable, Mapping
from typing import cast

import numpy as np
import pandas as pd

from mfsmc_jax.names import ANGLES, DOFS  # noqa: F401 - ANGLES re-exported for callers

STATUSES = ("stable", "marginal", "unstable")  # from best to worst
SEVERITY = {s: i for i, s in enumerate(STATUSES)}


@dataclasses.dataclass(frozen=True)
class Classify:
    """Thresholds of the stability classes (module docstring); units in brackets.

    Attributes:
        osc_att: oscillation index above which an angle oscillates [rad/s].
        osc_z: the same for altitude [m/s].
        growth_rate: envelope growth rate above which an error grows [1/s]; 0.05/s doubles the
            envelope in 14 s.
        growth_sigmas: the growth must clear ``growth_rate`` by this many standard errors of
            its fit (``growth_se_<dof>``) to count as growing [-]; short of that it is unresolved.
        floor_z: noise floor of the altitude error in the last growth window [m].
        floor_att: noise floor of the angle errors [rad].
        limit_horizon: an error that would reach its divergence limit within this time at its
            final trend is drifting [s].
        near_limit: an error whose last-window RMS is this fraction of its divergence limit or
            more is drifting too.
    """

    osc_att: float = 0.1
    osc_z: float = 0.1
    growth_rate: float = 0.05
    growth_sigmas: float = 2.0
    floor_z: float = 0.02
    floor_att: float = 0.01
    limit_horizon: float = 10.0
    near_limit: float = 0.5

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in dataclasses.fields(cls))

    def as_dict(self) -> dict[str, float]:
        return dataclasses.asdict(self)


def classify_causes(table: pd.DataFrame, c: Classify = Classify()) -> tuple[pd.Series, pd.Series]:
    """``(status, cause)`` of each flight from its metrics columns (module docstring).

    Tables written before a metric existed (no ``growth_*``, ``t_limit_*`` or ``tail_frac_*``
    columns) are classed without the rules that need it.
    """
    n = len(table)
    status = np.full(n, "stable", dtype=object)
    cause = np.full(n, "", dtype=object)

    def mark(mask: np.ndarray, st: str, why: str) -> None:
        free = mask & (cause == "")
        status[free] = st
        cause[free] = why

    def col(name: str, missing: float) -> np.ndarray:
        """A metric column; ``missing`` where the table predates it (the rule then never fires)."""
        return table[name].to_numpy(float) if name in table else np.full(n, missing)

    mark(table["diverged"].to_numpy(bool), "unstable", "diverged")
    unresolved = {}
    for dof in DOFS:
        floor = c.floor_z if dof == "z" else c.floor_att
        g = np.nan_to_num(col(f"growth_{dof}", np.nan), nan=-np.inf)
        se = np.nan_to_num(col(f"growth_se_{dof}", 0.0))  # tables before growth_se: 0
        tail = np.nan_to_num(col(f"tail_std_{dof}", 0.0))
        above = (g > c.growth_rate) & (tail > floor)
        sure = g - c.growth_sigmas * se > c.growth_rate
        mark(above & sure, "unstable", f"growing {dof}")
        unresolved[dof] = above & ~sure
    for dof in DOFS:
        t_lim = np.nan_to_num(col(f"t_limit_{dof}", np.inf), nan=np.inf)
        near = np.nan_to_num(col(f"tail_frac_{dof}", 0.0)) >= c.near_limit
        mark((t_lim < c.limit_horizon) | near, "unstable", f"drifting {dof}")
    for dof in DOFS:
        mark(unresolved[dof], "marginal", f"growth unresolved {dof}")
    for dof in DOFS:
        limit = c.osc_z if dof == "z" else c.osc_att
        mark(table[f"osc_{dof}"].to_numpy(float) > limit, "marginal", f"oscillating {dof}")
    return (
        pd.Series(status, index=table.index, name="status"),
        pd.Series(cause, index=table.index, name="cause"),
    )


def classify(table: pd.DataFrame, c: Classify = Classify()) -> pd.Series:
    """Status of each flight (see :func:`classify_causes`)."""
    return classify_causes(table, c)[0]


def status_counts(statuses: Iterable[str]) -> dict[str, int]:
    counts = pd.Series(list(statuses), dtype=object).value_counts()
    return {s: int(cast(int, counts.get(s, 0))) for s in STATUSES}


STABLE_SIDE = 0.5  # a group of flights is on the stable side when MORE than this fraction is stable
MIXED = "mixed"  # the class of a group in which no class has more than half of the flights
WILSON_Z = 1.959963984540054  # the standard normal's 97.5 % quantile: a two-sided 95 % interval


def wilson(k: int, n: int) -> tuple[float, float]:
    """95% Wilson score interval ``(lo, hi)`` of a fraction ``k/n`` (NaNs for ``n = 0``):
    ``(p + z^2/2n -+ z sqrt(p(1-p)/n + z^2/4n^2)) / (1 + z^2/n)``, ``p = k/n``, ``z`` =
    :data:`WILSON_Z`."""
    if n == 0:
        return (math.nan, math.nan)
    z = WILSON_Z
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return (max(0.0, centre - half), min(1.0, centre + half))


def group_class(statuses: Iterable[str]) -> str:
    """The class of a group of flights (module docstring): ``stable`` when more than half are
    stable, else the class more than half have, else :data:`MIXED`; ``"n/a"`` for no flights."""
    s = list(statuses)
    if not s:
        return "n/a"
    counts = pd.Series(s, dtype=object).value_counts()
    top = str(counts.index[0])
    return top if counts.iloc[0] > STABLE_SIDE * len(s) else MIXED


@dataclasses.dataclass(frozen=True)
class GroupStability:
    """A group's class (:func:`group_class`) with the counts it comes from.

    Attributes:
        status: the class.
        n: the group's flights.
        counts: flights per status (every status of :data:`STATUSES`, and any other one held).
        lo, hi: the 95% Wilson interval of the stable fraction ``counts["stable"] / n``.
        repeated: the flights are one flight repeated (a configuration without randomness,
            e.g. perfect feedback without noise: every seed the same metrics), so the class is
            known without sampling error and "surely" means "all of them".
    """

    status: str
    n: int
    counts: dict[str, int]
    lo: float
    hi: float
    repeated: bool = False

    @property
    def fraction(self) -> float:
        """The stable fraction (NaN for no flights)."""
        return self.counts["stable"] / self.n if self.n else math.nan

    def surely(self, status: str) -> bool:
        """More than half of the flights are ``status`` at 95% confidence: the Wilson lower bound
        of that status's fraction is above :data:`STABLE_SIDE` (False for no flights); for
        ``repeated`` flights, all of them are."""
        if self.repeated:
            return bool(self.n) and self.counts.get(status, 0) == self.n
        return bool(self.n) and wilson(self.counts.get(status, 0), self.n)[0] > STABLE_SIDE

    def surely_not_stable(self) -> bool:
        """At most half of the flights are stable at 95% confidence: the Wilson upper bound of the
        stable fraction is below :data:`STABLE_SIDE` (False for no flights); for ``repeated``
        flights, none is stable."""
        if self.repeated:
            return bool(self.n) and self.counts.get("stable", 0) == 0
        return bool(self.n) and self.hi < STABLE_SIDE

    def text(self) -> str:
        """``"stable (7/8 stable [0.53, 0.98])"``: the class, the stable count and its interval."""
        if not self.n:
            return self.status
        return f"{self.status} ({self.counts['stable']}/{self.n} stable [{self.lo:.2f}, {self.hi:.2f}])"


def group_stability(statuses: Iterable[str], repeated: bool = False) -> GroupStability:
    """The class of a group of flights with its counts and the Wilson interval of its stable
    fraction; ``repeated``: the flights are one flight repeated (:func:`repeated_flights`)."""
    s = list(statuses)
    counts = status_counts(s)
    for extra in pd.unique(pd.Series(s, dtype=object)):
        counts.setdefault(str(extra), sum(x == extra for x in s))
    return GroupStability(group_class(s), len(s), counts, *wilson(counts["stable"], len(s)), repeated)


def repeated_flights(
    rows: pd.DataFrame, columns: Iterable[str] = ("rms_z", "rms_phi", "rms_theta", "rms_psi")
) -> bool:
    """Whether ``rows`` are one flight repeated: two or more rows whose ``columns`` are all equal
    (bit for bit; NaN equal to NaN), as a configuration without randomness flies on every seed."""
    cols = [c for c in columns if c in rows]
    if len(rows) < 2 or not cols:
        return False
    v = rows[cols].to_numpy(dtype=float)
    return bool(np.all((v == v[0]) | (np.isnan(v) & np.isnan(v[0]))))


def stable_fraction(statuses: Iterable[str]) -> float:
    """Fraction of flights classed ``stable`` (NaN for none)."""
    s = list(statuses)
    return sum(x == "stable" for x in s) / len(s) if s else math.nan


def stable_fractions(table: pd.DataFrame, by: str | list[str]) -> pd.Series:
    """Fraction of the flights classed ``stable`` in each group of ``table`` by ``by`` (a column
    or a list of columns): a Series indexed by the groups, in sorted order."""
    stable = (table["status"] == "stable").astype(np.float64)
    return cast(pd.Series, stable.groupby([table[c] for c in ([by] if isinstance(by, str) else by)]).mean())


def on_stable_side(fraction: np.ndarray | float, threshold: float = STABLE_SIDE) -> np.ndarray:
    """True where more than ``threshold`` of a group's flights are stable (an even split is not;
    NaN, a group of no flights, is not)."""
    return np.nan_to_num(np.asarray(fraction, dtype=np.float64), nan=0.0) > threshold


def stable_wilson(table: pd.DataFrame, by: str | list[str]) -> pd.DataFrame:
    """Per group of ``table`` by ``by`` (as :func:`stable_fractions`): columns ``fraction`` (the
    stable fraction), ``lo`` and ``hi`` (its 95% Wilson interval), ``n`` (flights) and ``status``
    (:func:`group_class`)."""
    names = [by] if isinstance(by, str) else list(by)
    groups = cast(pd.Series, table["status"]).astype(object).groupby([table[c] for c in names])
    rows = {key: group_stability(g) for key, g in groups}
    if not rows:
        empty = pd.MultiIndex.from_arrays([[]] * len(names), names=names)
        return pd.DataFrame({c: [] for c in ("fraction", "lo", "hi", "n", "status")}, index=empty)
    out = pd.DataFrame(
        {
            "fraction": [g.fraction for g in rows.values()],
            "lo": [g.lo for g in rows.values()],
            "hi": [g.hi for g in rows.values()],
            "n": [g.n for g in rows.values()],
            "status": [g.status for g in rows.values()],
        },
        index=pd.Index(list(rows))
        if isinstance(by, str)
        else pd.MultiIndex.from_tuples([cast(tuple, k) for k in rows]),
    )
    out.index.names = names
    return out


RMS_POPULATION = "not diverged"  # the flights whose RMS errors a summary covers


@dataclasses.dataclass(frozen=True)
class RmsPopulation:
    """The flights whose RMS errors a summary covers (:func:`rms_population`).

    Attributes:
        mask: one bool per row of the table: the flight counts.
        n: flights in the table; ``used``: flights counted; ``diverged``: flights left out.
    """

    mask: np.ndarray
    n: int
    used: int
    diverged: int

    @property
    def text(self) -> str:
        """``"310 of 320 flights (not diverged; 10 diverged)"``."""
        return f"{self.used} of {self.n} flights ({RMS_POPULATION}; {self.diverged} diverged)"

    @property
    def label(self) -> str:
        """``"RMS over 310 of 320 flights (not diverged; 10 diverged)"``."""
        return f"RMS over {self.text}"

    @property
    def diverged_fraction(self) -> float:
        return self.diverged / self.n if self.n else math.nan


def rms_population(table: pd.DataFrame) -> RmsPopulation:
    """The default RMS population of every summary (terminal, page, report, notebooks): the
    flights that did not diverge (``diverged`` false), since a diverged flight's RMS covers only
    the ticks before it diverged. A table without a ``diverged`` column counts every flight."""
    n = len(table)
    if "diverged" in table:
        div = cast(pd.Series, table["diverged"]).to_numpy(dtype=bool)
    else:
        div = np.zeros(n, dtype=bool)
    return RmsPopulation(~div, n, int(n - div.sum()), int(div.sum()))


def classify_from_mapping(values: Mapping[str, float], c: Classify = Classify()) -> tuple[str, str]:
    """``(status, cause)`` of one flight given as a mapping of metric names to values."""
    table = pd.DataFrame([dict(values)])
    status, cause = classify_causes(table, c)
    return str(status.iloc[0]), str(cause.iloc[0])
