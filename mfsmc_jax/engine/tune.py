"""Gain tuning by CMA-ES: a validated :class:`~mfsmc_jax.config.tune.Tune` -> the best gains found.

The optimiser is the reference CMA-ES implementation (the ``cma`` package, Hansen), driven by
ask/tell: each generation asks for ``population`` candidates, flies them all as ONE batch of
``population x flights`` flights (every candidate on the same flight ids, so on common noise and
the same random draws; :func:`~mfsmc_jax.engine.parallel.run_batch` pads the batch to the
devices, and the batch size never changes, so the kernel compiles once), and tells it their mean
costs (:mod:`mfsmc_jax.config.tune` defines the cost). The search runs in normalised coordinates
u in [0, 1]^n (:class:`Box`: log scale for gains with positive bounds) with cma's own bound
handling on the unit box; the starting point is the scenario's gains, injected as the first
candidate of the first generation, so the starting cost is measured on the same flights as
every candidate at no extra flights.

The best candidate is the one with the lowest mean cost over all generations (the costs are
deterministic on common noise, so the best is a fair pick on this flight set; a different flight
set can rank candidates differently). The search stops when the budget's generations are flown,
or earlier when CMA-ES's own termination criteria fire (the reason is kept).

:func:`~mfsmc_jax.analysis.search.minimise` is the loop with a pluggable evaluator (a function of
a candidate matrix), so the optimiser can be tested on an analytic function;
:class:`FlightEvaluator` flies the candidates; :func:`run` ties them together and writes the
history after every generation, and returns a :class:`TuneRun`;
:func:`mfsmc_jax.outputs.tune.write_outputs` writes its files.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, cast

import jax
import numpy as np
import pandas as pd
import tomli_w

from mfsmc_jax.analysis.search import Box, Evaluate, SearchResult, minimise
from mfsmc_jax.config import scenario_dict
from mfsmc_jax.config.tune import COST_METRICS, Tune
from mfsmc_jax.engine import cluster, results
from mfsmc_jax.engine.batches import add_metrics, add_status, pad_flights
from mfsmc_jax.engine.parallel import devices_for, run_batch
from mfsmc_jax.engine.sweep import batched_params, flight_table
from mfsmc_jax.params import replace_path
from mfsmc_jax.runtime import Interrupted, run_interruptibly

# --------------------------------------------------------------------------------------------
# Flights


def flight_costs(table: pd.DataFrame, weights: dict[str, float] | Any) -> np.ndarray:
    """Cost of each flight (rows with the metric columns and ``status``; :mod:`mfsmc_jax.config.tune`).

    A non-finite metric term counts 0 and makes its flight count as unstable.
    """
    n = len(table)
    total = np.zeros(n)
    broken = np.zeros(n, dtype=bool)
    for name in COST_METRICS:
        w = float(weights[name])
        if w == 0:
            continue
        v = table[name].to_numpy(dtype=np.float64)
        bad = ~np.isfinite(v)
        broken |= bad
        total += w * np.where(bad, 0.0, v)
    status = table["status"].to_numpy(dtype=object)
    total += float(weights["unstable"]) * ((status == "unstable") | broken)
    total += float(weights["marginal"]) * ((status == "marginal") & ~broken)
    return total


class FlightEvaluator:
    """Flies candidates' gains on the tune's flight set: one batch of ``candidates x flights``.

    Calling it with a ``(population, n)`` matrix of gains returns their mean costs; :meth:`flights`
    gives the per-flight rows (metrics, status, cost, ``candidate``). ``last`` holds the rows of
    the latest batch. ``threaded``: run each batch in a worker thread so that a first Ctrl-C lets
    the batch finish (its generation is kept) and a second one stops at once.
    """

    def __init__(
        self,
        tune: Tune,
        n_devices: int = 1,
        log: Callable[[str], None] | None = None,
        threaded=False,
        engine: Any = None,
    ):
        self.tune, self.n_devices, self.log, self.threaded = tune, n_devices, log, threaded
        self.engine = engine  # a DaskEngine: each generation is split into one task per worker
        sw = tune.sweep
        self.ids = np.arange(sw.flights_per_controller)
        self.base = batched_params(sw, flight_table(sw, self.ids))
        self.config = sw.config_for(tune.controller)
        self.last: pd.DataFrame | None = None
        self.batches = 0

    def _fly(self, gains: np.ndarray) -> pd.DataFrame:
        gains = np.atleast_2d(np.asarray(gains, dtype=np.float64))
        pop, f = len(gains), len(self.ids)
        p = jax.tree.map(lambda x: np.tile(x, pop), self.base)
        for j, path in enumerate(self.tune.gains):
            p = replace_path(p, path, np.repeat(gains[:, j], f).astype(np.float32))
        ids = np.tile(self.ids, pop)
        if self.engine is None:
            devices = devices_for(len(ids), self.n_devices)  # a small generation: one device
            m = run_batch(p, ids, self.tune.sweep.noise, self.config, devices)
        else:
            m = self._fly_on_cluster(p, ids)
        rows = pd.DataFrame({"candidate": np.repeat(np.arange(pop), f), "flight": ids})
        add_status(add_metrics(rows, m), self.tune.sweep.classify, before_diverged=False)
        rows["cost"] = flight_costs(rows, self.tune.cost)
        return rows

    def _fly_on_cluster(self, params: Any, ids: np.ndarray) -> Any:
        """The generation's batch as equal parts, one task per worker (equal sizes: each worker
        compiles one kernel); the metrics do not depend on how the flights are batched."""
        n = len(ids)
        parts = max(1, min(self.engine.n_workers(), n // 2))  # >= 2 flights per part
        size = -(-n // parts)
        if parts * size > n:  # dropped again below
            params, ids = pad_flights(params, ids, parts * size)
        jobs = [
            (
                jax.tree.map(lambda x, i=i: x[i * size : (i + 1) * size], params),
                ids[i * size : (i + 1) * size],
                self.tune.sweep.noise,
                self.config,
            )
            for i in range(parts)
        ]
        metrics = cluster.map_batches(self.engine, jobs)
        return jax.tree.map(lambda *xs: np.concatenate(xs)[:n], *metrics)

    def flights(self, gains: np.ndarray) -> pd.DataFrame:
        """Per-flight rows of the candidates (announcing the compile of the first batch)."""
        if self.batches == 0 and self.log is not None:
            n = len(np.atleast_2d(gains)) * len(self.ids)
            self.log(
                f"compiling the {self.tune.controller} kernel for batches of {n} flights "
                f"(the first generation includes it)"
            )
        if self.threaded:

            def describe() -> str:
                return f"generation {self.batches + 1} in flight"

            rows = run_interruptibly(lambda: self._fly(gains), describe, self.log or (lambda _: None))
        else:
            rows = self._fly(gains)
        self.batches += 1
        self.last = rows
        return rows

    def __call__(self, gains: np.ndarray) -> np.ndarray:
        try:
            rows = self.flights(gains)
        except Interrupted as e:
            if e.finished:  # the batch finished: hand its costs on
                self.batches += 1
                self.last = e.value
                e.value = candidate_costs(e.value)
            raise
        return candidate_costs(rows)


def candidate_costs(rows: pd.DataFrame) -> np.ndarray:
    """Mean flight cost of each candidate of a batch (rows of :meth:`FlightEvaluator.flights`)."""
    means = cast(pd.Series, rows.groupby("candidate", sort=True)["cost"].mean())
    return np.asarray(means.to_numpy(), dtype=np.float64)


# --------------------------------------------------------------------------------------------
# A tuning run


@dataclasses.dataclass
class TuneRun:
    """A finished (or interrupted) tuning run: the search result and how long it took, and the
    held-out rows (:func:`holdout_rows`) when the tune has held-out flights."""

    tune: Tune
    result: SearchResult
    seconds: float
    n_devices: int
    holdout: pd.DataFrame | None = None

    @property
    def flights_used(self) -> int:
        return self.result.evaluations * self.tune.flights_per_candidate

    def effort(self, fraction: float) -> int:
        """Flights the search had flown when its best cost first came within ``1 - fraction`` of
        the whole improvement (``start - best <= fraction (start - final)``); 0 without one."""
        return flights_to_fraction(
            self.result.history, self.result.start_cost, self.result.best_cost, fraction
        )

    def gains(self, which: str) -> dict[str, float]:
        values = self.tune.start if which == "start" else self.result.best
        return {p: float(v) for p, v in zip(self.tune.gains, values)}


def flights_to_fraction(history: pd.DataFrame, start: float, final: float, fraction: float) -> int:
    """The ``flights`` of the first history row whose ``best_cost`` has made ``fraction`` of the
    improvement from ``start`` to ``final`` (0 when there was none to make)."""
    gain = start - final
    if not gain > 0 or history.empty:
        return 0
    reached = history["best_cost"].to_numpy(dtype=np.float64) <= start - fraction * gain * (1 - 1e-12)
    return int(history["flights"].to_numpy()[int(np.argmax(reached))])


def holdout_rows(
    tune: Tune, best: Sequence[float] | np.ndarray, n_devices: int = 1, engine: Any = None
) -> pd.DataFrame:
    """The starting and the tuned gains flown on the held-out flights (``tune.holdout``): one row
    per flight and gain set, column ``gains`` = ``start`` | ``tuned``, the metrics, status, cost."""
    assert tune.holdout is not None
    ev = FlightEvaluator(dataclasses.replace(tune, sweep=tune.holdout), n_devices, engine=engine)
    rows = ev.flights(np.array([tune.start, best], dtype=np.float64))
    rows.insert(0, "gains", np.where(rows["candidate"].to_numpy() == 0, "start", "tuned"))
    rows.insert(0, "controller", tune.controller)
    return rows.drop(columns=["candidate"])


def run(
    tune: Tune,
    out: str | Path | None = None,
    n_devices: int = 1,
    log: Callable[[str], None] | None = None,
    evaluate: Evaluate | None = None,
    threaded: bool = False,
    engine: Any = None,
) -> TuneRun:
    """Tune ``tune``'s gains; with ``out``, write ``history.parquet`` after every generation.

    ``evaluate`` replaces the flights (for tests); ``threaded`` makes a Ctrl-C wait for the
    generation in flight (the CLI's behaviour); ``engine``: a
    :class:`~mfsmc_jax.engine.cluster.DaskEngine` flies each generation as one task per worker
    (the same history as here).
    """
    evaluate = evaluate or FlightEvaluator(tune, n_devices, log, threaded, engine)
    folder = Path(out) if out is not None else None
    history_tail: list[float] = []

    def saved(history: pd.DataFrame) -> None:
        if folder is not None:
            results.write_table(folder / "history.parquet", history)
        row = history.iloc[-1]
        history_tail.append(float(row["best_cost"]))
        if log is not None:
            log(
                f"generation {int(row['generation'])}/{tune.generations}: {int(row['flights'])} flights, "
                f"best {row['best_cost']:.5g}, population mean {row['pop_mean']:.5g}, sigma {row['sigma']:.3g}"
            )

    started = time.perf_counter()
    result = minimise(
        evaluate,
        tune.start,
        Box.of(tune.lo, tune.hi),
        sigma0=tune.sigma0,
        population=tune.population,
        generations=tune.generations,
        seed=tune.seed,
        names=tune.gains,
        per_candidate=tune.flights_per_candidate,
        on_generation=saved,
    )
    seconds = time.perf_counter() - started
    held = None
    if tune.holdout is not None and not result.interrupted and result.generations:
        if log is not None:
            log(f"held-out flights: start and tuned gains on {tune.holdout.flights_per_controller} flights")
        try:
            held = holdout_rows(tune, result.best, n_devices, engine)
        except KeyboardInterrupt:  # the search is done: keep it, without the held-out flights
            if log is not None:
                log("interrupted during the held-out flights: they are left out")
            result = dataclasses.replace(result, interrupted=True)
    return TuneRun(tune, result, seconds, n_devices, held)


def tuned_scenario(tune: Tune, gains: Sequence[float] | np.ndarray) -> tuple[Any, Any]:
    """``(params, config)`` of the base scenario with ``gains`` written in and ``controller`` set."""
    params = tune.sweep.params
    for path, value in zip(tune.gains, gains):
        params = replace_path(params, path, float(value))
    return params, tune.sweep.config_for(tune.controller)


def tuned_toml(tune: Tune, gains: Sequence[float] | np.ndarray, header: str = "") -> str:
    """A complete scenario file (TOML) of the base scenario with the tuned gains."""
    params, config = tuned_scenario(tune, gains)
    lines = "".join(f"# {line}\n" for line in header.splitlines())
    return lines + tomli_w.dumps(scenario_dict(params, config))


def summary(run: TuneRun) -> str:
    """Starting vs tuned cost, the gains before and after, the flights used."""
    t, r = run.tune, run.result
    lines = [
        f"controller {t.controller}: {len(t.gains)} gain(s), population {t.population}, "
        f"{t.flights_per_candidate} flight(s) per candidate on common noise",
        f"cost: start {r.start_cost:.6g} -> tuned {r.best_cost:.6g}"
        + (f" ({100 * (1 - r.best_cost / r.start_cost):.1f}% lower)" if r.start_cost > 0 else ""),
        f"tuning effort: {run.flights_used} flights in {r.generations} generation(s) "
        f"(budget {t.budget}; stopped: {r.stop}), {run.seconds:.1f} s on {run.n_devices} device(s); "
        f"90% of the improvement after {run.effort(0.9)} flights, 99% after {run.effort(0.99)}",
        "",
        f"{'gain':<24}{'start':>14}{'tuned':>14}{'bounds':>28}",
    ]
    for path, x0, x1, lo, hi in zip(t.gains, t.start, r.best, t.lo, t.hi):
        lines.append(f"{path:<24}{x0:>14.6g}{x1:>14.6g}{f'[{lo:.4g}, {hi:.4g}]':>28}")
    if run.holdout is not None:
        h = holdout_summary(run.holdout)
        lines += [
            "",
            f"held-out flights ({h['flights']} per gain set, other noise): cost start {h['start_cost']:.6g} "
            f"-> tuned {h['tuned_cost']:.6g}; unstable {h['start_unstable']} -> {h['tuned_unstable']}",
        ]
    return "\n".join(lines)


def holdout_summary(rows: pd.DataFrame) -> dict[str, Any]:
    """Mean cost and metrics of the start and tuned gains on the held-out flights."""
    out: dict[str, Any] = {}
    for which in ("start", "tuned"):
        part = cast(pd.DataFrame, rows[rows["gains"].to_numpy() == which])
        out["flights"] = len(part)
        out[f"{which}_cost"] = float(np.mean(part["cost"].to_numpy(dtype=np.float64)))
        out[f"{which}_unstable"] = int(np.sum(part["status"].to_numpy() == "unstable"))
        for d in ("z", "phi", "theta", "psi"):
            out[f"{which}_rms_{d}"] = float(np.mean(part[f"rms_{d}"].to_numpy(dtype=np.float64)))
    return out
