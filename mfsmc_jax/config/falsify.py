"""Falsify configs: a sweep config plus a ``[falsify]`` table -> a validated :class:`Falsify` (no JAX).

Config layout (``sweeps/falsify_pid_delay.toml`` is a worked example)::

    [scenario]                       # the base scenario, as in any sweep config
    duration = 10.0
    max_delay = 0.8                  # delay.input's box must stay <= max_delay
    [sweep]                          # the flights every candidate flies (common noise)
    seeds = 1                        # its ``controllers`` are replaced by --controller NAME
    seed = 0
    [falsify]
    objective = "rms"                # "rms" (default), "peak" or "growth" (below)
    stop_at_unstable = true          # stop after the generation that flew the first unstable flight
    population = 6                   # default 4 + floor(3 ln n), n = number of box axes (CMA-ES)
    sigma0 = 0.3                     # initial step, normalised coordinates (a fraction of the box)
    [falsify.box]                    # the uncertain parameters searched: dotted float path = [lo, hi]
    "delay.input" = [0.0, 0.8]
    "plant.inertia_scale" = [0.5, 2.0]
    [falsify.cost]                   # weights of the objective's terms (below)
    unstable = 100.0

**Candidates and flights.** A candidate is one point of the box. It flies the sweep config's
flights for the one controller (its grid points times ``seeds``, with their random draws;
:mod:`mfsmc_jax.config.sweep`), the box values written over the scenario's; every candidate flies
the same flight ids, hence the same noise keys. A candidate's cost is the cost of its WORST
flight (the maximum over its flights, not the mean): the search is for one bad flight, and that
flight -- the candidate's parameters and that flight's noise key -- is what ``worst.toml``
re-flies.

**Box.** ``[falsify.box]`` maps a dotted float parameter path to ``[lo, hi]``: finite, ``lo < hi``,
both ends inside the parameter's allowed range (:func:`mfsmc_jax.params.limits_for`); the corners
of the box must pass the scenario's consistency rules
(:func:`mfsmc_jax.config.scenario.check_consistency`: ``delay.input <= max_delay``, sensor rates
<= control rate ...). A path must be read by the law (the sweep's rule for axes,
:func:`mfsmc_jax.config.sweep.check_axis_applies`), must not be an axis of the sweep, and may not
be a ``metrics.*`` setting (those change how a flight is scored, not the flight). The search runs
in the normalised coordinates of :class:`mfsmc_jax.analysis.search.Box` (log scale where ``lo > 0``)
and starts at the box's centre in those coordinates.

**Objectives** (the cost of a flight; the weights of ``[falsify.cost]``, every one >= 0):

``rms``
    tune's cost (:mod:`mfsmc_jax.config.tune`) with the same keys and defaults: weighted RMS of
    the true errors + saturation + chattering + class penalties. Falsify maximises what tune
    minimises.
``peak``
    ``w_z max_z + w_phi max_phi + w_theta max_theta + w_psi max_psi`` (peak true errors in the
    evaluation window, m and rad; weights 1 [1/m], [1/rad]) + class penalties.
``growth``
    ``max(w_z growth_z, w_phi growth_phi, w_theta growth_theta, w_psi growth_psi)``, the largest
    envelope growth rate [1/s] (weights 1 [s]; a NaN rate -- too few quiet windows to fit -- is left
    out, and a flight with none counts 0) + class penalties.

Class penalties, in every objective: ``unstable`` (default 100) per unstable flight and
``marginal`` (default 0.1) per marginal one, with the growth-aware status of
:func:`mfsmc_jax.analysis.stability.classify_causes` (``[sweep.classify]``). So an unstable flight
is always the worst; the objective ranks the flights that are not. A non-finite term counts 0 and
makes its flight unstable.

``--budget FLIGHTS``: ``generations = budget // (population x flights per candidate)``, at least
one (default 30 generations). ``--set`` takes ``falsify.<key>=``, ``falsify.cost.<key>=`` and
``falsify.box.<path>=[lo, hi]`` besides the sweep's and the scenario's keys.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from mfsmc_jax.config import scenario as cfgmod
from mfsmc_jax.config.errors import (
    ConfigError,
    did_you_mean,
    fail,
    other_command_error,
    require_new_folder,
    unknown_key_error,
)
from mfsmc_jax.config.sweep import Sweep, check_axis_applies, sweep_from_table
from mfsmc_jax.config.tune import COST_DEFAULTS, DEFAULT_GENERATIONS, Tune, default_population
from mfsmc_jax.params import get_path, leaf_paths, limits_for, replace_path
from mfsmc_jax.streams import SEED_RANGE, seed_allowed

FALSIFY_KEYS = ("box", "objective", "stop_at_unstable", "population", "sigma0", "cost")
PENALTIES = {"unstable": 100.0, "marginal": 0.1}
OBJECTIVES: dict[str, dict[str, float]] = {
    "rms": dict(COST_DEFAULTS),
    "peak": {"max_z": 1.0, "max_phi": 1.0, "max_theta": 1.0, "max_psi": 1.0, **PENALTIES},
    "growth": {"growth_z": 1.0, "growth_phi": 1.0, "growth_theta": 1.0, "growth_psi": 1.0, **PENALTIES},
}
DEFAULT_OBJECTIVE = "rms"
DEFAULT_SIGMA0 = 0.3  # normalised units: wider than tune's 0.2, a falsifier must explore the box


@dataclasses.dataclass(frozen=True)
class Falsify:
    """A validated falsification run (module docstring)."""

    sweep: Sweep  # controllers == (controller,)
    controller: str
    paths: tuple[str, ...]  # the box's axes
    lo: tuple[float, ...]
    hi: tuple[float, ...]
    objective: str
    cost: Mapping[str, float]  # every key of OBJECTIVES[objective]
    stop_at_unstable: bool
    population: int
    sigma0: float
    budget: int
    seed: int  # the optimiser's seed (the flights' noise follows sweep.seed)
    raw: Mapping[str, Any]  # the config as read, with the --set overrides applied

    @property
    def flights_per_candidate(self) -> int:
        return self.sweep.flights_per_controller

    @property
    def flights_per_generation(self) -> int:
        return self.population * self.flights_per_candidate

    @property
    def generations(self) -> int:
        return self.budget // self.flights_per_generation

    def as_tune(self) -> Tune:
        """The same search as a :class:`Tune` over the box paths (for tune's flight evaluator).

        Its ``start`` is the box's centre in normalised coordinates; its ``cost`` is tune's cost
        with this run's weights for the ``rms`` objective (the other objectives score the rows
        themselves).
        """
        start = tuple(math.sqrt(a * b) if a > 0 else 0.5 * (a + b) for a, b in zip(self.lo, self.hi))
        cost = dict(self.cost) if self.objective == "rms" else dict(COST_DEFAULTS)
        return Tune(
            sweep=self.sweep,
            controller=self.controller,
            gains=self.paths,
            start=start,
            lo=self.lo,
            hi=self.hi,
            population=self.population,
            sigma0=self.sigma0,
            cost=cost,
            budget=self.budget,
            seed=self.seed,
            raw=self.raw,
        )


def apply_falsify_overrides(
    raw: Mapping[str, Any], overrides: Sequence[str]
) -> tuple[dict[str, Any], tuple[str, ...]]:
    """The config with the ``falsify.*`` overrides written into its [falsify] table, and the others."""
    subs = {"cost": "<term>", "box": "<path>"}
    return cfgmod.apply_table_overrides(raw, overrides, "falsify", FALSIFY_KEYS, subs)


def _number(key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise fail(key, value, None, "a finite number")
    return float(value)


def _box_axis(params: Any, path: Any, spec: Any, controller: str, sweep: Sweep) -> tuple[float, float]:
    key = f"falsify.box.{path!r}"
    if path in cfgmod.setting_names():
        raise fail(key, spec, "a static setting, not a parameter", "a dotted float parameter path")
    try:
        leaf = get_path(params, path)
    except KeyError as e:
        floats = [p for p in leaf_paths(params) if p.split(".")[0] not in ("metrics", "trajectory")]
        hint = did_you_mean(str(path), floats)
        raise fail(
            key, spec, f"unknown parameter path ({e.args[0]}){hint}", "a float parameter, e.g. delay.input"
        ) from None
    if hasattr(leaf, "_fields") or isinstance(leaf, tuple):
        raise fail(key, spec, "a group, not one parameter", "a dotted path of one float parameter")
    if path.split(".")[0] == "metrics":
        raise fail(key, spec, "a measurement setting, not an uncertainty", "a parameter of the flight")
    try:
        check_axis_applies(path, (controller,))
    except ConfigError as e:
        raise ConfigError(f"{key}: {e}") from None
    if path in {a.path for a in sweep.axes}:
        raise fail(key, spec, "also an axis of [sweep.grid] or [sweep.random]", "a path that is not swept")
    lim = limits_for(path)
    if not (isinstance(spec, list) and len(spec) == 2):
        raise fail(key, spec, None, f"[lo, hi], two finite numbers {lim.describe()}")
    lo, hi = (_number(key, v) for v in spec)
    if not lo < hi:
        raise fail(key, spec, "empty or inverted", "[lo, hi] with lo < hi")
    if not (lim.contains(lo) and lim.contains(hi)):
        raise fail(key, spec, "out of range", f"both ends {lim.describe()}")
    return lo, hi


def _weights(objective: str, spec: Any) -> dict[str, float]:
    defaults = OBJECTIVES[objective]
    if not isinstance(spec, Mapping):
        raise fail("falsify.cost", spec, None, "a table of weights: " + ", ".join(defaults))
    cost = dict(defaults)
    for key, value in spec.items():
        if key not in defaults:
            raise unknown_key_error(
                f"falsify.cost.{key}", value, f"falsify.cost (objective {objective!r})", defaults
            )
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not (0 <= value < math.inf):
            raise fail(f"falsify.cost.{key}", value, None, "a finite number >= 0")
        cost[key] = float(value)
    if not any(cost[k] > 0 for k in defaults if k not in PENALTIES):
        raise fail("falsify.cost", dict(spec), "every metric weight is 0", "at least one weight > 0")
    return cost


def falsify_from_table(
    raw: Mapping[str, Any],
    controller: str,
    budget: int | None = None,
    seed: int = 0,
    overrides: Sequence[str] = (),
) -> Falsify:
    """Validate a falsify config (the parsed TOML) for ``controller``; every mistake raises ConfigError."""
    cfgmod.preload_plugins(raw.get("scenario", {}), overrides)  # a plugin law's name is known after
    cfgmod.check_controller("--controller", controller)
    raw, rest = apply_falsify_overrides(raw, overrides)
    table = raw.get("falsify")
    other = other_command_error(raw, "falsify")
    if table is None and other is not None:
        raise other
    if not isinstance(table, Mapping):
        raise fail("falsify", table, "missing or not a table", "a table [falsify] with a [falsify.box]")
    for key in table:
        if key not in FALSIFY_KEYS:
            raise unknown_key_error(f"falsify.{key}", table[key], "falsify", FALSIFY_KEYS)
    sweep_raw = {k: v for k, v in raw.items() if k != "falsify"}
    sw_table = sweep_raw.get("sweep", {})
    if not isinstance(sw_table, Mapping):
        raise fail("sweep", sw_table, None, "a table [sweep]")
    sweep_raw["sweep"] = {**sw_table, "controllers": [controller]}
    for text in rest:
        if cfgmod.parse_override(text)[0] == "sweep.controllers":
            raise ConfigError(f"--set {text}: a falsification run flies one law; allowed: --controller NAME")
    sweep = sweep_from_table(sweep_raw, tuple(rest))
    params = sweep.params

    box = table.get("box")
    if not isinstance(box, Mapping) or not box:
        raise fail(
            "falsify.box", box, None, 'a non-empty table of path = [lo, hi], e.g. "delay.input" = [0.0, 0.3]'
        )
    paths = tuple(box)
    lo, hi = zip(*(_box_axis(params, p, box[p], controller, sweep) for p in paths))
    for corner in (lo, hi):  # the rules between keys (max_delay, sensor rates ...) at both corners
        p = params
        for path, v in zip(paths, corner):
            p = replace_path(p, path, float(v))
        try:
            cfgmod.check_consistency(p, sweep.config)
        except ConfigError as e:
            raise ConfigError(f"falsify.box: {e}") from None

    objective = table.get("objective", DEFAULT_OBJECTIVE)
    if objective not in OBJECTIVES:
        raise fail("falsify.objective", objective, None, "one of " + ", ".join(f'"{k}"' for k in OBJECTIVES))
    cost = _weights(objective, table.get("cost", {}))
    stop = table.get("stop_at_unstable", False)
    if not isinstance(stop, bool):
        raise fail("falsify.stop_at_unstable", stop, None, "true or false")
    population = table.get("population", default_population(len(paths)))
    if isinstance(population, bool) or not isinstance(population, int) or population < 2:
        raise fail("falsify.population", population, None, "an integer >= 2")
    sigma0 = table.get("sigma0", DEFAULT_SIGMA0)
    if isinstance(sigma0, bool) or not isinstance(sigma0, (int, float)) or not 0 < sigma0 <= 1:
        raise fail(
            "falsify.sigma0",
            sigma0,
            None,
            "a number in (0, 1] (normalised coordinates: a fraction of the box)",
        )

    per_generation = population * sweep.flights_per_controller
    if budget is None:
        budget = DEFAULT_GENERATIONS * per_generation
    if isinstance(budget, bool) or not isinstance(budget, int) or budget < per_generation:
        raise fail(
            "--budget",
            budget,
            f"less than one generation ({population} candidates x {sweep.flights_per_controller} flights)",
            f"an integer >= {per_generation}",
        )
    if not seed_allowed(seed):
        raise fail("--seed", seed, None, SEED_RANGE)
    return Falsify(
        sweep=sweep,
        controller=controller,
        paths=paths,
        lo=tuple(lo),
        hi=tuple(hi),
        objective=objective,
        cost=cost,
        stop_at_unstable=stop,
        population=population,
        sigma0=float(sigma0),
        budget=budget,
        seed=seed,
        raw=raw,
    )


def load_falsify(
    path: str | Path,
    controller: str,
    budget: int | None = None,
    seed: int = 0,
    overrides: Sequence[str] = (),
) -> Falsify:
    """Read and validate a falsify config file; errors start with the file name."""
    raw = cfgmod.read_toml(path, "falsify config")
    try:
        return falsify_from_table(raw, controller, budget, seed, overrides)
    except ConfigError as e:
        raise ConfigError(f"{path}: {e}") from None


def check_out_dir(out: str | Path) -> None:
    """ConfigError when ``out`` exists and is not an empty folder (nothing is created here)."""
    require_new_folder(out, "falsify has no --resume")
