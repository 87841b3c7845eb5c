"""Bounded black-box minimisation by CMA-ES, in normalised coordinates: what tune and falsify search with.

* :class:`Box`: the map between a point ``x`` in ``[lo, hi]`` (natural units) and normalised
  coordinates ``u`` in ``[0, 1]^n``, logarithmic where ``lo > 0``;
* :func:`minimise`: the reference CMA-ES (the ``cma`` package, Hansen) driven by ask/tell on a
  pluggable ``evaluate`` of a whole generation (a ``(population, n)`` matrix -> ``(population,)``
  costs), with one history row per generation (:data:`HISTORY_COLUMNS` and the best point).

No JAX and no flights here: :mod:`mfsmc_jax.engine.tune` and :mod:`mfsmc_jax.engine.falsify` fly
the candidates, :mod:`mfsmc_jax.plotting.tune` draws the history in the box's coordinates.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import pandas as pd

from mfsmc_jax.runtime import finished_value
from mfsmc_jax.streams import cmaes_seed

Evaluate = Callable[[np.ndarray], np.ndarray]  # (population, n) gains -> (population,) costs


@dataclasses.dataclass(frozen=True)
class Box:
    """The map between gains ``x`` in ``[lo, hi]`` and normalised coordinates ``u`` in ``[0, 1]``:
    ``u = log(x / lo) / log(hi / lo)`` where ``lo > 0`` (a gain's decades explored evenly),
    ``u = (x - lo) / (hi - lo)`` elsewhere."""

    lo: np.ndarray
    hi: np.ndarray

    @classmethod
    def of(cls, lo: Sequence[float], hi: Sequence[float]) -> Box:
        return cls(np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64))

    @property
    def log(self) -> np.ndarray:
        return self.lo > 0

    def _ends(self) -> tuple[np.ndarray, np.ndarray]:
        safe_lo = np.where(self.log, self.lo, 1.0)
        safe_hi = np.where(self.log, self.hi, 1.0)
        a = np.where(self.log, np.log(safe_lo), self.lo)
        b = np.where(self.log, np.log(safe_hi), self.hi)
        return a, b

    def to_unit(self, x: np.ndarray) -> np.ndarray:
        a, b = self._ends()
        x = np.asarray(x, dtype=np.float64)
        t = np.where(self.log, np.log(np.where(self.log, np.maximum(x, 1e-300), 1.0)), x)
        return (t - a) / (b - a)

    def from_unit(self, u: np.ndarray) -> np.ndarray:
        a, b = self._ends()
        t = a + np.clip(np.asarray(u, dtype=np.float64), 0.0, 1.0) * (b - a)
        x = np.where(self.log, np.exp(t), t)
        return np.clip(x, self.lo, self.hi)


# --------------------------------------------------------------------------------------------
# The optimiser loop


HISTORY_COLUMNS = ("generation", "flights", "best_cost", "pop_mean", "pop_min", "pop_max", "sigma")


@dataclasses.dataclass
class SearchResult:
    """What a search found: best gains and cost, the starting cost, one history row per generation."""

    best: np.ndarray  # gains (natural units)
    best_cost: float
    start_cost: float
    history: pd.DataFrame
    generations: int
    evaluations: int  # candidates evaluated
    stop: str  # why it stopped: "budget", a CMA-ES criterion, or "interrupted"
    interrupted: bool = False


def minimise(
    evaluate: Evaluate,
    start: Sequence[float],
    box: Box,
    *,
    sigma0: float,
    population: int,
    generations: int,
    seed: int = 0,
    names: Sequence[str] | None = None,
    per_candidate: int = 1,
    on_generation: Callable[[pd.DataFrame], str | None] | None = None,
) -> SearchResult:
    """CMA-ES on ``evaluate`` in ``box``'s normalised coordinates, from ``start``.

    ``evaluate`` gets a ``(population, n)`` matrix of gains (natural units) and returns their
    costs; the first generation's first row is ``start`` itself. ``per_candidate``: flights (or
    evaluations) per candidate, for the history's ``flights`` column. ``names``: the gain columns
    of the history (default ``x0, x1, ...``). ``on_generation(history)`` runs after each
    generation (to save it); a non-empty string it returns stops the search after that
    generation, with that string as the result's ``stop`` (falsify's stop at the first unstable
    flight). An :class:`~mfsmc_jax.runtime.Interrupted` from ``evaluate`` whose call finished
    (its ``value`` the costs) ends the search after that generation; any other Ctrl-C ends it
    before. Either way the result has ``interrupted`` set
    and the history of the generations finished. ``seed``: the optimiser's random numbers
    (cma's seed :func:`mfsmc_jax.streams.cmaes_seed`, ``seed + 1``: cma reads 0 as "seed from
    the clock").
    """
    import cma

    x0 = np.asarray(start, dtype=np.float64)
    n = len(x0)
    names = list(names) if names is not None else [f"x{i}" for i in range(n)]
    u0 = box.to_unit(x0)
    options = {
        "popsize": population,
        "bounds": [0.0, 1.0],
        "seed": cmaes_seed(seed),
        "verbose": -9,
        "verb_log": 0,
        "verb_disp": 0,
        "maxiter": max(generations, 1),
    }
    es = cma.CMAEvolutionStrategy(list(u0), sigma0, options)
    es.inject([u0], force=True)
    best, best_cost, start_cost = x0.copy(), math.inf, math.nan
    rows: list[dict[str, Any]] = []
    stop, interrupted, evaluations = "budget", False, 0
    for g in range(1, generations + 1):
        us = es.ask()
        U = np.array(us, dtype=np.float64)
        X = box.from_unit(U)
        if g == 1:
            X[0] = x0  # the injected start, exactly (not through log and exp)
        try:
            costs = np.asarray(evaluate(X), dtype=np.float64)
        except KeyboardInterrupt as e:
            stop, interrupted = "interrupted", True
            finished, value = finished_value(e)
            if not finished:
                break
            costs = np.asarray(value, dtype=np.float64)
        evaluations += len(X)
        costs = np.where(np.isfinite(costs), costs, np.finfo(np.float64).max)
        if g == 1:
            start_cost = float(costs[0])
        i = int(np.argmin(costs))
        if costs[i] < best_cost:
            best, best_cost = X[i].copy(), float(costs[i])
        es.tell(us, list(costs))
        row: dict[str, Any] = {
            "generation": g,
            "flights": evaluations * per_candidate,
            "best_cost": best_cost,
            "pop_mean": float(np.mean(costs)),
            "pop_min": float(np.min(costs)),
            "pop_max": float(np.max(costs)),
            "sigma": float(es.sigma),
        }
        row.update({name: float(v) for name, v in zip(names, best)})
        rows.append(row)
        asked_stop = on_generation(pd.DataFrame(rows)) if on_generation is not None else None
        if interrupted:
            break
        if asked_stop:
            stop = asked_stop
            break
        reasons = {k: v for k, v in (es.stop() or {}).items() if k != "maxiter"}
        if reasons and g < generations:
            stop = "cma: " + ", ".join(sorted(reasons))
            break
    history = pd.DataFrame(rows, columns=[*HISTORY_COLUMNS, *names])
    return SearchResult(best, best_cost, start_cost, history, len(rows), evaluations, stop, interrupted)
