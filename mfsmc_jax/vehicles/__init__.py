"""Shipped vehicles as data: one TOML file per vehicle (docs/vehicles.md).

A vehicle file is a scenario fragment plus a ``[vehicle]`` table::

    yaw_sensor = "gyro"           # settings first: TOML puts keys after a header into its table
    [vehicle]
    name = "crazyflie2"
    description = "Bitcraze Crazyflie 2.x with the Flow deck"
    [vehicle.sources]             # dotted key (or pattern) -> where its value comes from
    "plant.mass" = "RotorPy 3.0.0 rotorpy/vehicles/crazyflie_params.py: mass"

    [plant]                       # any scenario table: plant, actuator, sensors, estimator, ...
    mass = 0.03
    [pid.targets]                 # the loop-shaped design's targets (pid_design.loop_shaped_design)
    max_time_constant = 10.2
    [pid.z]                       # the gains that design gives (:func:`design` regenerates them)
    kp = 0.0284

A scenario names one with ``vehicle = "NAME"`` (or the path of such a file); its keys are
applied first, the scenario's own keys over them (:mod:`mfsmc_jax.config.scenario`). The default
vehicle, ``ardrone2``, writes every package default out (:func:`mfsmc_jax.params.default_params`,
bit for bit), with the sources of its constants: the template for a vehicle of one's own.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path
from typing import Any, NamedTuple

from mfsmc_jax.params import DEFAULT_VEHICLE

VEHICLE_TABLE = "vehicle"
VEHICLE_TABLE_KEYS = ("name", "description", "sources")
# Keys a vehicle file may not hold: they are the scenario's, not the vehicle's.
NOT_IN_VEHICLE = ("vehicle", "plugins", "noise", "controller", "laws")


class Vehicle(NamedTuple):
    """One vehicle file, read: its name, a line about it, its scenario fragment and the sources
    of its constants (dotted key -> text)."""

    name: str
    description: str
    fragment: dict[str, Any]
    sources: dict[str, str]
    path: str


def shipped() -> dict[str, Path]:
    """The vehicles that ship with the package, name -> file."""
    folder = resources.files(__name__)
    out = {}
    for item in sorted(folder.iterdir(), key=lambda f: f.name):
        if item.name.endswith(".toml"):
            out[item.name[: -len(".toml")]] = Path(str(item))
    return out


def vehicle_names() -> tuple[str, ...]:
    names = tuple(shipped())
    return (DEFAULT_VEHICLE,) + tuple(n for n in names if n != DEFAULT_VEHICLE)


def load_vehicle(spec: Any, key: str = VEHICLE_TABLE) -> Vehicle:
    """The vehicle a scenario's ``vehicle`` key names: a shipped name or the path of a file.

    Raises ConfigError (key, value, what is allowed) for an unknown name, an unreadable file, a
    file without a ``[vehicle]`` table or with scenario-only keys. The fragment's own keys are
    validated where the scenario applies it.
    """
    from mfsmc_jax.config.errors import ConfigError, did_you_mean, fail, unknown_key_error
    from mfsmc_jax.config.scenario import read_toml

    names = vehicle_names()
    allowed = f"one of {', '.join(names)}, or the path of a vehicle file (.toml)"
    if not isinstance(spec, str) or not spec:
        raise fail(key, spec, None, allowed)
    files = shipped()
    if spec in files:
        path = files[spec]
    elif spec.endswith(".toml"):
        path = Path(spec)
    else:
        raise fail(key, spec, f"unknown vehicle{did_you_mean(spec, names)}", allowed)
    raw = read_toml(path, kind="vehicle file")
    where = f"{path}"
    table = raw.get(VEHICLE_TABLE)
    if not isinstance(table, dict) or not isinstance(table.get("name"), str):
        raise ConfigError(
            f"{where}: vehicle file without a [vehicle] table naming it; allowed: "
            '[vehicle] name = "..." (and description, [vehicle.sources]) before the scenario keys'
        )
    for k in table:
        if k not in VEHICLE_TABLE_KEYS:
            raise ConfigError(
                f"{where}: {unknown_key_error(f'vehicle.{k}', table[k], 'vehicle', VEHICLE_TABLE_KEYS)}"
            )
    sources = table.get("sources", {})
    if not isinstance(sources, dict) or not all(isinstance(v, str) for v in sources.values()):
        raise ConfigError(f"{where}: [vehicle.sources] must map dotted keys to text")
    fragment = {k: v for k, v in raw.items() if k != VEHICLE_TABLE}
    for k in fragment:
        if k in NOT_IN_VEHICLE:
            raise ConfigError(
                f"{where}: {k} is a scenario key, not a vehicle's; allowed in a vehicle file: settings "
                "and parameter tables (plant, actuator, sensors, estimator, model, metrics, pid, ...)"
            )
    return Vehicle(table["name"], str(table.get("description", "")), fragment, dict(sources), str(path))


def key_constants(v: Vehicle) -> dict[str, Any]:
    """The constants ``mfsmc-jax vehicles`` lists: mass, inertia, arm, rotor limit and lag, the
    sensors, the hover thrust ratio, from the vehicle's resolved scenario."""
    from mfsmc_jax.config.scenario import scenario_from_table

    params, config = scenario_from_table({VEHICLE_TABLE: v.path if v.name != DEFAULT_VEHICLE else v.name})
    p = params.plant
    return {
        "mass [kg]": p.mass,
        "Ix, Iy, Iz [kg m^2]": (p.Ix, p.Iy, p.Iz),
        "arm [m]": p.arm,
        "t_max [N/rotor]": p.t_max,
        "4 t_max / (m g)": 4.0 * p.t_max / (p.mass * p.g),
        "actuator.tau [s]": params.actuator.tau,
        "kt [kg/s]": p.kt,
        "yaw sensor": config.yaw_sensor,
        "altitude sensor": config.altitude_sensor,
        "z sensor sigma [m], rate [Hz]": (params.sensors.sonar_sigma, params.sensors.sonar_rate),
        "metrics.z_error_limit [m]": params.metrics.z_error_limit,
    }


def vehicle_scenario(name: str, overrides: tuple[str, ...] = ()):
    """``(Params, SimConfig)`` of a vehicle's scenario with the package's other defaults."""
    from mfsmc_jax.config.scenario import scenario_from_table

    return scenario_from_table({VEHICLE_TABLE: name}, overrides)


def pid_targets(v: Vehicle) -> dict[str, float]:
    """The loop-shaped design's targets a vehicle file states (``[pid.targets]``; missing keys
    take :func:`~mfsmc_jax.controllers.pid_design.loop_shaped_design`'s defaults)."""
    return dict(v.fragment.get("pid", {}).get("targets", {}))


def design(name: str):
    """The loop-shaped design (:class:`~mfsmc_jax.controllers.pid_design.Design`) on a vehicle's
    constants with its targets: what its file's ``[pid.*]`` gains are (tests/test_vehicles.py)."""
    from mfsmc_jax.controllers.pid_design import loop_shaped_design

    params, config = vehicle_scenario(name)
    t = pid_targets(load_vehicle(name))
    return loop_shaped_design(
        params,
        control_rate=config.control_rate,
        phase_margin=t.get("phase_margin", 45.0),
        gain_margin_db=t.get("gain_margin_db", 6.0),
        max_time_constant=t.get("max_time_constant", 5.0),
    )
