"""Estimate configs: a sweep config whose ``[sweep.random]`` table is the distribution of the
uncertain parameters, plus an optional ``[estimate]`` table -> a validated :class:`EstimateJob`
(no JAX).

Config layout (``sweeps/estimate_mass.toml`` is a worked example)::

    [scenario]                       # the base scenario, as in any sweep config
    duration = 5.0
    [sweep]
    seed = 0                         # master seed of the flights' noise (``estimate``'s own stream)
    [sweep.random]                   # the distribution: every axis uniform, normal or lognormal,
    "plant.mass_scale" = { normal = [1.0, 0.05], min = 0.8, max = 1.2 }   # min/max TRUNCATE
    [estimate]
    event = "unstable"               # the failure event (below)
    method = "mixture"               # mixture | crude | importance | subset (--method overrides it)
    budget = 20000                   # flights at most (--budget overrides it)
    target_cov = 0.15                # stop at this c.o.v. (about a +-30% 95% interval)
    batch = 1000                     # flights per batch / CE generation / subset level
    rho = 0.1                        # importance: elite fraction of a CE generation
    defensive = 0.1                  # importance: prior share of the proposal (weights <= 1/it)
    max_adapt = 15                   # importance: CE generations at most
    min_ess = 200                    # mixture, importance: the ESS the stop waits for (default 200, 30)
    smooth = true                    # mixture, importance: adapt on the score's fit over z too (true, false)
    components = 4                   # mixture: Gaussian components at most
    min_std = 1.0                    # importance: the proposal's standard deviations at least (z)
    p0 = 0.1                         # subset: level probability
    correlation = 0.8                # subset: r of the conditional-sampling candidate
    max_levels = 20                  # subset: levels at most
    score_dofs = ["z", "phi", "theta", "psi"]   # the DOFs whose terms make the score (below)

**The distribution** is ``[sweep.random]`` (at least one axis; no ``[sweep.grid]``: a grid is not
a distribution), each axis' law truncated to its ``min``/``max``
(:meth:`mfsmc_jax.config.sweep.Axis.quantile`); the axes are independent. ``sweep.seeds`` and
``sweep.controllers`` are not read (``--controller`` names the one law). **The noise** is random
too: every flight flies its own noise key, so the estimate is P(failure) over the parameters and
the noise.

**Events** (``event``): ``"unstable"`` (the growth-aware status of
:func:`mfsmc_jax.analysis.stability.classify_causes` with ``[sweep.classify]``; the default),
``"diverged"`` (a divergence limit hit), or ``"<metric> > <x>"`` with a metric column of the
flights (:class:`~mfsmc_jax.flight.metrics.FlightMetrics`, e.g. ``max_z > 0.5``) and ``x > 0``.
The continuous score behind each is :func:`mfsmc_jax.analysis.rare.event_scores`; for
``unstable`` and ``diverged`` it combines per-DOF terms, and ``score_dofs`` (a non-empty list of
``z``, ``phi``, ``theta``, ``psi``) keeps only those DOFs' terms: the event is unchanged (a flight
fails or not whatever the score), only the samplers' efficiency is (importance sampling's
adaptation and subset simulation's levels follow the score).

**The default method** is ``mixture`` (:mod:`mfsmc_jax.analysis.rare_mixture`: a crude pilot,
then importance sampling with a Gaussian-mixture cross-entropy proposal refitted to the failures
as they come, stopped on the c.o.v., the effective sample size and the failures seen; its
``reasons`` say when the result cannot be trusted). ``min_ess`` and ``smooth`` left out take the
method's own default (mixture: 200 and true; importance: 30 and false).
"""

from __future__ import annotations

import dataclasses
import math
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from mfsmc_jax.analysis.rare import METHODS, Event
from mfsmc_jax.config import scenario as cfgmod
from mfsmc_jax.config.errors import COMMAND_TABLES, ConfigError, fail, unknown_key_error
from mfsmc_jax.config.sweep import Sweep, sweep_from_table
from mfsmc_jax.names import DOFS, METRIC_NAMES
from mfsmc_jax.streams import SEED_RANGE, seed_allowed

DEFAULTS: dict[str, Any] = {
    "event": "unstable",
    "method": METHODS[0],
    "budget": 20000,
    "target_cov": 0.15,
    "batch": 1000,
    "rho": 0.1,
    "defensive": 0.1,
    "max_adapt": 15,
    "min_ess": None,  # the method's own default
    "smooth": None,
    "components": 4,
    "min_std": 1.0,
    "p0": 0.1,
    "correlation": 0.8,
    "max_levels": 20,
    "score_dofs": list(DOFS),
}
ESTIMATE_KEYS = tuple(DEFAULTS)
ESTIMATE_TABLES = ("scenario", "sweep", "estimate")  # the top-level tables of an estimate config
# key -> (kind, low, high): the rule of each numeric key ("open": > low; "open01": in (low, high))
RULES = {
    "budget": ("int", 2, None),
    "batch": ("int", 2, None),
    "max_adapt": ("int", 1, None),
    "max_levels": ("int", 1, None),
    "components": ("int", 1, None),
    "target_cov": ("open", 0.0, None),
    "min_ess": ("open", 0.0, None),
    "min_std": ("open", 0.0, None),
    "rho": ("open01", 0.0, 1.0),
    "defensive": ("open01", 0.0, 1.0),
    "p0": ("open01", 0.0, 0.5),
    "correlation": ("open01", 0.0, 1.0),
}
EVENT_HELP = '"unstable", "diverged" or "<metric> > <x>" with x > 0 (e.g. "max_z > 0.5")'


@dataclasses.dataclass(frozen=True)
class EstimateJob:
    """A validated estimate: the sweep (its random axes are the distribution), the law, the
    event, the method and its settings, the budget and the seed of the samplers."""

    sweep: Sweep
    controller: str
    event: Event
    method: str
    budget: int
    target_cov: float
    seed: int
    settings: Mapping[str, Any]  # every [estimate] key, defaults filled in

    @property
    def paths(self) -> tuple[str, ...]:
        return tuple(a.path for a in self.sweep.random)

    def method_settings(self) -> dict[str, Any]:
        """The keyword settings of :func:`mfsmc_jax.analysis.rare.estimate` for the method."""
        s = self.settings
        if self.method == "crude":
            return {"batch": int(s["batch"])}
        given = {k: s[k] for k in ("min_ess", "smooth") if s[k] is not None}
        if self.method == "mixture":
            return {
                "n": int(s["batch"]),
                "rho": float(s["rho"]),
                "alpha": float(s["defensive"]),
                "components": int(s["components"]),
                "min_std": float(s["min_std"]),
                **given,
            }
        if self.method == "importance":
            return {
                "n": int(s["batch"]),
                "rho": float(s["rho"]),
                "alpha": float(s["defensive"]),
                "max_adapt": int(s["max_adapt"]),
                "min_std": float(s["min_std"]),
                **given,
            }
        return {
            "n": int(s["batch"]),
            "p0": float(s["p0"]),
            "r": float(s["correlation"]),
            "max_levels": int(s["max_levels"]),
        }

    def describe(self) -> dict[str, Any]:
        """The distribution, as estimate.json records it."""
        return {
            a.path: {"dist": a.dist, "args": list(a.args), "min": a.lo, "max": a.hi}
            for a in self.sweep.random
        }


def parse_event(text: Any, key: str = "estimate.event") -> Event:
    """The :class:`~mfsmc_jax.analysis.rare.Event` of an ``event`` string."""
    if not isinstance(text, str):
        raise fail(key, text, None, EVENT_HELP)
    t = text.strip()
    if t in ("unstable", "diverged"):
        return Event(t)
    m = re.fullmatch(r"([a-zA-Z_0-9]+)\s*>\s*([0-9.eE+-]+)", t)
    if not m:
        raise fail(key, text, None, EVENT_HELP)
    name = m.group(1)
    metrics = [f for f in METRIC_NAMES if f not in ("diverged", "t_fail")]
    if name not in metrics:
        raise fail(key, text, f"{name!r} is not a metric", "a metric of " + ", ".join(metrics))
    try:
        x = float(m.group(2))
    except ValueError:
        raise fail(key, text, None, EVENT_HELP) from None
    if not (x > 0 and math.isfinite(x)):
        raise fail(key, text, "the threshold must be a finite number > 0", EVENT_HELP)
    return Event("threshold", name, x)


def _setting(key: str, value: Any) -> Any:
    if key == "event":
        parse_event(value)
        return value
    if key == "score_dofs":
        allowed = "a non-empty list of " + ", ".join(f'"{d}"' for d in DOFS) + ' (e.g. ["z"])'
        if not isinstance(value, list) or not value or any(v not in DOFS for v in value):
            raise fail("estimate.score_dofs", value, None, allowed)
        if len(set(value)) < len(value):
            raise fail("estimate.score_dofs", value, "a DOF named twice", allowed)
        return [d for d in DOFS if d in value]
    if key == "smooth":
        if not isinstance(value, bool):
            raise fail("estimate.smooth", value, None, "true or false")
        return value
    if key == "method":
        if value not in METHODS:
            raise fail("estimate.method", value, None, "one of " + ", ".join(METHODS))
        return value
    kind, lo, hi = RULES[key]
    if kind == "int":
        if isinstance(value, bool) or not isinstance(value, int) or value < lo:
            raise fail(f"estimate.{key}", value, None, f"an integer >= {lo}")
        return value
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise fail(f"estimate.{key}", value, None, "a finite number")
    if kind == "open" and not value > lo:
        raise fail(f"estimate.{key}", value, None, f"a number > {lo:g}")
    if kind == "open01" and not lo < value < hi:
        raise fail(f"estimate.{key}", value, None, f"a number in ({lo:g}, {hi:g})")
    return float(value)


def estimate_from_table(
    raw: Mapping[str, Any],
    controller: str,
    method: str | None = None,
    budget: int | None = None,
    target_cov: float | None = None,
    seed: int = 0,
    overrides: Sequence[str] = (),
) -> EstimateJob:
    """Validate an estimate config (the parsed TOML); every mistake raises ConfigError."""
    cfgmod.preload_plugins(raw.get("scenario", {}), overrides)  # a plugin law's name is known after
    cfgmod.check_controller("--controller", controller)
    if not seed_allowed(seed):
        raise fail("--seed", seed, None, SEED_RANGE)
    raw, rest = cfgmod.apply_table_overrides(raw, overrides, "estimate", ESTIMATE_KEYS, {})
    table = raw.get("estimate", {})
    if not isinstance(table, Mapping):
        raise fail("estimate", table, None, "a table [estimate]")
    for key in table:
        if key not in ESTIMATE_KEYS:
            raise unknown_key_error(f"estimate.{key}", table[key], "estimate", ESTIMATE_KEYS)
    settings = {k: _setting(k, table[k]) if k in table else v for k, v in DEFAULTS.items()}
    if method is not None:
        settings["method"] = _setting("method", method)
    if budget is not None:
        settings["budget"] = _setting("budget", budget)
    if target_cov is not None:
        if not (target_cov > 0 and math.isfinite(target_cov)):
            raise fail("--target-cov", target_cov, None, "a finite number > 0")
        settings["target_cov"] = float(target_cov)
    for key in raw:  # [tune] and [falsify]: the sweep loader names their command
        if key not in ESTIMATE_TABLES and key not in COMMAND_TABLES:
            raise unknown_key_error(key, raw[key], "", ESTIMATE_TABLES)
    sweep_raw = {k: v for k, v in raw.items() if k != "estimate"}
    sw_table = sweep_raw.get("sweep", {})
    if not isinstance(sw_table, Mapping):
        raise fail("sweep", sw_table, None, "a table [sweep]")
    sweep_raw["sweep"] = {**sw_table, "controllers": [controller], "seeds": 1}
    for text in rest:
        if cfgmod.parse_override(text)[0] in ("sweep.controllers", "sweep.seeds"):
            raise ConfigError(
                f"--set {text}: an estimate flies one law, one flight per draw; allowed: --controller NAME"
            )
    sweep = sweep_from_table(sweep_raw, tuple(rest))
    if sweep.grid:
        raise fail(
            f"sweep.grid.{sweep.grid[0].path!r}",
            list(sweep.grid[0].values),
            "an estimate draws every uncertain parameter from a distribution",
            "no [sweep.grid]: give the parameter a [sweep.random] law, or fix it in [scenario]",
        )
    if not sweep.random:
        raise fail(
            "sweep.random",
            dict(sw_table.get("random", {})),
            "no uncertain parameter",
            'a [sweep.random] table with at least one axis, e.g. "plant.mass_scale" = { normal = [1.0, 0.05] }',
        )
    if settings["method"] == "subset" and settings["batch"] * settings["p0"] < 2:
        raise fail(
            "estimate.batch", settings["batch"], "too few samples for two seeds per level", "batch x p0 >= 2"
        )
    return EstimateJob(
        sweep,
        controller,
        parse_event(settings["event"]),
        settings["method"],
        int(settings["budget"]),
        float(settings["target_cov"]),
        seed,
        settings,
    )


def load_estimate(
    path: str | Path,
    controller: str,
    method: str | None = None,
    budget: int | None = None,
    target_cov: float | None = None,
    seed: int = 0,
    overrides: Sequence[str] = (),
) -> EstimateJob:
    """Read and validate an estimate config file; errors start with the file name."""
    raw = cfgmod.read_toml(path)
    try:
        return estimate_from_table(raw, controller, method, budget, target_cov, seed, overrides)
    except ConfigError as e:
        raise ConfigError(f"{path}: {e}") from None
