"""How the PID's gains are designed: on the loop the controller actually closes.

Two designs, selected by name (:data:`DESIGNS`; in a scenario ``pid.design = "NAME"``):

* ``loop_shaped`` (the default gains, :data:`mfsmc_jax.params.DEFAULT_PID`): each channel modelled
  *as the controller sees it* (``docs/model.md`` §1-5), from the controllers' nominal model
  (:class:`~mfsmc_jax.params.ModelParams`) plus the estimator and sensor settings, and the three
  gains chosen for the fastest loop that meets stated frequency-domain targets (below). Its
  structure: the derivative's set-point weight is 1 (``PIDAxis.rate_weight``: the error is
  differentiated, with the reference's analytic rate, as the sliding laws read it), and the
  derivative is the filtered difference of the estimate (``PIDAxis.measured_rate = 0``).

  Why not the gyro for the attitude derivatives (``measured_rate = 1``, the rate the sliding
  laws read), measured on this design model: the complementary-filter estimate leads the true
  roll by about 14 deg near the 4 rad/s crossover, so the same gains on the gyro lose that lead
  (phase margin 45.0 -> 30.3 deg) and gain a lightly damped 0.05 Hz mode (time constant 14 s);
  with the gyro no PID meets 45 deg and 6 dB with every mode faster than 7 s (the design search
  finds none at 5.5, 6 and 7 s; at 8 s: crossover 2.8 rad/s, slowest mode 6.6 s). The option is
  kept (``loop_shaped_design(measured_rate=...)``, a tunable weight); on the default flight the
  unmatched combination (default gains, gyro) has roll RMS 0.021 rad against 0.070, the
  matched 8 s design 0.038 (and pitch, yaw and final errors worse): fast tracking that the
  margin targets do not reward, which is what ``mfsmc-jax tune`` measures.
* ``pole_placement`` (the first release's default, kept so old results can be reproduced): four
  poles on ``b / (s^2 (tau s + 1))``, ignoring everything between the plant and the PID's input,
  and the derivative on the estimate only (``rate_weight = 0``); :func:`pole_placement_pid`.

NumPy only (no JAX, no python-control); the independent check is ``tests/test_pid_design.py``
against the python-control roll reference.

Channel model (units SI, angles rad, moments N m, thrust N)
-----------------------------------------------------------
Loop cut at the controller output ``u``;
``L(s) = [C_PI(s) E(s) + kd D_f(s) ((1 - w) E(s) + w R(s))] H(s) G(s) e^{-s d_eff}`` with:

* ``G(s) = b / ((tau s + 1) s (s + c_p))``: nominal input gain ``b = 1/m, 1/Ix, 1/Iy, 1/Iz``
  (``model.*``), the controllers' rotor lag ``tau = model.tau`` (0.3 s), the rigid body. The
  angular channels have ``c_p = 0`` (the quadratic rotational drag has zero slope at hover); the
  altitude has the linear translational drag ``c_p = kt / m`` (``plant.kt`` over ``model.mass``:
  the controllers' model has no drag value, so the designer is taken to have measured it).
* ``E(s)``, estimate over true value (docs/model.md §4):
  roll and pitch, complementary filter ``cf`` with the accelerometer angle lagging the true
  angle through the drag, ``phi_acc = c/(s + c) phi`` (``c = kt/m``), hence
  ``E = (cf s (s + c) + c) / ((s + c)(cf s + 1))``; yaw, the magnetometer measures psi, so
  ``E = 1``; altitude, the ultrasonic range through the low-pass ``E = 1/(alt_tau s + 1)``
  (range = altitude at level hover).
  **Structural limit:** ``E`` of roll and pitch has the zero pair ``cf s^2 + cf c s + c = 0``
  (``-0.29 +- 0.71j`` rad/s at the defaults, time constant ``2/c`` = 3.4 s). With the derivative
  on the estimate (``w = 0``) the whole controller acts through ``E``: as the loop gain grows two
  closed-loop poles go to these zeros, so such a PID cannot make the true roll settle faster than
  about ``2/c`` after the estimate has. The gyro path (``w = 1``) does not pass through ``E``.
* ``R(s)``, the measured rate over the true value: the gyro measures the rate, ``R = s``; the
  altitude's rate estimate differentiates the altitude estimate, ``R = s E``.
* The discrete PID of ``controllers/pid.py`` evaluated exactly at ``z = e^{j w T}``
  (``T = 1/control_rate``): ``C_PI = kp + ki T z^-1/(1 - z^-1)`` on the estimate, and the
  derivative ``kd`` through the filter ``(1 - z^-1)/((tau_d + T)(1 - alpha z^-1))`` on the
  estimate (weight ``1 - w``) or ``T/((tau_d + T)(1 - alpha z^-1))`` on the measured rate
  (weight ``w``), ``alpha = tau_d/(tau_d + T)``; ``D_f`` above stands for either. The set-point
  weight ``c`` is not in the loop.
* ``H(s) = (1 - e^{-sT})/(sT)``: the zero-order hold of the command.
* ``d_eff = model.delay + (T_s - T)/2``: the nominal transport delay plus the mean extra age of a
  sensor sample held at its own period ``T_s`` on the control ticks (200 Hz gyro/accelerometer/
  magnetometer: +1.25 ms; 25 Hz ultrasonic: +18.75 ms).

Neglected: aliasing and the linear-time-variation of the sensor holds (replaced by their mean
delay), the backward-Euler discretisation of the complementary filter and altitude low-pass,
noise, saturation and anti-windup (linear design), the gyro bias (a constant: it sets the
``-cf b`` offset but not the loop), the cross-couplings (second order at hover), the tilt term of
the range, and the model error between ``model`` and the plant (``model.tau`` 0.3 s against the
plant's 0.25 s: the test checks the targets on both).

Targets (defaults) and how they are checked
-------------------------------------------
* phase margin ``>= phase_margin`` [deg] (45) at every gain crossover, ``pi - |arg L|``;
* gain margins ``>= gain_margin_db`` [dB] (6) in both directions: at every phase crossover
  (``L`` real negative) with ``|L| < 1`` the loop gain may rise by the margin (upper), and at every
  one with ``|L| > 1`` (the low-frequency crossings of a PID on a double integrator) fall by it
  (lower);
* no slow closed-loop pole: every pole has a time constant ``-1/Re p <= max_time_constant`` [s]
  (5 s: above the 3.4 s of the estimator's zeros, far below the tens of seconds of today's
  design). Poles come from the continuous equivalent (``C`` with its exact derivative filter,
  ``s/(tau_d s + 1)`` on either path,
  ``H e^{-s d_eff}`` as the delay ``d_eff + T/2`` through a second-order Pade), the roots of
  ``den(L) + num(L)``; the closed loop must be stable.

"Fastest" means the largest gain crossover frequency ``w_c``. For a candidate ``w_c`` the PID is
written ``kp (1 + 1/(Ti s) + Td s)`` and ``(Td w_c, Ti w_c)`` scanned on a log grid, ``kp``
set by ``|L(j w_c)| = 1``; the largest ``w_c`` with a feasible candidate is found by a scan from
above and bisection, and among the feasible candidates there the one with the largest ``ki``
(best rejection of a constant disturbance) is kept. ``tau_d`` is a fixed input (0.01 s, as
``pole_placement``).

Altitude against a hover-thrust mismatch: :class:`HoverThrustCriteria` (what a designer
accepts), :func:`hover_thrust_errors` (the check on this model), :func:`hover_thrust_search` and
:data:`HOVER_THRUST_Z` (the best altitude PID within the margin targets; docs/model.md §5.2).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import Any, NamedTuple

import numpy as np

from mfsmc_jax.params import ModelParams, Params, PIDAxis, PIDParams, default_params

CHANNELS = ("z", "phi", "theta", "psi")
# The derivative's source (PIDAxis.measured_rate) of the loop-shaped design, per channel: the
# difference of the estimate everywhere (module docstring: why not the gyro).
MEASURED_RATE = {"z": 0.0, "phi": 0.0, "theta": 0.0, "psi": 0.0}


def pole_placement_pid(model: ModelParams = ModelParams(), tau_d: float = 0.01) -> PIDParams:
    """The first release's gains: pole placement on the controllers' nominal linear model.

    Each channel is modelled as ``b / (s^2 (tau s + 1))`` (double integrator behind the assumed
    first-order actuator, ``b = 1/m, 1/Ix, 1/Iy, 1/Iz``). With ``u = kp e + ki/s e + kd s e`` the
    closed loop has the characteristic polynomial ``tau s^4 + s^3 + b kd s^2 + b kp s + b ki``;
    its s^3 coefficient is fixed by the actuator, so the procedure puts all four poles at
    ``-a`` with ``a = 1/(4 tau)``, the fastest repeated-pole placement the actuator allows:
    ``kd = 6 a^2 tau / b``, ``kp = 4 a^3 tau / b``, ``ki = a^4 tau / b``. Delay, the estimator
    and the derivative filter are neglected, and the derivative acts on the estimate only
    (``rate_weight = 0``, ``measured_rate = 0``). On the loop with the estimator the roll and pitch phase margin is
    about 7 degrees and the slowest mode has a time constant of about 50 s
    (:func:`design_margins`).
    """
    a = 1.0 / (4.0 * model.tau)

    def axis(b: float) -> PIDAxis:
        t = model.tau
        return PIDAxis(
            kp=4 * a**3 * t / b,
            ki=a**4 * t / b,
            kd=6 * a**2 * t / b,
            tau_d=tau_d,
            rate_weight=0.0,
            measured_rate=0.0,
        )

    return PIDParams(
        z=axis(1.0 / model.mass),
        phi=axis(1.0 / model.Ix),
        theta=axis(1.0 / model.Iy),
        psi=axis(1.0 / model.Iz),
    )


class HoverThrustCriteria(NamedTuple):
    """What a designer accepts from the altitude loop against a hover-thrust mismatch (issue 22
    item 7), fixed before the check was run.

    The PID's altitude integrator starts at the nominal hover thrust ``model.mass g``; with the
    true mass ``(1 +- offset) model.mass`` the loop sees a thrust step of ``offset model.mass g``
    (0.63 N at 15%) at t = 0. Accepted when, for both signs, on a 1 m hover and on the paper's
    trajectory (noise off), with the design's margins kept (phase margin >= 45 deg, gain
    margins >= 6 dB both ways, no mode slower than 5 s: :func:`loop_shaped_design`'s targets):

    * ``|z - z_ref| <= peak`` over the whole flight;
    * ``|z - z_ref| <= late`` from ``after`` seconds on (on the trajectory, over its final
      window, 8.5-10 s, where the reference is constant again).

    The values, for a 0.43 kg quadrotor hovering at 1 m on 0.5 m altitude steps:

    * ``offset`` 0.15: a battery or hull change (the indoor hull adds about 9%) or a small
      payload; the mass studies draw the true mass in [0.85, 1.2] x nominal.
    * ``peak`` 0.25 m: half the trajectory's 0.5 m step (a larger excursion is a manoeuvre of
      its own) and it keeps a 1 m hover 0.75 m off the floor, out of ground effect.
    * ``late`` 0.05 m: 10% of the 0.5 m step, the usual settling band of a step response.
    * ``after`` 5 s: half the 10 s flight; the offset must be gone before the second altitude
      step (6.5 s) and the report's final window (8.5-10 s).

    Ranking, for the search when no PID meets them: the worst of the two normalised errors,
    ``J = max(peak_error / peak, late_error / late)`` over both signs (accepted: ``J <= 1``);
    the PID a designer would accept is the margin-respecting one with the smallest ``J``.
    """

    offset: float = 0.15  # fraction of the nominal mass
    peak: float = 0.25  # m
    late: float = 0.05  # m
    after: float = 5.0  # s


CRITERIA = HoverThrustCriteria()  # the criteria as fixed (docs/model.md §5.2)


class ChannelModel(NamedTuple):
    """One channel as the controller sees it (module docstring); SI units."""

    name: str
    b: float  # input gain: 1/kg (z) or 1/(kg m^2)
    tau: float  # s, the controllers' rotor lag
    drag: float  # 1/s, plant velocity drag rate c_p (z only)
    est_num: tuple[float, ...]  # E(s) numerator, highest power first
    est_den: tuple[float, ...]  # E(s) denominator
    rate_num: tuple[float, ...]  # R(s) / s numerator: the measured rate over the true rate
    rate_den: tuple[float, ...]  # R(s) / s denominator
    delay: float  # s, d_eff: nominal delay + mean sensor-hold age
    dt: float  # s, control period T


class Margins(NamedTuple):
    """Achieved margins of one channel's loop (angles in degrees, gains in dB)."""

    phase_margin: float  # deg, smallest over the gain crossovers
    crossover: float  # rad/s, the highest gain crossover
    gain_margin_db: float  # dB, upward (inf if no phase crossover with |L| < 1)
    gain_margin_low_db: float  # dB, downward (inf if no phase crossover with |L| > 1)
    slowest_time_constant: float  # s, max over the closed-loop poles of -1/Re p
    stable: bool  # every closed-loop pole in the open left half plane
    peak_sensitivity: float  # max |1/(1 + L)| (a diagnostic, no target)


class Design(NamedTuple):
    """Result of :func:`loop_shaped_design`: the gains and their margins per channel."""

    pid: PIDParams
    margins: dict[str, Margins]
    targets: dict[str, float]


def channel_models(params: Params | None = None, control_rate: float = 400.0) -> dict[str, ChannelModel]:
    """The four channel models (z, phi, theta, psi) from ``params`` (default ``default_params()``)."""
    p = default_params() if params is None else params
    m: ModelParams = p.model
    T = 1.0 / control_rate
    c = p.plant.kt / m.mass
    cf = p.estimator.cf_tau
    s = p.sensors

    def hold(rate: float) -> float:
        return max(1.0 / rate - T, 0.0) / 2.0

    if c > 0.0:
        tilt_num = (cf, cf * c, c)  # cf s (s + c) + c
        tilt_den = tuple(np.polymul([1.0, c], [cf, 1.0]))
    else:  # no drag: the accelerometer angle is 0, E = cf s / (cf s + 1)
        tilt_num, tilt_den = (cf, 0.0), (cf, 1.0)
    att_hold = hold(min(s.gyro_rate, s.acc_rate))
    alt = (1.0,), (p.estimator.alt_tau, 1.0)
    gyro = (1.0,), (1.0,)
    return {
        "z": ChannelModel("z", 1.0 / m.mass, m.tau, c, *alt, *alt, m.delay + hold(s.sonar_rate), T),
        "phi": ChannelModel("phi", 1.0 / m.Ix, m.tau, 0.0, tilt_num, tilt_den, *gyro, m.delay + att_hold, T),
        "theta": ChannelModel(
            "theta", 1.0 / m.Iy, m.tau, 0.0, tilt_num, tilt_den, *gyro, m.delay + att_hold, T
        ),
        "psi": ChannelModel(
            "psi",
            1.0 / m.Iz,
            m.tau,
            0.0,
            (1.0,),
            (1.0,),
            *gyro,
            m.delay + hold(min(s.gyro_rate, s.mag_rate)),
            T,
        ),
    }


# --------------------------------------------------------------------------------------------
# Frequency response and poles


def _plant_response(ch: ChannelModel, w: np.ndarray) -> np.ndarray:
    """``H G e^{-s d_eff}`` at ``s = j w`` (the path from the controller output to the true value)."""
    s = 1j * w
    hold = (1.0 - np.exp(-s * ch.dt)) / (s * ch.dt)
    G = ch.b / ((ch.tau * s + 1.0) * s * (s + ch.drag))
    return hold * G * np.exp(-s * ch.delay)


def _paths(ch: ChannelModel, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``E(jw)`` and ``R(jw) / (jw)`` (module docstring)."""
    s = 1j * w
    E = np.polyval(ch.est_num, s) / np.polyval(ch.est_den, s)
    R = np.polyval(ch.rate_num, s) / np.polyval(ch.rate_den, s)
    return E, R


def _pid_response(kp, ki, kd, tau_d: float, measured_rate, ch: ChannelModel, w: np.ndarray) -> np.ndarray:
    """The discrete PID from the true value to the output, at ``z = e^{j w T}``, the estimator's
    paths included (``[C_PI E + kd D_f ((1 - w) E + w R)]``); kp, ki, kd broadcast against ``w``."""
    dt = ch.dt
    zi = np.exp(-1j * w * dt)
    alpha = tau_d / (tau_d + dt)
    E, R = _paths(ch, w)
    lowpass = 1.0 / ((tau_d + dt) * (1.0 - alpha * zi))
    d_est = (1.0 - zi) * lowpass * E  # the difference of the estimate
    d_rate = dt * lowpass * 1j * w * R  # the measured rate, sampled
    pi = (kp + ki * dt * zi / (1.0 - zi)) * E
    return pi + kd * ((1.0 - measured_rate) * d_est + measured_rate * d_rate)


def loop_response(ch: ChannelModel, axis: PIDAxis, w) -> np.ndarray:
    """``L(j w)`` of the channel with the PID ``axis``, for real ``w`` [rad/s]."""
    w = np.asarray(w, float)
    pid = _pid_response(axis.kp, axis.ki, axis.kd, axis.tau_d, axis.measured_rate, ch, w)
    return pid * _plant_response(ch, w)


class _Polys(NamedTuple):
    """The continuous equivalent's pieces (polynomials, highest power first):
    ``L = ctrl / loop_den * b / g_den * pade_num / pade_den``."""

    ctrl: np.ndarray
    loop_den: np.ndarray
    g_den: np.ndarray  # (tau s + 1) s (s + c_p)
    pade_num: np.ndarray
    pade_den: np.ndarray

    def closed(self, b: float) -> np.ndarray:
        """``den(1 + L)``: the characteristic polynomial."""
        return np.polyadd(
            np.polymul(np.polymul(self.loop_den, self.g_den), self.pade_den),
            np.polymul(np.polymul(self.ctrl, [b]), self.pade_num),
        )


def _polys(ch: ChannelModel, axis: PIDAxis) -> _Polys:
    kp, ki, kd, td, wr = axis.kp, axis.ki, axis.kd, axis.tau_d, axis.measured_rate
    d = ch.delay + ch.dt / 2.0
    pade_num = np.array([d * d / 12.0, -d / 2.0, 1.0])
    pade_den = np.array([d * d / 12.0, d / 2.0, 1.0])
    # L = [n1/d1 E + n2/d1 R/s] b/g_den Pade, d1 = s (td s + 1)
    n1 = np.polyadd(np.polymul([kp, ki], [td, 1.0]), [(1.0 - wr) * kd, 0.0, 0.0])
    n2 = [wr * kd, 0.0, 0.0]
    d1 = [td, 1.0, 0.0]
    g_den = np.polymul(np.polymul([ch.tau, 1.0], [1.0, 0.0]), [1.0, ch.drag])
    ctrl = np.polyadd(
        np.polymul(np.polymul(n1, ch.est_num), ch.rate_den),
        np.polymul(np.polymul(n2, ch.rate_num), ch.est_den),
    )
    loop_den = np.polymul(np.polymul(d1, ch.est_den), ch.rate_den)
    return _Polys(ctrl, loop_den, g_den, pade_num, pade_den)


def closed_loop_poles(ch: ChannelModel, axis: PIDAxis) -> np.ndarray:
    """Closed-loop poles [1/s] of the continuous equivalent (module docstring)."""
    return np.roots(_polys(ch, axis).closed(ch.b))


def _reference_loop(ch: ChannelModel, axis: PIDAxis) -> tuple[np.ndarray, np.ndarray]:
    """``(num, den)``: the continuous equivalent's TRUE output over the reference, with the PID's
    set-point path ``kp + ki/s + kd c s`` (c = ``rate_weight``, the reference's analytic rate)
    against the loop of :func:`closed_loop_poles`: ``P H C_r / (1 + L)`` (polynomials, highest
    power first)."""
    q = _polys(ch, axis)
    kp, ki, kd, td = axis.kp, axis.ki, axis.kd, axis.tau_d
    setpoint = np.polymul([axis.rate_weight * kd, kp, ki], [td, 1.0])  # C_r s (td s + 1)
    num = np.polymul(
        np.polymul(np.polymul(setpoint, np.polymul(ch.est_den, ch.rate_den)), [ch.b]), q.pade_num
    )
    return num, q.closed(ch.b)


def reference_step(ch: ChannelModel, axis: PIDAxis, t, prefilter: bool = False) -> np.ndarray:
    """The TRUE output's response to a unit reference step at the times ``t`` [s], on the
    continuous equivalent (module docstring). ``prefilter``: the reference passes through the
    estimator's model first (``reference_filter = "estimator"``: ``E(s)`` for roll and pitch,
    identity for z and yaw)."""
    from scipy import signal

    num, den = _reference_loop(ch, axis)
    if prefilter and ch.name in ("phi", "theta"):
        num = np.polymul(num, ch.est_num)
        den = np.polymul(den, ch.est_den)
    return signal.step(signal.lti(num, den), T=np.asarray(t, float))[1]


def settling_time(
    ch: ChannelModel, axis: PIDAxis, band: float = 0.02, horizon: float = 60.0, prefilter: bool = False
) -> float:
    """The last time [s] the true output's unit-step response is outside ``1 +- band``
    (:func:`reference_step`, on ``[0, horizon]`` at 0.01 s; ``inf`` if still outside at the end
    or unstable)."""
    t = np.arange(0.0, horizon + 1e-9, 0.01)
    y = reference_step(ch, axis, t, prefilter)
    out = np.nonzero(~(np.abs(y - 1.0) <= band))[0]
    if out.size == 0:
        return 0.0
    return math.inf if out[-1] >= t.size - 1 else float(t[out[-1] + 1])


def thrust_step(ch: ChannelModel, axis: PIDAxis, t) -> np.ndarray:
    """The TRUE output's response [m per N] to a unit step added to the controller's output, the
    reference constant, at the times ``t`` [s], on the continuous equivalent:
    ``z / d = H G e^{-s d_eff} / (1 + L)``. A hover-thrust mismatch is such a step: the rotors
    start at the TRUE hover thrust (``closed_loop.initial_plant_state``) while the PID commands
    its integrator's start ``model.mass g``, so ``d = (model.mass - m) g`` passes the rotor lag.
    For a true mass ``m`` take ``ch`` with ``b = 1/m`` and ``drag = kt/m``
    (:func:`hover_thrust_errors`)."""
    from scipy import signal

    q = _polys(ch, axis)
    num = np.polymul(np.polymul([ch.b], q.loop_den), q.pade_num)
    return signal.step(signal.lti(num, q.closed(ch.b)), T=np.asarray(t, float))[1]


class HoverThrustErrors(NamedTuple):
    """The altitude error against :class:`HoverThrustCriteria`, per sign of the mismatch."""

    peak: tuple[float, float]  # m, max |z - z_ref| at true mass (1 - offset, 1 + offset) x nominal
    late: tuple[float, float]  # m, max |z - z_ref| from ``criteria.after`` to ``horizon``
    score: float  # J = max(peak / criteria.peak, late / criteria.late), worst sign
    accepted: bool  # J <= 1 (the margins are checked apart: :func:`margins`)


def hover_thrust_errors(
    params: Params | None = None,
    axis: PIDAxis | None = None,
    criteria: HoverThrustCriteria = CRITERIA,
    horizon: float = 10.0,
    control_rate: float = 400.0,
) -> HoverThrustErrors:
    """The altitude loop's hover-thrust step on the design model (:func:`thrust_step`): the
    controllers' nominal model with the true mass ``(1 -+ offset) model.mass`` in the rigid body
    (``b``, the drag rate), the thrust offset ``-+ offset model.mass g``; ``axis`` default
    ``params.pid.z``; over ``[0, horizon]`` s at 0.01 s."""
    p = default_params() if params is None else params
    g = p.pid.z if axis is None else axis
    ch = channel_models(p, control_rate)["z"]
    t = np.arange(0.0, horizon + 1e-9, 0.01)
    peak, late = [], []
    for sign in (-1.0, 1.0):
        m = p.model.mass * (1.0 + sign * criteria.offset)
        force = -sign * criteria.offset * p.model.mass * p.model.g  # N: (model.mass - m) g
        e = thrust_step(ch._replace(b=1.0 / m, drag=p.plant.kt / m), g, t) * force
        peak.append(float(np.max(np.abs(e))))
        late.append(float(np.max(np.abs(e[t >= criteria.after - 1e-9]))))
    score = max(max(peak) / criteria.peak, max(late) / criteria.late)
    return HoverThrustErrors((peak[0], peak[1]), (late[0], late[1]), score, bool(score <= 1.0))


_W = np.logspace(-3, math.log10(0.95 * math.pi * 400.0), 900)


class _Crossings(NamedTuple):
    pm: np.ndarray  # rad, smallest pi - |arg L| over the gain crossovers (nan: none)
    wc: np.ndarray  # rad/s, highest gain crossover (nan: none)
    gm_up: np.ndarray  # dB, smallest upward gain margin (inf: none)
    gm_low: np.ndarray  # dB, smallest downward gain margin (inf: none)


def _crossings(L: np.ndarray, w: np.ndarray) -> _Crossings:
    """Margins along the last axis of ``L`` (rows: candidates), every crossing refined by linear
    interpolation between grid points (in L, and in log w for the frequency)."""
    L = np.atleast_2d(L)
    m = np.log(np.abs(L))
    a, b = L[:, :-1], L[:, 1:]
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        gc = np.sign(m[:, 1:]) != np.sign(m[:, :-1])
        f = m[:, :-1] / (m[:, :-1] - m[:, 1:])
        pm = np.where(gc, np.pi - np.abs(np.angle(a + f * (b - a))), np.inf)
        wgrid = w[:-1] * (w[1:] / w[:-1]) ** f
        wc = np.where(gc, wgrid, -np.inf).max(axis=1)
        ai, bi = np.imag(a), np.imag(b)
        pc = (np.sign(ai) != np.sign(bi)) & (np.real(a) < 0) & (np.real(b) < 0)
        g = np.abs(np.real(a + (ai / (ai - bi)) * (b - a)))
        db = 20.0 * np.log10(g)
    gm_up = np.where(pc & (g < 1.0), -db, np.inf).min(axis=1)
    gm_low = np.where(pc & (g > 1.0), db, np.inf).min(axis=1)
    pm_min = pm.min(axis=1)
    none = ~gc.any(axis=1)
    return _Crossings(np.where(none, np.nan, pm_min), np.where(none, np.nan, wc), gm_up, gm_low)


def _grid(ch: ChannelModel) -> np.ndarray:
    return _W[_W < 0.95 * math.pi / ch.dt]


def margins(ch: ChannelModel, axis: PIDAxis) -> Margins:
    """Phase and gain margins, slowest pole and stability of one channel with gains ``axis``."""
    w = _grid(ch)
    L = loop_response(ch, axis, w)
    c = _crossings(L, w)
    re = np.real(closed_loop_poles(ch, axis))
    stable = bool(np.all(re < 0))
    return Margins(
        phase_margin=float(np.degrees(c.pm[0])),
        crossover=float(c.wc[0]),
        gain_margin_db=float(c.gm_up[0]),
        gain_margin_low_db=float(c.gm_low[0]),
        slowest_time_constant=float(np.max(-1.0 / re)) if stable else math.inf,
        stable=stable,
        peak_sensitivity=float(np.max(np.abs(1.0 / (1.0 + L)))),
    )


def design_margins(params: Params | None = None, pid: PIDParams | None = None, control_rate: float = 400.0):
    """Margins per channel of ``pid`` (default: ``params.pid``) on :func:`channel_models`."""
    p = default_params() if params is None else params
    g = p.pid if pid is None else pid
    models = channel_models(p, control_rate)
    return {name: margins(models[name], getattr(g, name)) for name in CHANNELS}


# --------------------------------------------------------------------------------------------
# The design


_TD = np.logspace(-1.5, 1.5, 25)  # Td * w_c
_TI = np.logspace(-0.3, 2.0, 18)  # Ti * w_c


def _feasible(ch, wc, tau_d, wr, pm, gm, tmax, settle=None):
    """The feasible candidate with the largest ki at crossover ``wc``, or None. ``settle``:
    ``(max_settling [s], band, rate_weight, filtered)``, the settling target on the true output
    (or None)."""
    td, ti = np.meshgrid(_TD / wc, _TI / wc, indexing="ij")
    td, ti = td.ravel(), ti.ravel()
    at = np.array([wc])
    kp = 1.0 / np.abs(_pid_response(1.0, 1.0 / ti, td, tau_d, wr, ch, at) * _plant_response(ch, at)[0])
    w = _grid(ch)
    L = _pid_response(kp[:, None], (kp / ti)[:, None], (kp * td)[:, None], tau_d, wr, ch, w[None, :])
    c = _crossings(L * _plant_response(ch, w)[None, :], w)
    ok = (c.pm >= math.radians(pm)) & (c.wc <= wc * 1.02) & (c.gm_up >= gm) & (c.gm_low >= gm)
    for k in sorted(np.nonzero(ok)[0], key=lambda j: -kp[j] / ti[j]):
        axis = PIDAxis(float(kp[k]), float(kp[k] / ti[k]), float(kp[k] * td[k]), tau_d, measured_rate=wr)
        re = np.real(closed_loop_poles(ch, axis))
        if np.all(re < 0) and np.max(-1.0 / re) <= tmax:
            if settle is not None:
                limit, band, c, filtered = settle
                if settling_time(ch, axis._replace(rate_weight=c), band, 4.0 * limit, filtered) > limit:
                    continue
            return axis
    return None


def _design_channel(ch, tau_d, wr, pm, gm, tmax, settle=None):
    grid = np.logspace(math.log10(30.0), -2, 36)  # rad/s, from fast to slow
    for j, wc in enumerate(grid):
        found = _feasible(ch, wc, tau_d, wr, pm, gm, tmax, settle)
        if found is None:
            continue
        if j == 0:
            return found
        lo, hi = math.log(wc), math.log(grid[j - 1])
        for _ in range(9):
            mid = 0.5 * (lo + hi)
            f = _feasible(ch, math.exp(mid), tau_d, wr, pm, gm, tmax, settle)
            if f is None:
                hi = mid
            else:
                lo, found = mid, f
        return found
    also = "" if settle is None else f", true-output settling {settle[0]} s to {settle[1]:.0%}"
    raise ValueError(
        f"{ch.name}: no PID meets the targets (pm {pm} deg, gm {gm} dB, slowest pole {tmax} s{also})"
    )


def loop_shaped_design(
    params: Params | None = None,
    *,
    phase_margin: float = 45.0,
    gain_margin_db: float = 6.0,
    max_time_constant: float = 5.0,
    tau_d: float = 0.01,
    control_rate: float = 400.0,
    rate_weight: float = 1.0,
    measured_rate: Mapping[str, float] | None = None,
    channels: tuple[str, ...] = CHANNELS,
    max_settling: float | None = None,
    settling_band: float = 0.02,
    settling_filtered: bool = False,
) -> Design:
    """Loop-shaped gains and their achieved margins (module docstring for the maths).

    Args:
        params: supplies ``model`` (nominal mass, inertias, rotor lag, delay), ``estimator``
            (``cf_tau``, ``alt_tau``), ``sensors`` rates and ``plant.kt``; default
            ``default_params()``.
        phase_margin: minimum phase margin [deg] at every gain crossover.
        gain_margin_db: minimum gain margin [dB], up and down.
        max_time_constant: bound on every closed-loop pole's time constant [s].
        tau_d: derivative filter time constant of every channel [s].
        control_rate: the PID's rate [Hz] (``SimConfig.control_rate``).
        rate_weight: the derivative's set-point weight ``c`` of every designed channel (it does
            not enter the loop, so not the margins either).
        measured_rate: the derivative's source weight ``w`` per channel (default
            :data:`MEASURED_RATE`: 0, the estimate's difference); channels left out take 0.
        channels: the channels to design; the others keep :func:`pole_placement_pid`.
        max_settling: a time-domain target on what the reference excites [s]: the TRUE output's
            unit-step response (:func:`settling_time`, the set-point path with ``rate_weight``)
            stays within ``1 +- settling_band`` after it; None (the default) for none.
        settling_band: the band of ``max_settling`` (fraction of the step).
        settling_filtered: the settling target with the reference filter in front (the PID
            flown with ``reference_filter = "estimator"``).
    """
    p = default_params() if params is None else params
    models = channel_models(p, control_rate)
    base = pole_placement_pid(p.model, tau_d)
    source = dict(MEASURED_RATE if measured_rate is None else measured_rate)
    gains = {
        name: (
            _design_channel(
                models[name],
                tau_d,
                source.get(name, 0.0),
                phase_margin,
                gain_margin_db,
                max_time_constant,
                None
                if max_settling is None
                else (max_settling, settling_band, rate_weight, settling_filtered),
            )._replace(rate_weight=rate_weight)
            if name in channels
            else getattr(base, name)
        )
        for name in CHANNELS
    }
    pid = PIDParams(**gains)
    targets = {
        "phase_margin": phase_margin,
        "gain_margin_db": gain_margin_db,
        "max_time_constant": max_time_constant,
    }
    if max_settling is not None:
        targets |= {
            "max_settling": max_settling,
            "settling_band": settling_band,
            "settling_filtered": float(settling_filtered),
        }
    return Design(pid, design_margins(p, pid, control_rate), targets)


class ThrustSearch(NamedTuple):
    """Result of :func:`hover_thrust_search`."""

    best: PIDAxis  # the margin-respecting z gains with the smallest score J
    errors: HoverThrustErrors  # of ``best``
    margins: Margins  # of ``best`` on the design model
    candidates: int  # PIDs on the grid that meet the margins
    best_peak: float  # m, the smallest worst-sign peak among them
    best_late: float  # m, the smallest worst-sign late error among them


def hover_thrust_search(
    params: Params | None = None,
    criteria: HoverThrustCriteria = CRITERIA,
    *,
    phase_margin: float = 45.0,
    gain_margin_db: float = 6.0,
    max_time_constant: float = 5.0,
    tau_d: float = 0.01,
    control_rate: float = 400.0,
    crossovers=None,
) -> ThrustSearch:
    """The altitude PID a designer would accept: among the PIDs that meet the design's margin
    targets (those of :func:`loop_shaped_design`), the one with the smallest hover-thrust score
    ``J`` (:func:`hover_thrust_errors`). The PIDs scanned are the design's own parametrisation:
    crossover ``w_c`` on ``crossovers`` [rad/s] (default 40 values, log-spaced 0.3-4), and
    ``(Td w_c, Ti w_c)`` on the design's grid, ``kp`` set by ``|L(j w_c)| = 1``; derivative on the
    estimate, ``rate_weight`` 1 (as the default gains); then the best of them refined by a compass
    search on the three gains within the same targets (:func:`_compass`). ValueError if none on
    the grid meets the margins."""
    p = default_params() if params is None else params
    ch = channel_models(p, control_rate)["z"]
    grid = np.geomspace(0.3, 4.0, 40) if crossovers is None else np.asarray(crossovers, float)
    w = _grid(ch)
    plant = _plant_response(ch, w)[None, :]
    found: list[tuple[float, PIDAxis, HoverThrustErrors]] = []
    for wc in grid:
        td, ti = np.meshgrid(_TD / wc, _TI / wc, indexing="ij")
        td, ti = td.ravel(), ti.ravel()
        at = np.array([wc])
        kp = 1.0 / np.abs(_pid_response(1.0, 1.0 / ti, td, tau_d, 0.0, ch, at) * _plant_response(ch, at)[0])
        L = _pid_response(kp[:, None], (kp / ti)[:, None], (kp * td)[:, None], tau_d, 0.0, ch, w[None, :])
        c = _crossings(L * plant, w)
        ok = (c.pm >= math.radians(phase_margin)) & (c.wc <= wc * 1.02)
        ok &= (c.gm_up >= gain_margin_db) & (c.gm_low >= gain_margin_db)
        for k in np.nonzero(ok)[0]:
            axis = PIDAxis(float(kp[k]), float(kp[k] / ti[k]), float(kp[k] * td[k]), tau_d, rate_weight=1.0)
            re = np.real(closed_loop_poles(ch, axis))
            if np.all(re < 0) and np.max(-1.0 / re) <= max_time_constant:
                err = hover_thrust_errors(p, axis, criteria, control_rate=control_rate)
                found.append((err.score, axis, err))
    if not found:
        raise ValueError("z: no PID on the grid meets the margin targets")
    _, start, _ = min(found, key=lambda f: f[0])

    def judge(axis: PIDAxis) -> HoverThrustErrors | None:
        m = margins(ch, axis)
        ok = m.stable and m.phase_margin >= phase_margin and m.slowest_time_constant <= max_time_constant
        if not (ok and min(m.gain_margin_db, m.gain_margin_low_db) >= gain_margin_db):
            return None
        return hover_thrust_errors(p, axis, criteria, control_rate=control_rate)

    best, err = _compass(start, judge)
    return ThrustSearch(
        best,
        err,
        margins(ch, best),
        len(found),
        min(max(f[2].peak) for f in found),
        min(max(f[2].late) for f in found),
    )


def _compass(start: PIDAxis, judge) -> tuple[PIDAxis, HoverThrustErrors]:
    """Compass search on ``(log kp, log ki, log kd)`` from ``start``: the best feasible move of
    +-h on one gain while one lowers the score (``judge``: errors, or None where the targets
    fail), h from 0.2 halved to 0.2/64."""
    best, err = start, judge(start)
    assert err is not None
    h = 0.2
    while h >= 0.2 / 64:
        moves = []
        for i in range(3):
            for sign in (-1.0, 1.0):
                g = list(best[:3])
                g[i] *= math.exp(sign * h)
                axis = best._replace(kp=g[0], ki=g[1], kd=g[2])
                e = judge(axis)
                if e is not None and e.score < err.score:
                    moves.append((e.score, axis, e))
        if moves:
            _, best, err = min(moves, key=lambda m: m[0])
        else:
            h /= 2.0
    return best, err


HOVER_THRUST_Z = PIDAxis(
    kp=0.5900400624045079,
    ki=0.31353617318770016,
    kd=0.8249559417886912,
    tau_d=0.01,
    rate_weight=1.0,
    measured_rate=0.0,
)
"""The altitude gains a designer would accept against a hover-thrust mismatch, the least bad:
``hover_thrust_search(default_params()).best`` (stored; ``tests/test_hover_thrust.py``
regenerates them from the grid's best crossover, 1.58 rad/s). Integral time ``kp/ki`` 1.9 s (the
default gains': 7.5 s). They meet the margins but NOT :class:`HoverThrustCriteria` (no PID within the
margins does): docs/model.md §5.2. Flown with the other channels' default gains as
``sweeps/paper/pid_vs_mfsmc-hover_thrust.toml`` (claim (f) against it)."""


def loop_shaped_pid(params: Params | None = None, **options: Any) -> PIDParams:
    """The gains of :func:`loop_shaped_design` (same keyword arguments). With the defaults on
    ``default_params()`` these are :data:`mfsmc_jax.params.DEFAULT_PID` (a test regenerates them);
    on another nominal model use ``params._replace(pid=loop_shaped_pid(params))``."""
    return loop_shaped_design(params, **options).pid


DESIGNS: dict[str, Callable[[Params, float], PIDParams]] = {
    "loop_shaped": lambda params, control_rate: loop_shaped_pid(params, control_rate=control_rate),
    "pole_placement": lambda params, control_rate: pole_placement_pid(params.model),
}
"""The PID designs by name: each maps a scenario's parameters and control rate [Hz] to gains."""


def design_pid(name: str, params: Params, control_rate: float = 400.0) -> PIDParams:
    """The gains of design ``name`` (:data:`DESIGNS`) on ``params`` (nominal model, estimator and
    sensor settings); a KeyError lists the designs that exist."""
    if name not in DESIGNS:
        raise KeyError(f"unknown PID design {name!r} (allowed: {', '.join(DESIGNS)})")
    return DESIGNS[name](params, control_rate)
