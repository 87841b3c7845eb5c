"""Quadrotor plant: rigid body (paper Eqs. 15-16), drag, X mixing, rotor saturation and lag,
exact input transport delay, fixed-step RK4.

Frames and signs. Earth frame: x forward, y left, z up; Euler angles ZYX (yaw psi, pitch theta,
roll phi), ``R = Rz(psi) Ry(theta) Rx(phi)`` maps body to earth. With these, Eq. 15 says that a
positive pitch theta tilts the thrust toward +x (nose down) and a positive roll phi tilts it
toward -y (right side down). Body rotor positions (X configuration, ``a = L / sqrt 2``):
front-left (+a, +a) CW, front-right (+a, -a) CCW, rear-right (-a, -a) CW, rear-left (-a, +a) CCW
(seen from above). The moment of thrust ``T_i e_z`` at ``r_i`` is ``r_i x T_i e_z``, and a rotor
spinning clockwise drives the body counter-clockwise (+z), so::

    U1 = T1 + T2 + T3 + T4
    U2 = a ( T1 - T2 - T3 + T4)      roll moment: left rotors up -> +phi
    U3 = a (-T1 - T2 + T3 + T4)      pitch moment: rear rotors up -> +theta (nose down)
    U4 = k ( T1 - T2 + T3 - T4)      yaw moment, k = Ct / Cf

(REFERENCE.md leaves these signs to be chosen; this is the geometric choice for x forward.)

The paper's angular equations use Euler rates as body rates (its refs [5, 23]); they are
implemented literally. The A_z drag term is used where the paper misprints A_y (REFERENCE 1).
No ground contact is modelled: a falling vehicle simply leaves the altitude bound and the flight
is flagged as diverged.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax.numpy as jnp

from mfsmc_jax.params import ActuatorParams, QuadParams


class PlantState(NamedTuple):
    """True state: position [m], Euler angles [rad], their rates, and rotor thrusts T1..T4 [N]."""

    x: jnp.ndarray
    y: jnp.ndarray
    z: jnp.ndarray
    phi: jnp.ndarray
    theta: jnp.ndarray
    psi: jnp.ndarray
    xd: jnp.ndarray
    yd: jnp.ndarray
    zd: jnp.ndarray
    phid: jnp.ndarray
    thetad: jnp.ndarray
    psid: jnp.ndarray
    T1: jnp.ndarray
    T2: jnp.ndarray
    T3: jnp.ndarray
    T4: jnp.ndarray


class Inputs(NamedTuple):
    """Generalised inputs: thrust U1 [N] and roll, pitch, yaw moments U2..U4 [N m]."""

    U1: jnp.ndarray
    U2: jnp.ndarray
    U3: jnp.ndarray
    U4: jnp.ndarray


class Rotors(NamedTuple):
    """Per-rotor thrusts (commands or actual) [N]: front-left, front-right, rear-right, rear-left."""

    T1: jnp.ndarray
    T2: jnp.ndarray
    T3: jnp.ndarray
    T4: jnp.ndarray


def true_mass(p: QuadParams):
    return p.mass * p.mass_scale


def true_inertia(p: QuadParams):
    s = p.inertia_scale
    return p.Ix * s, p.Iy * s, p.Iz * s


def hover_thrust(p: QuadParams):
    """Total thrust that holds the true plant in level hover, ``m g`` [N]."""
    return true_mass(p) * p.g


def mix(T: Rotors, p: QuadParams) -> Inputs:
    """Rotor thrusts -> (U1, U2, U3, U4), X configuration (module docstring)."""
    a = p.arm / math.sqrt(2.0)
    k = p.ct / p.cf
    return Inputs(
        T.T1 + T.T2 + T.T3 + T.T4,
        a * (T.T1 - T.T2 - T.T3 + T.T4),
        a * (-T.T1 - T.T2 + T.T3 + T.T4),
        k * (T.T1 - T.T2 + T.T3 - T.T4),
    )


def unmix(U: Inputs, p: QuadParams) -> Rotors:
    """Inverse of :func:`mix` (the sign patterns are orthogonal, so it is a scaled transpose)."""
    a = p.arm / math.sqrt(2.0)
    k = p.ct / p.cf
    u1, u2, u3, u4 = U.U1 / 4.0, U.U2 / (4.0 * a), U.U3 / (4.0 * a), U.U4 / (4.0 * k)
    return Rotors(u1 + u2 - u3 + u4, u1 - u2 - u3 - u4, u1 - u2 + u3 + u4, u1 + u2 + u3 - u4)


def saturate(T: Rotors, p: QuadParams) -> tuple[Rotors, jnp.ndarray]:
    """Clip each rotor command to ``[0, t_max]``; also return whether any rotor was clipped."""
    clipped = Rotors(*(jnp.clip(t, 0.0, p.t_max) for t in T))
    hit = jnp.zeros((), bool)
    for t in T:
        hit = hit | (t < 0.0) | (t > p.t_max)
    return clipped, hit


def rigid_body_accelerations(s: PlantState, p: QuadParams):
    """(xdd, ydd, zdd, phidd, thetadd, psidd) of Eqs. 15-16 with drag, from the rotor thrusts."""
    U = mix(Rotors(s.T1, s.T2, s.T3, s.T4), p)
    m = true_mass(p)
    Ix, Iy, Iz = true_inertia(p)
    sphi, cphi = jnp.sin(s.phi), jnp.cos(s.phi)
    sth, cth = jnp.sin(s.theta), jnp.cos(s.theta)
    spsi, cpsi = jnp.sin(s.psi), jnp.cos(s.psi)
    f = U.U1 / m
    drag = p.kt / m
    xdd = f * (sphi * spsi + cphi * sth * cpsi) - drag * s.xd
    ydd = f * (-sphi * cpsi + cphi * sth * spsi) - drag * s.yd
    zdd = f * (cphi * cth) - p.g - drag * s.zd
    phidd = (U.U2 + (Iy - Iz) * s.thetad * s.psid - p.kr * s.phid * jnp.abs(s.phid)) / Ix
    thetadd = (U.U3 + (Iz - Ix) * s.phid * s.psid - p.kr * s.thetad * jnp.abs(s.thetad)) / Iy
    psidd = (U.U4 + (Ix - Iy) * s.phid * s.thetad - p.kr * s.psid * jnp.abs(s.psid)) / Iz
    return xdd, ydd, zdd, phidd, thetadd, psidd


def derivative(s: PlantState, cmd: Rotors, p: QuadParams, act: ActuatorParams) -> PlantState:
    """Time derivative of the full plant state for a constant rotor command ``cmd``."""
    xdd, ydd, zdd, phidd, thetadd, psidd = rigid_body_accelerations(s, p)
    inv = 1.0 / act.tau
    return PlantState(
        s.xd, s.yd, s.zd, s.phid, s.thetad, s.psid,
        xdd, ydd, zdd, phidd, thetadd, psidd,
        (cmd.T1 - s.T1) * inv, (cmd.T2 - s.T2) * inv,
        (cmd.T3 - s.T3) * inv, (cmd.T4 - s.T4) * inv,
    )  # fmt: skip


def _axpy(a, x: PlantState, y: PlantState) -> PlantState:
    return PlantState(*(yi + a * xi for xi, yi in zip(x, y)))


def rk4_step(s: PlantState, cmd: Rotors, h, p: QuadParams, act: ActuatorParams) -> PlantState:
    """One classical RK4 step of length ``h`` [s] with the rotor command held constant."""
    k1 = derivative(s, cmd, p, act)
    k2 = derivative(_axpy(0.5 * h, k1, s), cmd, p, act)
    k3 = derivative(_axpy(0.5 * h, k2, s), cmd, p, act)
    k4 = derivative(_axpy(h, k3, s), cmd, p, act)
    return PlantState(
        *(
            si + (h / 6.0) * (a + 2.0 * b + 2.0 * c + d)
            for si, a, b, c, d in zip(s, k1, k2, k3, k4)
        )
    )


def integrate(s: PlantState, cmd: Rotors, duration, substeps: int, p, act) -> PlantState:
    """``substeps`` RK4 steps over ``duration`` [s] (a traced float; zero is the identity)."""
    h = duration / substeps
    for _ in range(substeps):
        s = rk4_step(s, cmd, h, p, act)
    return s


def advance_control_period(
    s: PlantState, cmd_before: Rotors, cmd_after: Rotors, switch, dt: float, substeps: int, p, act
) -> PlantState:
    """Advance one control period ``[t_k, t_k + dt)`` with the delayed command switching inside it.

    The actuator sees ``cmd_before`` on ``[t_k, t_k + switch)`` and ``cmd_after`` on
    ``[t_k + switch, t_k + dt)``; integrating the two pieces separately keeps the input constant
    within every RK4 step, so the scheme stays fourth order for any fractional delay.
    """
    s = integrate(s, cmd_before, switch, substeps, p, act)
    return integrate(s, cmd_after, dt - switch, substeps, p, act)


# --------------------------------------------------------------------------------------------
# Transport delay


class DelayLine(NamedTuple):
    """Last ``n`` commands, newest first: ``cmds[j]`` was issued j periods ago.

    A command is any NamedTuple of scalars: rotor thrusts here, (U1..U4) in the controllers'
    actuator models.
    """

    cmds: tuple


def delay_init(cmd0, n: int) -> DelayLine:
    """A delay line that has held ``cmd0`` forever (the trim command before the flight)."""
    return DelayLine(tuple(cmd0 for _ in range(n)))


def delay_split(delay, dt: float):
    """Whole periods ``m = floor(d / dt)`` and the switch instant ``(d/dt - m) dt`` inside a period."""
    ratio = delay / dt
    m = jnp.floor(ratio + 1e-6)
    frac = jnp.clip(ratio - m, 0.0, 1.0)
    return m, frac * dt


def delay_push_read(line: DelayLine, cmd, m):
    """Push the newest command and read the two that straddle the delay.

    With the command ``u_k`` issued at ``t_k`` and held for one period, the actuator input at
    ``t`` is ``u(t - d)``. For ``d = (m + f) dt`` that is ``u_{k-m-1}`` on ``[t_k, t_k + f dt)``
    and ``u_{k-m}`` on ``[t_k + f dt, t_{k+1})``. Returns ``(u_{k-m-1}, u_{k-m}, new line)``.
    ``m`` is a traced per-flight float, so the read is a one-hot weighted sum (no gather).
    """
    cmds = (cmd,) + line.cmds[:-1]
    width = len(cmd)
    dtype = jnp.result_type(cmd[0])
    after = [jnp.zeros_like(cmd[0]) for _ in range(width)]
    before = [jnp.zeros_like(cmd[0]) for _ in range(width)]
    for j in range(len(cmds)):
        w_after = (m == j).astype(dtype)
        w_before = (m == j - 1).astype(dtype)
        for i in range(width):
            after[i] = after[i] + w_after * cmds[j][i]
            before[i] = before[i] + w_before * cmds[j][i]
    kind = type(cmd)
    return kind(*before), kind(*after), DelayLine(cmds)
