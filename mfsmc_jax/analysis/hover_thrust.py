"""The altitude loop against a hover-thrust mismatch, FLOWN: the simulator's side of
:class:`~mfsmc_jax.controllers.pid_design.HoverThrustCriteria` (the design model's side is
:func:`~mfsmc_jax.controllers.pid_design.hover_thrust_errors`).

Each case is one noise-free flight (``sensors.noise_scale = 0``; the gyro bias kept) of the PID
with altitude gains ``axis``, the true mass ``(1 -+ offset)`` times the controllers'
``model.mass`` (``plant.mass_scale``; the integrator starts at ``model.mass g``), on

* ``"hover"``: the trajectory of ``params`` with every step, ramp and sine amplitude set to 0
  (a hover at the base altitudes; same shapes, so the same compiled flight), the late error
  taken from ``criteria.after`` on;
* ``"trajectory"``: the trajectory of ``params`` (the paper's), the late error over the
  metrics' final window (``duration - metrics.final_window`` on: 8.5-10 s by default).

Errors are of the TRUE altitude, ``|z - z_ref|`` [m], on the trace at 100 Hz (every 4th tick).
All cases fly as one batch (one compile).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from mfsmc_jax.controllers.common import channel_limits
from mfsmc_jax.controllers.pid_design import CRITERIA, HoverThrustCriteria
from mfsmc_jax.flight.closed_loop import simulate
from mfsmc_jax.params import DofTrajectory, Params, PIDAxis, SimConfig, Trajectory

KINDS = ("hover", "trajectory")
TRACE_EVERY = 4  # ticks per trace row: 100 Hz at 400 Hz
CONFIG = SimConfig(controller="pid", duration=10.0)  # the default flight: 10 s at 400 Hz


class Flown(NamedTuple):
    """One case's true altitude error [m]."""

    peak: float  # max |z - z_ref| over the flight
    late: float  # max |z - z_ref| over the late window (module docstring)
    final: float  # z - z_ref at the end of the flight (signed)
    saturated: bool  # the thrust command touched its bound (anti-windup acted)


def hover(traj: Trajectory) -> Trajectory:
    """``traj`` with every component's amplitude (and ramp rate) 0: a hover at the bases."""

    def flat(d: DofTrajectory) -> DofTrajectory:
        return d._replace(
            steps=tuple(s._replace(amp=0.0) for s in d.steps),
            ramps=tuple(r._replace(rate=0.0) for r in d.ramps),
            sines=tuple(s._replace(amp=0.0) for s in d.sines),
        )

    return Trajectory(*(flat(d) for d in traj))


def flown_hover_thrust(
    params: Params,
    gains: Mapping[str, PIDAxis],
    criteria: HoverThrustCriteria = CRITERIA,
    config: SimConfig = CONFIG,
    kinds: tuple[str, ...] = KINDS,
) -> dict[tuple[str, str, float], Flown]:
    """``(label, kind, mass_scale) -> Flown`` for every altitude gain set of ``gains`` (label ->
    ``PIDAxis``), each of ``kinds`` and both signs of the mismatch (``mass_scale``
    ``1 -+ offset``)."""
    if config.controller != "pid":
        raise ValueError(f"controller {config.controller!r}: the hover-thrust check flies the PID")
    if not set(kinds) <= set(KINDS):
        raise ValueError(f"kinds {kinds!r}: allowed {', '.join(KINDS)}")
    base = params._replace(sensors=params.sensors._replace(noise_scale=0.0))
    cases, flights = [], []
    for label, axis in gains.items():
        for kind in kinds:
            traj = hover(base.trajectory) if kind == "hover" else base.trajectory
            for scale in (1.0 - criteria.offset, 1.0 + criteria.offset):
                p = base._replace(
                    plant=base.plant._replace(mass_scale=scale),
                    pid=base.pid._replace(z=axis),
                    trajectory=traj,
                )
                cases.append((label, kind, scale))
                flights.append(p)
    batch = jax.tree.map(lambda *xs: jnp.stack([jnp.asarray(x) for x in xs]), *flights)
    key = jax.random.key(0)  # noise off: the key draws nothing that matters

    def fly(p):
        tr = simulate(p, key, config, TRACE_EVERY).trace
        assert tr is not None
        return tr.t, tr.plant.z - tr.ref[0], tr.U.U1

    t, e, u1 = (np.asarray(a) for a in jax.jit(jax.vmap(fly))(batch))
    u1_max = channel_limits(base.plant).u1_max
    late_from = {"hover": criteria.after, "trajectory": config.duration - float(params.metrics.final_window)}
    out = {}
    for i, case in enumerate(cases):
        late = np.abs(e[i][t[i] >= late_from[case[1]] - 1e-9])
        out[case] = Flown(
            float(np.max(np.abs(e[i]))),
            float(np.max(late)),
            float(e[i][-1]),
            bool(np.any(u1[i] <= 1e-9) or np.any(u1[i] >= u1_max - 1e-9)),
        )
    return out
