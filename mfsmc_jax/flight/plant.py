"""Quadrotor plant: rigid body (paper Eqs. 15-16), drag, X mixing, rotor saturation and lag,
exact input transport delay, fixed-step RK4 with exact rotor lag.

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

(the paper leaves these signs open; docs/model.md §1; this is the geometric choice for x forward.)

The paper's angular equations use Euler rates as body rates (its refs [5, 23]); they are
implemented literally (``SimConfig.kinematics = "euler_rates"``, the default). The A_z drag term
is used where the paper misprints A_y (docs/model.md §1). No ground contact is modelled: a falling
vehicle simply leaves the altitude bound and the flight is flagged as diverged.

The exact rigid body (``kinematics = "rigid_body"``, docs/model.md §1.1). The state stays the ZYX
angles ``eta = (phi, theta, psi)`` and their rates ``eta'``; the body angular velocity is
``w = (p, q, r) = W(phi, theta) eta'`` with::

    p = phid - sin(theta) psid
    q = cos(phi) thetad + sin(phi) cos(theta) psid
    r = -sin(phi) thetad + cos(phi) cos(theta) psid

Euler's equations ``I w' = M - w x I w - drag(w)`` (``M = (U2, U3, U4)``, body axes; drag on the
body rates) give ``w'``, and the angles' accelerations are ``eta'' = W^-1 (w' - W' eta')``, the
exact kinematics differentiated (:func:`rigid_body_angular`). ``W`` is singular at
``|theta| = pi/2``; the divergence check ends a flight at ``metrics.tilt_limit`` (1.2 rad) first,
and a ``cos theta`` smaller than ``COS_FLOOR`` in size is replaced by it, so a stage past the
limit stays finite (its Euler rates then exceed ``metrics.rate_limit``: diverged). The translational equations are the
same in both models (they were exact already).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax.numpy as jnp

from mfsmc_jax.params import KINEMATICS, QuadParams

# Smallest |cos theta| the rigid body divides by (module docstring): far past any tilt a flight
# survives (1e-4 is theta = pi/2 - 1e-4), there only to keep a diverging stage finite.
COS_FLOOR = 1e-4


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


def rotors(s: PlantState) -> Rotors:
    """The actual rotor thrusts of a plant state."""
    return Rotors(s.T1, s.T2, s.T3, s.T4)


class Trig(NamedTuple):
    """Sines and cosines of the Euler angles."""

    sphi: jnp.ndarray
    cphi: jnp.ndarray
    sth: jnp.ndarray
    cth: jnp.ndarray
    spsi: jnp.ndarray
    cpsi: jnp.ndarray


def trig(s: PlantState) -> Trig:
    return Trig(
        jnp.sin(s.phi),
        jnp.cos(s.phi),
        jnp.sin(s.theta),
        jnp.cos(s.theta),
        jnp.sin(s.psi),
        jnp.cos(s.psi),
    )


def rotate_trig(tr: Trig, dphi, dtheta, dpsi) -> Trig:
    """Sines and cosines of the angles shifted by small increments, by the addition theorems.

    The increments inside one RK4 step are ``|d| <= h |rate|``; with the rate bound of the
    divergence check (``metrics.rate_limit``) and h = 2.5 ms, ``|d| < 0.13`` and the truncated
    series (errors ``d^6/720`` and ``d^7/5040``) are exact to float32 round-off. It saves three
    of the four sine/cosine evaluations of every RK4 step.
    """

    def shift(s0, c0, d):
        d2 = d * d
        cd = 1.0 - d2 * (0.5 - d2 * (1.0 / 24.0))
        sd = d * (1.0 - d2 * (1.0 / 6.0 - d2 * (1.0 / 120.0)))
        return s0 * cd + c0 * sd, c0 * cd - s0 * sd

    sphi, cphi = shift(tr.sphi, tr.cphi, dphi)
    sth, cth = shift(tr.sth, tr.cth, dtheta)
    spsi, cpsi = shift(tr.spsi, tr.cpsi, dpsi)
    return Trig(sphi, cphi, sth, cth, spsi, cpsi)


def check_kinematics(kinematics: str) -> None:
    """Refuse an unknown ``SimConfig.kinematics`` (a static choice: at trace time)."""
    if kinematics not in KINEMATICS:
        raise ValueError(f"kinematics {kinematics!r}: unknown; allowed: {', '.join(KINEMATICS)}")


def body_rates(s: PlantState, tr: Trig):
    """Body angular velocity ``(p, q, r)`` [rad/s] of the exact ZYX kinematics, ``w = W eta'``
    (module docstring)."""
    wy = tr.sphi * tr.cth * s.psid
    wz = tr.cphi * tr.cth * s.psid
    return s.phid - tr.sth * s.psid, tr.cphi * s.thetad + wy, wz - tr.sphi * s.thetad


def rigid_body_angular(s: PlantState, U: Inputs, p: QuadParams, tr: Trig):
    """(phidd, thetadd, psidd) of the exact rigid body for moments ``U2..U4`` [N m].

    ``w' = I^-1 (M - w x I w - D(w))`` with ``w = W eta'`` (:func:`body_rates`) and the drag
    moments ``D = kr w |w| + kr_lin (p, q, 0)`` on the body rates; then
    ``eta'' = W^-1 (w' - W' eta')``, which with the identities ``cos(phi) q - sin(phi) r = thetad``
    and ``cos(phi) r + sin(phi) q = cos(theta) psid`` is::

        psidd   = (sin(phi) q' + cos(phi) r' + (phid + sin(theta) psid) thetad) / cos(theta)
        thetadd = cos(phi) q' - sin(phi) r' - cos(theta) phid psid
        phidd   = p' + cos(theta) thetad psid + sin(theta) psidd

    At zero angles ``W = 1`` and the extra terms are second order: the paper's Eq. 16 to first
    order.
    """
    Ix, Iy, Iz = true_inertia(p)
    sphi, cphi, sth, cth = tr.sphi, tr.cphi, tr.sth, tr.cth
    wp, wq, wr = body_rates(s, tr)
    pd = (U.U2 + (Iy - Iz) * wq * wr - p.kr * wp * jnp.abs(wp) - p.kr_lin * wp) / Ix
    qd = (U.U3 + (Iz - Ix) * wp * wr - p.kr * wq * jnp.abs(wq) - p.kr_lin * wq) / Iy
    rd = (U.U4 + (Ix - Iy) * wp * wq - p.kr * wr * jnp.abs(wr)) / Iz
    phid, thetad, psid = s.phid, s.thetad, s.psid
    cth_safe = jnp.where(jnp.abs(cth) < COS_FLOOR, COS_FLOOR, cth)
    psidd = (sphi * qd + cphi * rd + (phid + sth * psid) * thetad) / cth_safe
    thetadd = cphi * qd - sphi * rd - cth * phid * psid
    return pd + cth * thetad * psid + sth * psidd, thetadd, psidd


def accelerations(
    s: PlantState, T: Rotors, p: QuadParams, tr: Trig | None = None, kinematics: str = "euler_rates"
):
    """(xdd, ydd, zdd, phidd, thetadd, psidd) of Eqs. 15-16 with drag, for rotor thrusts ``T``.

    Drag (docs/model.md §1): translational ``kt v / m`` plus ``kt_axial (b3 . v) b3 / m`` along
    the body z axis ``b3`` (the thrust direction); rotational ``kr w |w|`` on every axis plus the
    linear ``kr_lin w`` on roll and pitch.

    ``tr``: the sines and cosines of ``s``'s angles, when the caller has them. ``kinematics``
    (static): ``"euler_rates"``, the paper's Eq. 16 (Euler rates for body rates, rotational drag
    on the Euler rates), or ``"rigid_body"``, the exact rigid body (:func:`rigid_body_angular`).
    """
    check_kinematics(kinematics)
    U = mix(T, p)
    m = true_mass(p)
    Ix, Iy, Iz = true_inertia(p)
    sphi, cphi, sth, cth, spsi, cpsi = trig(s) if tr is None else tr
    f = U.U1 / m
    drag = p.kt / m
    bx, by, bz = sphi * spsi + cphi * sth * cpsi, -sphi * cpsi + cphi * sth * spsi, cphi * cth
    # Body-frame drag R diag(kt, kt, kt + kt_axial) R^T v = kt v + kt_axial (b3 . v) b3; with
    # kt_axial = 0 (the default) the extra term is exactly zero: the isotropic earth-frame form.
    axial = p.kt_axial / m * (bx * s.xd + by * s.yd + bz * s.zd)
    xdd = f * bx - drag * s.xd - axial * bx
    ydd = f * by - drag * s.yd - axial * by
    zdd = f * bz - p.g - drag * s.zd - axial * bz
    if kinematics == "rigid_body":
        tr = Trig(sphi, cphi, sth, cth, spsi, cpsi)
        return (xdd, ydd, zdd, *rigid_body_angular(s, U, p, tr))
    rot_x = p.kr * s.phid * jnp.abs(s.phid) + p.kr_lin * s.phid
    rot_y = p.kr * s.thetad * jnp.abs(s.thetad) + p.kr_lin * s.thetad
    phidd = (U.U2 + (Iy - Iz) * s.thetad * s.psid - rot_x) / Ix
    thetadd = (U.U3 + (Iz - Ix) * s.phid * s.psid - rot_y) / Iy
    psidd = (U.U4 + (Ix - Iy) * s.phid * s.thetad - p.kr * s.psid * jnp.abs(s.psid)) / Iz
    return xdd, ydd, zdd, phidd, thetadd, psidd


def rigid_body_accelerations(
    s: PlantState, p: QuadParams, tr: Trig | None = None, kinematics: str = "euler_rates"
):
    """Accelerations of :func:`accelerations` with the state's own rotor thrusts."""
    return accelerations(s, rotors(s), p, tr, kinematics)


def rotor_response(T0: Rotors, before: Rotors, after: Rotors, switch, t, tau) -> Rotors:
    """Exact rotor thrusts ``t`` seconds into a control period (first-order lag, Sec. 4.2).

    The command is ``before`` until ``switch`` and ``after`` from then on, so
    ``T(t) = b + (T0 - b) e^{-t/tau}`` up to the switch and
    ``T(t) = a + (T(switch) - a) e^{-(t - switch)/tau}`` after it.
    """
    e_before = jnp.exp(-jnp.minimum(t, switch) / tau)
    e_after = jnp.exp(-jnp.maximum(t - switch, 0.0) / tau)
    return Rotors(*(a + (b + (x - b) * e_before - a) * e_after for x, b, a in zip(T0, before, after)))


def _rigid_derivative(
    s: PlantState, T: Rotors, p: QuadParams, tr: Trig, acc=None, kinematics: str = "euler_rates"
) -> tuple:
    xdd, ydd, zdd, phidd, thetadd, psidd = accelerations(s, T, p, tr, kinematics) if acc is None else acc
    return (s.xd, s.yd, s.zd, s.phid, s.thetad, s.psid, xdd, ydd, zdd, phidd, thetadd, psidd)


def _with_rigid(s: PlantState, rigid) -> PlantState:
    return PlantState._make((*rigid, s.T1, s.T2, s.T3, s.T4))


def advance_control_period(
    s: PlantState,
    cmd_before: Rotors,
    cmd_after: Rotors,
    switch,
    dt: float,
    substeps: int,
    p,
    act,
    acc0=None,
    trig0: Trig | None = None,
    kinematics: str = "euler_rates",
) -> PlantState:
    """Advance the plant over one control period ``[t_k, t_k + dt)``.

    The actuator sees ``cmd_before`` on ``[t_k, t_k + switch)`` and ``cmd_after`` after it (the
    delayed command switching inside the period). Rotor thrusts follow their first-order lag
    exactly (:func:`rotor_response`); the 12 rigid-body states take ``substeps`` classical RK4
    steps, each stage seeing the exact thrusts of its time (stage angles' sines and cosines by
    :func:`rotate_trig`). ``acc0`` and ``trig0``: the accelerations at ``t_k`` and the sines and
    cosines of ``s``'s angles, when the caller has them already (the accelerometer needs them too).
    ``kinematics`` (static): the attitude dynamics (:func:`accelerations`).

    Accuracy: fourth order where the thrust is smooth; the step that contains the switch sees a
    kink in the thrust (its slope jumps by ``(a - b)/tau``) and makes a local error of order
    ``h^2 |a - b| / tau`` in the velocities (``h^3`` in the positions), so the global error is
    second order with a small constant.
    ``tests/test_plant.py`` measures both and the error at 400 Hz.
    """
    h = dt / substeps
    T0 = rotors(s)
    rigid = tuple(s[:12])

    def stage(base: Trig, y0, k, c, T):
        y = [x + c * h * d for x, d in zip(y0, k)]
        tr = rotate_trig(base, y[3] - y0[3], y[4] - y0[4], y[5] - y0[5])
        return _rigid_derivative(_with_rigid(s, y), T, p, tr, kinematics=kinematics)

    for j in range(substeps):
        t0 = j * h
        state = _with_rigid(s, rigid)
        base = trig0 if j == 0 and trig0 is not None else trig(state)
        T_mid = rotor_response(T0, cmd_before, cmd_after, switch, t0 + 0.5 * h, act.tau)
        T_end = rotor_response(T0, cmd_before, cmd_after, switch, t0 + h, act.tau)
        T_start = T0 if j == 0 else rotor_response(T0, cmd_before, cmd_after, switch, t0, act.tau)
        k1 = _rigid_derivative(state, T_start, p, base, acc0 if j == 0 else None, kinematics)
        k2 = stage(base, rigid, k1, 0.5, T_mid)
        k3 = stage(base, rigid, k2, 0.5, T_mid)
        k4 = stage(base, rigid, k3, 1.0, T_end)
        rigid = tuple(
            x + (h / 6.0) * (a + 2.0 * b + 2.0 * c + d) for x, a, b, c, d in zip(rigid, k1, k2, k3, k4)
        )
    T1 = rotor_response(T0, cmd_before, cmd_after, switch, dt, act.tau)
    return PlantState._make((*rigid, *T1))


# --------------------------------------------------------------------------------------------
# Transport delay


class DelayLine(NamedTuple):
    """The last ``n`` commands in a ring buffer: row ``head`` holds the newest command.

    ``buf[(head - j) mod n]`` was issued j periods ago. A command is any NamedTuple of scalars:
    rotor thrusts here, (U1..U4) in the controllers' actuator models. Pushing writes one row at
    an index that is the same for every flight of a batch (``head`` advances with the tick), and
    reading gathers two rows, so a tick costs the same whatever ``n`` (``SimConfig.max_delay``).
    """

    buf: jnp.ndarray  # (n, width)
    head: jnp.ndarray  # int32 scalar: row of the newest command


def delay_init(cmd0, n: int) -> DelayLine:
    """A delay line that has held ``cmd0`` forever (the trim command before the flight)."""
    row = jnp.stack([jnp.asarray(c) for c in cmd0])
    return DelayLine(jnp.broadcast_to(row, (n,) + row.shape), jnp.zeros((), jnp.int32))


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
    ``m`` is a traced per-flight float (whole periods, ``0 <= m <= n - 2``).
    """
    n = line.buf.shape[0]
    head = (line.head + 1) % n
    buf = line.buf.at[head].set(jnp.stack([jnp.asarray(c, line.buf.dtype) for c in cmd]))
    j = jnp.clip(m, 0, n - 2).astype(jnp.int32)
    after = buf[(head - j) % n]
    before = buf[(head - j - 1) % n]
    kind = type(cmd)
    return kind(*before), kind(*after), DelayLine(buf, head)


def delay_ordered(line: DelayLine) -> jnp.ndarray:
    """The buffer newest first, ``(n, width)``: row j was issued j periods ago."""
    n = line.buf.shape[0]
    return line.buf[(line.head - jnp.arange(n)) % n]
