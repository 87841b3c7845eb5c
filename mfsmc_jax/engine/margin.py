"""Margin search: the critical value of one parameter where the stable fraction crosses 50%.

A margin search takes a sweep config (``[scenario]`` + ``[sweep]``, as ``mfsmc-jax sweep`` reads
it) and one float parameter, the search axis ``PATH`` with a range ``[A, B]``. For every grid
point of the config's other grid axes and every law of ``sweep.controllers`` it finds the value
of ``PATH`` at which the fraction of the point's seeds that fly ``stable``
(:func:`mfsmc_jax.analysis.stability.classify`) crosses one half, by bracketing and bisection:

1. Evaluate the stable fraction at ``A`` and at ``B``. A point is on the *stable side* at a
   value when MORE than half of its seeds are stable there (an even split is not stable): the
   rule of :func:`mfsmc_jax.analysis.stability.group_class`, whose ``stable`` is this side.
2. Both ends on the same side: no crossing in ``[A, B]``; the row says ``"stable throughout"``
   or ``"unstable throughout"`` and its critical value is NaN.
3. Otherwise halve the bracket, keeping the half whose ends are on opposite sides, until it is
   no wider than the tolerance ``T`` (default ``(B - A) / 64``): ``ceil(log2((B - A) / T))``
   steps. The critical value is the midpoint of the final bracket ``[critical_lo,
   critical_hi]``, which is as fine as a dense grid with spacing ``T`` would resolve it.

The crossing may go either way (stable below and unstable above it, as for a delay, or the
reverse); ``stable_lo`` and ``stable_hi`` (the stable fractions at the bracket's ends) say which.

**Confidence interval** ``[critical_ci_low, critical_ci_high]`` (95%). ``critical`` is the
crossing for one set of seeds, and the bracket is its resolution, not its accuracy. Each seed
has its own critical value ``c_i`` (where that seed switches between stable and not; one switch
per seed assumed, as above), and "more than half of the seeds stable" switches at the median of
the ``c_i``: ``critical`` estimates the median ``m`` of the per-seed critical values over the
population of seeds (noise, random axes). The interval is the distribution-free one for a
median: with ``n`` seeds, ``[c_(k), c_(n+1-k)]`` (order statistics) covers ``m`` with probability
``1 - 2 P(Binomial(n, 1/2) <= k - 1)`` whatever the distribution of ``c_i``, and ``k`` is the
largest rank that keeps this at least 95% (:func:`median_ci_ranks`: n = 6-8 gives the range of the
seeds, k = 1, 96.9-99.2%; n = 20 gives k = 6, 95.9%). Fewer than 6 seeds cannot reach 95%: the
columns are NaN. The order statistic ``c_(k)`` is where the number of stable seeds passes
``k - 1/2`` (or ``n - k + 1/2``), so each end is found by the same bisection with that threshold
in place of one half, on the same flights (:func:`median_interval`); each end is reported at the
outer edge of its final bracket, so the interval also contains the bisection's resolution. An end
whose seeds do not switch inside ``[A, B]`` is reported as ``A`` or ``B`` (the interval reaches
at least that far). Cost: a value already flown for a point is not flown again (the ends ``A``,
``B`` and the first midpoint are shared), so the interval adds at most ``2 (steps - 1) x seeds``
flights per point with a crossing: for the default 6 steps at most 18 values per point against
the critical value's 8, 2.25 x (the
benchmark ``benchmarks/margin_ci_coverage.py`` measures the coverage and stores it in
``benchmarks/margin_ci_coverage.json``). In ``flights.parquet`` the column ``search`` says which
bisection flew a flight first (``critical``, ``ci_few``, ``ci_many``: :func:`median_interval`).

**One crossing assumed.** Bisection looks only at the ends of the bracket and at midpoints. If
the stable side changes more than once in ``[A, B]`` (a stability island, a pocket of marginal
flights), an even number of changes looks like none ("stable throughout" or "unstable
throughout" although the point is unstable somewhere inside), and an odd number of changes
converges to one of them, which one depending on where the midpoints fall. The fraction is a
step function of ``PATH`` for fixed seeds, so several seeds switching near each other can also
make it non-monotone. A dense sweep of ``PATH`` (``mfsmc-jax sweep`` with ``PATH`` as a grid
axis) shows the whole curve when in doubt.

**Common random numbers.** Flight ids and noise keys are those of the sweep engine: the flight of
grid point ``p`` and seed ``s`` is flight ``p * seeds + s`` at every bisection step, with noise key
``fold_in(root, id)`` (the sensor-noise root of ``seed``, :mod:`mfsmc_jax.streams`) and the same
random-axis draws; only ``PATH`` changes. The stable
fraction of a point is then a deterministic function of ``PATH``, and the bisection does not
chase noise.

**Batching.** The points of a law that are still bisecting are evaluated together: one
:func:`mfsmc_jax.engine.parallel.run_batch` per law and step, all points' seeds in one batch (chunks
of the sweep's ``chunk_size`` when larger). Every call of a law is padded to the same batch size
(``min(chunk_size, points x seeds)``, padding with copies of the last flight, which are not
counted or kept) so that each law compiles ONE kernel; the end-point step (``A`` and ``B``) is two
such calls.

**Grid axes that a law does not read.** A sweep refuses an axis that does not apply to one of
its laws (``config.sweep.check_axis_applies``: ``mfsmc.lam`` and PID). A margin search instead treats
such an axis as a no-op for that law: the law is searched once, on the grid of the axes it
reads, and its rows hold NaN in the columns of the others (the figure draws it as a horizontal
line across them). A search axis that some laws do not read skips those laws (with a note); one
that no law reads is an error. A random axis that a law does not read is still an error, and the
search axis may not be a random axis.

**Delay axes.** When ``PATH`` is ``delay.input`` and ``B`` exceeds the scenario's ``max_delay``,
``max_delay`` is raised to ``B`` for the run (the delay line is a ring buffer: a longer buffer
costs nothing per tick), with a note.

**Linear prediction** (``linear=True``): the same bisection on the sign of ``lin_growth_att``, the
attitude channels' dominant growth rate of the linearised loop from
:func:`mfsmc_jax.analysis.linear.analyse` (exact, and checked against an independent model):
``lin_critical``, ``lin_crossing``; a point is on the stable side when ``lin_growth_att < 0`` (for
more than half its seeds when random axes make the seeds' parameters differ; otherwise it is
analysed once per point, noise-free as the linear analysis is). A second bisection on
``lin_growth_z``, the altitude channel's rate, gives ``lin_critical_z_stand_in`` and
``lin_crossing_z_stand_in``: for the sliding laws that rate comes from the describing-function
stand-in of the differentiator, not checked against an independent model (exact for ``pid``).
Laws the linear analysis cannot serve (``hosm``) are refused before anything runs.
The linear analysis takes padded batches of parameter sets (:class:`LinearRunner`). It
linearises about the trimmed hover with zero initial offsets, so it sees the search axis only
where the linear loop does (a delay, a gain), not e.g. ``initial.phi``.

:func:`run` returns a :class:`MarginResult` and writes nothing; :func:`mfsmc_jax.outputs.margin.write_outputs`
writes it: ``margins.parquet`` (one row per law and grid point, :attr:`MarginResult.table`),
``flights.parquet`` (every flight flown, with its value of ``PATH``, the bisection step and its
class), ``manifest.json`` (:func:`manifest`) and ``margins.png``.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np
import pandas as pd

from mfsmc_jax import __version__
from mfsmc_jax.analysis import stability
from mfsmc_jax.analysis.stability import STABLE_SIDE, on_stable_side
from mfsmc_jax.config import ConfigError
from mfsmc_jax.config.margin import (  # noqa: F401 - the search's names, for callers of the engine
    LawPlan,
    MarginSearch,
    dense_values,
    load,
    n_steps,
    prepare,
)
from mfsmc_jax.controllers import plugins
from mfsmc_jax.engine import cluster
from mfsmc_jax.engine import sweep as sweepmod
from mfsmc_jax.engine.batches import add_metrics, add_status, pad_table
from mfsmc_jax.engine.parallel import run_batch
from mfsmc_jax.params import replace_path

CROSSINGS = ("found", "stable throughout", "unstable throughout")
THRESHOLD = STABLE_SIDE  # the stable side: a fraction of stable seeds above this

MARGIN_COLUMNS = (
    "critical",
    "critical_lo",
    "critical_hi",
    "critical_ci_low",
    "critical_ci_high",
    "crossing",
    "stable_lo",
    "stable_hi",
    "flights",
)
CI_LEVEL = 0.95  # of [critical_ci_low, critical_ci_high]
LINEAR_COLUMNS = ("lin_critical", "lin_crossing", "lin_critical_z_stand_in", "lin_crossing_z_stand_in")
LINEAR_GROWTH = {"": "lin_growth_att", "_z_stand_in": "lin_growth_z"}  # column suffix -> rate bisected


# --------------------------------------------------------------------------------------------
# Bisection (no flights: testable on any function)


@dataclasses.dataclass
class Bisection:
    """Result of :func:`bisect`, one entry per point.

    Attributes:
        lo, hi: the final bracket (``[A, B]`` where there is no crossing).
        f_lo, f_hi: the evaluated fractions at ``lo`` and ``hi``.
        crossing: ``"found"``, ``"stable throughout"`` or ``"unstable throughout"``.
        evaluations: how many values of the axis each point was evaluated at.
        steps: bisection steps taken (after the end-point evaluation).
    """

    lo: np.ndarray
    hi: np.ndarray
    f_lo: np.ndarray
    f_hi: np.ndarray
    crossing: np.ndarray
    evaluations: np.ndarray
    steps: int

    @property
    def critical(self) -> np.ndarray:
        """Midpoint of the final bracket; NaN where there is no crossing."""
        mid = 0.5 * (self.lo + self.hi)
        return np.where(self.crossing == "found", mid, np.nan)


def bisect(
    evaluate: Callable[[np.ndarray, np.ndarray], np.ndarray],
    n_points: int,
    lo: float,
    hi: float,
    tol: float,
    *,
    threshold: float = THRESHOLD,
    on_step: Callable[[int, int], None] | None = None,
) -> Bisection:
    """Bracket and bisect the ``threshold`` crossing of ``n_points`` functions at once.

    Args:
        evaluate: ``evaluate(points, values) -> fractions``: the stable fraction of each given
            point (int indices into ``range(n_points)``, repeats allowed) at the given axis
            value; called once for both end points, then once per step with every point still
            bisecting (the batching of the module docstring).
        n_points: number of points.
        lo, hi: the search range ``[A, B]``, ``lo < hi``.
        tol: the bracket width to reach, ``0 < tol < hi - lo``.
        threshold: the stable side is ``fraction > threshold``.
        on_step: called as ``on_step(step, n_active)`` before each evaluation (step 0: the ends).

    Returns:
        The :class:`Bisection`; see the module docstring for what one crossing assumes.
    """
    if not lo < hi:
        raise ValueError(f"lo = {lo} must be below hi = {hi}")
    if not 0 < tol < hi - lo:
        raise ValueError(f"tol = {tol} must be in (0, hi - lo = {hi - lo})")
    points = np.arange(n_points)
    if on_step:
        on_step(0, n_points)
    f = np.asarray(
        evaluate(
            np.concatenate([points, points]), np.concatenate([np.full(n_points, lo), np.full(n_points, hi)])
        ),
        dtype=np.float64,
    )
    f_lo, f_hi = f[:n_points].copy(), f[n_points:].copy()
    s_lo, s_hi = on_stable_side(f_lo, threshold), on_stable_side(f_hi, threshold)
    crossing = np.where(
        s_lo != s_hi, "found", np.where(s_lo, "stable throughout", "unstable throughout")
    ).astype(object)
    a, b = np.full(n_points, float(lo)), np.full(n_points, float(hi))
    evaluations = np.full(n_points, 2, dtype=np.int64)
    active = np.flatnonzero(crossing == "found")
    steps = n_steps(lo, hi, tol) if len(active) else 0
    for step in range(1, steps + 1):
        if on_step:
            on_step(step, len(active))
        mid = a[active] + 0.5 * (b[active] - a[active])
        fm = np.asarray(evaluate(active, mid), dtype=np.float64)
        evaluations[active] += 1
        same_as_lo = on_stable_side(fm, threshold) == s_lo[active]
        lo_idx, hi_idx = active[same_as_lo], active[~same_as_lo]
        a[lo_idx], f_lo[lo_idx] = mid[same_as_lo], fm[same_as_lo]
        b[hi_idx], f_hi[hi_idx] = mid[~same_as_lo], fm[~same_as_lo]
    return Bisection(a, b, f_lo, f_hi, crossing, evaluations, steps)


def median_ci_ranks(n: int, level: float = CI_LEVEL) -> tuple[int, float] | None:
    """``(k, coverage)`` of the distribution-free interval ``[x_(k), x_(n+1-k)]`` for the median
    of ``n`` independent continuous values: ``coverage = 1 - 2 P(Binomial(n, 1/2) <= k - 1)``,
    the largest ``k`` (at most ``n // 2``) whose coverage is at least ``level``; None when even
    ``k = 1`` (the sample's range, ``1 - 2^(1-n)``) falls short (``n < 6`` at 95%)."""
    best, cdf = None, 0.0
    for k in range(1, n // 2 + 1):
        cdf += math.comb(n, k - 1) / 2.0**n  # P(B <= k - 1)
        if 1.0 - 2.0 * cdf < level:
            break
        best = (k, 1.0 - 2.0 * cdf)
    return best


def median_interval(
    evaluate: Callable[[np.ndarray, np.ndarray], np.ndarray],
    main: Bisection,
    n_seeds: int,
    lo: float,
    hi: float,
    tol: float,
    *,
    level: float = CI_LEVEL,
    on_phase: Callable[[str], None] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """``(ci_low, ci_high)``: the ``level`` interval of the median per-seed critical value of
    each point where ``main`` (the :func:`bisect` of the same ``evaluate``) found a crossing
    (module docstring); NaN elsewhere and where ``n_seeds`` is too few (:func:`median_ci_ranks`).

    Two more bisections of the same points on ``[lo, hi]`` to ``tol``, with thresholds
    ``(k - 1/2) / n`` and ``(n - k + 1/2) / n`` of the stable fraction in place of one half: with
    ``N(x)`` stable seeds, ``N`` passes ``k - 1/2`` at one order statistic ``c_(k)`` or
    ``c_(n+1-k)`` and ``n - k + 1/2`` at the other, whichever way the crossing goes.
    ``on_phase(name)`` is called before each: ``"ci_few"`` (threshold ``(k - 1/2) / n``) and
    ``"ci_many"`` (``(n - k + 1/2) / n``).
    """
    n_points = len(main.crossing)
    low, high = np.full(n_points, np.nan), np.full(n_points, np.nan)
    ranks = median_ci_ranks(n_seeds, level)
    found = np.flatnonzero(main.crossing == "found")
    if ranks is None or not len(found):
        return low, high
    k = ranks[0]
    thresholds = {"ci_few": (k - 0.5) / n_seeds, "ci_many": (n_seeds - k + 0.5) / n_seeds}
    res = {}
    for name, t in thresholds.items():
        if on_phase:
            on_phase(name)
        res[name] = bisect(
            lambda p, v: evaluate(found[np.asarray(p, dtype=np.int64)], v),
            len(found),
            lo,
            hi,
            tol,
            threshold=t,
        )
    # stable at lo (as for a delay): N(x) falls, so it passes n - k + 1/2 at c_(k) (the lower
    # end) and k - 1/2 at c_(n+1-k); the other way round where the crossing rises
    stable_at_lo = on_stable_side(main.f_lo[found])
    few, many = res["ci_few"], res["ci_many"]
    for out, pick, edge, beyond in ((low, (many, few), "lo", lo), (high, (few, many), "hi", hi)):
        inside = np.where(stable_at_lo, pick[0].crossing == "found", pick[1].crossing == "found")
        value = np.where(stable_at_lo, getattr(pick[0], edge), getattr(pick[1], edge))
        out[found] = np.where(inside, value, beyond)
    return low, high


# --------------------------------------------------------------------------------------------
# Flights


def classify_settings(c) -> stability.Classify:
    """The sweep's thresholds as :class:`mfsmc_jax.analysis.stability.Classify` (fields it knows)."""
    if isinstance(c, stability.Classify):
        return c
    names = stability.Classify.field_names()
    return stability.Classify(**{k: v for k, v in dataclasses.asdict(c).items() if k in names})


def batch_size(plan: LawPlan, n_devices: int, seeds: int | None = None) -> int:
    """The one batch size of a law's kernel calls: min(chunk_size, points x seeds), rounded up
    to a multiple of the device count."""
    per_point = plan.sweep.seeds if seeds is None else seeds
    k = max(1, min(plan.sweep.chunk_size, plan.n_points * per_point))
    return -(-k // n_devices) * n_devices


def flight_rows(
    plan: LawPlan, axis: str, points: np.ndarray, values: np.ndarray, seeds: int | None = None
) -> pd.DataFrame:
    """The flight table of ``points`` (grid-point indices) at ``values`` of the search axis.

    Flight ids are the sweep engine's (``point * seeds + seed``), so a point's seeds are the same
    flights at every value; ``seeds`` (default all) takes the first few only.
    """
    sw = plan.sweep
    per = sw.seeds if seeds is None else seeds
    ids = (np.asarray(points, dtype=np.int64)[:, None] * sw.seeds + np.arange(per)[None, :]).ravel()
    table = sweepmod.flight_table(sw, ids)
    table[axis] = np.repeat(np.asarray(values, dtype=np.float64), per)
    return table


def _padded_params(plan: LawPlan, axis: str, table: pd.DataFrame, size: int):
    """Batched params of ``table`` padded to ``size`` rows with copies of its last row."""
    table = pad_table(table, size)
    p = sweepmod.batched_params(plan.sweep, table)
    p = replace_path(p, axis, table[axis].to_numpy(dtype=np.float32))
    return p, table["flight"].to_numpy()


class Runner:
    """Evaluates stable fractions of one law's points, one padded kernel call per chunk.

    A (point, value) pair already flown is answered from its first flights (the same flights:
    common random numbers), so the interval's bisections fly only values the others did not;
    ``phase`` (``"critical"``, ``"ci_few"``, ``"ci_many"``) goes into the flights' ``search``
    column and ``per_point`` counts each point's flights.
    """

    def __init__(
        self,
        search: MarginSearch,
        plan: LawPlan,
        n_devices: int = 1,
        log: Callable[[str], None] | None = None,
        engine: Any = None,
    ):
        self.search, self.plan, self.n_devices, self.log = search, plan, n_devices, log
        self.engine = engine  # a DaskEngine: each step's batches become its tasks
        self.size = batch_size(plan, n_devices)
        self.classify = classify_settings(plan.sweep.classify)
        self.flights = 0  # flights flown (padding not counted)
        self.padding = 0
        self.calls = 0
        self.step = 0
        self.tables: list[pd.DataFrame] = []
        self.phase = "critical"
        self.known: dict[tuple[int, float], float] = {}  # (point, value) -> stable fraction
        self.per_point = np.zeros(plan.n_points, dtype=np.int64)

    def metrics(self, table: pd.DataFrame) -> pd.DataFrame:
        """``table`` with the metric columns and ``status`` of its flights, in padded batches of
        one size (one kernel per law), all of them handed to ``map_batches`` at once."""
        sw = self.plan.sweep
        cfg = sw.config_for(self.plan.law)
        parts, jobs = [], []
        for a in range(0, len(table), self.size):
            part = table.iloc[a : a + self.size].reset_index(drop=True)
            params, ids = _padded_params(self.plan, self.search.axis, part, self.size)
            parts.append(part)
            jobs.append((params, ids, sw.seed, cfg))
        out = []
        for part, m in zip(parts, self.map_batches(jobs)):
            self.calls += 1
            self.padding += self.size - len(part)
            out.append(add_status(add_metrics(part.copy(), m), self.classify))
        return pd.concat(out, ignore_index=True)

    def map_batches(self, jobs: list[tuple[Any, Any, int, Any]]) -> list[Any]:
        """Metrics of each ``(params, ids, seed, config)`` batch: on this process's devices, or
        one task per batch on the Dask engine given to :func:`run`."""
        if self.engine is not None:
            return cluster.map_batches(self.engine, jobs)
        return [run_batch(p, ids, seed, cfg, self.n_devices) for p, ids, seed, cfg in jobs]

    def __call__(self, points: np.ndarray, values: np.ndarray) -> np.ndarray:
        t0 = time.perf_counter()
        pairs = [(int(p), float(v)) for p, v in zip(np.asarray(points), np.asarray(values, dtype=np.float64))]
        new = list(dict.fromkeys(q for q in pairs if q not in self.known))
        if new:
            points = np.array([p for p, _ in new], dtype=np.int64)
            values = np.array([v for _, v in new], dtype=np.float64)
            table = flight_rows(self.plan, self.search.axis, points, values)
            rows = self.metrics(table)
            rows.insert(0, "controller", self.plan.law)
            rows.insert(1, "step", self.step)
            rows.insert(2, "point", np.repeat(points, self.plan.sweep.seeds))
            rows.insert(3, "search", self.phase)
            self.tables.append(rows)
            self.flights += len(rows)
            np.add.at(self.per_point, points, self.plan.sweep.seeds)
            # one group per (point, value) flown: a point may be asked at two values at once
            asked = pd.DataFrame(
                {"status": rows["status"], "asked": np.repeat(np.arange(len(new)), self.plan.sweep.seeds)}
            )
            fractions = stability.stable_fractions(asked, "asked").to_numpy(dtype=np.float64)
            self.known.update(zip(new, fractions.tolist()))
            if self.log:
                self.log(
                    f"{self.plan.law}: step {self.step} ({self.phase}), {len(rows)} flights at "
                    f"{len(new)} value(s) in {time.perf_counter() - t0:.1f} s"
                )
        self.step += 1
        return np.array([self.known[q] for q in pairs], dtype=np.float64)


class LinearRunner:
    """Fraction of a point's (distinct) parameter sets whose linearised loop has ``column < 0``
    (a growth rate of :func:`mfsmc_jax.analysis.linear.analyse`, default ``lin_growth_att``).

    ``batch`` parameter sets per :func:`mfsmc_jax.analysis.linear.analyse` call, the last call padded, so
    one kernel serves a whole search.
    """

    batch = 16

    def __init__(self, search: MarginSearch, plan: LawPlan, column: str = "lin_growth_att"):
        # looked up when a search asks for it: the linear analysis is optional (probe_linear)
        from mfsmc_jax.analysis import linear

        self.linear = linear
        self.search, self.plan = search, plan
        self.per = plan.sweep.seeds if plan.sweep.random else 1  # seeds differ only by random axes
        self.cfg = plan.sweep.config_for(plan.law)
        self.calls = 0
        self.column = column

    def growth(self, points: np.ndarray, values: np.ndarray) -> np.ndarray:
        """``column`` [1/s] of each point's parameter sets, shape (points, sets)."""
        table = flight_rows(self.plan, self.search.axis, points, values, seeds=self.per)
        out = []
        for a in range(0, len(table), self.batch):
            part = table.iloc[a : a + self.batch].reset_index(drop=True)
            params, _ = _padded_params(self.plan, self.search.axis, part, self.batch)
            res = self.linear.analyse(params, self.cfg, batched=True)
            self.calls += 1
            out.append(np.asarray(res[self.column], dtype=np.float64).reshape(-1)[: len(part)])
        return np.concatenate(out).reshape(len(points), self.per)

    def __call__(self, points: np.ndarray, values: np.ndarray) -> np.ndarray:
        g = self.growth(points, values)
        return (np.nan_to_num(g, nan=np.inf) < 0).mean(axis=1)


def probe_linear(search: MarginSearch) -> None:
    """Import mfsmc_jax.analysis.linear and analyse each law once at ``lo``; ConfigError if it cannot."""
    if not search.linear:
        return
    try:
        from mfsmc_jax.analysis import linear  # noqa: F401
    except ImportError as e:
        raise ConfigError(
            f"--linear: the linear analysis (mfsmc_jax.analysis.linear) is not available "
            f"here ({e}); run without --linear"
        ) from None
    from mfsmc_jax.config.sweep import linearisable

    supported = linearisable()  # the laws that declare linear tags, plugin laws included
    for plan in search.plans:
        if plan.law not in supported:
            raise ConfigError(
                f"--linear: controller {plan.law!r} cannot be linearised (the linear "
                f"analysis serves {', '.join(supported)}); drop it from "
                f"sweep.controllers or leave out --linear"
            )
    for plan in search.plans:
        try:
            LinearRunner(search, plan).growth(np.array([0]), np.array([search.lo]))
        except ValueError as e:
            raise ConfigError(
                f"--linear: controller {plan.law!r}: the linear analysis refuses it "
                f"({e}); drop it from sweep.controllers or leave out --linear"
            ) from None


# --------------------------------------------------------------------------------------------
# Running


@dataclasses.dataclass
class MarginResult:
    """Everything a margin search produced."""

    search: MarginSearch
    table: pd.DataFrame  # margins.parquet
    flights: pd.DataFrame  # every flight flown
    seconds: float
    flights_by_law: dict[str, int]
    padding: int
    kernel_calls: int

    @property
    def flights_used(self) -> int:
        return int(sum(self.flights_by_law.values()))


def _point_columns(plan: LawPlan, others: Sequence[str]) -> dict[str, np.ndarray]:
    pts = np.array(sweepmod.grid_points(plan.sweep), dtype=np.float64).reshape(plan.n_points, -1)
    cols = {}
    read = [a.path for a in plan.sweep.grid]
    for name in others:
        cols[name] = pts[:, read.index(name)] if name in read else np.full(plan.n_points, np.nan)
    return cols


def run(
    search: MarginSearch, n_devices: int = 1, log: Callable[[str], None] | None = None, engine: Any = None
) -> MarginResult:
    """Run the search law by law (see the module docstring); nothing is written.

    ``engine``: a :class:`~mfsmc_jax.engine.cluster.DaskEngine` to fly each bisection step's
    batches as tasks on a cluster (the same result as here: every batch has one size and the
    metrics do not depend on the device that flew them); None for this process's devices.
    """
    t0 = time.perf_counter()
    rows, flights, by_law = [], [], {}
    padding = calls = 0
    for plan in search.plans:
        runner = Runner(search, plan, n_devices, log, engine)
        res = bisect(runner, plan.n_points, search.lo, search.hi, search.tol)
        ci_low, ci_high = median_interval(
            runner,
            res,
            plan.sweep.seeds,
            search.lo,
            search.hi,
            search.tol,
            on_phase=lambda name, r=runner: setattr(r, "phase", name),
        )
        by_law[plan.law] = runner.flights
        padding += runner.padding
        calls += runner.calls
        flights.extend(runner.tables)
        part = pd.DataFrame(
            {
                "controller": np.full(plan.n_points, plan.law, dtype=object),
                **_point_columns(plan, search.other_axes),
            }
        )
        part["critical"] = res.critical
        part["critical_lo"], part["critical_hi"] = res.lo, res.hi
        part["critical_ci_low"], part["critical_ci_high"] = ci_low, ci_high
        part["crossing"] = res.crossing.astype(str)
        part["stable_lo"], part["stable_hi"] = res.f_lo, res.f_hi
        part["flights"] = runner.per_point
        if search.linear:
            t_lin = time.perf_counter()
            step_log = (
                (
                    lambda k, n, law=plan.law: log(
                        f"{law}: linear step {k}, {n} point(s), {time.perf_counter() - t_lin:.1f} s"
                    )
                )
                if log
                else None
            )
            for suffix, column in LINEAR_GROWTH.items():
                runner = LinearRunner(search, plan, column)
                lin = bisect(runner, plan.n_points, search.lo, search.hi, search.tol, on_step=step_log)
                part[f"lin_critical{suffix}"] = lin.critical
                part[f"lin_crossing{suffix}"] = lin.crossing.astype(str)
        rows.append(part)
    table = pd.concat(rows, ignore_index=True)
    flown = pd.concat(flights, ignore_index=True) if flights else pd.DataFrame()
    return MarginResult(search, table, flown, time.perf_counter() - t0, by_law, padding, calls)


# --------------------------------------------------------------------------------------------
# Summary and manifest


def _fmt(v: float) -> str:
    return f"{v:.4g}"


def summary(result: MarginResult) -> str:
    """Per law the critical values (or "none in [A, B]"), then the flights used."""
    s = result.search
    lines = [
        f"critical {s.axis} (more than half of {s.seeds} seeds stable on one side) in "
        f"[{_fmt(s.lo)}, {_fmt(s.hi)}], bracket width <= {_fmt(s.tol)} ({s.steps} bisection "
        f"steps):"
    ]
    width = max(len(p.law) for p in s.plans)
    for plan in s.plans:
        part = result.table[result.table["controller"] == plan.law]
        for i, (_, row) in enumerate(part.iterrows()):
            r: Any = row  # a row's cells are scalars (pandas infers Series | scalar for each)
            where = ", ".join(f"{a} = {_fmt(r[a])}" for a in s.other_axes if a not in plan.unread)
            head = f"  {plan.law if i == 0 else '':<{width}}  " + (f"{where}: " if where else "")
            if r["crossing"] == "found":
                text = (
                    f"{_fmt(r['critical'])} [{_fmt(r['critical_lo'])}, {_fmt(r['critical_hi'])}]"
                    f"  (stable {r['stable_lo']:.0%} -> {r['stable_hi']:.0%})"
                )
                if math.isfinite(r["critical_ci_low"]):
                    text += f", 95% CI [{_fmt(r['critical_ci_low'])}, {_fmt(r['critical_ci_high'])}]"
            else:
                text = f"none in [{_fmt(s.lo)}, {_fmt(s.hi)}] ({r['crossing']})"
            if s.linear:
                for suffix, name in (("", "linear (attitude)"), ("_z_stand_in", "altitude stand-in")):
                    lin, crossing = r[f"lin_critical{suffix}"], r[f"lin_crossing{suffix}"]
                    text += (
                        f"; {name}: {_fmt(lin)}" if crossing == "found" else f"; {name}: none ({crossing})"
                    )
            if i == 0 and plan.unread:
                text += f"  (does not read {', '.join(plan.unread)})"
            lines.append(head + text)
    ranks = median_ci_ranks(s.seeds)
    lines.append(
        f"95% CI: the median per-seed critical value, order statistics {ranks[0]} and "
        f"{s.seeds + 1 - ranks[0]} of {s.seeds} seeds (coverage {ranks[1]:.1%})"
        if ranks
        else f"95% CI: none (needs at least 6 seeds, the search has {s.seeds})"
    )
    lines.append(
        f"flights used: {result.flights_used} (a dense grid of the same resolution "
        f"would need {s.dense_flights})"
    )
    return "\n".join(lines)


def _ci_manifest(seeds: int) -> dict[str, Any]:
    ranks = median_ci_ranks(seeds)
    return {
        "level": CI_LEVEL,
        "method": "distribution-free interval of the median per-seed critical value: order "
        "statistics k and n+1-k of the seeds' critical values, each found by bisection",
        "ranks": [ranks[0], seeds + 1 - ranks[0]] if ranks else None,
        "coverage": ranks[1] if ranks else None,
    }


def manifest(result: MarginResult, versions: Mapping[str, str] | None = None) -> dict[str, Any]:
    """The search's ``manifest.json``: the config, the search, the flights it took, ``versions``."""
    s = result.search
    return {
        "kind": "margin",  # mfsmc_jax.engine.folders
        "config": s.raw,
        "source": s.source,
        "overrides": list(s.overrides),
        "axis": s.axis,
        "lo": s.lo,
        "hi": s.hi,
        "tol": s.tol,
        "bisection_steps": s.steps,
        "stable_side": f"more than {THRESHOLD:.0%} of a point's seeds classed stable",
        "critical_ci": _ci_manifest(s.seeds),
        "controllers": list(s.controllers),
        "other_axes": list(s.other_axes),
        "unread_axes": {p.law: list(p.unread) for p in s.plans if p.unread},
        "seeds": s.seeds,
        "points": s.n_points,
        "max_delay": s.plans[0].sweep.config.max_delay,
        "classify": classify_settings(s.plans[0].sweep.classify).as_dict(),
        "linear": s.linear,
        "flights_used": result.flights_used,
        "flights_by_controller": dict(result.flights_by_law),
        "dense_grid_flights": s.dense_flights,
        "dense_grid_values": dense_values(s.lo, s.hi, s.tol),
        "padding_flights": result.padding,
        "kernel_calls": result.kernel_calls,
        "seconds": round(result.seconds, 3),
        "crossings": result.table["crossing"].value_counts().to_dict(),
        "notes": list(s.notes),
        "package_version": __version__,
        "versions": dict(versions or {}),
        **plugins.manifest_entry(s.plans[0].sweep.params),
    }


__all__ = [
    "Bisection",
    "MarginResult",
    "bisect",
    "manifest",
    "median_ci_ranks",
    "median_interval",
    "run",
    "summary",
]
