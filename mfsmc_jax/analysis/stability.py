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
   and needing ``metrics.growth_min_windows`` of them (else NaN, and this rule does not apply):
   see :mod:`mfsmc_jax.flight.metrics`. A flight counts as growing when that rate exceeds
   ``growth_rate`` and the spread in the last window, ``tail_std_<dof>``, is above the noise
   floor (``floor_z`` [m], ``floor_att`` [rad]), so that noise-level wander never counts.
3. ``unstable``, cause ``drifting <dof>``: the error is heading for its divergence limit: at the
   trend of its last two windows it would reach the limit within ``limit_horizon`` seconds
   (``t_limit_<dof>``, inf when not approaching; yaw has no limit), or the RMS error of the last
   window is already ``near_limit`` of the limit or more (``tail_frac_<dof>``): a flight that
   ends 4.7 m off in altitude, with a 5 m limit, is not stable, whatever its last trend.
4. ``marginal``, cause ``oscillating <dof>``: bounded and not growing, but the oscillation index
   of a DOF over the last ``metrics.final_window`` seconds exceeds ``osc_att`` [rad/s] (angles)
   or ``osc_z`` [m/s]. The index is the excess total variation of the true error per second:
   0 for a monotone settle, about ``4 A f`` for a sustained oscillation of amplitude A and
   frequency f, ``2 A / final_window`` for one overshoot of size A. The default 0.1 marks a
   sustained 0.025 rad (1.4 deg) or 2.5 cm oscillation at 1 Hz, not a 5 cm or 0.05 rad overshoot
   left from the last manoeuvre.
5. ``stable`` otherwise.

The class of a grid point (several seeds) is :func:`majority`: the most frequent class, a tie
going to the worse class (a robustness map should not call a coin toss stable).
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
    for dof in DOFS:
        floor = c.floor_z if dof == "z" else c.floor_att
        g = np.nan_to_num(col(f"growth_{dof}", np.nan), nan=-np.inf)
        tail = np.nan_to_num(col(f"tail_std_{dof}", 0.0))
        mark((g > c.growth_rate) & (tail > floor), "unstable", f"growing {dof}")
    for dof in DOFS:
        t_lim = np.nan_to_num(col(f"t_limit_{dof}", np.inf), nan=np.inf)
        near = np.nan_to_num(col(f"tail_frac_{dof}", 0.0)) >= c.near_limit
        mark((t_lim < c.limit_horizon) | near, "unstable", f"drifting {dof}")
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


def majority(statuses: Iterable[str]) -> str:
    """The most frequent class of a group of flights; a tie goes to the worse class; ``"n/a"``
    for no flights."""
    counts = pd.Series(list(statuses), dtype=object).value_counts()
    if counts.empty:
        return "n/a"
    top = cast(pd.Series, counts[counts == counts.max()]).index
    return max(top, key=lambda s: SEVERITY.get(s, -1))


def status_counts(statuses: Iterable[str]) -> dict[str, int]:
    counts = pd.Series(list(statuses), dtype=object).value_counts()
    return {s: int(cast(int, counts.get(s, 0))) for s in STATUSES}


STABLE_SIDE = 0.5  # a group of flights is on the stable side when MORE than this fraction is stable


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


def classify_from_mapping(values: Mapping[str, float], c: Classify = Classify()) -> tuple[str, str]:
    """``(status, cause)`` of one flight given as a mapping of metric names to values."""
    table = pd.DataFrame([dict(values)])
    status, cause = classify_causes(table, c)
    return str(status.iloc[0]), str(cause.iloc[0])
