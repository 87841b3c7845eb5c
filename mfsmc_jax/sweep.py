"""Monte Carlo sweeps: a TOML sweep config -> a table with one row per flight.

Config layout::

    [scenario]                       # any scenario key (as in a scenario file), by name
    duration = 10.0
    [sweep]
    controllers = ["pid", "mfsmc_state", "mfsmc_input"]
    seeds = 16                       # noise seeds per grid point
    seed = 0                         # master seed
    chunk_size = 512                 # flights per compiled call (optional)
    [sweep.grid]                     # full factorial over these axes
    "mfsmc.lam" = { linspace = [0.5, 4.0, 15] }
    "delay.input" = [0.0, 0.003, 0.006, 0.01]
    "sensors.noise_scale" = { logspace = [-1, 1, 5] }       # 10^-1 .. 10^1
    [sweep.random]                   # a fresh draw per flight
    "plant.mass_scale" = { uniform = [0.9, 1.1] }
    "actuator.tau" = { normal = [0.25, 0.02], min = 0.15, max = 0.35 }
    "plant.kt" = { lognormal = [-1.4, 0.3] }                 # exp(N(mu, sigma))
    [sweep.classify]                 # thresholds of the stability classes (mfsmc_jax.stability)
    osc_att = 0.1
    growth_rate = 0.05

Flights: the grid points times ``seeds``, for each controller; flight ``i`` of a controller is
grid point ``i // seeds``, seed ``i % seeds``. The flight id does not depend on the controller, so
every law flies the same noise and the same random draws. Noise key: ``fold_in(key(seed), i)``;
random axis values: a draw from ``fold_in(fold_in(key(seed + 1), axis_index), i)``. Neither
depends on the chunk size or the device count.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import math
from pathlib import Path
from typing import Any, Mapping

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd

from mfsmc_jax import config as cfgmod
from mfsmc_jax import controllers
from mfsmc_jax.config import ConfigError
from mfsmc_jax.params import Params, SimConfig, get_path, replace_path
from mfsmc_jax.stability import STATUSES, Classify, classify_causes

# Parameter groups that hold a law's gains: every group a law reads except the shared model.
CONTROLLER_GROUPS = tuple(
    dict.fromkeys(g for law in controllers.LAWS.values() for g in law.groups if g != "model")
)
# Nominal-model keys that only the laws reading the "model" group use (PID uses mass and g).
MODEL_ONLY = ("model.tau", "model.delay", "model.uncertainty", "model.Ix", "model.Iy", "model.Iz")
SWEEP_KEYS = ("controllers", "seeds", "seed", "chunk_size", "grid", "random", "classify", "linear")
# Laws that the linear analysis (mfsmc_jax.linear) serves; kept here so that validating a sweep
# does not import JAX. tests/test_linear.py checks it equals linear.SUPPORTED.
LINEARISABLE = ("pid", "mfsmc_input", "mfsmc_state", "smc")


@dataclasses.dataclass(frozen=True)
class Axis:
    path: str
    kind: str  # "grid" or "random"
    values: tuple[float, ...] = ()  # grid values
    dist: str = ""  # uniform | normal | lognormal
    args: tuple[float, ...] = ()
    lo: float = -math.inf
    hi: float = math.inf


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
    linear: bool = False  # add the linear analysis' lin_* columns (mfsmc_jax.linear)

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
        text = json.dumps({**raw, "sweep": sweep, "overrides": list(self.overrides)},
                          sort_keys=True, default=str)  # fmt: skip
        return hashlib.sha256(text.encode()).hexdigest()[:16]


# --------------------------------------------------------------------------------------------
# Parsing


def _fail(key: str, value: Any, allowed: str) -> ConfigError:
    return ConfigError(f"{key} = {cfgmod.show_value(value)}: {allowed}")


def _grid_values(path: str, spec: Any) -> tuple[float, ...]:
    key = f"sweep.grid.{path!r}"
    if isinstance(spec, list):
        values = spec
    elif isinstance(spec, Mapping) and len(spec) == 1 and next(iter(spec)) in ("linspace", "logspace"):
        (kind, args), = spec.items()
        ok = isinstance(args, list) and len(args) == 3 and all(
            isinstance(a, (int, float)) and not isinstance(a, bool) for a in args
        )
        if not ok or int(args[2]) != args[2] or args[2] < 1:
            raise _fail(key, spec, f"{kind} takes [start, stop, count] with an integer count >= 1")
        fn = np.linspace if kind == "linspace" else np.logspace
        values = [float(v) for v in fn(float(args[0]), float(args[1]), int(args[2]))]
    else:
        raise _fail(key, spec, "a list of numbers, { linspace = [a, b, n] } or { logspace = [a, b, n] }")
    if len(values) == 0:
        raise _fail(key, spec, "a non-empty list of values")
    return tuple(values)


def _random_axis(path: str, spec: Any) -> Axis:
    key = f"sweep.random.{path!r}"
    shapes = "{ uniform = [lo, hi] }, { normal = [mean, std] } or { lognormal = [mu, sigma] }, optionally with min and max"
    if not isinstance(spec, Mapping):
        raise _fail(key, spec, shapes)
    dists = [k for k in spec if k in ("uniform", "normal", "lognormal")]
    extra = [k for k in spec if k not in ("uniform", "normal", "lognormal", "min", "max")]
    if len(dists) != 1 or extra:
        raise _fail(key, spec, shapes)
    dist = dists[0]
    args = spec[dist]
    if not (isinstance(args, list) and len(args) == 2 and all(
        isinstance(a, (int, float)) and not isinstance(a, bool) and math.isfinite(a) for a in args
    )):
        raise _fail(key, spec, f"{dist} takes two finite numbers")
    a, b = float(args[0]), float(args[1])
    if dist == "uniform" and not a < b:
        raise _fail(key, spec, "uniform = [lo, hi] with lo < hi")
    if dist in ("normal", "lognormal") and not b > 0:
        raise _fail(key, spec, f"{dist} = [mean, std] with std > 0")
    lo, hi = float(spec.get("min", -math.inf)), float(spec.get("max", math.inf))
    if not lo < hi:
        raise _fail(key, spec, "min < max")
    if dist == "uniform":
        lo, hi = max(lo, a), min(hi, b)
    return Axis(path, "random", dist=dist, args=(a, b), lo=lo, hi=hi)


def _check_axis_applies(path: str, names: tuple[str, ...]) -> None:
    head = path.split(".")[0]
    for name in names:
        groups = controllers.get(name).groups
        if head in CONTROLLER_GROUPS and head not in groups:
            raise ConfigError(
                f"sweep axis {path!r}: does not apply to controller {name!r}, which reads "
                f"{', '.join(groups)} (sweep it with controllers that use {head!r}, or drop {name!r})"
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
        raise _fail(f"sweep.{key}", value, f"an integer >= {lo}")
    return value


def sweep_from_table(raw: Mapping[str, Any], overrides: tuple[str, ...] = ()) -> Sweep:
    """Validate a sweep config (the parsed TOML); every mistake raises ConfigError."""
    for key in raw:
        if key not in ("scenario", "sweep"):
            raise cfgmod.unknown_key_error(key, raw[key], "", ("scenario", "sweep"))
    scen = raw.get("scenario", {})
    if not isinstance(scen, Mapping):
        raise _fail("scenario", scen, "a table [scenario]")
    params, config = cfgmod.scenario_from_table(scen, overrides, source="[scenario]")
    sw = raw.get("sweep")
    if not isinstance(sw, Mapping):
        raise ConfigError("sweep: missing table [sweep] (with controllers, seeds, grid, random)")
    for key in sw:
        if key not in SWEEP_KEYS:
            raise cfgmod.unknown_key_error(f"sweep.{key}", sw[key], "sweep", SWEEP_KEYS)
    names = sw.get("controllers", [config.controller])
    if isinstance(names, str):
        names = [names]
    if not isinstance(names, list) or not names:
        raise _fail("sweep.controllers", names, "a non-empty list of " + ", ".join(controllers.LAWS))
    for n in names:
        if n not in controllers.LAWS:
            raise _fail("sweep.controllers", n, "one of " + ", ".join(controllers.LAWS))
    if len(set(names)) != len(names):
        raise _fail("sweep.controllers", names, "each controller once")
    seeds = _int_setting(sw, "seeds", 1, 1)
    seed = _int_setting(sw, "seed", 0, 0)
    chunk = _int_setting(sw, "chunk_size", 512, 1)

    axes_grid, axes_random = [], []
    for kind, table in (("grid", sw.get("grid", {})), ("random", sw.get("random", {}))):
        if not isinstance(table, Mapping):
            raise _fail(f"sweep.{kind}", table, f"a table [sweep.{kind}] of axes")
        for path, spec in table.items():
            if path in cfgmod.setting_names():
                raise _fail(f"sweep.{kind}.{path!r}", spec,
                            "a float parameter path; static settings cannot be swept")  # fmt: skip
            _require_leaf(params, path, spec)
            if kind == "grid":
                values = _grid_values(path, spec)
                values = tuple(cfgmod.validate_value(path, v, params) for v in values)
                axes_grid.append(Axis(path, "grid", values=values))
            else:
                ax = _random_axis(path, spec)
                lim = cfgmod.limits_for(path)
                if ax.lo < lim.lo or (lim.open_lo and ax.lo <= lim.lo) or ax.hi > lim.hi:
                    raise _fail(f"sweep.random.{path!r}", spec,
                                f"draws must stay {lim.describe()}: add min/max inside it")  # fmt: skip
                axes_random.append(ax)
            _check_axis_applies(path, tuple(names))
    dup = {a.path for a in axes_grid} & {a.path for a in axes_random}
    if dup:
        raise ConfigError(f"sweep axis {sorted(dup)[0]!r}: given both as a grid and a random axis")
    for ax in axes_grid:
        if ax.path in cfgmod.DELAY_PATHS:
            cfgmod.check_delay(f"sweep.grid.{ax.path!r}", max(ax.values), config,
                               "raise [scenario] max_delay")  # fmt: skip
    for ax in axes_random:
        if ax.path in cfgmod.DELAY_PATHS:
            cfgmod.check_delay(f"sweep.random.{ax.path!r}", ax.hi, config,
                               "set the axis' max below it or raise [scenario] max_delay")  # fmt: skip

    cl = sw.get("classify", {})
    if not isinstance(cl, Mapping):
        raise _fail("sweep.classify", cl, "a table with " + ", ".join(f.name for f in dataclasses.fields(Classify)))
    fields = set(Classify.field_names())
    for k, v in cl.items():
        if k not in fields:
            raise cfgmod.unknown_key_error(f"sweep.classify.{k}", v, "sweep.classify", sorted(fields))
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not (v > 0) or math.isinf(v):
            raise _fail(f"sweep.classify.{k}", v, "a finite number > 0")
    classify_settings = Classify(**{k: float(v) for k, v in cl.items()})
    linear = sw.get("linear", False)
    if not isinstance(linear, bool):
        raise _fail("sweep.linear", linear, "true or false")
    if linear:
        refused = [n for n in names if n not in LINEARISABLE]
        if refused:
            raise _fail("sweep.linear", linear,
                        f"the linear analysis cannot serve controller {refused[0]!r} (Levant's "
                        f"quasi-continuous law has no derivative at its operating point); "
                        f"allowed with: {', '.join(LINEARISABLE)}")  # fmt: skip
    return Sweep(params, config, tuple(names), tuple(axes_grid), tuple(axes_random), seeds, seed,
                 chunk, classify_settings, raw, tuple(overrides), linear)  # fmt: skip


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
    raw = cfgmod.read_toml(path)
    try:
        return sweep_from_table(raw, tuple(overrides))
    except ConfigError as e:
        raise ConfigError(f"{path}: {e}") from None


# --------------------------------------------------------------------------------------------
# Flight table


def grid_points(sweep: Sweep) -> list[tuple[float, ...]]:
    return list(itertools.product(*(a.values for a in sweep.grid)))


def random_values(sweep: Sweep, flight_ids: np.ndarray) -> dict[str, np.ndarray]:
    """Draws of every random axis for the given flights (independent of chunking)."""
    out = {}
    base = jax.random.key(sweep.seed + 1)
    ids = jnp.asarray(flight_ids, dtype=jnp.int32)
    for j, ax in enumerate(sweep.random):
        k_axis = jax.random.fold_in(base, j)
        keys = jax.vmap(lambda i: jax.random.fold_in(k_axis, i))(ids)
        a, b = ax.args
        if ax.dist == "uniform":
            v = jax.vmap(lambda k: jax.random.uniform(k, (), minval=a, maxval=b))(keys)
        else:
            z = jax.vmap(lambda k: jax.random.normal(k, ()))(keys)
            v = a + b * z if ax.dist == "normal" else jnp.exp(a + b * z)
        out[ax.path] = np.clip(np.asarray(v, dtype=np.float64), ax.lo, ax.hi)
    return out


def flight_table(sweep: Sweep, flight_ids: np.ndarray) -> pd.DataFrame:
    """Axis values and seed of the given flight ids (one controller's flights)."""
    ids = np.asarray(flight_ids, dtype=np.int64)
    table = pd.DataFrame({"flight": ids, "seed": ids % sweep.seeds})
    points = np.array(grid_points(sweep), dtype=np.float64).reshape(sweep.n_grid, len(sweep.grid))
    for j, ax in enumerate(sweep.grid):
        table[ax.path] = points[ids // sweep.seeds, j]
    for path, v in random_values(sweep, ids).items():
        table[path] = v
    return table


def sweep_from_manifest(manifest: Mapping[str, Any]) -> Sweep:
    """The sweep that wrote a results directory, rebuilt from its manifest."""
    return sweep_from_table(manifest["config"], tuple(manifest.get("overrides", ())))


def flight_setup(sweep: Sweep, controller: str, flight_id: int):
    """``(params, config, key)`` that reproduce one flight of the table, e.g. to trace it.

    ``closed_loop.simulate(params, key, config, trace_every=n)`` then gives the same metrics as
    the table's row (to float32 round-off of the batched kernel) plus a trace.
    """
    from mfsmc_jax.parallel import flight_key

    if controller not in sweep.controllers:
        raise ConfigError(f"controller {controller!r}: not in this sweep ({', '.join(sweep.controllers)})")
    if not 0 <= flight_id < sweep.flights_per_controller:
        raise ConfigError(f"flight {flight_id}: allowed 0..{sweep.flights_per_controller - 1}")
    row = flight_table(sweep, np.array([flight_id]))
    p = sweep.params
    for ax in sweep.axes:
        p = replace_path(p, ax.path, float(np.float32(row[ax.path].iloc[0])))
    return p, sweep.config_for(controller), flight_key(sweep.seed, flight_id)


def batched_params(sweep: Sweep, table: pd.DataFrame) -> Params:
    """The base params broadcast to the table's flights, with each axis column written in."""
    n = len(table)
    p = jax.tree.map(lambda x: np.full((n,), x, dtype=np.float32), sweep.params)
    for ax in sweep.axes:
        p = replace_path(p, ax.path, table[ax.path].to_numpy(dtype=np.float32))
    return p


# --------------------------------------------------------------------------------------------
# Engine


def final_window_warning(sweep: Sweep) -> str | None:
    """A warning when the reference still moves during the oscillation index's final window."""
    from mfsmc_jax.trajectory import reference

    t_end = sweep.config.duration
    t0 = max(0.0, t_end - float(sweep.params.metrics.final_window))
    times = np.linspace(t0, t_end, 41)
    moving = []
    for name in ("z", "phi", "theta", "psi"):
        values = np.array([float(getattr(reference(sweep.params.trajectory, t), name).x) for t in times])
        if np.ptp(values) > 1e-6:
            moving.append(name)
    if not moving:
        return None
    return (f"warning: the reference of {', '.join(moving)} still changes in the final window "
            f"[{t0:g}, {t_end:g}] s, so oscillation-based 'marginal' classes mix in tracking; "
            f"lengthen duration or shorten metrics.final_window")  # fmt: skip


def effective_chunk_size(sweep: Sweep, chunk_size: int) -> int:
    """The chunk size actually used: never more flights than one law has (no wasted padding)."""
    return max(1, min(chunk_size, sweep.flights_per_controller))


def chunks(sweep: Sweep, chunk_size: int) -> list[tuple[str, int, int]]:
    """(controller, first flight, end) of every chunk, controller by controller."""
    f = sweep.flights_per_controller
    return [(c, a, min(a + chunk_size, f)) for c in sweep.controllers for a in range(0, f, chunk_size)]


def run_chunk(sweep: Sweep, controller: str, start: int, stop: int, chunk_size: int, n_devices: int):
    """The results rows of flights ``start..stop-1`` of one law (padded to ``chunk_size``)."""
    from mfsmc_jax.metrics import FlightMetrics
    from mfsmc_jax.parallel import run_batch

    ids = np.arange(start, stop)
    table = flight_table(sweep, ids)
    padded = np.concatenate([ids, np.full(chunk_size - len(ids), ids[-1])]) if len(ids) < chunk_size else ids
    ptable = flight_table(sweep, padded) if len(padded) != len(ids) else table
    m = run_batch(batched_params(sweep, ptable), padded, sweep.seed, sweep.config_for(controller), n_devices)
    rows = table.copy()
    rows.insert(0, "controller", controller)
    for name in FlightMetrics._fields:
        rows[name] = np.asarray(getattr(m, name))[: len(ids)].astype(np.float64)
    if sweep.linear:
        from mfsmc_jax import linear

        lin = linear.analyse(batched_params(sweep, ptable), sweep.config_for(controller))
        for name, values in lin.items():
            rows[name] = np.asarray(values)[: len(ids)].astype(np.float64)
    rows["diverged"] = rows["diverged"].astype(bool)
    status, cause = classify_causes(rows, sweep.classify)
    rows.insert(rows.columns.get_loc("diverged"), "status", status)
    rows.insert(rows.columns.get_loc("diverged"), "cause", cause)
    return rows


class Progress:
    """A one-line progress bar on stderr with flights/s and ETA."""

    def __init__(self, total: int, done: int = 0, enabled: bool = True):
        import sys
        import time

        self.total, self.done, self.enabled = total, done, enabled
        self.start_done, self.t0, self.time, self.out = done, time.perf_counter(), time, sys.stderr

    def update(self, n: int, label: str) -> None:
        self.done += n
        if not self.enabled:
            return
        dt = self.time.perf_counter() - self.t0
        rate = (self.done - self.start_done) / dt if dt > 0 else 0.0
        eta = (self.total - self.done) / rate if rate > 0 else float("nan")
        eta_s = "--" if math.isnan(eta) else f"{int(eta) // 60}:{int(eta) % 60:02d}"
        width = 30
        fill = int(width * self.done / max(self.total, 1))
        self.out.write(f"\r[{'#' * fill}{'.' * (width - fill)}] {self.done}/{self.total} flights"
                       f"  {rate:,.1f} flights/s  ETA {eta_s}  ({label})   ")  # fmt: skip
        self.out.flush()

    def close(self) -> None:
        if self.enabled:
            self.out.write("\n")


def dry_run_summary(sweep: Sweep, chunk_size: int, n_devices: int, ticks_per_s: float = 2.0e6) -> str:
    """What a sweep would do: flights, kernels, chunks, and rough time and memory estimates.

    The time estimate assumes ``ticks_per_s`` closed-loop ticks per second per CPU core (the PID
    figure of benchmarks/throughput.py on a laptop-class core), plus about 10 s of compile per law.
    """
    chunk_size = effective_chunk_size(sweep, chunk_size)
    n_chunks = len(chunks(sweep, chunk_size))
    ticks = sweep.n_flights * sweep.config.n_ticks
    seconds = ticks / (ticks_per_s * max(n_devices, 1) ** 0.6) + 10.0 * len(sweep.controllers)
    row_bytes = 8 * (60 + len(sweep.axes))
    mem = 350e6 + chunk_size * 16e3 + sweep.n_flights * row_bytes
    axes = ", ".join(f"{a.path} ({len(a.values)} values)" for a in sweep.grid) or "none"
    rnd = ", ".join(f"{a.path} ~ {a.dist}{list(a.args)}" for a in sweep.random) or "none"
    return "\n".join([
        f"controllers : {', '.join(sweep.controllers)}  ({len(sweep.controllers)} compiled kernels)",
        f"grid axes   : {axes}  -> {sweep.n_grid} grid points",
        f"random axes : {rnd}",
        f"seeds       : {sweep.seeds} per grid point (master seed {sweep.seed})",
        f"flights     : {sweep.n_flights} ({sweep.flights_per_controller} per controller), "
        f"{sweep.config.duration:g} s each = {sweep.config.n_ticks} ticks",
        f"chunks      : {n_chunks} of up to {chunk_size} flights on {n_devices} device(s)",
        f"estimate    : about {seconds / 60:.1f} min, peak memory about {mem / 2**20:.0f} MiB",
    ])  # fmt: skip


def run_sweep(
    sweep: Sweep,
    out: str | Path,
    *,
    resume: bool = False,
    chunk_size: int | None = None,
    n_devices: int = 1,
    progress: bool = True,
    max_chunks: int | None = None,
    source: str | Path | None = None,
) -> pd.DataFrame:
    """Run every missing chunk of ``sweep`` into ``out`` and return the merged results table.

    Each chunk is written as soon as it finishes, atomically; with ``resume`` the chunks already
    on disk are kept (the config hash and chunk size must match), so an interrupted sweep loses
    only the chunk in flight. ``max_chunks`` stops after that many new chunks (for tests).
    """
    import time

    import mfsmc_jax
    from mfsmc_jax import results

    out = Path(out)
    chunk_size = effective_chunk_size(sweep, chunk_size or sweep.chunk_size)
    manifest_path = out / "manifest.json"
    if out.exists() and any(out.iterdir()):
        if not resume:
            raise ConfigError(f"--out {out}: directory is not empty (use --resume to continue it, or another --out)")
        if manifest_path.exists():
            old = results.load_manifest(out)
            if old.get("config_hash") != sweep.digest():
                raise ConfigError(f"--resume {out}: the sweep config differs from the one that started it")
            if old.get("chunk_size") != chunk_size:
                raise ConfigError(f"--chunk-size {chunk_size}: the sweep in {out} was started with "
                                  f"--chunk-size {old.get('chunk_size')}; resume with that")  # fmt: skip
    out.mkdir(parents=True, exist_ok=True)
    if source is not None:
        text = Path(source).read_text(encoding="utf-8")
        results.write_atomic(out / "sweep.toml", lambda tmp: tmp.write_text(text, encoding="utf-8"))
    manifest = {
        "config": sweep.raw,
        "overrides": list(sweep.overrides),
        "config_hash": sweep.digest(),
        "chunk_size": chunk_size,
        "controllers": list(sweep.controllers),
        "n_flights": sweep.n_flights,
        "axes": [a.path for a in sweep.axes],
        "classify": dataclasses.asdict(sweep.classify),  # the thresholds behind `status`
        "growth_fit": {  # how the growth_* columns were measured (metrics.py)
            k: float(getattr(sweep.params.metrics, k))
            for k in ("growth_window", "growth_span", "growth_min_windows", "final_window")
        },
        "linear": sweep.linear,
        "package_version": mfsmc_jax.__version__,
        "jax_version": jax.__version__,
        "device": f"{n_devices} x {jax.local_devices()[0].device_kind} ({jax.default_backend()})",
        "finished": False,
    }
    results.write_json(manifest_path, manifest)
    todo = [c for c in chunks(sweep, chunk_size) if not results.chunk_path(out, *c).exists()]
    done = sweep.n_flights - sum(b - a for _, a, b in todo)
    bar = Progress(sweep.n_flights, done, progress)
    t0 = time.perf_counter()
    for i, (law, a, b) in enumerate(todo):
        if max_chunks is not None and i >= max_chunks:
            break
        rows = run_chunk(sweep, law, a, b, chunk_size, n_devices)
        results.write_table(results.chunk_path(out, law, a, b), rows)
        bar.update(b - a, law)
    bar.close()
    elapsed = time.perf_counter() - t0
    ran = bar.done - done
    table = results.read_chunks(out)
    complete = len(table) == sweep.n_flights
    if complete:
        order = {c: i for i, c in enumerate(sweep.controllers)}
        table = table.sort_values(["controller", "flight"], key=lambda s: s.map(order) if s.name == "controller" else s)
        table = table.reset_index(drop=True)
        results.write_table(out / "results.parquet", table)
    counts = table["status"].value_counts().to_dict() if len(table) else {}
    manifest.update(
        finished=complete,
        flights_done=len(table),
        seconds_this_run=round(elapsed, 3),
        flights_this_run=ran,
        flights_per_second_this_run=round(ran / elapsed, 1) if elapsed > 0 else None,
        counts={s: int(counts.get(s, 0)) for s in STATUSES},
    )
    results.write_json(manifest_path, manifest)
    return table


def summary(table: pd.DataFrame) -> pd.DataFrame:
    """Per controller: flights by status and the median RMS errors of the stable flights."""
    counts = table.groupby(["controller", "status"], sort=False).size().unstack(fill_value=0)
    counts = counts.reindex(columns=list(STATUSES), fill_value=0)
    stable = table[table.status == "stable"]
    med = stable.groupby("controller", sort=False)[["rms_z", "rms_phi", "rms_theta", "rms_psi"]]
    out = counts.join(med.median().add_prefix("median "), how="left")
    return out.reindex(table["controller"].unique())
