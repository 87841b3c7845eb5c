"""Sensitivity runs: a sweep config's ``[sweep.random]`` as the uncertain inputs -> a validated
:class:`Sensitivity` (no JAX).

``mfsmc-jax sensitivity CONFIG --controller NAME --out DIR [--budget FLIGHTS] [--metric M ...]
[--seed N]`` reads any sweep config (``sweeps/sensitivity_paper.toml`` is a worked example): its
``[scenario]`` is the base scenario, each axis of ``[sweep.random]`` one uncertain parameter with
its distribution (``min``/``max`` truncate it, :meth:`mfsmc_jax.config.sweep.Axis.quantile`), and
``[sweep.classify]`` the thresholds of the failure indicator. ``sweep.controllers`` and
``sweep.seeds`` are not read (``--controller`` names the one law; the design sets the flights),
nor is an ``[estimate]`` table (``mfsmc-jax estimate``'s settings: one config serves both commands,
so that the two answer for the same distribution, e.g. ``sweeps/estimate_mass.toml``), nor is
``[sweep.grid]`` allowed: a grid axis is a fixed value, so write it into ``[scenario]``, or make it
a random axis.

**Design size.** The design (:mod:`mfsmc_jax.engine.sensitivity`) flies ``n (d + 3)`` flights for
``d`` uncertain parameters: ``n`` rows in each of the matrices A and B and in each of the ``d + 1``
matrices AB (one per parameter, one for the noise). ``n`` is the largest power of two with
``n (d + 3) <= --budget`` (a Sobol' sequence is balanced at powers of two), at least
:data:`MIN_ROWS`; the default budget is ``DEFAULT_ROWS (d + 3)``.

**Metrics.** Any per-flight metric (:data:`mfsmc_jax.names.METRIC_NAMES`) and ``unstable``, the
failure indicator (1 for a flight of growth-aware status ``unstable``, else 0:
:func:`mfsmc_jax.analysis.stability.classify_causes`) and ``score``, its continuous distance to
failure (the event ``unstable``'s score, ``>= 1`` exactly on the failures:
:func:`mfsmc_jax.engine.sensitivity.metric_values`); default :data:`DEFAULT_METRICS`.
``--seed`` (default ``sweep.seed``) seeds the design's scrambling, the flights' noise keys and the
bootstrap (:mod:`mfsmc_jax.streams`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from mfsmc_jax.config import scenario as cfgmod
from mfsmc_jax.config.errors import ConfigError, did_you_mean, fail
from mfsmc_jax.config.sweep import Sweep, sweep_from_table
from mfsmc_jax.names import DOFS, METRIC_NAMES
from mfsmc_jax.streams import SEED_RANGE, seed_allowed

UNSTABLE = "unstable"  # the failure indicator's metric name
SCORE = "score"  # the failure event's continuous score (mfsmc_jax.analysis.rare.event_scores)
DEFAULT_METRICS = (*(f"rms_{d}" for d in DOFS), UNSTABLE, SCORE)
METRICS = (*METRIC_NAMES, UNSTABLE, SCORE)
MIN_ROWS = 16  # rows per matrix: fewer leave the bootstrap nothing to resample
DEFAULT_ROWS = 256


def design_columns(d: int) -> int:
    """Flights per design row for ``d`` uncertain parameters: A, B, and one AB per parameter and
    one for the noise, ``d + 3``."""
    return d + 3


@dataclasses.dataclass(frozen=True)
class Sensitivity:
    """A validated sensitivity run.

    Attributes:
        sweep: the sweep config, its controllers replaced by ``controller``.
        controller: the law flown.
        parameters: the uncertain parameters, the paths of ``sweep.random`` in config order.
        metrics: the metrics whose indices are computed.
        budget: the flights allowed; ``n * design_columns(d)`` of them are flown.
        n: rows per design matrix (a power of two, >= MIN_ROWS).
        seed: the seed of the design, the noise keys and the bootstrap.
        raw: the config as read (with the ``--set`` overrides of [sweep] applied).
    """

    sweep: Sweep
    controller: str
    parameters: tuple[str, ...]
    metrics: tuple[str, ...]
    budget: int
    n: int
    seed: int
    raw: Mapping[str, Any]

    @property
    def n_flights(self) -> int:
        return self.n * design_columns(len(self.parameters))


def rows_for_budget(budget: int, d: int) -> int:
    """The largest power of two ``n`` with ``n * design_columns(d) <= budget`` (0 when even one
    row does not fit)."""
    rows = budget // design_columns(d)
    return 0 if rows < 1 else 1 << (rows.bit_length() - 1)


def check_metrics(metrics: Sequence[str]) -> tuple[str, ...]:
    """The metric names, each known and once; ConfigError naming the first that is not."""
    for m in metrics:
        if m not in METRICS:
            raise ConfigError(
                f"--metric {m}: unknown metric{did_you_mean(m, METRICS)}; allowed: {UNSTABLE} (the "
                f"failure indicator), {SCORE} (its continuous score) or a per-flight metric: "
                f"{', '.join(METRIC_NAMES)}"
            )
    if len(set(metrics)) != len(metrics):
        raise fail("--metric", list(metrics), "a metric given twice", "each metric once")
    return tuple(metrics)


def sensitivity_from_table(
    raw: Mapping[str, Any],
    controller: str,
    budget: int | None = None,
    metrics: Sequence[str] | None = None,
    seed: int | None = None,
    overrides: Sequence[str] = (),
) -> Sensitivity:
    """Validate a sensitivity run of the config ``raw`` (parsed TOML); every mistake raises
    ConfigError (module docstring)."""
    cfgmod.preload_plugins(raw.get("scenario", {}), overrides)  # a plugin law's name is known after
    cfgmod.check_controller("--controller", controller)
    chosen = check_metrics(tuple(metrics) if metrics else DEFAULT_METRICS)
    for text in overrides:
        if cfgmod.parse_override(text)[0] == "sweep.controllers":
            raise ConfigError(f"--set {text}: a sensitivity run flies one law; allowed: --controller NAME")
    sw_table = raw.get("sweep", {})
    if not isinstance(sw_table, Mapping):
        raise fail("sweep", sw_table, None, "a table [sweep] with a [sweep.random] table")
    for text in overrides:
        if cfgmod.parse_override(text)[0].split(".")[0] == "estimate":
            raise ConfigError(
                f"--set {text}: a sensitivity run does not read [estimate]; allowed: a [scenario] or [sweep] key"
            )
    table = {k: v for k, v in raw.items() if k != "estimate"}  # estimate's settings: not read here
    sweep = sweep_from_table({**table, "sweep": {**sw_table, "controllers": [controller]}}, tuple(overrides))
    if sweep.grid:
        raise fail(
            f"sweep.grid.{sweep.grid[0].path!r}",
            list(sweep.grid[0].values),
            "a sensitivity run has no grid",
            "no [sweep.grid] axes (write the value into [scenario], or make it a [sweep.random] axis)",
        )
    if not sweep.random:
        raise ConfigError(
            "sweep.random: no uncertain parameters; allowed: a [sweep.random] table of at least one "
            'axis, e.g. "plant.mass_scale" = { normal = [1.0, 0.05], min = 0.8, max = 1.2 }'
        )
    d = len(sweep.random)
    smallest = MIN_ROWS * design_columns(d)
    if budget is None:
        budget = DEFAULT_ROWS * design_columns(d)
    if isinstance(budget, bool) or not isinstance(budget, int) or budget < smallest:
        raise fail(
            "--budget",
            budget,
            f"less than the smallest design ({MIN_ROWS} rows x {design_columns(d)} flights per row for "
            f"{d} uncertain parameter(s): A, B, one AB per parameter and one for the noise)",
            f"an integer >= {smallest}",
        )
    seed = sweep.seed if seed is None else seed
    if not seed_allowed(seed):
        raise fail("--seed", seed, None, SEED_RANGE)
    return Sensitivity(
        sweep=sweep,
        controller=controller,
        parameters=tuple(a.path for a in sweep.random),
        metrics=chosen,
        budget=budget,
        n=rows_for_budget(budget, d),
        seed=seed,
        raw=sweep.raw,
    )


def load_sensitivity(
    path: str | Path,
    controller: str,
    budget: int | None = None,
    metrics: Sequence[str] | None = None,
    seed: int | None = None,
    overrides: Sequence[str] = (),
) -> Sensitivity:
    """Read and validate a sensitivity run's config file; errors start with the file name."""
    raw = cfgmod.read_toml(path)
    try:
        return sensitivity_from_table(raw, controller, budget, metrics, seed, overrides)
    except ConfigError as e:
        raise ConfigError(f"{path}: {e}") from None
