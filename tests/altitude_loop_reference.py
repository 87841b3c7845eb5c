"""Independent continuous-time linear reference of the altitude loop at hover (python-control only).

Nothing here imports the simulator's or the design's code: only parameter VALUES come from
:mod:`mfsmc_jax.params`. The structure is read from the docstrings of ``plant.py``, ``sensors.py``,
``estimator.py`` and ``controllers/pid.py`` and rebuilt as transfer functions, so that a
disagreement with ``pid_design.hover_thrust_errors`` (the design's continuous equivalent) or
with the simulator points at one of them.

Operating point: level hover, reference constant, noise off; signals are deviations from hover.

* Rigid body with the true mass ``m = plant.mass * plant.mass_scale`` [kg] and the linear drag
  ``kt`` [kg/s]: ``m z'' = dT - kt z'``.
* Rotors: ``dT = e^{-s delay.input} / (actuator.tau s + 1) (u + d)`` (per-rotor lag, linear);
  ``d`` [N] is a force added to the command. A hover-thrust mismatch is
  ``d = (model.mass - m) g``: the rotors start at the true hover thrust ``m g`` (the plant's
  initial state) while the PID commands its integrator's start ``model.mass g``.
* Range and estimate: the ultrasonic range equals ``z`` at level hover, sampled at
  ``sensors.sonar_rate`` and held (mean age half its period), then the low-pass
  ``1 / (estimator.alt_tau s + 1)``; the 400 Hz hold of the command adds half a control period.
  All delays are lumped, ``D = delay.input + T/2 + 1/(2 sonar_rate)``, as one Pade approximant of
  order 4.
* PID (derivative on the estimate, ``measured_rate = 0``; constant reference):
  ``u = -(kp + ki/s) z_hat - kd s / (tau_d s + 1) z_hat``.

Then ``z / d = P A / (1 + P A C E)`` with ``P = 1/(m s^2 + kt s)``, ``A`` the rotors with the delay,
``C`` the PID and ``E`` the estimate's low-pass.
"""

from __future__ import annotations

from typing import NamedTuple

import control
import numpy as np

from mfsmc_jax.params import Params, PIDAxis

CONTROL_RATE = 400.0  # Hz, SimConfig().control_rate
PADE_ORDER = 4


class Loop(NamedTuple):
    disturbance: control.TransferFunction  # z [m] over the force d [N] added to the command
    loop: control.TransferFunction  # L = P A C E, cut at the PID's output


def altitude_loop(
    params: Params, axis: PIDAxis, mass_scale: float = 1.0, rotor_tau: float | None = None
) -> Loop:
    """The altitude loop of ``params`` with the gains ``axis``, true mass ``mass_scale`` times
    ``plant.mass`` and the rotor lag ``rotor_tau`` [s] (default ``actuator.tau``, the plant's)."""
    p = params
    m = p.plant.mass * mass_scale
    tau = p.actuator.tau if rotor_tau is None else rotor_tau
    T = 1.0 / CONTROL_RATE
    delay = p.delay.input + T / 2.0 + 0.5 / p.sensors.sonar_rate
    s = control.tf("s")
    num, den = control.pade(delay, PADE_ORDER)
    P = 1 / (m * s**2 + p.plant.kt * s)
    A = control.tf(num, den) / (tau * s + 1)
    E = 1 / (p.estimator.alt_tau * s + 1)
    C = axis.kp + axis.ki / s + axis.kd * s / (axis.tau_d * s + 1)
    L = control.minreal(P * A * C * E, verbose=False)
    return Loop(control.feedback(P * A, C * E), L)


class StepErrors(NamedTuple):
    peak: float  # m, max |z| over [0, horizon]
    late: float  # m, max |z| over [after, horizon]
    final: float  # m, z at the horizon (signed)


def hover_thrust_step(
    params: Params,
    axis: PIDAxis,
    mass_scale: float,
    after: float = 5.0,
    horizon: float = 10.0,
    rotor_tau: float | None = None,
) -> StepErrors:
    """The altitude error [m] after a hover-thrust mismatch (true mass ``mass_scale`` times the
    nominal ``model.mass``, which ``plant.mass`` equals by default)."""
    m = params.plant.mass * mass_scale
    d = (params.model.mass - m) * params.model.g
    t = np.arange(0.0, horizon + 1e-9, 0.005)
    loop = altitude_loop(params, axis, mass_scale, rotor_tau)
    z = d * np.asarray(control.step_response(control.ss(loop.disturbance), T=t).outputs).ravel()
    return StepErrors(float(np.max(np.abs(z))), float(np.max(np.abs(z[t >= after - 1e-9]))), float(z[-1]))


def margins(params: Params, axis: PIDAxis, mass_scale: float = 1.0, rotor_tau: float | None = None):
    """(phase margin [deg], gain margin [dB], crossover [rad/s], delay margin [s]) of the loop."""
    L = altitude_loop(params, axis, mass_scale, rotor_tau).loop
    gm, pm, _, wc = control.margin(L)
    return float(pm), float(20.0 * np.log10(gm)), float(wc), float(np.radians(pm) / wc)
