"""Tune configs: a sweep config plus a ``[tune]`` table -> a validated :class:`Tune` (no JAX here).

Config layout (``sweeps/tune_pid_roll.toml`` is a worked example)::

    [scenario]                       # the base scenario, as in any sweep config
    duration = 2.0
    [sweep]                          # the flight set every candidate flies (common noise)
    seeds = 4                        # its ``controllers`` are replaced by --controller NAME
    seed = 0
    [sweep.random]
    "delay.input" = { uniform = [0.0, 0.006] }
    [tune]
    gains = ["pid.phi.kp", "pid.phi.ki", "pid.phi.kd"]   # default: the law's own gains (below)
    population = 8                   # default 4 + floor(3 ln n), n = number of gains (CMA-ES)
    sigma0 = 0.2                     # initial step, in normalised coordinates (a fraction of the box)
    [tune.bounds]                    # default [x0 / 10, 10 x0] for each gain, clipped to its limits
    "pid.phi.kp" = [0.005, 0.5]
    [tune.cost]                      # weights of the cost terms (below)
    rms_phi = 1.0
    unstable = 100.0

**Flights.** The flight set is the sweep config's flights for the one controller: its grid points
times ``seeds``, each with its random draws (:mod:`mfsmc_jax.config.sweep`). Every candidate flies
the same flight ids, hence the same noise keys and random draws: the costs of two candidates
differ only through their gains.

**Gains.** ``gains`` are dotted float paths; each must be a parameter of a group the controller
reads (``controllers.LAWS[NAME].groups``) and not an axis of the sweep. Default: every float leaf of
the law's own gain groups (not the shared nominal ``model``, which is what a designer measured,
not a gain), without the derivative filter constants ``pid.*.tau_d`` and the boundary-layer floor
``*.phi_min``, which are numerical safeguards rather than tuning knobs, and the PID's derivative
set-point weights ``pid.*.rate_weight`` and derivative sources ``pid.*.measured_rate`` (choices of
structure; list them, with bounds, to tune them): PID 12 gains (kp, ki, kd of
z, phi, theta, psi), mfsmc_* and smc 3 (lam, sigma, eta), hosm 3 (alpha_z, alpha_att, beta).
Paths of ``model`` may be listed explicitly for the laws that read it.

**Bounds.** ``[tune.bounds]`` maps a tuned path to ``[lo, hi]``: finite, ``lo < hi``, both inside the
parameter's allowed range (:func:`mfsmc_jax.params.limits_for`), and containing the starting
value (the scenario's). Default: ``[x0 / 10, 10 x0]`` for a positive start (``[10 x0, x0 / 10]``
for a negative one), clipped to the allowed range; a gain that starts at 0 needs explicit bounds.
The search runs in normalised coordinates u in [0, 1]: ``u = log(x / lo) / log(hi / lo)`` when
``lo > 0`` (so each decade of a gain gets the same share of the search), ``u = (x - lo) / (hi - lo)``
otherwise.

**Cost** of a flight, in cost units (a sum of dimensionless numbers; the weights carry the units)::

    c = w_z rms_z + w_phi rms_phi + w_theta rms_theta + w_psi rms_psi     RMS of the TRUE errors
      + w_sat sat_frac                                                    fraction of saturated ticks
      + w_U1 chatter_U1 + w_U2 chatter_U2 + w_U3 chatter_U3 + w_U4 chatter_U4   chattering indices
      + unstable * [status == "unstable"] + marginal * [status == "marginal"]

with the growth-aware status of :func:`mfsmc_jax.analysis.stability.classify_causes` (the
``[sweep.classify]`` thresholds). A candidate's cost is the mean over its flights. Keys of
``[tune.cost]`` and their defaults:

=============  =======  ======================================================================
key            default  meaning
=============  =======  ======================================================================
rms_z          1.0      weight of the RMS altitude error [1/m]
rms_phi        1.0      weight of the RMS roll error [1/rad]
rms_theta      1.0      weight of the RMS pitch error [1/rad]
rms_psi        1.0      weight of the RMS yaw error [1/rad]
sat_frac       1.0      weight of the fraction of ticks with a clipped rotor command [-]
chatter_U1     0.001    weight of the thrust's chattering index [s/N]
chatter_U2     0.1      weight of the roll moment's chattering index [s/(N m)]
chatter_U3     0.1      weight of the pitch moment's chattering index [s/(N m)]
chatter_U4     0.1      weight of the yaw moment's chattering index [s/(N m)]
unstable       100.0    penalty per unstable flight (diverged, growing or drifting) [-]
marginal       0.1      penalty per marginal (oscillating) flight [-]
=============  =======  ======================================================================

The penalty must dominate: a diverged flight's RMS covers only the ticks before it diverged and
is bounded by the divergence limits (``metrics.z_error_limit`` 5 m, ``metrics.tilt_limit``
1.2 rad), so a flight that diverges early can have a small RMS. At 100 per flight one unstable
flight outweighs any stable flight's RMS terms. A term that is not finite (NaN state) counts 0 and
its flight is counted unstable. At the default weights, chattering costs the MFSMC laws about a
fifth of their RMS terms on a default flight and PID almost nothing; set the weights to 0 to
ignore it.

**Held-out flights.** ``holdout_seeds = N`` (default 0: none) flies the starting and the tuned
gains once more, after the search, on ``N`` seeds per grid point drawn from the held-out streams
(:mod:`mfsmc_jax.streams`: their own sensor noise and their own random-axis draws, under the
master seed ``holdout_seed``, default ``sweep.seed``, an integer in ``[0, 2**32 - 1]``): the tuned
gains' cost on flights they were not fitted to. No held-out flight shares a key with a tuning
flight, whatever the two seeds. Not counted in the budget (the tuning effort is
the search's flights).

``--budget FLIGHTS`` bounds the flights flown: ``generations = budget // (population x flights per
candidate)``, at least one. ``--set`` takes ``tune.<key>=``, ``tune.cost.<key>=`` and
``tune.bounds.<path>=[lo, hi]`` besides the sweep's and the scenario's keys.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from mfsmc_jax import controllers
from mfsmc_jax.config import scenario as cfgmod
from mfsmc_jax.config.errors import ConfigError, fail, require_new_folder, unknown_key_error
from mfsmc_jax.config.sweep import Sweep, sweep_from_table
from mfsmc_jax.params import get_path, leaf_paths, limits_for
from mfsmc_jax.streams import SEED_RANGE, seed_allowed

TUNE_KEYS = ("gains", "bounds", "population", "sigma0", "cost", "holdout_seeds", "holdout_seed")
COST_DEFAULTS: dict[str, float] = {
    "rms_z": 1.0,
    "rms_phi": 1.0,
    "rms_theta": 1.0,
    "rms_psi": 1.0,
    "sat_frac": 1.0,
    "chatter_U1": 0.001,
    "chatter_U2": 0.1,
    "chatter_U3": 0.1,
    "chatter_U4": 0.1,
    "unstable": 100.0,
    "marginal": 0.1,
}
# Metric columns the cost weighs (the class penalties are the other keys).
COST_METRICS = tuple(k for k in COST_DEFAULTS if k not in ("unstable", "marginal"))
DEFAULT_SIGMA0 = 0.2  # normalised units: a fifth of the box, 0.4 decades for the default bounds
DEFAULT_GENERATIONS = 30  # the budget when --budget is not given: this many generations
# Float leaves of a law's gain groups that are not tuned by default (numerical safeguards and the
# PID's structure weight).
NOT_TUNED_BY_DEFAULT = ("tau_d", "phi_min", "rate_weight", "measured_rate")


@dataclasses.dataclass(frozen=True)
class Tune:
    """A validated tuning run (module docstring)."""

    sweep: Sweep  # controllers == (controller,)
    controller: str
    gains: tuple[str, ...]
    start: tuple[float, ...]  # the scenario's values of the gains
    lo: tuple[float, ...]
    hi: tuple[float, ...]
    population: int
    sigma0: float
    cost: Mapping[str, float]  # every key of COST_DEFAULTS
    budget: int
    seed: int  # the optimiser's seed (the flights' noise follows sweep.seed)
    raw: Mapping[str, Any]  # the config as read, with the --set overrides applied
    holdout: Sweep | None = None  # the held-out flights (other noise), None without them

    @property
    def n_gains(self) -> int:
        return len(self.gains)

    @property
    def flights_per_candidate(self) -> int:
        return self.sweep.flights_per_controller

    @property
    def flights_per_generation(self) -> int:
        return self.population * self.flights_per_candidate

    @property
    def generations(self) -> int:
        return self.budget // self.flights_per_generation

    @property
    def log_scale(self) -> tuple[bool, ...]:
        return tuple(lo > 0 for lo in self.lo)


def default_population(n: int) -> int:
    """CMA-ES's default population for ``n`` parameters: ``4 + floor(3 ln n)``."""
    return 4 + int(math.floor(3 * math.log(max(n, 1))))


def default_gains(params: Any, controller: str) -> tuple[str, ...]:
    """The float leaves of the law's own gain groups, less the filter constants (module docstring)."""
    groups = [g for g in controllers.get(controller).groups if g != "model"]
    out = []
    for g in groups:
        for path in leaf_paths(get_path(params, g), g):  # a plugin's group is laws.<name>
            if path.rsplit(".", 1)[-1] not in NOT_TUNED_BY_DEFAULT:
                out.append(path)
    return tuple(out)


def apply_tune_overrides(
    raw: Mapping[str, Any], overrides: Sequence[str]
) -> tuple[dict[str, Any], tuple[str, ...]]:
    """The config with the ``tune.*`` overrides written into its [tune] table, and the others."""
    subs = {"cost": "<term>", "bounds": "<path>"}
    return cfgmod.apply_table_overrides(raw, overrides, "tune", TUNE_KEYS, subs)


def _check_gain(params: Any, path: Any, controller: str, sweep: Sweep) -> str:
    if not isinstance(path, str):
        raise fail("tune.gains", path, "not a string", "dotted float parameter paths such as 'pid.phi.kp'")
    if path in cfgmod.setting_names():
        raise fail("tune.gains", path, "a static setting, not a parameter", "dotted float parameter paths")
    groups = controllers.get(controller).groups
    try:
        leaf = get_path(params, path)
    except KeyError as e:
        own = ", ".join(default_gains(params, controller))
        raise fail("tune.gains", path, f"unknown parameter path ({e.args[0]})", f"e.g. {own}") from None
    if hasattr(leaf, "_fields") or isinstance(leaf, tuple):
        raise fail("tune.gains", path, "a group, not one parameter", "dotted paths of float parameters")
    head = path.split(".")[0]
    if not any(path == g or path.startswith(g + ".") for g in groups):
        head = ".".join(path.split(".")[:2]) if head == cfgmod.LAWS_GROUP else head
        raise fail(
            "tune.gains",
            path,
            f"controller {controller!r} does not read [{head}] (it reads {', '.join(groups)})",
            "paths of its groups, e.g. " + ", ".join(default_gains(params, controller)[:4]),
        )
    if path in {a.path for a in sweep.axes}:
        raise fail(
            "tune.gains", path, "also an axis of [sweep.grid] or [sweep.random]", "a path that is not swept"
        )
    return path


def _number(key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise fail(key, value, None, "a finite number")
    return float(value)


def _bounds(path: str, x0: float, spec: Any) -> tuple[float, float]:
    key = f"tune.bounds.{path!r}"
    lim = limits_for(path)
    if spec is None:
        if x0 == 0:
            raise ConfigError(
                f"{key}: missing, and the starting value is 0, so the default [x0/10, 10 x0] is empty; "
                f"allowed: give [lo, hi] {lim.describe()}"
            )
        lo, hi = sorted((x0 / 10, x0 * 10))
        return max(lo, lim.lo), min(hi, lim.hi)
    if not (isinstance(spec, list) and len(spec) == 2):
        raise fail(key, spec, None, f"[lo, hi], two finite numbers {lim.describe()}")
    lo, hi = (_number(key, v) for v in spec)
    if not lo < hi:
        raise fail(key, spec, "empty or inverted", "[lo, hi] with lo < hi")
    if not (lim.contains(lo) and lim.contains(hi)):
        raise fail(key, spec, "out of range", f"both ends {lim.describe()}")
    if not lo <= x0 <= hi:
        raise fail(
            key,
            spec,
            f"does not contain the starting value {x0:g} (the scenario's)",
            f"[lo, hi] with lo <= {x0:g} <= hi, or change the scenario's value",
        )
    return lo, hi


def tune_from_table(
    raw: Mapping[str, Any],
    controller: str,
    budget: int | None = None,
    seed: int = 0,
    overrides: Sequence[str] = (),
) -> Tune:
    """Validate a tune config (the parsed TOML) for ``controller``; every mistake raises ConfigError."""
    cfgmod.preload_plugins(raw.get("scenario", {}), overrides)  # a plugin law's name is known after
    cfgmod.check_controller("--controller", controller)
    raw, rest = apply_tune_overrides(raw, overrides)
    tune = raw.get("tune", {})
    if not isinstance(tune, Mapping):
        raise fail("tune", tune, None, "a table [tune] with " + ", ".join(TUNE_KEYS))
    for key in tune:
        if key not in TUNE_KEYS:
            raise unknown_key_error(f"tune.{key}", tune[key], "tune", TUNE_KEYS)
    sweep_raw = {k: v for k, v in raw.items() if k != "tune"}
    sw_table = sweep_raw.get("sweep", {})
    if not isinstance(sw_table, Mapping):
        raise fail("sweep", sw_table, None, "a table [sweep]")
    sweep_raw["sweep"] = {**sw_table, "controllers": [controller]}
    for text in rest:
        if cfgmod.parse_override(text)[0] == "sweep.controllers":
            raise ConfigError(f"--set {text}: a tuning run flies one law; allowed: --controller NAME")
    sweep = sweep_from_table(sweep_raw, tuple(rest))
    params = sweep.params

    gains_spec = tune.get("gains")
    if gains_spec is None:
        gains = default_gains(params, controller)
    else:
        if isinstance(gains_spec, str):
            gains_spec = [gains_spec]
        if not isinstance(gains_spec, list) or not gains_spec:
            raise fail("tune.gains", gains_spec, None, "a non-empty list of dotted float parameter paths")
        gains = tuple(_check_gain(params, p, controller, sweep) for p in gains_spec)
        if len(set(gains)) != len(gains):
            raise fail("tune.gains", gains_spec, None, "each path once")
    start = tuple(float(get_path(params, p)) for p in gains)

    bounds_spec = tune.get("bounds", {})
    if not isinstance(bounds_spec, Mapping):
        raise fail("tune.bounds", bounds_spec, None, "a table of path = [lo, hi]")
    for path, spec in bounds_spec.items():
        if path not in gains:
            raise fail(
                f"tune.bounds.{path!r}", spec, "not a tuned gain", "one of tune.gains: " + ", ".join(gains)
            )
    lo, hi = zip(*(_bounds(p, x, bounds_spec.get(p)) for p, x in zip(gains, start)))

    population = tune.get("population", default_population(len(gains)))
    if isinstance(population, bool) or not isinstance(population, int) or population < 2:
        raise fail("tune.population", population, None, "an integer >= 2")
    sigma0 = tune.get("sigma0", DEFAULT_SIGMA0)
    if isinstance(sigma0, bool) or not isinstance(sigma0, (int, float)) or not 0 < sigma0 <= 1:
        raise fail(
            "tune.sigma0", sigma0, None, "a number in (0, 1] (normalised coordinates: a fraction of the box)"
        )

    cost_spec = tune.get("cost", {})
    if not isinstance(cost_spec, Mapping):
        raise fail("tune.cost", cost_spec, None, "a table of weights: " + ", ".join(COST_DEFAULTS))
    cost = dict(COST_DEFAULTS)
    for key, value in cost_spec.items():
        if key not in COST_DEFAULTS:
            raise unknown_key_error(f"tune.cost.{key}", value, "tune.cost", COST_DEFAULTS)
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not (0 <= value < math.inf):
            raise fail(f"tune.cost.{key}", value, None, "a finite number >= 0")
        cost[key] = float(value)
    if not any(cost[k] > 0 for k in COST_METRICS):
        raise fail("tune.cost", dict(cost_spec), "every metric weight is 0", "at least one weight > 0")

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
    holdout = _holdout(tune, sweep, sweep_raw, rest)
    return Tune(
        sweep=sweep,
        controller=controller,
        gains=gains,
        start=start,
        lo=tuple(lo),
        hi=tuple(hi),
        population=population,
        sigma0=float(sigma0),
        cost=cost,
        budget=budget,
        seed=seed,
        raw=raw,
        holdout=holdout,
    )


def _holdout(tune: Mapping[str, Any], sweep: Sweep, sweep_raw: Mapping[str, Any], rest) -> Sweep | None:
    """The held-out flights: the same sweep with ``holdout_seeds`` seeds per grid point, master
    seed ``holdout_seed``, on the held-out streams (``stream = "holdout"``)."""
    n = tune.get("holdout_seeds", 0)
    if isinstance(n, bool) or not isinstance(n, int) or n < 0:
        raise fail("tune.holdout_seeds", n, None, "an integer >= 0 (0: no held-out flights)")
    seed = tune.get("holdout_seed", sweep.seed)
    if not seed_allowed(seed):
        raise fail("tune.holdout_seed", seed, None, SEED_RANGE)
    if n == 0:
        return None
    held = sweep_from_table(sweep_raw, (*rest, f"sweep.seeds={n}", f"sweep.seed={seed}"))
    return dataclasses.replace(held, stream="holdout")


def load_tune(
    path: str | Path,
    controller: str,
    budget: int | None = None,
    seed: int = 0,
    overrides: Sequence[str] = (),
) -> Tune:
    """Read and validate a tune config file; errors start with the file name."""
    raw = cfgmod.read_toml(path, "tune config")
    try:
        return tune_from_table(raw, controller, budget, seed, overrides)
    except ConfigError as e:
        raise ConfigError(f"{path}: {e}") from None


def check_out_dir(out: str | Path) -> None:
    """ConfigError when ``out`` exists and is not an empty folder (nothing is created here)."""
    require_new_folder(out, "a tuning run has no --resume")
