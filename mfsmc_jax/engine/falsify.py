"""Worst-case search (falsification): a validated :class:`~mfsmc_jax.config.falsify.Falsify` -> the
worst flight found in a box of uncertain parameters.

The machinery is tune's (:mod:`mfsmc_jax.engine.tune`), the other way round: :func:`minimise`
(CMA-ES, ``cma``) on the NEGATED candidate costs in the box's normalised coordinates
(:class:`~mfsmc_jax.analysis.search.Box`), each generation flown as ONE batch of ``population x
flights`` by tune's :class:`~mfsmc_jax.engine.tune.FlightEvaluator` (the box paths in the place of
the gains). A candidate's cost is its worst flight's (:mod:`mfsmc_jax.config.falsify`). The search
starts at the box's centre. ``stop_at_unstable`` ends the search after the generation that flew
the first unstable flight (tune's ``on_generation`` may return a stop reason).

Flights to the first unstable flight count the flights in the order of the batch (candidate by
candidate, flight by flight within a candidate), after all flights of the earlier generations:
the number a one-flight-at-a-time falsifier would have flown, given this sample. The random
baseline (:func:`run` with ``method="random"``, :func:`random_search`) draws uniformly in the
same normalised coordinates as CMA-ES (``Box.from_unit(u)``, ``u`` uniform in ``[0, 1]^n``:
log-uniform where ``lo > 0``) and uses the same batches, budget and counting.

**The worst flight and its exact re-flight.** The worst flight is the one with the highest cost
of all flown (an unstable one when any was found: the penalty dominates). ``worst.toml`` is the
base scenario with the sweep's axis values of that flight (if any) and the candidate's box values
written in (rounded to float32, the values the batch flew, so exact in TOML). Its noise is that of
a sweep flight: key :func:`~mfsmc_jax.engine.parallel.flight_key` of ``sweep.seed`` and
``flight_id``, written in its ``[noise]`` table (``seed``, ``flight``), so that
``mfsmc-jax simulate worst.toml`` flies it; the manifest's ``worst.noise`` records them too, and
:func:`refly` flies ``worst.toml`` with that key and rescores it: the same cost to float32
round-off (the batched kernel against the one-flight kernel).
:func:`mfsmc_jax.outputs.falsify.write_outputs` does it once and records the difference in the
manifest.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any, cast

import numpy as np
import pandas as pd
import tomli_w

from mfsmc_jax import streams
from mfsmc_jax.analysis.search import Box, SearchResult, minimise
from mfsmc_jax.analysis.stability import Classify, classify_causes
from mfsmc_jax.config import load_scenario, scenario_dict
from mfsmc_jax.config.falsify import PENALTIES, Falsify
from mfsmc_jax.engine import results
from mfsmc_jax.engine.flights import fly as fly_one
from mfsmc_jax.engine.parallel import flight_key
from mfsmc_jax.engine.sweep import flight_setup
from mfsmc_jax.engine.tune import FlightEvaluator, flight_costs
from mfsmc_jax.flight.noise import threefry2x32
from mfsmc_jax.params import replace_path
from mfsmc_jax.runtime import Interrupted, finished_value

Fly = Callable[[np.ndarray], pd.DataFrame]  # (population, n) box points -> per-flight rows
METHODS = ("cmaes", "random")
STOP_UNSTABLE = "unstable flight found"
HISTORY_COLUMNS = (
    "generation",
    "flights",
    "worst_cost",
    "pop_max",
    "pop_mean",
    "pop_min",
    "unstable",
    "unstable_found",
    "flights_to_unstable",
    "sigma",
)


# --------------------------------------------------------------------------------------------
# Cost


def objective_costs(rows: pd.DataFrame, objective: str, weights: Mapping[str, float]) -> np.ndarray:
    """Cost of each flight for ``objective`` (rows with the metric columns and ``status``)."""
    if objective == "rms":
        return flight_costs(rows, weights)
    n = len(rows)
    broken = np.zeros(n, dtype=bool)
    terms = []
    for name, w in weights.items():
        if name in PENALTIES or w == 0:
            continue
        v = rows[name].to_numpy(dtype=np.float64)
        if objective == "growth":
            broken |= np.isinf(v)
            terms.append(np.where(np.isfinite(v), w * v, -np.inf))  # NaN: no fit, left out
        else:
            broken |= ~np.isfinite(v)
            terms.append(np.where(np.isfinite(v), w * v, 0.0))
    if objective == "growth":
        top = np.max(np.vstack(terms), axis=0)
        total = np.where(np.isfinite(top), top, 0.0)
    else:
        total = np.sum(np.vstack(terms), axis=0)
    status = rows["status"].to_numpy(dtype=object)
    total = total + float(weights["unstable"]) * ((status == "unstable") | broken)
    total = total + float(weights["marginal"]) * ((status == "marginal") & ~broken)
    return total


def candidate_worst(rows: pd.DataFrame) -> np.ndarray:
    """The worst (largest) flight cost of each candidate of a batch."""
    top = cast(pd.Series, rows.groupby("candidate", sort=True)["cost"].max())
    return np.asarray(top.to_numpy(), dtype=np.float64)


# --------------------------------------------------------------------------------------------
# The evaluator: flies a generation and keeps the worst flight, the first unstable one, all rows


class FalsifyEvaluator:
    """Flies a generation of box points and returns their NEGATED worst costs (for :func:`minimise`).

    ``fly`` replaces the flights (tests); by default tune's :class:`FlightEvaluator` flies each
    generation as one batch. Keeps every flight's row (``rows``), the worst flight (``worst``)
    and the first unstable flight (``first_unstable``), and one summary per generation.
    """

    def __init__(
        self,
        falsify: Falsify,
        n_devices: int = 1,
        log: Callable[[str], None] | None = None,
        threaded: bool = False,
        fly: Fly | None = None,
        engine: Any = None,
    ):
        if fly is None:
            fly = FlightEvaluator(falsify.as_tune(), n_devices, log, threaded, engine).flights
        self.f, self.fly = falsify, fly
        self.rows: list[pd.DataFrame] = []
        self.generations: list[dict[str, Any]] = []
        self.worst: dict[str, Any] | None = None
        self.first_unstable: dict[str, Any] | None = None
        self.flights_done = 0

    def _point(self, x: np.ndarray) -> dict[str, float]:
        return {p: float(np.float32(v)) for p, v in zip(self.f.paths, x)}

    def _record(self, X: np.ndarray, rows: pd.DataFrame) -> np.ndarray:
        rows = rows.copy()
        rows["cost"] = objective_costs(rows, self.f.objective, self.f.cost)
        g = len(self.generations) + 1
        rows.insert(0, "generation", g)
        rows.insert(1, "order", self.flights_done + np.arange(1, len(rows) + 1))
        for j, path in enumerate(self.f.paths):
            rows[path] = np.float32(X[rows["candidate"].to_numpy(), j]).astype(np.float64)
        unstable = (rows["status"] == "unstable").to_numpy()
        if self.first_unstable is None and unstable.any():
            i = int(np.argmax(unstable))
            self.first_unstable = self._describe(rows.iloc[i], X)
        i = int(np.argmax(rows["cost"].to_numpy()))
        if self.worst is None or rows["cost"].iloc[i] > self.worst["cost"]:
            self.worst = self._describe(rows.iloc[i], X)
        self.flights_done += len(rows)
        self.rows.append(rows)
        costs = candidate_worst(rows)
        self.generations.append(
            {
                "generation": g,
                "flights": self.flights_done,
                "worst_cost": self.worst["cost"],
                "pop_max": float(np.max(costs)),
                "pop_mean": float(np.mean(costs)),
                "pop_min": float(np.min(costs)),
                "unstable": int(unstable.sum()),
                "unstable_found": self.first_unstable is not None,
                "flights_to_unstable": (
                    self.first_unstable["flights"] if self.first_unstable is not None else math.nan
                ),
            }
        )
        return costs

    def _describe(self, row: Any, X: np.ndarray) -> dict[str, Any]:
        return {
            "cost": float(row["cost"]),
            "status": str(row["status"]),
            "cause": str(row["cause"]),
            "generation": int(row["generation"]),
            "flights": int(row["order"]),  # flights flown up to and including this one
            "candidate": int(row["candidate"]),
            "flight_id": int(row["flight"]),
            "params": self._point(X[int(row["candidate"])]),
        }

    def __call__(self, X: np.ndarray) -> np.ndarray:
        try:
            rows = self.fly(X)
        except Interrupted as e:
            if e.finished:  # the batch finished: record it, hand its costs on
                e.value = -self._record(X, e.value)
            raise
        return -self._record(X, rows)

    def table(self) -> pd.DataFrame:
        """Every flight flown (one row each: generation, order, candidate, box values, metrics, cost)."""
        return pd.concat(self.rows, ignore_index=True) if self.rows else pd.DataFrame()


def random_points(falsify: Falsify, generation: int) -> np.ndarray:
    """The random baseline's ``(population, n)`` box points of ``generation`` (1, 2, ...):
    ``Box.from_unit(u)``, ``u`` from :func:`mfsmc_jax.streams.unit_uniform` of the Threefry-2x32
    words of the counter ``(candidate, coordinate)`` under the falsify-random root of
    ``falsify.seed`` (:data:`mfsmc_jax.streams.FALSIFY_RANDOM`), candidates counted over all
    generations: uniform in ``[lo, hi]`` where ``lo <= 0``, log-uniform where ``lo > 0``."""
    pop, n = falsify.population, len(falsify.paths)
    k1, k2 = streams.root_data(falsify.seed, streams.FALSIFY_RANDOM)
    cand = np.arange((generation - 1) * pop, generation * pop, dtype=np.uint32)[:, None]
    coord = np.arange(n, dtype=np.uint32)[None, :]
    w1, w2 = threefry2x32(np.uint32(k1), np.uint32(k2), cand, coord)
    return Box.of(falsify.lo, falsify.hi).from_unit(streams.unit_uniform(w1, w2))


def random_search(
    evaluate: Callable[[np.ndarray], np.ndarray],
    falsify: Falsify,
    on_generation: Callable[[pd.DataFrame], str | None],
) -> SearchResult:
    """The baseline: each generation ``population`` points uniform in the box's normalised
    coordinates (:func:`random_points`), the coordinates CMA-ES searches in."""
    lo, hi = np.asarray(falsify.lo), np.asarray(falsify.hi)
    best, best_cost, start_cost = (lo + hi) / 2, math.inf, math.nan
    rows: list[dict[str, Any]] = []
    stop, interrupted = "budget", False
    for g in range(1, falsify.generations + 1):
        X = random_points(falsify, g)
        try:
            costs = np.asarray(evaluate(X), dtype=np.float64)
        except KeyboardInterrupt as e:
            stop, interrupted = "interrupted", True
            finished, value = finished_value(e)
            if not finished:
                break
            costs = np.asarray(value, dtype=np.float64)
        if g == 1:
            start_cost = float(costs[0])
        i = int(np.argmin(costs))
        if costs[i] < best_cost:
            best, best_cost = X[i].copy(), float(costs[i])
        rows.append({"generation": g, "flights": g * falsify.flights_per_generation, "sigma": math.nan})
        asked = on_generation(pd.DataFrame(rows))
        if interrupted:
            break
        if asked:
            stop = asked
            break
    n = len(rows)
    return SearchResult(
        best, best_cost, start_cost, pd.DataFrame(rows), n, n * falsify.population, stop, interrupted
    )


# --------------------------------------------------------------------------------------------
# A falsification run


@dataclasses.dataclass
class FalsifyRun:
    """A finished (or interrupted) falsification run."""

    falsify: Falsify
    result: SearchResult  # of the negated costs: result.best is the worst candidate's point
    evaluator: FalsifyEvaluator
    history: pd.DataFrame
    method: str
    seconds: float
    n_devices: int

    @property
    def flights_used(self) -> int:
        return self.evaluator.flights_done

    @property
    def worst(self) -> dict[str, Any]:
        assert self.evaluator.worst is not None
        return self.evaluator.worst

    @property
    def first_unstable(self) -> dict[str, Any] | None:
        return self.evaluator.first_unstable


def run(
    falsify: Falsify,
    out: str | Path | None = None,
    n_devices: int = 1,
    log: Callable[[str], None] | None = None,
    fly: Fly | None = None,
    threaded: bool = False,
    method: str = "cmaes",
    engine: Any = None,
) -> FalsifyRun:
    """Search ``falsify``'s box; with ``out``, write ``history.parquet`` after every generation.

    ``method``: ``"cmaes"`` (the falsifier) or ``"random"`` (the baseline). ``fly`` replaces the
    flights (tests); ``threaded`` makes a Ctrl-C wait for the generation in flight (the CLI);
    ``engine``: a :class:`~mfsmc_jax.engine.cluster.DaskEngine`, one task per worker per
    generation (as for tune).
    """
    if method not in METHODS:
        raise ValueError(f"method {method!r}: allowed {', '.join(METHODS)}")
    f = falsify
    evaluator = FalsifyEvaluator(f, n_devices, log, threaded, fly, engine)
    folder = Path(out) if out is not None else None
    history: list[pd.DataFrame] = [pd.DataFrame(columns=[*HISTORY_COLUMNS, *f.paths])]

    def saved(search_history: pd.DataFrame) -> str | None:
        sigma = search_history["sigma"].to_numpy(dtype=np.float64)
        rows = [{**gen, "sigma": float(s)} for gen, s in zip(evaluator.generations, sigma)]
        table = pd.DataFrame(rows, columns=[*HISTORY_COLUMNS, *f.paths])
        table[list(f.paths)] = _worst_points(evaluator, f.paths)  # the worst flight so far
        history[0] = table
        if folder is not None:
            results.write_table(folder / "history.parquet", table)
        last = table.iloc[-1]
        if log is not None:
            found = (
                f", first unstable at flight {int(last['flights_to_unstable'])}"
                if last["unstable_found"]
                else ", no unstable flight yet"
            )
            log(
                f"generation {int(last['generation'])}/{f.generations}: {int(last['flights'])} flights, "
                f"worst {last['worst_cost']:.5g}, population max {last['pop_max']:.5g}{found}"
            )
        if f.stop_at_unstable and evaluator.first_unstable is not None:
            return STOP_UNSTABLE
        return None

    started = time.perf_counter()
    if method == "cmaes":
        tune = f.as_tune()
        result = minimise(
            evaluator,
            tune.start,
            Box.of(f.lo, f.hi),
            sigma0=f.sigma0,
            population=f.population,
            generations=f.generations,
            seed=f.seed,
            names=f.paths,
            per_candidate=f.flights_per_candidate,
            on_generation=saved,
        )
    else:
        result = random_search(evaluator, f, saved)
    seconds = time.perf_counter() - started
    return FalsifyRun(f, result, evaluator, history[0], method, seconds, n_devices)


def _worst_points(evaluator: FalsifyEvaluator, paths: Sequence[str]) -> np.ndarray:
    """Per generation, the box values of the worst flight up to it."""
    out, best, point = [], -math.inf, [math.nan] * len(paths)
    for rows in evaluator.rows:
        i = int(np.argmax(rows["cost"].to_numpy()))
        if rows["cost"].iloc[i] > best:
            best, point = float(rows["cost"].iloc[i]), [float(rows[p].iloc[i]) for p in paths]
        out.append(point)
    return np.array(out, dtype=np.float64).reshape(len(out), len(paths))


# --------------------------------------------------------------------------------------------
# The worst flight: scenario, re-flight, outputs


def worst_scenario(falsify: Falsify, worst: Mapping[str, Any]) -> tuple[Any, Any, Any]:
    """``(params, config, key)`` of the worst flight: the sweep flight's setup with the box values."""
    params, config, key = flight_setup(falsify.sweep, falsify.controller, int(worst["flight_id"]))
    for path, value in worst["params"].items():
        params = replace_path(params, path, float(value))
    return params, config, key


def worst_toml(falsify: Falsify, worst: Mapping[str, Any], header: str = "") -> str:
    """A complete scenario file (TOML) of the worst flight, its noise key in a ``[noise]`` table
    (the seed and flight id of the sweep stream it flew: see the module docstring), so that
    ``mfsmc-jax simulate worst.toml`` re-flies it."""
    params, config, _ = worst_scenario(falsify, worst)
    lines = "".join(f"# {line}\n" for line in header.splitlines())
    noise = {"seed": int(falsify.sweep.seed), "flight": int(worst["flight_id"])}
    return lines + tomli_w.dumps({**scenario_dict(params, config), "noise": noise})


def refly(folder: str | Path, trace_every: int | None = None) -> dict[str, Any]:
    """Fly ``folder/worst.toml`` on its recorded noise key and score it as the search did.

    Returns ``{"cost", "status", "cause", "metrics", "trace"}``; ``trace`` only with ``trace_every``.
    """
    folder = Path(folder)
    manifest = results.load_manifest(folder)
    noise = manifest["worst"]["noise"]
    params, config = load_scenario(folder / "worst.toml")
    key = flight_key(int(noise["sweep_seed"]), int(noise["flight_id"]))
    flown = fly_one(params, config, key, trace_every or config.n_ticks)
    row = pd.DataFrame([flown.metrics])
    status, cause = classify_causes(row, Classify(**manifest["classify"]))
    row["status"] = status
    cost = objective_costs(row, manifest["objective"], manifest["cost_weights"])
    out: dict[str, Any] = {
        "cost": float(cost[0]),
        "status": str(status.iloc[0]),
        "cause": str(cause.iloc[0]),
        "metrics": flown.metrics,
    }
    if trace_every is not None:
        out["trace"] = flown.trace
    return out


def summary(run: FalsifyRun) -> str:
    """The worst flight found, the first unstable flight, the flights used."""
    f, w, u = run.falsify, run.worst, run.first_unstable
    box = ", ".join(f"{p} in [{lo:g}, {hi:g}]" for p, lo, hi in zip(f.paths, f.lo, f.hi))
    lines = [
        f"controller {f.controller}: objective {f.objective}, {box}",
        f"search: {run.method}, population {f.population}, {f.flights_per_candidate} flight(s) per "
        f"candidate; {run.flights_used} flights in {run.result.generations} generation(s) (budget "
        f"{f.budget}; stopped: {run.result.stop}), {run.seconds:.1f} s on {run.n_devices} device(s)",
        f"worst flight: cost {w['cost']:.6g}, {w['status']}{' (' + w['cause'] + ')' if w['cause'] else ''}, "
        f"generation {w['generation']}, flight id {w['flight_id']}: "
        + ", ".join(f"{p} = {v:.6g}" for p, v in w["params"].items()),
        (
            f"first unstable flight: after {u['flights']} flights ({u['cause']}): "
            + ", ".join(f"{p} = {v:.6g}" for p, v in u["params"].items())
            if u is not None
            else f"no unstable flight in {run.flights_used} flights"
        ),
    ]
    return "\n".join(lines)
