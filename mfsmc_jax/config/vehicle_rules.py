"""The rules a scenario's vehicle must satisfy (issue 35; docs/vehicles.md): it can hover, its
laws' nominal model is not far off its plant, and its PID design targets are in range.

* :func:`check_hover`: the four rotors lift the true mass, ``m g < 4 t_max`` (``m = plant.mass x
  plant.mass_scale``), else a ConfigError naming ``plant.mass``.
* :func:`model_errors`: the nominal model's mass, inertias and rotor lag against the true plant's;
  more than :data:`MODEL_WARN_FACTOR` apart in either direction is a warning line.
* :data:`MODEL_FOLLOWS_PLANT`: the nominal model's keys that take the plant's values unless a
  scenario or vehicle file writes them (``mfsmc_jax.config.scenario``); model error is then
  ``plant.mass_scale`` and ``plant.inertia_scale``.
"""

from __future__ import annotations

import math
import sys

from mfsmc_jax.config.errors import fail
from mfsmc_jax.params import POSITIVE, Interval, Params

PID_TARGETS = {  # name -> allowed range (controllers.pid_design.loop_shaped_design's arguments)
    "phase_margin": Interval(0.0, 90.0, open_lo=True),  # deg
    "gain_margin_db": Interval(0.0, open_lo=True),  # dB
    "max_time_constant": POSITIVE,  # s
}
# The nominal model's keys that follow the plant's unless a scenario (or vehicle file) writes them.
MODEL_FOLLOWS_PLANT = ("mass", "Ix", "Iy", "Iz", "g")
# A nominal value further than this factor from the true plant's draws a warning.
MODEL_WARN_FACTOR = 2.0


def check_hover(params: Params, strict: bool = True) -> None:
    """ConfigError unless the four rotors can lift the true mass: ``m g < 4 t_max``. Not
    ``strict`` (a scenario without a vehicle key: the previous release's, flown and falling as
    data): the message as a ``warning:`` line on stderr instead."""
    p = params.plant
    weight = p.mass * p.mass_scale * p.g
    if weight >= 4.0 * p.t_max:
        scaled = f" x plant.mass_scale = {p.mass_scale:g}" if p.mass_scale != 1.0 else ""
        error = fail(
            "plant.mass",
            p.mass,
            f"the vehicle cannot hover: m g = {weight:.4g} N (plant.mass{scaled} x plant.g = {p.g:g}) "
            f">= 4 plant.t_max = {4.0 * p.t_max:.4g} N",
            f"m g < 4 t_max: plant.mass{' x mass_scale' if scaled else ''} < {4.0 * p.t_max / p.g:.4g} kg, "
            f"or plant.t_max > {weight / 4.0:.4g} N",
        )
        if strict:
            raise error
        print(f"warning: {error}", file=sys.stderr)


def model_errors(params: Params) -> list[str]:
    """The nominal model's values more than :data:`MODEL_WARN_FACTOR` off the true plant's, one
    line each (key, both values, the factor)."""
    p, m = params.plant, params.model
    pairs = [
        ("model.mass", m.mass, "plant.mass x plant.mass_scale", p.mass * p.mass_scale),
        ("model.Ix", m.Ix, "plant.Ix x plant.inertia_scale", p.Ix * p.inertia_scale),
        ("model.Iy", m.Iy, "plant.Iy x plant.inertia_scale", p.Iy * p.inertia_scale),
        ("model.Iz", m.Iz, "plant.Iz x plant.inertia_scale", p.Iz * p.inertia_scale),
        ("model.tau", m.tau, "actuator.tau", params.actuator.tau),
    ]
    out = []
    for key, nominal, what, true in pairs:
        ratio = nominal / true if true > 0 else math.inf
        if not 1.0 / MODEL_WARN_FACTOR <= ratio <= MODEL_WARN_FACTOR:
            out.append(
                f"{key} = {nominal:g} is {ratio:.3g}x the plant's {true:g} ({what}): the laws' nominal "
                f"model is more than {MODEL_WARN_FACTOR:g}x off the plant"
            )
    return out


def warn_model_error(params: Params) -> None:
    """Print :func:`model_errors` on stderr as ``warning: ...`` lines."""
    for line in model_errors(params):
        print(f"warning: {line}", file=sys.stderr)
