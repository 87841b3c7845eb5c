"""Global variance-based sensitivity: Sobol' first-order and total indices of per-flight metrics to
each uncertain parameter of a sweep config's ``[sweep.random]``, and to the sensor noise.

**Inputs.** The ``d`` uncertain parameters ``X_1..X_d`` (independent, each with its axis'
truncated distribution) and the noise realisation ``W`` (the flight's noise key, drawn from the
nominal noise distribution) make a flight's metric ``Y = f(X, W)``. The noise is the input
``d + 1``, named ``noise`` in the tables. With ``V = Var Y``, the first-order index of input ``i``
is ``S1_i = Var E[Y | X_i] / V`` (the share of the variance that ``X_i`` alone explains) and the
total index ``ST_i = E Var[Y | X_~i] / V`` (its share with every interaction it takes part in).
``sum S1 <= 1`` over all inputs, the remainder being the interactions' share; the parameters'
``S1`` alone sum to less than that by the noise's own ``S1``. The noise's row says how much of a
metric is luck that no better knowledge of the vehicle removes.

**Design** (Saltelli 2010, the design ``scipy.stats.sobol_indices`` builds for a callable):
``n`` points (a power of two) of a scrambled Sobol' sequence in ``2 d`` dimensions
(``scipy.stats.qmc.Sobol``, scrambled with a generator seeded from the ``sensitivity_design``
stream, :mod:`mfsmc_jax.streams`) are the rows of the unit matrices ``A`` (the first ``d``
columns) and ``B`` (the last ``d``); each axis' inverse CDF
(:meth:`~mfsmc_jax.config.sweep.Axis.quantile`) maps them to parameter values. Row ``j`` of ``A``
flies noise key ``j``, row ``j`` of ``B`` key ``n + j`` (the ``sensitivity_noise`` stream): the
noise is a column of the design like the parameters. ``AB_i`` is ``A`` with parameter ``i`` from
``B`` (and ``A``'s noise); ``AB_noise`` is ``A``'s parameters with ``B``'s noise. So
``n (d + 3)`` flights: ``A``, ``B``, ``AB_1..AB_d``, ``AB_noise``, in that order in the flight
table. Because ``A`` and ``AB_i`` share a noise key, ``f(A) - f(AB_i)`` is the effect of ``X_i``
alone, and a parameter the flight does not read has ``ST = 0`` exactly. (Fresh noise in every
flight would add the noise's share to every parameter's ``ST``, and leave ``S1`` unbiased.)

**Estimator.** ``scipy.stats.sobol_indices`` with the flown values as ``func={"f_A", "f_B",
"f_AB"}`` (its default ``saltelli_2010``: ``S1_i = mean(f_B (f_AB_i - f_A)) / V``,
``ST_i = mean((f_A - f_AB_i)^2) / (2 V)``, ``V`` from ``A`` and ``B``). The 95% intervals are
percentile bootstrap intervals over the design's rows (``scipy.stats.bootstrap`` of
``sobol_indices`` on resampled rows, as ``SobolResult.bootstrap`` does but with a generator seeded
from the ``sensitivity_design`` stream and the metric's name, so that they are reproducible; not
its BCa: BCa's jackknife leaves ``n - 1`` rows, which ``sobol_indices`` refuses, not being a power
of two). Estimates may fall outside ``[0, 1]`` by sampling error; they are not clipped.

**Metrics.** ``unstable`` is the failure indicator (1 when the flight's growth-aware status is
``unstable``). Every other metric is taken as flown, except in diverged flights: a flight's metrics
stop at divergence, so a flight that diverged early has a small RMS. There the value is
``max(its own, the largest value among the design's flights that did not diverge)``: a diverged
flight counts at least as bad as the worst flight that held (the number replaced is counted in
:attr:`SobolTable.notes`). A metric whose variance is 0 (a law that never fails has a constant
failure indicator) or that is not finite in a flight that held (a growth rate a short flight cannot
fit) gets NaN indices and a note: its variance has nothing to apportion.
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
import time
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from scipy import stats
from scipy.special import ndtr
from scipy.stats import qmc

from mfsmc_jax import __version__, streams
from mfsmc_jax.analysis import rare, regional
from mfsmc_jax.analysis.stability import STATUSES
from mfsmc_jax.config import ConfigError
from mfsmc_jax.config.sensitivity import SCORE, UNSTABLE, Sensitivity
from mfsmc_jax.config.sweep import Axis
from mfsmc_jax.controllers import plugins
from mfsmc_jax.engine import folders, results
from mfsmc_jax.engine.design import chunk_spans, fly_table
from mfsmc_jax.engine.sweep import Progress, build_changes, build_record

NOISE_INPUT = "noise"  # the name of the noise input in the tables
SOBOL_COLUMNS = (
    "parameter",
    "metric",
    "S1",
    "S1_lo",
    "S1_hi",
    "ST",
    "ST_lo",
    "ST_hi",
    "S1_resolved",
    "ST_resolved",
    "S1_rows_needed",
    "ST_rows_needed",
)
RESOLVED_WIDTH = 0.3  # an index is resolved when its 95% interval is at most this wide
SCORE_CAP = 2.0  # the score metric: min(score, SCORE_CAP) (twice the failure level)
MIN_FAILURES = 10  # the failure indicator's indices are unresolved with fewer A and B failures
CONFIDENCE = 0.95
N_RESAMPLES = 999  # scipy's default for SobolResult.bootstrap
_UNIT_BITS = 52


# --------------------------------------------------------------------------------------------
# The design


def _generator(seed: int, *words: int) -> np.random.Generator:
    """NumPy's generator seeded by the ``sensitivity_design`` root of ``seed`` and ``words``."""
    root = [int(w) for w in streams.root_data(seed, streams.SENSITIVITY_DESIGN)]
    return np.random.default_rng(np.random.SeedSequence([*root, *words]))


def unit_design(n: int, d: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """The unit matrices ``A`` and ``B``, each ``(n, d)``: the first ``n`` points of a scrambled
    Sobol' sequence in ``2 d`` dimensions (``A`` its first ``d`` columns), moved to the centres of
    a grid of ``2**-52`` so that no coordinate is 0 or 1 (``(floor(u 2**52) + 1/2) / 2**52``)."""
    if n < 1 or n & (n - 1):
        raise ValueError(f"n = {n}: a Sobol' design takes a power of two")
    u = qmc.Sobol(d=2 * d, scramble=True, rng=_generator(seed, 0)).random(n)
    u = (np.floor(u * 2.0**_UNIT_BITS) + 0.5) / 2.0**_UNIT_BITS
    return u[:, :d], u[:, d:]


def design_table(axes: Sequence[Axis], n: int, seed: int) -> pd.DataFrame:
    """The design's flights (module docstring), one row each: ``flight`` (0..n(d+3)-1), ``block``
    (``A``, ``B`` or ``AB``), ``input`` (the input an AB block takes from ``B``; '' for A and B),
    ``row`` (0..n-1), ``noise_id``, and each axis' value (float64)."""
    d = len(axes)
    ua, ub = unit_design(n, d, seed)
    rows = np.arange(n)
    blocks = [("A", "", ua, rows), ("B", "", ub, n + rows)]
    for i, ax in enumerate(axes):
        u = ua.copy()
        u[:, i] = ub[:, i]
        blocks.append(("AB", ax.path, u, rows))
    blocks.append(("AB", NOISE_INPUT, ua, n + rows))
    parts = []
    for block, name, u, noise in blocks:
        part = pd.DataFrame({"block": block, "input": name, "row": rows, "noise_id": noise})
        for j, ax in enumerate(axes):
            part[ax.path] = ax.quantile(u[:, j])
        parts.append(part)
    table = pd.concat(parts, ignore_index=True)
    table.insert(0, "flight", np.arange(len(table), dtype=np.int64))
    return table


# --------------------------------------------------------------------------------------------
# The indices


@dataclasses.dataclass(frozen=True)
class SobolTable:
    """The indices of a design's flights: ``table`` (:data:`SOBOL_COLUMNS`, one row per input and
    metric, inputs in design order with ``noise`` last) and ``notes``: per metric, what was
    replaced or why its indices are NaN."""

    table: pd.DataFrame
    notes: dict[str, str]


def metric_values(
    rows: pd.DataFrame, metric: str, limits: tuple[float, float, Any] | None = None
) -> tuple[np.ndarray, str]:
    """The values of ``metric`` that enter the indices, one per flight (module docstring), and a
    note ('' when nothing was replaced). ``score`` needs ``limits``, ``(z_limit, tilt_limit,
    classify)`` of :func:`mfsmc_jax.analysis.rare.event_scores`."""
    if metric == UNSTABLE:
        return (rows["status"].to_numpy(dtype=object) == "unstable").astype(np.float64), ""
    if metric == SCORE:
        if limits is None:
            raise ValueError("the score metric needs the divergence limits and thresholds")
        score = rare.event_scores(rows, rare.Event("unstable"), *limits)
        return np.minimum(score, SCORE_CAP), ""
    v = rows[metric].to_numpy(dtype=np.float64).copy()
    if metric in ("diverged", "t_fail"):
        return v, ""
    diverged = rows["diverged"].to_numpy(dtype=bool)
    if not diverged.any():
        return v, ""
    held = v[~diverged]
    if held.size == 0 or not np.all(np.isfinite(held)):
        return v, ""  # the caller reports the non-finite values
    cap = float(held.max())
    own = np.where(np.isfinite(v[diverged]), v[diverged], -np.inf)
    v[diverged] = np.maximum(own, cap)
    return v, f"{int(diverged.sum())} diverged flight(s) counted at >= {cap:.6g}, the worst that held"


def _split(f: np.ndarray, n: int, k: int) -> dict[str, np.ndarray]:
    """``{"f_A", "f_B", "f_AB"}`` of a metric's values in design order, for ``k`` AB blocks."""
    return {"f_A": f[None, :n], "f_B": f[None, n : 2 * n], "f_AB": f[2 * n :].reshape(k, 1, n)}


def _indices(parts: Mapping[str, np.ndarray], idx: np.ndarray | None = None) -> np.ndarray:
    """``(2, k)``: scipy's first-order and total indices (of the rows ``idx``)."""
    if idx is not None:
        parts = {"f_A": parts["f_A"][:, idx], "f_B": parts["f_B"][:, idx], "f_AB": parts["f_AB"][..., idx]}
    n = parts["f_A"].shape[1]
    res = stats.sobol_indices(func=dict(parts), n=n)
    return np.vstack([np.ravel(res.first_order), np.ravel(res.total_order)])


def sobol_indices(
    design: pd.DataFrame,
    values: Mapping[str, np.ndarray],
    inputs: Sequence[str],
    seed: int,
    notes: Mapping[str, str] | None = None,
    n_resamples: int = N_RESAMPLES,
) -> SobolTable:
    """The indices and their bootstrap intervals of every metric in ``values`` (name -> values in
    the design's flight order; ``inputs``: the design's input names, the noise last).

    ``design``: :func:`design_table`'s columns ``block`` and ``input`` say where each flight
    belongs (checked against the order it lays out).
    """
    k = len(inputs)
    blocks = design["block"].to_numpy(dtype=object)
    n = int(np.count_nonzero(blocks == "A"))
    expect = ["A"] * n + ["B"] * n + ["AB"] * (k * n)
    if list(blocks) != expect or list(design["input"].iloc[2 * n :: n]) != list(inputs):
        raise ValueError("the design's flights are not in the order design_table lays out")
    out, said = [], dict(notes or {})
    for metric, f in values.items():
        f = np.asarray(f, dtype=np.float64)
        row = {c: np.full(k, np.nan) for c in SOBOL_COLUMNS[2:]}
        if not np.all(np.isfinite(f)):
            said[metric] = f"{int((~np.isfinite(f)).sum())} flight(s) without a finite value: no indices"
        elif np.var(f[: 2 * n]) == 0.0:
            said[metric] = f"constant ({f[0]:.6g}) over the design: no variance to apportion, no indices"
        else:
            parts = _split(f, n, k)
            point = _indices(parts)
            words = streams.path_words(metric)  # the metric's own generator: intervals do not
            rng = _generator(seed, 1, *words)  # depend on which other metrics are asked
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # degenerate resamples give NaN, handled below
                boot = stats.bootstrap(
                    (np.arange(n),),
                    lambda idx: _indices(parts, idx),
                    method="percentile",
                    n_resamples=n_resamples,
                    confidence_level=CONFIDENCE,
                    rng=rng,
                )
            lo, hi = np.asarray(boot.confidence_interval.low), np.asarray(boot.confidence_interval.high)
            flat = np.ptp(boot.bootstrap_distribution, axis=-1) == 0  # e.g. no noise effect at all
            lo, hi = np.where(flat, point, lo), np.where(flat, point, hi)
            row = {
                "S1": point[0],
                "S1_lo": lo[0],
                "S1_hi": hi[0],
                "ST": point[1],
                "ST_lo": lo[1],
                "ST_hi": hi[1],
            }
        out.append(pd.DataFrame({"parameter": list(inputs), "metric": metric, **row}))
    table = pd.concat(out, ignore_index=True) if out else pd.DataFrame(columns=list(SOBOL_COLUMNS[:8]))
    return SobolTable(resolution(pd.DataFrame(table, columns=list(SOBOL_COLUMNS[:8])), n), said)


def resolution(table: pd.DataFrame, n: int, width: float = RESOLVED_WIDTH) -> pd.DataFrame:
    """``table`` with, per index, ``*_resolved`` (its 95% interval at most ``width`` wide: narrow
    enough to rank it against indices a ``width`` apart) and ``*_rows_needed``: the design rows at
    which it would be, from the interval's width ``w`` at ``n`` rows and the ``1 / sqrt(n)`` law
    of a Monte Carlo interval, ``n (w / width)^2`` up to a power of two (``n`` when resolved, 0
    without indices). Flights: rows x (d + 3)."""
    t = table.copy()
    for k in ("S1", "ST"):
        w = (t[f"{k}_hi"] - t[f"{k}_lo"]).to_numpy(dtype=float)
        ok = np.isfinite(w)
        t[f"{k}_resolved"] = ok & (w <= width)
        need = np.where(ok, n * np.maximum(w / width, 1.0) ** 2, 0.0)
        t[f"{k}_rows_needed"] = [int(2 ** math.ceil(math.log2(v))) if v >= 1 else 0 for v in need]
    return pd.DataFrame(t, columns=list(SOBOL_COLUMNS))


def score_limits(sens: Sensitivity) -> tuple[float, float, Any]:
    """``(z_limit, tilt_limit, classify)`` of the score metric (the divergence limits and the
    config's ``[sweep.classify]``), as ``mfsmc-jax estimate`` scores its flights."""
    m = sens.sweep.params.metrics
    return float(m.z_error_limit), float(m.tilt_limit), sens.sweep.classify


def indices_of_flights(sens: Sensitivity, flights: pd.DataFrame) -> SobolTable:
    """:func:`sobol_indices` of a finished design's flights for ``sens.metrics``."""
    values, notes = {}, {}
    for m in sens.metrics:
        values[m], note = metric_values(flights, m, score_limits(sens))
        if note:
            notes[m] = note
    got = sobol_indices(flights, values, (*sens.parameters, NOISE_INPUT), sens.seed, notes)
    if UNSTABLE not in values:
        return got
    return few_failures(got, values[UNSTABLE], sens.n)


def few_failures(sobol: SobolTable, unstable: np.ndarray, n: int) -> SobolTable:
    """With fewer than :data:`MIN_FAILURES` failures among the ``2 n`` A and B flights, no index
    of the failure indicator is resolved, however narrow its bootstrap interval (with a handful of
    failures a resample often changes nothing, and the interval collapses on the point): its
    ``*_rows_needed`` become at least the rows that would see about ``MIN_FAILURES`` of them."""
    k = int(np.sum(unstable[: 2 * n]))
    if k >= MIN_FAILURES:
        return sobol
    t = sobol.table.copy()
    rows = (t["metric"] == UNSTABLE).to_numpy()
    need = 2 ** math.ceil(math.log2(n * MIN_FAILURES / max(k, 1)))
    for c in ("S1", "ST"):
        t.loc[rows, f"{c}_resolved"] = False
        t.loc[rows, f"{c}_rows_needed"] = np.maximum(t.loc[rows, f"{c}_rows_needed"].to_numpy(), need)
    notes = {**sobol.notes}
    said = f"{k} failure(s) among the {2 * n} A and B flights (< {MIN_FAILURES}): no index resolved"
    notes[UNSTABLE] = f"{notes[UNSTABLE]}; {said}" if UNSTABLE in notes else said
    return SobolTable(t, notes)


# --------------------------------------------------------------------------------------------
# Which inputs drive failure, from the failures (regional sensitivity)


def regional_of_design(sens: Sensitivity, flights: pd.DataFrame) -> pd.DataFrame:
    """:func:`mfsmc_jax.analysis.regional.failure_shift` of the design's A and B flights: ``2 n``
    independent draws of the distribution, each with its own noise key, so their failures are
    draws of the law given failure; ``u`` is their unit design (:func:`unit_design`). Column
    ``source`` = ``"design"``."""
    n, d = sens.n, len(sens.parameters)
    ua, ub = unit_design(n, d, sens.seed)
    status = flights.sort_values("flight")["status"].to_numpy(dtype=object)[: 2 * n]
    table = regional.failure_shift(np.vstack([ua, ub]), status == "unstable", sens.parameters)
    table.insert(0, "source", "design")
    return table


# --------------------------------------------------------------------------------------------
# The run


@dataclasses.dataclass(frozen=True)
class SensitivityRun:
    """A sensitivity run's flights and, once every flight is flown, its indices.

    Attributes:
        sens: the validated run.
        flights: the design's rows flown so far (:func:`design_table`'s columns, every metric,
            ``status``, ``cause``), in flight order.
        sobol: the indices, None until the design is complete.
        flown_now: flights flown by this call (the rest came from an earlier one: ``--resume``).
        seconds: wall time of this call [s].
        interrupted, abandoned: a Ctrl-C stopped it (abandoned: a second one).
        device: where the flights ran.
        regional: once complete, :func:`regional_of_design` and, with ``failures``, the
            estimate's (column ``source``).
    """

    sens: Sensitivity
    flights: pd.DataFrame
    sobol: SobolTable | None
    flown_now: int
    seconds: float
    interrupted: bool
    abandoned: bool
    device: str
    regional: pd.DataFrame | None = None  # the failures' regional sensitivity (design, estimate)

    @property
    def complete(self) -> bool:
        return self.sobol is not None


def manifest(sens: Sensitivity, device: str) -> dict[str, Any]:
    """The folder's manifest before the flights: what ``--resume`` compares."""
    sw = sens.sweep
    return {
        "kind": "sensitivity",  # mfsmc_jax.engine.folders
        "command": "sensitivity",
        "config": sens.raw,
        "overrides": list(sw.overrides),
        "config_hash": sw.digest(),
        "controller": sens.controller,
        "seed": sens.seed,
        "budget": sens.budget,
        "rows": sens.n,
        "n_flights": sens.n_flights,
        "parameters": {
            a.path: {"dist": a.dist, "args": list(a.args), "min": a.lo, "max": a.hi} for a in sw.random
        },
        "inputs": [*sens.parameters, NOISE_INPUT],
        "metrics": list(sens.metrics),
        "classify": dataclasses.asdict(sw.classify),
        "duration": sw.config.duration,
        "package_version": __version__,
        "build": build_record(sw),
        "device": device,
        "finished": False,
        **plugins.manifest_entry(sw.params),
    }


def check_resume(old: Mapping[str, Any], new: Mapping[str, Any], out: Path) -> None:
    """ConfigError unless the folder's manifest ``old`` describes the same design as ``new``."""
    if old.get("config_hash") != new["config_hash"]:
        changes = folders.setting_changes(old, new) or ["the config differs"]
        raise ConfigError(folders.changes_message(out, changes, old))
    for key in ("controller", "seed", "rows"):
        if old.get(key) != new[key]:
            said = {"config_hash": "the config", "rows": "the design size (--budget)"}.get(key, f"--{key}")
            raise ConfigError(
                f"--resume {out}: {said} differs from the run that started it ({old.get(key)!r} there, "
                f"{new[key]!r} now); allowed: the same config, --controller, --seed and --budget"
            )
    folders.refuse_changed_plugins(out, old.get("plugins", []), new.get("plugins", []))
    changed = build_changes(dict(old), dict(new["build"]))
    if changed:
        raise ConfigError(
            f"--resume {out}: its flights were made by another build ({'; '.join(changed)}); allowed: "
            f"resume with the build that started it, or start anew in another folder (--out NEW_DIR)"
        )


def run(
    sens: Sensitivity,
    out: str | Path,
    *,
    resume: bool = False,
    n_devices: int = 1,
    chunk_size: int | None = None,
    device: str = "",
    progress: bool = True,
    max_chunks: int | None = None,
    failures: pd.DataFrame | None = None,
) -> SensitivityRun:
    """Fly the design of ``sens`` into ``out`` (its chunks in ``out/chunks/``; a fresh folder, or
    with ``resume`` one this design started) and, once every flight is there, compute the indices.

    Ctrl-C keeps the finished chunks (:func:`mfsmc_jax.engine.design.fly_table`); the run returned
    then has ``interrupted`` set and no indices. ``chunk_size``: flights per compiled call (default
    the config's ``sweep.chunk_size``; on ``resume``, the one that started the folder, and no other);
    the flights do not depend on it. ``failures``: the regional sensitivity of an estimate's
    failures (:func:`estimate_failures`), kept beside the design's.
    """
    from_estimate = failures

    def log(text: str) -> None:
        if progress:
            print(text, file=sys.stderr, flush=True)

    out = Path(out)
    sw = sens.sweep
    new = manifest(sens, device)
    folders.refuse_other_kind(out, "sensitivity")  # before anything is written
    if out.exists() and any(out.iterdir()):
        if not resume:
            raise ConfigError(
                f"--out {out}: not an empty folder; allowed: a new or empty folder, or --resume"
            )
        if not (out / "manifest.json").is_file():
            raise ConfigError(
                f"--resume {out}: no manifest.json there; allowed: a folder a sensitivity run started"
            )
        old = results.load_manifest(out)
        check_resume(old, new, out)
        if chunk_size is not None and min(chunk_size, sens.n_flights) != old.get("chunk_size"):
            raise ConfigError(
                f"--chunk-size {chunk_size}: the run in {out} was started with --chunk-size "
                f"{old.get('chunk_size')}; leave --chunk-size out to resume with that"
            )
        chunk_size = int(old.get("chunk_size") or chunk_size or sw.chunk_size)
    chunk_size = max(1, min(chunk_size or sw.chunk_size, sens.n_flights))
    new["chunk_size"] = chunk_size
    out.mkdir(parents=True, exist_ok=True)
    results.write_json(out / "manifest.json", results.json_safe(new))
    design = design_table(sw.random, sens.n, sens.seed)
    stream = streams.Stream(sens.seed, streams.SENSITIVITY_NOISE)
    started = time.perf_counter()
    done = sum(
        b - a
        for a, b in chunk_spans(len(design), chunk_size)
        if results.chunk_path(out, sens.controller, a, b).exists()
    )
    if done:
        log(f"resuming {out}: {done} of {len(design)} flights already done")
    bar = Progress(len(design), done, progress)
    flown = fly_table(
        sw,
        sens.controller,
        design,
        sens.parameters,
        stream,
        out,
        chunk_size,
        n_devices,
        log,
        on_chunk=lambda k: bar.update(k, sens.controller),
        max_chunks=max_chunks,
    )
    bar.close()
    sobol = indices_of_flights(sens, flown.rows) if flown.complete else None
    shift = None
    if flown.complete:
        shift = pd.concat([t for t in (regional_of_design(sens, flown.rows), from_estimate) if t is not None])
    return SensitivityRun(
        sens,
        flown.rows,
        sobol,
        flown.flown_now,
        time.perf_counter() - started,
        flown.interrupted,
        flown.abandoned,
        device,
        shift.reset_index(drop=True) if shift is not None else None,
    )


def counts(flights: pd.DataFrame) -> dict[str, int]:
    """Flights by status."""
    have = flights["status"].value_counts().to_dict() if len(flights) else {}
    return {s: int(have.get(s, 0)) for s in STATUSES}


def summary(run: SensitivityRun, most: int = 3) -> str:
    """A few lines: per metric, the inputs with the largest total index (with their intervals;
    an unresolved one says so and the flights that would resolve it), then the inputs that drive
    failure by the failures' regional sensitivity."""
    if run.sobol is None:
        return f"{len(run.flights)} of {run.sens.n_flights} flights flown; no indices yet"
    lines = [
        f"{run.sens.controller}: {run.sens.n_flights} flights ({run.sens.n} rows), {counts(run.flights)}"
    ]
    table = run.sobol.table
    per_row = run.sens.n_flights // run.sens.n
    for metric, g in table.groupby("metric", sort=False):
        st = g["ST"].to_numpy(dtype=float)
        if np.isnan(st).all():
            lines.append(f"  {metric}: {run.sobol.notes.get(str(metric), 'no indices')}")
            continue
        top = g.sort_values("ST", ascending=False).head(most).to_dict("records")
        said = ", ".join(
            f"{r['parameter']} ST {r['ST']:.2f} [{r['ST_lo']:.2f}, {r['ST_hi']:.2f}] S1 {r['S1']:.2f}"
            for r in top
        )
        lines.append(f"  {metric}: {said}")
        resolved = g["ST_resolved"].to_numpy(dtype=bool)
        if not resolved.all():
            need = int(g["ST_rows_needed"].to_numpy(dtype=np.int64).max()) * per_row
            lines.append(
                f"    unresolved: {int((~resolved).sum())} ST interval(s) wider than "
                f"{RESOLVED_WIDTH} (no ranking); about {need:.2g} flights would resolve them"
            )
    if run.regional is not None:
        for source, g in run.regional.groupby("source", sort=False):
            k, m = int(g["failures"].to_numpy()[0]), float(g["m_eff"].to_numpy()[0])
            drives = [
                f"{r['parameter']} KS {r['ks']:.2f} [{r['ks_lo']:.2f}, {r['ks_hi']:.2f}] (median quantile "
                f"{r['u_median']:.2f})"
                for r in g.sort_values("ks", ascending=False).to_dict("records")
                if r["drives"]
            ]
            head = f"  failures ({source}: {k}, effective {m:.0f})"
            lines.append(f"{head} drive: {', '.join(drives)}" if drives else f"{head}: no input resolved")
    return "\n".join(lines)


def estimate_failures(sens: Any, folder: str | Path) -> pd.DataFrame:
    """the failures' :func:`~mfsmc_jax.analysis.regional.failure_shift` of a finished
    ``mfsmc-jax estimate`` folder (``--failures DIR``) of the same law, event ``unstable`` and
    distribution (``[scenario]`` and ``[sweep.random]`` as this run's): the flights its estimate
    rests on (``used``), each weighted as the estimate weighs it (``weight``: 1 for crude, ``phi /
    q`` for importance sampling and the mixture), ``u = Phi(z)`` of their standard-normal coordinates. Subset
    simulation's samples are not weighted draws of the law: refused. ConfigError naming what
    differs. ``sens``: a :class:`mfsmc_jax.config.sensitivity.Sensitivity`."""
    folder = Path(folder)
    where = f"--failures {folder}"
    if not (folder / "manifest.json").is_file() or not (folder / "flights.parquet").is_file():
        raise ConfigError(
            f"{where}: no manifest.json and flights.parquet there; allowed: a finished estimate's folder"
        )
    man = json.loads((folder / "manifest.json").read_text())
    raw, mine = man.get("config") or {}, sens.raw
    checks = (
        (man.get("command") == "estimate", f"the folder holds no estimate ({man.get('command')!r})"),
        (
            man.get("controller") == sens.controller,
            f"its law is {man.get('controller')!r}, not {sens.controller!r}",
        ),
        ((man.get("settings") or {}).get("event") == "unstable", "its event is not unstable"),
        (man.get("method") in ("mixture", "crude", "importance"), f"its method is {man.get('method')!r}"),
        (
            (raw.get("sweep") or {}).get("random") == (mine.get("sweep") or {}).get("random")
            and raw.get("scenario", {}) == mine.get("scenario", {}),
            "its [scenario] or [sweep.random] differs from this config's",
        ),
    )
    for ok, why in checks:
        if not ok:
            raise ConfigError(
                f"{where}: {why}; allowed: an estimate (mixture, crude or importance, event unstable) of the "
                f"same law and config"
            )
    flights = pd.read_parquet(folder / "flights.parquet")
    used = flights["used"].to_numpy(dtype=bool)
    z = flights[[f"z{j}" for j in range(len(sens.parameters))]].to_numpy(dtype=np.float64)[used]
    failed = flights["status"].to_numpy(dtype=object)[used] == "unstable"
    weights = flights["weight"].to_numpy(dtype=np.float64)[used]
    table = regional.failure_shift(ndtr(z), failed, sens.parameters, weights)
    table.insert(0, "source", f"estimate ({man['method']}, {folder.name})")
    return table
