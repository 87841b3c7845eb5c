"""Scenario files: TOML -> validated ``(Params, SimConfig)``, plus ``key=value`` overrides.

A scenario is a TOML file. Its top-level scalar keys are :class:`~mfsmc_jax.params.SimConfig`
fields and its tables are :class:`~mfsmc_jax.params.Params` groups, named as the dotted paths
name them::

    duration = 5.0                 # SimConfig.duration [s]
    controller = "pid"

    [delay]
    input = 0.005                  # params.delay.input [s]

    [pid.phi]
    kp = 0.02

    [trajectory.z]
    base = 1.0
    steps = [{ t0 = 1.0, duration = 2.0, amp = 0.5 }]   # replaces the whole tuple of steps

Anything not written keeps its package default (:func:`~mfsmc_jax.params.default_params`); the
PID gains are not redesigned when ``[model]`` changes, unless the scenario names a design::

    [pid]
    design = "pole_placement"      # or "loop_shaped" (controllers.pid_design.DESIGNS)

which computes the gains on the scenario's final nominal model, estimator, sensors and control
rate; gains written explicitly (``[pid.phi] kp = ...``) replace the designed ones, in any order.
Overrides are ``key=value`` strings with dotted keys (``delay.input=0.005``, ``duration=5``,
``controller=pid``, ``trajectory.z.steps.0.amp=0.3``, ``pid.design=pole_placement``); the value
is read as a TOML value, and a bare word that is not one is taken as a string.

Plugin laws (:mod:`mfsmc_jax.controllers.plugins`): ``plugins = ["my_module", "path/to/law.py"]``
imports each (before any other key is read, whatever the order; ``--set plugins=[...]`` and the
commands' ``--plugin`` add to the list) and registers its laws, whose gains are then the table
``[laws.<name>]`` (dotted ``laws.<name>.<gain>``), validated against the law's own limits.

A ``[noise]`` table (``seed``, ``flight``) names the sensor noise the file's flight flies: that of
flight ``flight`` of a sweep with master seed ``seed`` (``mfsmc-jax simulate`` reads it,
:func:`scenario_noise`; falsify's ``worst.toml`` carries one), so the file alone re-flies it.

Every mistake raises :class:`ConfigError` before anything compiles, with a message that names the
key, the value and what is allowed. :func:`validate_value` checks one ``(path, value)`` pair and
:func:`check_consistency` the rules between keys, for reuse by a sweep engine on its axis values.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import re
import tomllib
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any, NamedTuple

from mfsmc_jax.config.errors import ConfigError, did_you_mean, fail, kind_of, unknown_key_error
from mfsmc_jax.config.vehicle_rules import (  # noqa: F401 - the scenario's vehicle rules, for callers
    MODEL_FOLLOWS_PLANT,
    PID_TARGETS,
    check_hover,
    model_errors,
    warn_model_error,
)
from mfsmc_jax.params import (
    ALTITUDE_SENSORS,
    BOUNDARY_LAYERS,
    DEFAULT_VEHICLE,
    FEEDBACK_MODES,
    HOSM_ORDERS,
    KINEMATICS,
    MAX_SMD_ORDER,
    NONNEG,
    POSITIVE,
    REFERENCE_FILTERS,
    YAW_SENSORS,
    Interval,
    Params,
    Ramp,
    SimConfig,
    Sine,
    Step,
    config_fields,
    default_params,
    limits_for,
    replace_path,
)
from mfsmc_jax.streams import FLIGHT_RANGE, SEED_RANGE, flight_allowed, seed_allowed

# Trajectory component tuples: the field name in DofTrajectory -> the component type.
COMPONENTS: dict[str, type] = {"steps": Step, "ramps": Ramp, "sines": Sine}


# --------------------------------------------------------------------------------------------
# One value


def _check_number(path: str, value: Any, interval: Interval) -> float:
    """A float in ``interval``; ints are accepted, bools and strings are not."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise fail(path, value, f"wrong type, {kind_of(value)}", interval.describe())
    number = float(value)
    if math.isnan(number):
        raise fail(path, value, "not a number", interval.describe())
    if not interval.contains(number):
        raise fail(path, value, "out of range", interval.describe())
    return number


def _check_integer(path: str, value: Any, lo: int, hi: int | None) -> int:
    allowed = f"an integer >= {lo}" if hi is None else f"an integer in [{lo}, {hi}]"
    if isinstance(value, bool) or not isinstance(value, int):
        raise fail(path, value, f"wrong type, {kind_of(value)}", allowed)
    if value < lo or (hi is not None and value > hi):
        raise fail(path, value, "out of range", allowed)
    return value


def _check_choice(path: str, value: Any, choices: tuple[str, ...], what: str) -> str:
    allowed = ", ".join(choices)
    if not isinstance(value, str):
        raise fail(path, value, f"wrong type, {kind_of(value)}", f"a string: {allowed}")
    if value not in choices:
        raise fail(path, value, f"unknown {what}{did_you_mean(value, choices)}", allowed)
    return value


PID_DESIGN_KEY = "pid.design"  # a scenario key that is no parameter: the gains' design, by name
PLUGINS_KEY = "plugins"  # a scenario key that is no parameter: the plugin modules, loaded first
LAWS_GROUP = "laws"  # Params.laws: the plugin laws' gains
VEHICLE_KEY = "vehicle"  # a shipped vehicle's name or a vehicle file: applied before every other key
PID_TARGETS_KEY = "pid.targets"  # the loop-shaped design's targets (a vehicle's or the scenario's)


def _pid_design_names() -> tuple[str, ...]:
    from mfsmc_jax.controllers.pid_design import DESIGNS

    return tuple(DESIGNS)


def _controller_names() -> tuple[str, ...]:
    from mfsmc_jax import controllers  # imported on use: it pulls in the control laws

    return tuple(controllers.LAWS)


# Rules for the SimConfig fields; a field without a rule is checked by the type of its default.
_SETTING_RULES: dict[str, Callable[[str, Any], Any]] = {
    "controller": lambda k, v: _check_choice(k, v, _controller_names(), "controller"),
    "control_rate": lambda k, v: _check_number(k, v, POSITIVE),
    "duration": lambda k, v: _check_number(k, v, POSITIVE),
    "substeps": lambda k, v: _check_integer(k, v, 1, None),
    "max_delay": lambda k, v: _check_number(k, v, NONNEG),
    "smd_order": lambda k, v: _check_integer(k, v, 1, MAX_SMD_ORDER),
    "feedback": lambda k, v: _check_choice(k, v, FEEDBACK_MODES, "feedback"),
    "boundary_layer": lambda k, v: _check_choice(k, v, BOUNDARY_LAYERS, "boundary layer"),
    "hosm_order": lambda k, v: _check_integer(k, v, min(HOSM_ORDERS), max(HOSM_ORDERS)),
    "reference_filter": lambda k, v: _check_choice(k, v, REFERENCE_FILTERS, "reference filter"),
    "kinematics": lambda k, v: _check_choice(k, v, KINEMATICS, "plant kinematics"),
    "yaw_sensor": lambda k, v: _check_choice(k, v, YAW_SENSORS, "yaw sensor"),
    "altitude_sensor": lambda k, v: _check_choice(k, v, ALTITUDE_SENSORS, "altitude sensor"),
}


def setting_names() -> tuple[str, ...]:
    """The top-level scalar keys of a scenario: the SimConfig fields."""
    return tuple(f.name for f in dataclasses.fields(SimConfig))


def _check_setting(name: str, value: Any) -> Any:
    rule = _SETTING_RULES.get(name)
    if rule is not None:
        return rule(name, value)
    default = getattr(SimConfig(), name)
    if isinstance(default, str):
        if not isinstance(value, str):
            raise fail(name, value, f"wrong type, {kind_of(value)}", "a string")
        return value
    if isinstance(default, int) and not isinstance(default, bool):
        return _check_integer(name, value, 0, None)
    return _check_number(name, value, Interval())


def _is_tree(node: Any) -> bool:
    return hasattr(node, "_fields")


def _is_component_tuple(node: Any) -> bool:
    return isinstance(node, tuple) and not _is_tree(node)


def _resolve(params: Params, path: str, value: Any) -> Any:
    """The node of ``params`` at ``path``; unknown names and bad indices raise ConfigError."""
    node: Any = params
    names = path.split(".")
    for i, name in enumerate(names):
        where = ".".join(names[:i])
        if _is_tree(node):
            if name not in node._fields:
                raise unknown_key_error(path, value, where, node._fields)
            node = getattr(node, name)
        elif _is_component_tuple(node):
            if not name.isdigit() or int(name) >= len(node):
                whole = f"set the whole array: {where} = [...]"
                if node:
                    count, allowed = f"{len(node)} entries", f"0..{len(node) - 1}, or {whole}"
                else:
                    count, allowed = "no entries", whole
                problem = f"no entry {name!r} in {where}, which has {count}"
                raise fail(path, value, problem, allowed)
            node = node[int(name)]
        else:
            raise fail(
                path, value, f"{where} is a single number, it has no key {name!r}", f"{where} = <number>"
            )
    return node


def validate_value(path: str, value: Any, params: Params | None = None) -> Any:
    """The checked, converted value of one dotted key, for a scenario or a sweep axis.

    Args:
        path: a SimConfig field (``"duration"``) or the path of one float leaf of ``params``
            (``"delay.input"``, ``"trajectory.z.steps.0.amp"``).
        value: the value as TOML gives it (int, float, str, bool ...).
        params: the tree whose paths are valid (default :func:`default_params`); it matters for
            the indices of trajectory components.

    Returns:
        A Python float for a parameter; the setting's own type for a SimConfig field.

    Raises:
        ConfigError: unknown key, wrong type, NaN, or a value outside ``limits_for(path)``. Rules
            between keys (delay against ``max_delay`` ...) are :func:`check_consistency`'s.
    """
    if path in setting_names():
        return _check_setting(path, value)
    params = default_params() if params is None else params
    head = path.split(".")[0]
    if head not in params._fields:
        raise unknown_key_error(path, value, "", setting_names() + params._fields)
    _check_law_gains(params, path, value)
    node = _resolve(params, path, value)
    if _is_tree(node) or _is_component_tuple(node):
        inner = ", ".join(node._fields) if _is_tree(node) else "an array of tables"
        problem = f"{path} is a group, not a single number"
        raise fail(path, value, problem, f"{path}.<key>: {inner}")
    return _check_number(path, value, limits_for(path))


def _check_law_gains(params: Params, path: str, value: Any) -> None:
    """ConfigError for ``laws.<name>...`` where ``<name>`` is no law of the scenario's plugins."""
    names = path.split(".")
    if names[0] != LAWS_GROUP or len(names) < 2:
        return
    loaded = tuple(getattr(params.laws, "_fields", ()))
    if names[1] not in loaded:
        where = f"the plugins' laws: {', '.join(loaded)}" if loaded else "none: the scenario loads no plugin"
        raise fail(
            path,
            value,
            f"no plugin law {names[1]!r}{did_you_mean(names[1], loaded)}",
            f"laws.<law>.<gain> for a law of plugins = [...] or --plugin MODULE ({where})",
        )


def check_plugins_value(value: Any) -> list[str]:
    """The ``plugins`` key's list of module specs (a string counts as a list of one)."""
    items = [value] if isinstance(value, str) else value
    if not isinstance(items, list) or not all(isinstance(v, str) and v for v in items):
        raise fail(PLUGINS_KEY, value, None, 'a list of module names or .py paths, e.g. ["my_laws"]')
    return list(items)


def load_plugins(specs: Iterable[str]) -> list[str]:
    """Import the plugins (:func:`mfsmc_jax.controllers.plugins.load`); their law names."""
    from mfsmc_jax.controllers import plugins

    names: list[str] = []
    for spec in specs:
        try:
            names += plugins.load(spec).laws
        except plugins.PluginError as e:
            raise fail(
                PLUGINS_KEY, spec, str(e), "a module that declares LAWS (examples/plugins/lqr.py)"
            ) from None
    return names


def preload_plugins(table: Mapping[str, Any], overrides: Iterable[str] = ()) -> None:
    """Load the plugins a scenario table and its ``--set`` overrides name (before a command checks
    a law's name against the registry)."""
    specs = []
    if isinstance(table, Mapping) and PLUGINS_KEY in table:
        specs += check_plugins_value(table[PLUGINS_KEY])
    for text in overrides:
        key, value = parse_override(text)
        if key == PLUGINS_KEY:
            specs += check_plugins_value(value)
    load_plugins(specs)


def check_controller(key: str, name: Any, params: Params | None = None) -> str:
    """``name`` when it is a registered law (and, with ``params``, a plugin law whose gains the
    scenario holds); else the one ConfigError that lists the laws."""
    from mfsmc_jax import controllers

    allowed = "one of " + ", ".join(controllers.LAWS)
    if not isinstance(name, str) or name not in controllers.LAWS:
        hint = did_you_mean(name, controllers.LAWS) if isinstance(name, str) else ""
        problem = f"unknown controller{hint}" if hint else None
        raise fail(key, name, problem, allowed + " (a plugin law: plugins = [...] or --plugin MODULE)")
    if params is not None and controllers.LAWS[name].gains is not None:
        if name not in getattr(params.laws, "_fields", ()):
            raise fail(
                key,
                name,
                "a plugin law this scenario does not load",
                "add its module to the scenario's plugins = [...] (or --plugin MODULE)",
            )
    return name


# --------------------------------------------------------------------------------------------
# Subtrees


def _build_component(kind: type, path: str, value: Any) -> NamedTuple:
    fields = kind._fields
    shape = "a table with " + ", ".join(fields)
    if not isinstance(value, Mapping):
        raise fail(path, value, f"wrong type, {kind_of(value)}", shape)
    for key in value:
        if key not in fields:
            raise unknown_key_error(f"{path}.{key}", value[key], path, fields)
    missing = [f for f in fields if f not in value and f not in kind._field_defaults]
    if missing:
        raise fail(path, value, "missing " + ", ".join(missing), shape)
    merged = {**kind._field_defaults, **value}
    return kind(**{f: _check_number(f"{path}.{f}", merged[f], limits_for(f"{path}.{f}")) for f in fields})


def _build(node: Any, path: str, value: Any) -> Any:
    """The new subtree at ``path`` (currently ``node``) after writing ``value`` into it."""
    if _is_tree(node):
        if not isinstance(value, Mapping):
            raise fail(
                path,
                value,
                f"wrong type, {kind_of(value)}",
                f"a table [{path}] with keys " + ", ".join(node._fields),
            )
        for key, item in value.items():
            if key not in node._fields:
                raise unknown_key_error(f"{path}.{key}", item, path, node._fields)
            node = node._replace(**{key: _build(getattr(node, key), f"{path}.{key}", item)})
        return node
    if _is_component_tuple(node):
        kind = COMPONENTS[path.rsplit(".", 1)[-1]]
        if not isinstance(value, (list, tuple)):
            raise fail(
                path,
                value,
                f"wrong type, {kind_of(value)}",
                "an array of tables with " + ", ".join(kind._fields),
            )
        return tuple(_build_component(kind, f"{path}.{i}", v) for i, v in enumerate(value))
    return _check_number(path, value, limits_for(path))


class _Scenario:
    """Params and SimConfig fields being assembled, one assignment at a time."""

    def __init__(self) -> None:
        self.params = default_params()
        self.settings = dataclasses.asdict(SimConfig())
        self.pid_design: str | None = None  # PID_DESIGN_KEY, applied by finish()
        self.pid_gains: list[tuple[str, Any]] = []  # explicit pid.* assignments, kept over it
        self.plugins: list[str] = []  # PLUGINS_KEY, as written (loaded by add_plugins)
        self.vehicle = DEFAULT_VEHICLE  # VEHICLE_KEY, as written (applied by add_vehicle)
        self.vehicle_named = False  # whether the scenario has a vehicle key (check_hover: an error)
        self.pid_targets: dict[str, float] = {}  # PID_TARGETS_KEY
        self.model_written: set[str] = set()  # model.* keys written (MODEL_FOLLOWS_PLANT)

    def add_vehicle(self, spec: Any) -> None:
        """Apply a vehicle file's fragment (:mod:`mfsmc_jax.vehicles`), before any other key."""
        from mfsmc_jax.vehicles import load_vehicle

        vehicle = load_vehicle(spec, VEHICLE_KEY)
        try:
            self.assign_table(vehicle.fragment)
        except ConfigError as e:
            raise ConfigError(f"{vehicle.path}: {e}") from None
        self.vehicle, self.vehicle_named = spec, True

    def add_plugins(self, value: Any) -> None:
        """Load the plugins of one ``plugins`` assignment and give their laws gains."""
        from mfsmc_jax.controllers.plugins import canonical, laws_record

        specs = [s for s in check_plugins_value(value) if canonical(s) not in map(canonical, self.plugins)]
        names = load_plugins(specs)
        self.plugins += specs
        laws = tuple(getattr(self.params.laws, "_fields", ())) + tuple(names)
        self.params = self.params._replace(laws=laws_record(tuple(dict.fromkeys(laws)), self.params.laws))

    def assign(self, path: str, value: Any) -> None:
        head, _, rest = path.partition(".")
        if path in (PLUGINS_KEY, VEHICLE_KEY):
            return  # applied before everything else (scenario_from_table)
        if path == PID_TARGETS_KEY or path.startswith(PID_TARGETS_KEY + "."):
            self.assign_targets(path, value)
            return
        if path == "pid" and isinstance(value, Mapping) and "targets" in value:  # [pid.targets]
            value = dict(value)
            self.assign(PID_TARGETS_KEY, value.pop("targets"))
        if head == "model":
            names = [rest.split(".")[0]] if rest else list(value) if isinstance(value, Mapping) else []
            self.model_written.update(names)
        if head == LAWS_GROUP:  # [laws.NAME] or laws.NAME.gain: NAME a law of the plugins loaded
            names = [rest] if rest else list(value) if isinstance(value, Mapping) else []
            for name in names or ["<law>"] if self.params.laws == () else names:
                _check_law_gains(self.params, path if rest else f"{path}.{name}", value)
        if path == PID_DESIGN_KEY:
            self.pid_design = _check_choice(path, value, _pid_design_names(), "PID design")
            return
        if path == "pid" and isinstance(value, Mapping) and "design" in value:  # [pid] design = ...
            value = dict(value)
            self.assign(PID_DESIGN_KEY, value.pop("design"))
        if head == "pid":
            self.pid_gains.append((path, value))
        if head in self.settings:
            if rest:
                raise fail(
                    path, value, f"{head} is a single value, it has no key {rest!r}", f"{head} = <value>"
                )
            self.settings[head] = _check_setting(head, value)
        elif head in self.params._fields:
            node = _resolve(self.params, path, value)
            self.params = replace_path(self.params, path, _build(node, path, value))
        else:
            raise unknown_key_error(
                path, value, "", tuple(self.settings) + (PLUGINS_KEY,) + self.params._fields
            )

    def assign_targets(self, path: str, value: Any) -> None:
        names = tuple(PID_TARGETS)
        if path == PID_TARGETS_KEY:
            if not isinstance(value, Mapping):
                raise fail(
                    path,
                    value,
                    f"wrong type, {kind_of(value)}",
                    f"a table [{path}] with keys " + ", ".join(names),
                )
            for k, v in value.items():
                self.assign_targets(f"{path}.{k}", v)
            return
        name = path[len(PID_TARGETS_KEY) + 1 :]
        if name not in PID_TARGETS:
            raise unknown_key_error(path, value, PID_TARGETS_KEY, names)
        self.pid_targets[name] = _check_number(path, value, PID_TARGETS[name])

    def assign_table(self, table: Mapping[str, Any]) -> None:
        for key, value in table.items():
            self.assign(key, value)

    def finish(self) -> tuple[Params, SimConfig]:
        """The assembled scenario; a named PID design is computed here, on the final values."""
        config = SimConfig(**{**self.settings, VEHICLE_KEY: self.vehicle})
        self.follow_plant()
        check_hover(self.params, strict=self.vehicle_named)  # without a vehicle key: a warning
        if self.pid_design is not None:
            from mfsmc_jax.controllers.pid_design import design_pid, loop_shaped_pid

            if self.pid_targets and self.pid_design == "loop_shaped":  # the only design with targets
                pid = loop_shaped_pid(self.params, control_rate=config.control_rate, **self.pid_targets)
            else:
                pid = design_pid(self.pid_design, self.params, config.control_rate)
            self.params = self.params._replace(pid=pid)
            gains, self.pid_gains = self.pid_gains, []
            for path, value in gains:
                self.assign(path, value)
        check_controller("controller", config.controller, self.params)
        warn_model_error(self.params)
        return self.params, config

    def follow_plant(self) -> None:
        """The nominal model's :data:`MODEL_FOLLOWS_PLANT` keys that nothing wrote take the
        plant's nominal values (model error is then ``plant.*_scale``)."""
        follow = {
            k: getattr(self.params.plant, k) for k in MODEL_FOLLOWS_PLANT if k not in self.model_written
        }
        self.params = self.params._replace(model=self.params.model._replace(**follow))


# --------------------------------------------------------------------------------------------
# Rules between keys


# Delays held in a delay line of SimConfig.buffer_len rows: the plant's input delay and the
# delay the controllers' actuator model assumes.
DELAY_PATHS = ("delay.input", "model.delay")


def check_delay(key: str, value: float, config: SimConfig, hint: str = "raise max_delay") -> None:
    """The one rule between a delay and the buffer: ``value <= max_delay`` (``key`` names where
    the value came from: a scenario key or a sweep axis)."""
    if value > config.max_delay:
        raise fail(
            key,
            value,
            f"longer than max_delay = {config.max_delay:g} s",
            f"{key} <= max_delay ({hint} for longer delays)",
        )


def check_consistency(params: Params, config: SimConfig) -> None:
    """Raise ConfigError where keys contradict each other (scalar ``params``, one flight).

    Rules: at least one control tick; ``delay.input`` and ``model.delay`` at most ``max_delay``
    (:func:`check_delay`); every sensor rate at most
    ``control_rate`` (sensors sample at control ticks); ``metrics.eval_start`` before both
    ``metrics.eval_end`` and ``duration``; ``t1 > t0`` for every ramp and sine.
    """
    if config.n_ticks < 1:
        shortest = 0.5 / config.control_rate
        allowed = f"duration >= {shortest:g} s at control_rate = {config.control_rate:g} Hz"
        raise fail("duration", config.duration, "shorter than one control tick", allowed)
    for path in DELAY_PATHS:
        group, name = path.split(".")
        check_delay(path, float(getattr(getattr(params, group), name)), config)
    for name in params.sensors._fields:
        if name.endswith("_rate"):
            rate = float(getattr(params.sensors, name))
            if rate > config.control_rate:
                raise fail(
                    f"sensors.{name}",
                    rate,
                    f"faster than control_rate = {config.control_rate:g} Hz",
                    "a rate <= control_rate (sensors sample at control ticks)",
                )
    start, end = float(params.metrics.eval_start), float(params.metrics.eval_end)
    if not start < end:
        raise fail(
            "metrics.eval_start",
            start,
            f"not before metrics.eval_end = {end:g}",
            "metrics.eval_start < metrics.eval_end",
        )
    if start >= config.duration:
        raise fail(
            "metrics.eval_start",
            start,
            f"not before the end of the flight (duration = {config.duration:g} s)",
            "metrics.eval_start < duration",
        )
    for dof in params.trajectory._fields:
        for family in ("ramps", "sines"):
            for i, c in enumerate(getattr(getattr(params.trajectory, dof), family)):
                if not float(c.t1) > float(c.t0):
                    raise fail(
                        f"trajectory.{dof}.{family}.{i}.t1",
                        float(c.t1),
                        f"not after t0 = {float(c.t0):g}",
                        "t1 > t0",
                    )


# --------------------------------------------------------------------------------------------
# Files and overrides


def read_toml(path: str | Path, kind: str = "scenario file") -> dict[str, Any]:
    """The raw table of a TOML file (``kind``: what it should be, for the messages); a missing
    file or bad syntax raises ConfigError (file:line)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"{path}: {kind} not found") from None
    except UnicodeDecodeError:
        raise ConfigError(f"{path}: not a UTF-8 text file") from None
    except OSError as e:
        raise ConfigError(f"{path}: cannot read {kind} ({e.strerror})") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        message = str(e)
        where = re.search(r"\(at line (\d+), column (\d+)\)$", message)
        if where:
            line = where.group(1)
            message = f"{message[: where.start()].rstrip()} (column {where.group(2)})"
        else:  # "(at end of document)"
            line = str(text.count("\n") + 1)
            message = re.sub(r"\s*\(at end of document\)$", " at end of file", message)
        raise ConfigError(f"{path}:{line}: malformed TOML: {message}") from None


_KEY = re.compile(r"[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z0-9_]+)*")


def parse_override(text: str) -> tuple[str, Any]:
    """``"delay.input=0.005"`` -> ``("delay.input", 0.005)``; the value is read as TOML."""
    key, sep, raw = text.partition("=")
    key, raw = key.strip(), raw.strip()
    if not sep or not _KEY.fullmatch(key):
        hint = " (give the scenario file before --set)" if text.endswith(".toml") else ""
        raise ConfigError(
            f"override {text!r}: expected key=value with a dotted key, e.g. delay.input=0.005{hint}"
        )
    try:
        value = tomllib.loads(f"value = {raw}")["value"]
    except tomllib.TOMLDecodeError as e:
        if raw[:1] in "[{\"'" or raw[-1:] in "]}\"'":  # meant as an array, table or string
            message = re.sub(r"\s*\(at (line \d+, column \d+|end of document)\)$", "", str(e))
            raise ConfigError(
                f"--set {text}: the value {raw} is malformed TOML ({message}); allowed: a TOML value, "
                f'e.g. 0.3, [0.3, 0.5], {{ amp = 0.3 }} or "text" (quote the whole KEY=VALUE for the shell)'
            ) from None
        value = raw  # a bare word such as controller=pid
    return key, value


def apply_table_overrides(
    raw: Mapping[str, Any],
    overrides: Iterable[str],
    table: str,
    keys: Sequence[str],
    sub_tables: Mapping[str, str],
) -> tuple[dict[str, Any], tuple[str, ...]]:
    """The config with the ``<table>.*`` overrides written into its ``[table]``, and the other
    overrides, in order.

    ``<table>.<key>=value`` sets a plain key of ``keys``; ``<table>.<sub>.<rest>=value`` sets
    ``rest`` (which may itself hold dots, e.g. a parameter path) in the sub-table ``sub``, one of
    ``sub_tables``, which maps each to what ``rest`` names in the error message (``"<path>"``).
    The input is not modified. A key that fits neither is a ConfigError listing what is allowed.
    """
    out = copy.deepcopy(dict(raw))
    rest = []
    for text in overrides:
        key, value = parse_override(text)
        if not key.startswith(f"{table}."):
            rest.append(text)
            continue
        target = out.setdefault(table, {})
        if not isinstance(target, dict):
            raise fail(table, target, None, f"a table [{table}]")
        name = key[len(table) + 1 :]
        head, _, tail = name.partition(".")
        if head in sub_tables and tail:
            sub = target.setdefault(head, {})
            if not isinstance(sub, dict):
                raise fail(f"{table}.{head}", sub, None, f"a table [{table}.{head}]")
            sub[tail] = value
        elif head in keys and head not in sub_tables and not tail:
            target[head] = value
        else:
            allowed = [f"{table}.{k}" for k in keys if k not in sub_tables]
            allowed += [f"{table}.{k}.{what}" for k, what in sub_tables.items()]
            raise ConfigError(f"--set {key}: unknown {table} key {name!r}; allowed: {', '.join(allowed)}")
    return out, tuple(rest)


def scenario_from_table(
    table: Mapping[str, Any], overrides: Iterable[str] = (), source: str | None = None
) -> tuple[Params, SimConfig]:
    """Parameters and static settings of a scenario given as nested tables, then the overrides.

    Args:
        table: the layout of a scenario file (as :func:`tomllib.loads` or :func:`scenario_dict`
            give it); keys left out keep their defaults.
        overrides: ``key=value`` strings, applied in order after the table.
        source: where the table came from, to start its error messages (a file name).

    Raises:
        ConfigError: for any mistake in the table or the overrides (see the module docstring).
    """
    scenario = _Scenario()
    try:  # plugins first: they make the laws and gains the other keys may name
        if PLUGINS_KEY in table:
            scenario.add_plugins(table[PLUGINS_KEY])
    except ConfigError as e:
        raise ConfigError(f"{source}: {e}" if source else str(e)) from None
    vehicle, vehicle_source = table.get(VEHICLE_KEY), source
    for text in overrides:
        key, value = parse_override(text)
        if key == PLUGINS_KEY:
            try:
                scenario.add_plugins(value)
            except ConfigError as e:
                raise ConfigError(f"--set {e}") from None
        if key == VEHICLE_KEY:
            vehicle, vehicle_source = value, "--set"
    if vehicle is not None:  # the vehicle's keys next: the scenario's own keys are written over them
        try:
            scenario.add_vehicle(vehicle)
        except ConfigError as e:
            where = vehicle_source if vehicle_source in (None, "--set") else f"{vehicle_source}:"
            raise ConfigError(f"{where} {e}" if where else str(e)) from None
    try:
        scenario.assign_table(table)
    except ConfigError as e:
        raise ConfigError(f"{source}: {e}" if source else str(e)) from None
    for text in overrides:
        key, value = parse_override(text)
        try:
            scenario.assign(key, value)
        except ConfigError as e:
            raise ConfigError(f"--set {e}") from None
    try:
        params, config = scenario.finish()
    except ValueError as e:  # a design that no PID meets (controllers.pid_design)
        raise ConfigError(f"{PID_DESIGN_KEY} = {scenario.pid_design}: {e}") from None
    check_consistency(params, config)
    return params, config


class NoiseKey(NamedTuple):
    """A scenario's ``[noise]`` table: the noise of flight ``flight`` of master seed ``seed``."""

    seed: int
    flight: int


NOISE_TABLE_KEYS = ("seed", "flight")


def noise_from_table(table: Any) -> NoiseKey:
    """The validated ``[noise]`` table of a scenario file."""
    if not isinstance(table, Mapping):
        raise fail("noise", table, None, "a table [noise] with seed and flight")
    for key in table:
        if key not in NOISE_TABLE_KEYS:
            raise unknown_key_error(f"noise.{key}", table[key], "noise", NOISE_TABLE_KEYS)
    limits = {"seed": (SEED_RANGE, seed_allowed), "flight": (FLIGHT_RANGE, flight_allowed)}
    values = {}
    for key, (allowed, ok) in limits.items():
        if key not in table:
            raise fail(f"noise.{key}", None, "missing", allowed)
        if not ok(table[key]):
            raise fail(f"noise.{key}", table[key], None, allowed)
        values[key] = int(table[key])
    return NoiseKey(**values)


def scenario_noise(path: str | Path | None) -> NoiseKey | None:
    """The ``[noise]`` table of a scenario file, None when it has none (or no file)."""
    if path is None:
        return None
    table = read_toml(path)
    if "noise" not in table or "sweep" in table or "scenario" in table:
        return None
    try:
        return noise_from_table(table["noise"])
    except ConfigError as e:
        raise ConfigError(f"{path}: {e}") from None


def load_scenario(path: str | Path | None = None, overrides: Iterable[str] = ()) -> tuple[Params, SimConfig]:
    """Parameters and static settings of a scenario file (or the defaults), then the overrides.

    Args:
        path: a TOML scenario file, or None for the package defaults.
        overrides: ``key=value`` strings such as ``"delay.input=0.005"``, applied in order.

    Raises:
        ConfigError: for any mistake in the file or the overrides (see the module docstring).
    """
    table = {} if path is None else read_toml(path)
    if path is not None and ("sweep" in table or "scenario" in table):
        raise ConfigError(
            f"{path}: this is a sweep config (it has a [sweep] or [scenario] table); allowed here: a "
            f"scenario file, whose top-level keys are settings and parameter tables (e.g. "
            f"sweeps/default.toml); run a sweep config with `mfsmc-jax sweep {path} --out DIR`"
        )
    if "noise" in table:  # the flight's noise key, not a setting (scenario_noise)
        table = {k: v for k, v in table.items() if k != "noise"}
        scenario_noise(path)  # a bad [noise] table fails here too
    return scenario_from_table(table, overrides, source=None if path is None else str(path))


def scenario_dict(params: Params, config: SimConfig) -> dict[str, Any]:
    """The scenario as nested tables, the layout a scenario file uses (for manifests, JSON)."""

    def tables(node: Any) -> Any:
        if _is_tree(node):
            return {f: tables(getattr(node, f)) for f in node._fields}
        if _is_component_tuple(node):
            return [tables(c) for c in node]
        return float(node)

    out = {**config_fields(config), **tables(params)}
    if params.laws == ():  # no plugins: the layout (and every digest of it) of the previous release
        del out[LAWS_GROUP]
    else:
        from mfsmc_jax.controllers.plugins import provenance

        out = {PLUGINS_KEY: [p["spec"] for p in provenance(params)], **out}
    return out
