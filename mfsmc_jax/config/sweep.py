"""Sweep configs: a TOML file with [scenario] and [sweep] tables -> a validated :class:`Sweep`.

Config layout::

    [scenario]                       # any scenario key (as in a scenario file), by name
    duration = 10.0
    [sweep]
    controllers = ["pid", "mfsmc_state", "mfsmc_input"]
    seeds = 16                       # noise seeds per grid point
    seed = 0                         # master seed
    chunk_size = 4096                # flights per compiled call (optional; default 4096)
    [sweep.grid]                     # full factorial over these axes
    "mfsmc.lam" = { linspace = [0.5, 4.0, 15] }
    "delay.input" = [0.0, 0.003, 0.006, 0.01]
    "sensors.noise_scale" = { logspace = [-1, 1, 5] }       # 10^-1 .. 10^1
    [sweep.random]                   # a fresh draw per flight
    "plant.mass_scale" = { uniform = [0.9, 1.1] }
    "actuator.tau" = { normal = [0.25, 0.02], min = 0.15, max = 0.35 }  # truncated
    "plant.kt" = { lognormal = [-1.4, 0.3] }                 # exp(N(mu, sigma))
    [sweep.classify]                 # thresholds of the stability classes (mfsmc_jax.analysis.stability)
    osc_att = 0.1
    growth_rate = 0.05

Flights: the grid points times ``seeds``, for each controller; flight ``i`` of a controller is
grid point ``i // seeds``, seed ``i % seeds``. The flight id does not depend on the controller, so
every law flies the same noise and the same random draws. Noise key: ``fold_in(root, i)`` under
the sensor-noise root of ``seed``; random axis values: a draw from the random-axes root of
``seed``, the axis' path and ``i`` (:mod:`mfsmc_jax.streams`; :func:`mfsmc_jax.engine.sweep.random_values`).
Neither depends on the chunk size or the device count. ``seed``: an integer in ``[0, 2**32 - 1]``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from mfsmc_jax import controllers
from mfsmc_jax.analysis.stability import Classify
from mfsmc_jax.config import scenario as cfgmod
from mfsmc_jax.config.errors import ConfigError, did_you_mean, fail, other_command_error, unknown_key_error
from mfsmc_jax.params import Params, SimConfig, config_fields, get_path, leaf_paths, limits_for
from mfsmc_jax.streams import FLIGHT_STREAMS, SEED_RANGE, Stream, seed_allowed

# Parameter groups that hold a law's gains: every group a law reads except the shared model.
CONTROLLER_GROUPS = tuple(
    dict.fromkeys(g for law in controllers.LAWS.values() for g in law.groups if g != "model")
)
# Nominal-model keys that only the laws reading the "model" group use (PID uses mass and g).
MODEL_ONLY = ("model.tau", "model.delay", "model.uncertainty", "model.Ix", "model.Iy", "model.Iz")
SWEEP_KEYS = ("controllers", "seeds", "seed", "chunk_size", "grid", "random", "classify", "linear")
# Flights per chunk by default: wide enough that a chunk's host work (drawing, classifying,
# writing) is a few percent of its kernel time, and the kernel runs its full-speed sub-batches
# (docs/performance.md, "Sweeps end to end"); small enough that a Ctrl-C waits seconds.
DEFAULT_CHUNK_SIZE = 4096


def linearisable() -> tuple[str, ...]:
    """The registered laws that the linear analysis (:mod:`mfsmc_jax.analysis.linear`) serves:
    those that declare linear tags (``ControlLaw.linear``), plugin laws included."""
    return tuple(n for n, law in controllers.LAWS.items() if law.linear is not None)


def linear_refusal(name: str) -> str:
    """Why the linear analysis cannot serve law ``name`` (it declares no tags)."""
    law = controllers.get(name)
    why = law.not_linear or "declares no linear-analysis tags (ControlLaw.linear)"
    return f"controller {name!r} is {why}"


@dataclasses.dataclass(frozen=True)
class Axis:
    path: str
    kind: str  # "grid" or "random"
    values: tuple[float, ...] = ()  # grid values
    dist: str = ""  # uniform | normal | lognormal
    args: tuple[float, ...] = ()
    lo: float = -math.inf
    hi: float = math.inf

    def quantile(self, u: Any) -> np.ndarray:
        """The random axis' value at probability ``u`` in ``(0, 1)``: the inverse CDF of its
        distribution TRUNCATED to ``[lo, hi]`` (float64, shape of ``u``).

        ``uniform = [a, b]``: ``a + (b - a) u`` on ``[max(a, lo), min(b, hi)]``. ``normal = [m, s]``:
        ``m + s z`` with ``z = Phi^-1(Phi(zl) + u (Phi(zh) - Phi(zl)))``, ``zl = (lo - m) / s``,
        ``zh = (hi - m) / s`` (computed on the side of the smaller tail, so a truncation far out
        keeps its precision). ``lognormal = [mu, sigma]``: ``exp`` of the normal ``[mu, sigma]``
        truncated to ``[log lo, log hi]``. Without bounds, ``z = sqrt 2 erfinv(2 u - 1)``
        (:func:`mfsmc_jax.streams.standard_normal`). Draws never leave ``[lo, hi]``; a bound has
        no probability mass of its own (truncation, not clipping).
        """
        from scipy.special import ndtr, ndtri

        from mfsmc_jax.streams import standard_normal

        u = np.asarray(u, dtype=np.float64)
        a, b = self.args
        if self.dist == "uniform":
            return self.lo + (self.hi - self.lo) * u
        lo, hi = self.lo, self.hi
        if self.dist == "lognormal":
            lo = math.log(lo) if lo > 0 else -math.inf
            hi = math.log(hi) if hi < math.inf else math.inf
        if lo == -math.inf and hi == math.inf:
            z = standard_normal(u)
        else:
            zl, zh = (lo - a) / b, (hi - a) / b
            if zl > 0:  # both bounds in the upper tail: work with the mirrored lower tail
                z = -ndtri(ndtr(-zl) - u * (ndtr(-zl) - ndtr(-zh)))
            else:
                z = ndtri(ndtr(zl) + u * (ndtr(zh) - ndtr(zl)))
            z = np.clip(z, zl, zh)  # round-off only
        v = a + b * z
        return v if self.dist == "normal" else np.exp(v)

    def cdf(self, x: float) -> float:
        """P(X <= x) of the distribution before truncation."""
        from scipy.special import ndtr

        a, b = self.args
        if self.dist == "uniform":
            return min(max((x - a) / (b - a), 0.0), 1.0)
        if self.dist == "lognormal":
            x = math.log(x) if x > 0 else -math.inf
        return float(ndtr((x - a) / b))

    def mass(self) -> float:
        """Probability of ``[lo, hi]`` before truncation (1 without bounds); from the upper tail's
        survival function when the interval lies above the median (no cancellation far out)."""
        if self.dist != "uniform" and self.sf(self.lo) < 0.5:
            return self.sf(self.lo) - self.sf(self.hi)
        return self.cdf(self.hi) - self.cdf(self.lo)

    def sf(self, x: float) -> float:
        """P(X > x) of the distribution before truncation (normal and lognormal)."""
        from scipy.special import ndtr

        a, b = self.args
        if self.dist == "lognormal":
            x = math.log(x) if x > 0 else -math.inf
        return float(ndtr(-(x - a) / b))


@dataclasses.dataclass(frozen=True)
class Sweep:
    """A validated sweep: base scenario, axes, controllers, seeds and settings."""

    params: Params
    config: SimConfig
    controllers: tuple[str, ...]
    grid: tuple[Axis, ...]
    random: tuple[Axis, ...]
    seeds: int
    seed: int
    chunk_size: int
    classify: Classify
    raw: Mapping[str, Any]  # the config as read, for the manifest
    overrides: tuple[str, ...] = ()  # --set overrides of [scenario] keys
    linear: bool = False  # add the linear analysis' lin_* columns (mfsmc_jax.analysis.linear)
    # The random streams of the flights (mfsmc_jax.streams.FLIGHT_STREAMS): "sweep", or
    # "holdout" for tune's held-out flights (their own noise and random-axis draws).
    stream: str = "sweep"

    @property
    def noise_tag(self) -> int:
        return FLIGHT_STREAMS[self.stream][0]

    @property
    def axes_tag(self) -> int:
        return FLIGHT_STREAMS[self.stream][1]

    @property
    def noise(self) -> Stream:
        """The flights' noise stream (what ``run_batch`` takes as the master seed)."""
        return Stream(self.seed, self.noise_tag)

    @property
    def n_grid(self) -> int:
        return math.prod(len(a.values) for a in self.grid)

    @property
    def flights_per_controller(self) -> int:
        return self.n_grid * self.seeds

    @property
    def n_flights(self) -> int:
        return self.flights_per_controller * len(self.controllers)

    @property
    def axes(self) -> tuple[Axis, ...]:
        return self.grid + self.random

    def config_for(self, controller: str) -> SimConfig:
        return dataclasses.replace(self.config, controller=controller)

    def digest(self) -> str:
        """Hash of everything that determines the results table (not chunking or devices)."""
        raw = {k: v for k, v in self.raw.items()}
        sweep = {k: v for k, v in raw.get("sweep", {}).items() if k != "chunk_size"}
        text = json.dumps(
            {**raw, "sweep": sweep, "overrides": list(self.overrides)}, sort_keys=True, default=str
        )
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    def resolved(self) -> dict[str, Any]:
        """The values the flights read, as the sweep flies them (defaults included, whatever the
        config text says): ``{"params": {dotted path: value}, "config": {law: SimConfig fields}}``;
        each base parameter as the float32 the kernels get (written as a float, exact in JSON),
        the SimConfig of every law. Grid and random axes overwrite their paths per flight."""
        params = {path: float(np.float32(get_path(self.params, path))) for path in leaf_paths(self.params)}
        config = {law: config_fields(self.config_for(law)) for law in self.controllers}
        return {"params": params, "config": config}

    def resolved_digest(self) -> str:
        """Hash (16 hex digits) of :meth:`resolved`: changes when a default the flights read does."""
        text = json.dumps(self.resolved(), sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()[:16]


# --------------------------------------------------------------------------------------------
# Parsing


def _grid_values(path: str, spec: Any) -> tuple[float, ...]:
    key = f"sweep.grid.{path!r}"
    if isinstance(spec, list):
        values = spec
    elif isinstance(spec, Mapping) and len(spec) == 1 and next(iter(spec)) in ("linspace", "logspace"):
        ((kind, args),) = spec.items()
        ok = (
            isinstance(args, list)
            and len(args) == 3
            and all(isinstance(a, (int, float)) and not isinstance(a, bool) for a in args)
        )
        if not ok or int(args[2]) != args[2] or args[2] < 1:
            raise fail(key, spec, None, f"{kind} takes [start, stop, count] with an integer count >= 1")
        fn = np.linspace if kind == "linspace" else np.logspace
        values = [float(v) for v in fn(float(args[0]), float(args[1]), int(args[2]))]
    else:
        raise fail(key, spec, None, "a list of numbers, { linspace = [a, b, n] } or { logspace = [a, b, n] }")
    if len(values) == 0:
        raise fail(key, spec, None, "a non-empty list of values")
    return tuple(values)


def _random_axis(path: str, spec: Any) -> Axis:
    key = f"sweep.random.{path!r}"
    shapes = "{ uniform = [lo, hi] }, { normal = [mean, std] } or { lognormal = [mu, sigma] }, optionally with min and max"
    if not isinstance(spec, Mapping):
        raise fail(key, spec, None, shapes)
    keys = ("uniform", "normal", "lognormal", "min", "max")
    dists = [k for k in spec if k in keys[:3]]
    extra = [k for k in spec if k not in keys]
    if extra:  # e.g. 'mn = 0.5', a typo of min
        raise fail(
            key,
            spec,
            f"unknown key {extra[0]!r} in the distribution{did_you_mean(extra[0], keys)}",
            "the keys " + ", ".join(keys) + ": " + shapes,
        )
    if len(dists) != 1:
        raise fail(key, spec, None, shapes)
    dist = dists[0]
    args = spec[dist]
    if not (
        isinstance(args, list)
        and len(args) == 2
        and all(isinstance(a, (int, float)) and not isinstance(a, bool) and math.isfinite(a) for a in args)
    ):
        raise fail(key, spec, None, f"{dist} takes two finite numbers")
    a, b = float(args[0]), float(args[1])
    if dist == "uniform" and not a < b:
        raise fail(key, spec, None, "uniform = [lo, hi] with lo < hi")
    if dist in ("normal", "lognormal") and not b > 0:
        raise fail(key, spec, None, f"{dist} = [mean, std] with std > 0")
    for bound in ("min", "max"):
        v = spec.get(bound, 0.0)
        if not (isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)):
            raise fail(key, spec, None, f"{bound} a finite number")
    lo, hi = float(spec.get("min", -math.inf)), float(spec.get("max", math.inf))
    if not lo < hi:
        raise fail(key, spec, None, "min < max")
    if dist == "uniform":
        lo, hi = max(lo, a), min(hi, b)
        if not lo < hi:
            raise fail(key, spec, None, "min and max that overlap [lo, hi]")
    if dist == "lognormal" and hi <= 0:
        raise fail(key, spec, None, "max > 0 (a lognormal is positive)")
    axis = Axis(path, "random", dist=dist, args=(a, b), lo=lo, hi=hi)
    if dist != "uniform" and not axis.mass() > 0:
        raise fail(key, spec, None, f"min and max that keep some of the {dist}'s probability")
    return axis


def check_axis_applies(path: str, names: tuple[str, ...]) -> None:
    head = path.split(".")[0]
    for name in names:
        groups = controllers.get(name).groups
        if head == cfgmod.LAWS_GROUP and not any(path.startswith(g + ".") for g in groups):
            raise ConfigError(
                f"sweep axis {path!r}: does not apply to controller {name!r}, which reads "
                f"{', '.join(groups)} (sweep a plugin law's gains with that law only, or drop {name!r})"
            )
        if head in CONTROLLER_GROUPS and head not in groups:
            raise ConfigError(
                f"sweep axis {path!r}: does not apply to controller {name!r}, which reads "
                f"{', '.join(groups)} (sweep it with controllers that use {head!r}, or drop {name!r}; "
                f"a margin search, `mfsmc-jax margin FILE --axis PATH ...`, takes such a grid)"
            )
        if path in MODEL_ONLY and "model" not in groups:
            raise ConfigError(
                f"sweep axis {path!r}: does not apply to controller {name!r} (it does not use "
                f"the nominal model's {path.split('.')[1]}); allowed for: "
                + ", ".join(n for n, law in controllers.LAWS.items() if "model" in law.groups)
            )


def _int_setting(table: Mapping[str, Any], key: str, default: int | None, lo: int) -> int:
    value = table.get(key, default)
    if value is None:
        raise ConfigError(f"sweep.{key}: missing (an integer >= {lo})")
    if isinstance(value, bool) or not isinstance(value, int) or value < lo:
        raise fail(f"sweep.{key}", value, None, f"an integer >= {lo}")
    return value


def _looks_like_a_scenario(raw: Mapping[str, Any]) -> bool:
    """A scenario file's top level: settings and parameter tables, no [sweep] or [scenario]."""
    from mfsmc_jax.params import default_params

    known = set(cfgmod.setting_names()) | set(default_params()._fields) | {cfgmod.PLUGINS_KEY}
    return "sweep" not in raw and "scenario" not in raw and bool(raw) and set(raw) <= known


def apply_sweep_overrides(
    raw: Mapping[str, Any], overrides: Sequence[str]
) -> tuple[dict[str, Any], tuple[str, ...]]:
    """The config with the ``sweep.*`` overrides written into its [sweep] table, and the others.

    ``sweep.seeds=2``, ``sweep.controllers=["pid"]``, ``sweep.classify.osc_att=0.2`` set that key;
    ``sweep.grid.<path>=<spec>`` and ``sweep.random.<path>=<spec>`` set (or add) the axis whose
    dotted parameter path is everything after ``sweep.grid.``. The remaining overrides are the
    [scenario] keys', returned in order.
    """
    subs = {"grid": "<path>", "random": "<path>", "classify": "<threshold>"}
    return cfgmod.apply_table_overrides(raw, overrides, "sweep", SWEEP_KEYS, subs)


def sweep_from_table(raw: Mapping[str, Any], overrides: tuple[str, ...] = ()) -> Sweep:
    """Validate a sweep config (the parsed TOML) after the ``--set`` overrides; every mistake
    raises ConfigError.

    ``overrides``: ``key=value`` strings; ``sweep.*`` keys change the [sweep] table
    (:func:`apply_sweep_overrides`), the others the [scenario]. The returned sweep's ``raw`` is the
    config with the sweep keys applied, and its ``overrides`` all of them (re-applying them to
    ``raw`` changes nothing, so a manifest rebuilds the same sweep).
    """
    if _looks_like_a_scenario(raw):
        raise ConfigError(
            "this is a scenario file (settings and parameter tables at the top level, no [sweep] "
            "table); allowed here: a sweep config with a [scenario] table (the scenario's keys) and "
            "a [sweep] table (controllers, seeds, grid, random), e.g. sweeps/quick.toml; fly a "
            "scenario with `mfsmc-jax simulate FILE`"
        )
    raw, scenario_overrides = apply_sweep_overrides(raw, overrides)
    other = other_command_error(raw)
    if other is not None:
        raise other
    for key in raw:
        if key not in ("scenario", "sweep"):
            raise unknown_key_error(key, raw[key], "", ("scenario", "sweep"))
    scen = raw.get("scenario", {})
    if not isinstance(scen, Mapping):
        raise fail("scenario", scen, None, "a table [scenario]")
    params, config = cfgmod.scenario_from_table(scen, scenario_overrides, source="[scenario]")
    sw = raw.get("sweep")
    if not isinstance(sw, Mapping):
        raise ConfigError("sweep: missing table [sweep] (with controllers, seeds, grid, random)")
    for key in sw:
        if key not in SWEEP_KEYS:
            raise unknown_key_error(f"sweep.{key}", sw[key], "sweep", SWEEP_KEYS)
    names = sw.get("controllers", [config.controller])
    if isinstance(names, str):
        names = [names]
    if not isinstance(names, list) or not names:
        raise fail("sweep.controllers", names, None, "a non-empty list of " + ", ".join(controllers.LAWS))
    for n in names:
        cfgmod.check_controller("sweep.controllers", n, params)
    if len(set(names)) != len(names):
        raise fail("sweep.controllers", names, None, "each controller once")
    seeds = _int_setting(sw, "seeds", 1, 1)
    seed = sw.get("seed", 0)
    if not seed_allowed(seed):
        raise fail("sweep.seed", seed, None, SEED_RANGE)
    chunk = _int_setting(sw, "chunk_size", DEFAULT_CHUNK_SIZE, 1)

    axes_grid, axes_random = [], []
    for kind, table in (("grid", sw.get("grid", {})), ("random", sw.get("random", {}))):
        if not isinstance(table, Mapping):
            raise fail(f"sweep.{kind}", table, None, f"a table [sweep.{kind}] of axes")
        for path, spec in table.items():
            if path in cfgmod.setting_names():
                raise fail(
                    f"sweep.{kind}.{path!r}",
                    spec,
                    None,
                    "a float parameter path; static settings cannot be swept",
                )
            _require_leaf(params, path, spec)
            if kind == "grid":
                values = _grid_values(path, spec)
                values = tuple(cfgmod.validate_value(path, v, params) for v in values)
                axes_grid.append(Axis(path, "grid", values=values))
            else:
                ax = _random_axis(path, spec)
                lim = limits_for(path)
                # a lognormal's draws are > 0 whatever its min: an open bound at 0
                lo, open_lo = (max(ax.lo, 0.0), ax.lo <= 0.0) if ax.dist == "lognormal" else (ax.lo, False)
                if lo < lim.lo or (lim.open_lo and lo <= lim.lo and not open_lo) or ax.hi > lim.hi:
                    raise fail(
                        f"sweep.random.{path!r}",
                        spec,
                        None,
                        f"draws must stay {lim.describe()}: add min/max inside it",
                    )
                axes_random.append(ax)
            check_axis_applies(path, tuple(names))
    dup = {a.path for a in axes_grid} & {a.path for a in axes_random}
    if dup:
        raise ConfigError(f"sweep axis {sorted(dup)[0]!r}: given both as a grid and a random axis")
    for ax in axes_grid:
        if ax.path in cfgmod.DELAY_PATHS:
            cfgmod.check_delay(
                f"sweep.grid.{ax.path!r}", max(ax.values), config, "raise [scenario] max_delay"
            )
    for ax in axes_random:
        if ax.path in cfgmod.DELAY_PATHS:
            cfgmod.check_delay(
                f"sweep.random.{ax.path!r}",
                ax.hi,
                config,
                "set the axis' max below it or raise [scenario] max_delay",
            )

    cl = sw.get("classify", {})
    if not isinstance(cl, Mapping):
        raise fail(
            "sweep.classify",
            cl,
            None,
            "a table with " + ", ".join(f.name for f in dataclasses.fields(Classify)),
        )
    fields = set(Classify.field_names())
    for k, v in cl.items():
        if k not in fields:
            raise unknown_key_error(f"sweep.classify.{k}", v, "sweep.classify", sorted(fields))
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not (v > 0) or math.isinf(v):
            raise fail(f"sweep.classify.{k}", v, None, "a finite number > 0")
    classify_settings = Classify(**{k: float(v) for k, v in cl.items()})
    linear = sw.get("linear", False)
    if not isinstance(linear, bool):
        raise fail("sweep.linear", linear, None, "true or false")
    if linear:
        refused = [n for n in names if controllers.get(n).linear is None]
        if refused:
            raise fail(
                "sweep.linear",
                linear,
                None,
                f"the linear analysis cannot serve it ({linear_refusal(refused[0])}); "
                f"allowed with: {', '.join(linearisable())}",
            )
    return Sweep(
        params,
        config,
        tuple(names),
        tuple(axes_grid),
        tuple(axes_random),
        seeds,
        seed,
        chunk,
        classify_settings,
        raw,
        tuple(overrides),
        linear,
    )


def _require_leaf(params: Params, path: str, spec: Any) -> None:
    """ConfigError unless ``path`` names one float parameter of ``params``."""
    try:
        leaf = get_path(params, path)
        if not (hasattr(leaf, "_fields") or isinstance(leaf, tuple)):
            return
    except KeyError:
        pass
    cfgmod.validate_value(path, spec, params)  # raises the error that names the path


def load_sweep(path: str | Path, overrides: tuple[str, ...] = ()) -> Sweep:
    """Read and validate a sweep config file."""
    raw = cfgmod.read_toml(path, "sweep config")
    try:
        return sweep_from_table(raw, tuple(overrides))
    except ConfigError as e:
        raise ConfigError(f"{path}: {e}") from None


def sweep_from_manifest(manifest: Mapping[str, Any]) -> Sweep:
    """The sweep that wrote a results directory, rebuilt from its manifest."""
    return sweep_from_table(manifest["config"], tuple(manifest.get("overrides", ())))
