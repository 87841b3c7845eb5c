"""Independent continuous-time linear reference of the roll loop at hover (python-control only).

Nothing here imports the simulator's code: only parameter VALUES come from
:mod:`mfsmc_jax.params`. The structure is read from the docstrings of ``plant.py``,
``sensors.py``, ``estimator.py`` and ``controllers/`` and rebuilt here as transfer functions /
a hand-assembled state space, so that a disagreement with the simulator points at one of the
two.

Operating point and assumptions
-------------------------------
Level hover, reference zero, noise off, gyro bias off, small angles; the roll axis is then
decoupled from the others to first order (the gyroscopic term ``(Iy - Iz) theta' psi'`` is of
second order, the z loop holds ``U1 = m g``). The controller and sensors are treated as
continuous: the 400 Hz zero-order hold of the command, the 200 Hz hold of the gyro and
accelerometer and the backward-Euler filters are not modelled (together they add roughly one
control period, 2.5 ms, of effective delay to the simulator's loop; see :func:`roll_loop`).

Signals and units: roll ``phi`` [rad], rate ``phi'`` [rad/s], roll moment ``U2`` [N m].

Components (defaults of :func:`mfsmc_jax.params.default_params`)
------------------------------------------------------------------
* Rigid body: ``Ix phi'' = U2 + w`` with ``Ix = plant.Ix * plant.inertia_scale`` [kg m^2] and
  ``w`` an external disturbance moment [N m] (the input of the returned model). The quadratic
  rotational drag ``kr phi'|phi'|`` has zero slope at ``phi' = 0`` and drops out.
* Input delay and rotor lag: ``U2 = e^{-s d} / (tau s + 1) u``, ``d = delay.input`` [s],
  ``tau = actuator.tau`` [s]. The per-rotor lag is linear, so it acts on the mixed moment
  unchanged. ``e^{-s d}`` is replaced by the Pade approximant ``control.pade(d, n)``, realised
  as a cascade of first/second-order all-pass sections (:func:`pade_delay`), which stays well
  conditioned for small ``d`` and high ``n``.
* Accelerometer roll, through the translational drag. The specific force in the body frame is
  ``f_b = R^T (a + g e_z) = (U1/m) e_z - (kt/m) R^T v`` (``m a = U1 R e_z - m g e_z - kt v``). At
  hover (``U1 = m g``, ``psi = theta = 0``, ``v`` of first order) ``acc_y = -(kt/m) y'`` and
  ``acc_z = g``, while the lateral dynamics are ``y'' = -g phi - (kt/m) y'``. Hence
  ``phi_acc = atan2(acc_y, acc_z) ~= -(kt/m) y'/g`` and, with ``y' = -g phi / (s + kt/m)``::

      phi_acc = c / (s + c) * phi,     c = kt / m  [1/s]   (0.583/s: a 1.7 s lag)

  It is realised with the lateral velocity ``y'`` as its state (``kt = 0`` gives
  ``phi_acc = 0``, with no state).
* Gyro: ``gyro = phi'`` exactly.
* Complementary filter (estimator Eq. 17, ``cf_tau`` [s])::

      phi_hat = cf s/(cf s + 1) * (gyro / s) + 1/(cf s + 1) * phi_acc
              = phi + (phi_acc - phi) / (cf s + 1)

  since ``gyro / s = phi`` exactly. Written on ``phi`` directly, with the one state
  ``e = phi_hat - phi``, ``cf e' = phi_acc - phi - e``: no integrator and hence no spurious
  pole at 0 (the ``1/s`` of the gyro integration and the ``s`` of the gyro cancel exactly).
* Angular acceleration: ``phidd_hat = s / (ta s + 1) * gyro``, ``ta = estimator.angacc_tau``.
* Laws (reference zero, so every tracking error is the estimate itself):

  ``pid``: ``U2 = -(kp + ki/s) phi_hat - kd s/(tau_d s + 1) [(1 - w) phi_hat + w phi]`` (gains
  ``params.pid.phi``, ``w = measured_rate``: the PID differentiates the estimate, or takes the
  gyro ``phi'``, with filter ``tau_d``).

  ``mfsmc_state``: with ``S = gyro + lam phi_hat`` and ``S' = phidd_hat + lam gyro``, the law of
  ``controllers/mfsmc.py`` (``state_based_terms``) has base
  ``(-f_hat - lam xt')/b_hat`` with ``f_hat = phidd_hat - b_hat u_hat``, i.e.
  ``u_hat - S'/b_hat``; ``make_sliding_law`` subtracts ``(K - phi_bl') sat(S/phi_bl)/b_hat`` and
  with the paper's layer ``phi_bl' = K - lam phi_bl`` that is ``lam phi_bl sat(S/phi_bl)``,
  which is ``lam S`` inside the layer whatever K is. So, inside the layer::

      u = u_hat - (S' + lam S)/b_hat = u_hat - (phidd_hat + 2 lam gyro + lam^2 phi_hat)/b_hat

  with ``b_hat = sqrt(1 - unc^2)/model.Ix`` and the controller's actuator model of the applied
  input ``u_hat = e^{-s model.delay}/(model.tau s + 1) u`` (Pade for the model delay too).
  Because ``u_hat -> u`` at DC, ``u = -(...)/(b_hat (1 - G_m))`` contains an integrator: the
  "model-free" law has integral action.

  ``mfsmc_input``: ``u = 2 u_hat(t) - u_hat(t - T) - (S' + lam S)/b_hat`` inside the layer
  (``input_based_terms``: base ``-S'/b_hat + 2 u_now - u_prev``), ``T = 1/control_rate``. By
  default the one-period delay is an exact delay (Pade, ``extrapolation="pade"``); with
  ``extrapolation="first_order"`` it is ``u_hat + T u_hat'`` (algebraic loop through the
  biproper Pade of the model delay, solved exactly by the assembler).

Results at the defaults (``tests/test_roll_loop_reference.py`` checks them): delay margins
[s] 0.250 (pid, a slow 0.096 Hz drag/CF ringing that then grows at only ~0.005/s at 0.3 s);
mfsmc_state 0.271, 0.196, 0.146, 0.111, 0.067 and mfsmc_input 0.269, 0.195, 0.145, 0.111,
0.067 for lam = 0.5, 1, 1.5, 2, 3 (crossing modes 0.62-0.96 Hz), each with one gain crossover
and equal to phase margin / crossover frequency.

The closed loop is assembled by hand (:func:`_close`: stacked blocks, static interconnection
solved with ``(I - D M)^{-1}``), so it has exactly the states listed above and no pole/zero
cancellation artefacts; :func:`roll_loop` names every state.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import control
import numpy as np
from scipy.optimize import brentq

from mfsmc_jax.params import default_params

LAWS = ("pid", "mfsmc_state", "mfsmc_input")
EXTRAPOLATIONS = ("pade", "first_order")
CONTROL_RATE = 400.0  # Hz, SimConfig().control_rate


# --------------------------------------------------------------------------------------------
# Building blocks


class Block(NamedTuple):
    """A linear block ``x' = A x + B u``, ``y = C x + D u`` with named scalar signals."""

    name: str
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    inputs: tuple[str, ...]
    outputs: tuple[str, ...]
    states: tuple[str, ...]


def _block(name, A, B, C, D, inputs, outputs, states=None) -> Block:
    A = np.atleast_2d(np.asarray(A, float)) if np.size(A) else np.zeros((0, 0))
    nx, ni, no = A.shape[0], len(inputs), len(outputs)
    B = np.asarray(B, float).reshape(nx, ni)
    C = np.asarray(C, float).reshape(no, nx)
    D = np.asarray(D, float).reshape(no, ni)
    states = tuple(states) if states is not None else tuple(f"{name}.x{i}" for i in range(nx))
    return Block(name, A, B, C, D, tuple(inputs), tuple(outputs), states)


def _static(name, gains: dict[str, float], output: str) -> Block:
    """``output = sum(gain * signal)``, no state."""
    ins = tuple(gains)
    return _block(name, [], np.zeros((0, len(ins))), np.zeros((1, 0)), [list(gains.values())], ins, (output,))


def _series(first, second):
    """(A, B, C, D) of ``second`` after ``first`` (both SISO)."""
    A1, B1, C1, D1 = first
    A2, B2, C2, D2 = second
    n1, n2 = A1.shape[0], A2.shape[0]
    A = np.block([[A1, np.zeros((n1, n2))], [B2 @ C1, A2]])
    B = np.vstack([B1, B2 @ D1])
    C = np.hstack([D2 @ C1, C2])
    return A, B, C, D2 @ D1


def pade_delay(delay: float, order: int):
    """State-space ``(A, B, C, D)`` of ``control.pade(delay, order)``, the approximant of
    ``e^{-s delay}`` [delay in s].

    The Pade numerator is the denominator at ``-s``, so with the poles ``p_i`` (those of the
    unit-delay approximant divided by ``delay``) it factors into all-pass sections: for a real
    pole ``(-s - p)/(s - p)`` (``A = p, B = 1, C = -2p, D = -1``), for a pair ``a +- jw``
    ``(s^2 + 2 a s + r)/(s^2 - 2 a s + r) = 1 + 4 a s / ((s - a)^2 + w^2)`` (``r = a^2 + w^2``),
    realised in the modal form ``A = [[a, w], [-w, a]], B = [1, 0]^T, C = [4a, -4a^2/w],
    D = 1``. All entries scale with ``|p|``, unlike the companion form of ``tf2ss``, whose
    coefficients span ``|p|^order``.
    ``delay == 0`` or ``order == 0`` gives the identity with no state.
    """
    if delay < 0:
        raise ValueError(f"delay must be >= 0, got {delay}")
    ident = (np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.ones((1, 1)))
    if delay == 0 or order == 0:
        return ident
    _, den = control.pade(1.0, order)
    poles = np.roots(den) / delay
    sys = ident
    for p in sorted(poles, key=lambda z: (z.real, z.imag)):
        if abs(p.imag) <= 1e-9 * abs(p):
            a = p.real
            sec = (np.array([[a]]), np.array([[1.0]]), np.array([[-2.0 * a]]), -np.ones((1, 1)))
        elif p.imag > 0:
            a, w = p.real, p.imag
            sec = (
                np.array([[a, w], [-w, a]]),
                np.array([[1.0], [0.0]]),
                np.array([[4.0 * a, -4.0 * a * a / w]]),
                np.ones((1, 1)),
            )
        else:
            continue
        sys = _series(sys, sec)
    return sys


def _delay_block(name, delay, order, inp, out) -> Block:
    A, B, C, D = pade_delay(delay, order)
    states = tuple(f"{name}.pade{i}" for i in range(A.shape[0]))
    return _block(name, A, B, C, D, (inp,), (out,), states)


def _close(blocks: Sequence[Block], external: Sequence[str], outputs: Sequence[str]):
    """Interconnect blocks whose inputs are other blocks' outputs or ``external`` signals.

    With the stacked ``x' = A x + B v``, ``y = C x + D v`` and ``v = M y + N w``, the static
    part ``y = (I - D M)^{-1} (C x + D N w)`` is solved once (this resolves algebraic loops of
    feed-through blocks exactly). Returns a ``control.StateSpace`` from ``external`` to
    ``outputs`` with named states.
    """
    names = [o for b in blocks for o in b.outputs]
    if len(set(names)) != len(names):
        raise ValueError(f"a signal is produced twice: {names}")
    index = {o: i for i, o in enumerate(names)}
    ext = {w: i for i, w in enumerate(external)}
    nx = sum(b.A.shape[0] for b in blocks)
    nv = sum(len(b.inputs) for b in blocks)
    ny, nw = len(names), len(external)
    A = np.zeros((nx, nx))
    B = np.zeros((nx, nv))
    C = np.zeros((ny, nx))
    D = np.zeros((ny, nv))
    M = np.zeros((nv, ny))
    N = np.zeros((nv, nw))
    ix = iv = iy = 0
    for b in blocks:
        n, k, m = b.A.shape[0], len(b.inputs), len(b.outputs)
        A[ix : ix + n, ix : ix + n] = b.A
        B[ix : ix + n, iv : iv + k] = b.B
        C[iy : iy + m, ix : ix + n] = b.C
        D[iy : iy + m, iv : iv + k] = b.D
        for j, sig in enumerate(b.inputs):
            if sig in index:
                M[iv + j, index[sig]] = 1.0
            elif sig in ext:
                N[iv + j, ext[sig]] = 1.0
            else:
                raise ValueError(f"block {b.name}: input {sig!r} is not produced anywhere")
        ix, iv, iy = ix + n, iv + k, iy + m
    static = np.linalg.solve(np.eye(ny) - D @ M, np.hstack([C, D @ N]))
    Cy, Dy = static[:, :nx], static[:, nx:]
    A_cl = A + B @ M @ Cy
    B_cl = B @ (M @ Dy + N)
    rows = [index[o] for o in outputs]
    states = [s for b in blocks for s in b.states]
    return control.ss(
        A_cl, B_cl, Cy[rows], Dy[rows], inputs=list(external), outputs=list(outputs), states=states
    )


# --------------------------------------------------------------------------------------------
# The roll loop


class RollValues(NamedTuple):
    """The numbers the roll loop uses, in SI units (from a ``Params`` tree)."""

    Ix: float  # kg m^2, true roll inertia
    tau: float  # s, rotor lag
    c: float  # 1/s, kt/m, translational-drag rate
    cf: float  # s, complementary-filter time constant
    ta: float  # s, angular-acceleration filter
    kp: float  # N m/rad
    ki: float  # N m/(rad s)
    kd: float  # N m s/rad
    tau_d: float  # s
    w: float  # the derivative's gyro weight (pid.phi.measured_rate)
    cw: float  # the derivative's set-point weight (pid.phi.rate_weight)
    c_nom: float  # 1/s, model.kt / model.mass: the drag rate the reference filter assumes
    b_hat: float  # 1/(kg m^2), sqrt(1 - unc^2)/model.Ix
    tau_m: float  # s, the controllers' actuator lag
    d_m: float  # s, the controllers' assumed delay


def roll_values(params=None) -> RollValues:
    p = default_params() if params is None else params
    pl = p.plant
    return RollValues(
        Ix=pl.Ix * pl.inertia_scale,
        tau=p.actuator.tau,
        c=pl.kt / (pl.mass * pl.mass_scale),
        cf=p.estimator.cf_tau,
        ta=p.estimator.angacc_tau,
        kp=p.pid.phi.kp,
        ki=p.pid.phi.ki,
        kd=p.pid.phi.kd,
        tau_d=p.pid.phi.tau_d,
        w=p.pid.phi.measured_rate,
        cw=p.pid.phi.rate_weight,
        c_nom=p.model.kt / p.model.mass,
        b_hat=math.sqrt(1.0 - p.model.uncertainty**2) / p.model.Ix,
        tau_m=p.model.tau,
        d_m=p.model.delay,
    )


def _check(law, extrapolation):
    if law not in LAWS:
        raise ValueError(f"unknown law {law!r} (allowed: {', '.join(LAWS)})")
    if extrapolation not in EXTRAPOLATIONS:
        raise ValueError(f"unknown extrapolation {extrapolation!r}")


def _blocks(
    law,
    lam,
    params,
    pade_order,
    *,
    estimator=True,
    drag=True,
    derivative_filter=True,
    extrapolation="pade",
    control_rate=CONTROL_RATE,
    tracking=False,
):
    """Every block of the loop except the input delay; the rotor lag's input is signal ``v``.
    ``tracking``: the PID also reads a reference ``r`` and its rate ``rd`` (signals)."""
    _check(law, extrapolation)
    r = roll_values(params)
    bl = [
        _block("rotor", [[-1 / r.tau]], [[1 / r.tau]], [[1.0]], [[0.0]], ("v",), ("U2",), ("U2",)),
        _block(
            "body",
            [[0, 1], [0, 0]],
            [[0, 0], [1 / r.Ix, 1 / r.Ix]],
            [[1, 0], [0, 1], [0, 0]],
            [[0, 0], [0, 0], [1 / r.Ix, 1 / r.Ix]],
            ("U2", "w"),
            ("phi", "phid", "phidd"),
            ("phi", "phid"),
        ),
    ]
    if estimator:
        if not drag:  # ideal inclinometer: the limit kt/m -> infinity of the drag lag
            bl.append(_static("acc", {"phi": 1.0}, "phi_acc"))
        elif r.c == 0.0:  # no drag: the specific force has no lateral part
            bl.append(_static("acc", {"phi": 0.0}, "phi_acc"))
        else:  # y'' = -g phi - c y',  phi_acc = -(c/g) y'  (g drops out of phi_acc/phi)
            g = 9.81
            bl.append(_block("acc", [[-r.c]], [[-g]], [[-r.c / g]], [[0.0]], ("phi",), ("phi_acc",), ("vy",)))
        # e = phi_hat - phi, cf e' = phi_acc - phi - e; outputs phi_hat and its rate
        bl.append(
            _block(
                "cf",
                [[-1 / r.cf]],
                [[-1 / r.cf, 0, 1 / r.cf]],
                [[1.0], [-1 / r.cf]],
                [[1, 0, 0], [-1 / r.cf, 1, 1 / r.cf]],
                ("phi", "phid", "phi_acc"),
                ("phi_hat", "phi_hat_dot"),
                ("cf_err",),
            )
        )
        # filtered derivative of the gyro: ta q' = phid - q, phidd_hat = (phid - q)/ta
        bl.append(
            _block(
                "angacc",
                [[-1 / r.ta]],
                [[1 / r.ta]],
                [[-1 / r.ta]],
                [[1 / r.ta]],
                ("phid",),
                ("phidd_hat",),
                ("angacc",),
            )
        )
    else:  # perfect feedback (SimConfig.feedback = "true"): true angle, rate, acceleration
        bl.append(_static("est_phi", {"phi": 1.0}, "phi_hat"))
        bl.append(_static("est_rate", {"phid": 1.0}, "phi_hat_dot"))
        bl.append(_static("est_acc", {"phidd": 1.0}, "phidd_hat"))

    if law == "pid":
        if derivative_filter and tracking:
            # with a reference r (rate rd, set-point weight cw): e = r - phi_hat,
            # u = kp e + int(ki e) + kd (cw rd - D), D = s/(td s + 1) y_D
            td, w = r.tau_d, r.w
            bl.append(
                _block(
                    "pid",
                    [[0, 0], [0, -1 / td]],
                    [[-r.ki, 0, r.ki, 0], [(1 - w) / td, w / td, 0, 0]],
                    [[1.0, r.kd / td]],
                    [[-r.kp - (1 - w) * r.kd / td, -w * r.kd / td, r.kp, r.kd * r.cw]],
                    ("phi_hat", "phi", "r", "rd"),
                    ("u",),
                    ("pid.int", "pid.dfilt"),
                )
            )
        elif derivative_filter:
            td = r.tau_d
            # dfilt follows y_D = (1 - w) phi_hat + w phi through the filter: kd (y_D - dfilt)/td
            # is kd s/(td s + 1) y_D
            w = r.w
            bl.append(
                _block(
                    "pid",
                    [[0, 0], [0, -1 / td]],
                    [[-r.ki, 0], [(1 - w) / td, w / td]],
                    [[1.0, r.kd / td]],
                    [[-r.kp - (1 - w) * r.kd / td, -w * r.kd / td]],
                    ("phi_hat", "phi"),
                    ("u",),
                    ("pid.int", "pid.dfilt"),
                )
            )
        else:  # exact derivative of the estimate (or of phi: the gyro)
            bl.append(
                _block(
                    "pid",
                    [[0]],
                    [[-r.ki, 0, 0]],
                    [[1.0]],
                    [[-r.kp, -(1 - r.w) * r.kd, -r.w * r.kd]],
                    ("phi_hat", "phi_hat_dot", "phid"),
                    ("u",),
                    ("pid.int",),
                )
            )
        return bl

    # model-free sliding mode laws inside the boundary layer
    T = 1.0 / control_rate
    bl.append(_delay_block("model_delay", r.d_m, pade_order, "u", "u_m"))
    bl.append(
        _block(
            "model_lag",
            [[-1 / r.tau_m]],
            [[1 / r.tau_m]],
            [[1.0], [-1 / r.tau_m]],
            [[0.0], [1 / r.tau_m]],
            ("u_m",),
            ("u_hat", "u_hat_dot"),
            ("u_hat",),
        )
    )
    gains = {"u_hat": 1.0}
    if law == "mfsmc_input":
        if extrapolation == "pade":
            bl.append(_delay_block("period", T, pade_order, "u_hat", "u_hat_prev"))
            gains = {"u_hat": 2.0, "u_hat_prev": -1.0}
        else:
            gains = {"u_hat": 1.0, "u_hat_dot": T}
    inv_b = 1.0 / r.b_hat
    gains.update({"phidd_hat": -inv_b, "phid": -2.0 * lam * inv_b, "phi_hat": -(lam**2) * inv_b})
    bl.append(_static("law", gains, "u"))
    return bl


def roll_loop(law: str, delay: float, lam: float = 1.0, params=None, pade_order: int = 10, **options):
    """Closed-loop state-space model (control.StateSpace) of the roll axis.

    Input ``w``: disturbance roll moment [N m] added to ``U2``. Outputs: ``phi`` [rad],
    ``phi_hat`` [rad], ``u`` (the commanded moment) and ``U2`` (the applied moment) [N m].

    Args:
        law: ``"pid"``, ``"mfsmc_state"`` or ``"mfsmc_input"`` (module docstring).
        delay: input transport delay ``d`` [s] (``delay.input``), Pade of ``pade_order``.
        lam: sliding-surface slope [1/s] (``mfsmc.lam``); unused by the PID.
        params: a :class:`mfsmc_jax.params.Params` (default: ``default_params()``).
        pade_order: order of the Pade approximants (input delay, model delay, one period).
        estimator: ``False`` for perfect feedback (true phi, phi', phi'').
        drag: ``False`` makes the accelerometer angle the true roll (an ideal inclinometer,
            the limit ``kt/m -> inf`` of the drag lag; ``plant.kt = 0`` instead gives
            ``phi_acc = 0``). Ignored with ``estimator=False``.
        derivative_filter: ``False`` makes the PID's derivative exact (``kd s phi_hat``).
        extrapolation: ``"pade"`` (exact one-period delay) or ``"first_order"``
            (``u_hat + T u_hat'``) for ``mfsmc_input``.
        control_rate: [Hz], the period ``T`` of ``mfsmc_input``'s extrapolation.

    The simulator's loop has about one control period (2.5 ms: command hold T/2, 200 Hz
    sensor hold ~T/2) of extra effective delay that this continuous model does not have.
    """
    bl = _blocks(law, lam, params, pade_order, **options)
    bl.insert(0, _delay_block("input_delay", delay, pade_order, "u", "v"))
    return _close(bl, ["w"], ["phi", "phi_hat", "u", "U2"])


def reference_filter(params=None):
    """The reference filter (``reference_filter = "estimator"``) as a transfer function
    (control.TransferFunction), built from the complementary filter's own formula with the
    nominal drag lag: ``F(s) = (cf s + c_nom/(s + c_nom)) / (cf s + 1)``, ``c_nom = model.kt /
    model.mass``. It is the estimator's response ``phi_hat / phi`` of :func:`loop_transfer` with
    the nominal drag in place of the plant's; ``F(0) = 1``."""
    r = roll_values(params)
    s = control.tf("s")
    return (r.cf * s + r.c_nom / (s + r.c_nom)) / (r.cf * s + 1)


def tracking_loop(delay: float, params=None, pade_order: int = 10):
    """Closed-loop state-space model of the PID roll loop tracking a reference: inputs ``r``
    [rad] and its rate ``rd`` [rad/s] as the PID reads them (the desired trajectory, or the
    filtered one) and the disturbance moment ``w`` [N m], outputs ``phi`` and ``phi_hat``
    [rad]. Same blocks as :func:`roll_loop`."""
    bl = _blocks("pid", 1.0, params, pade_order, tracking=True)
    bl.insert(0, _delay_block("input_delay", delay, pade_order, "u", "v"))
    return _close(bl, ["r", "rd", "w"], ["phi", "phi_hat"])


def track(t, r, rd, delay: float, params=None, prefilter: bool = False, pade_order: int = 10):
    """True roll [rad] of the PID loop at the times ``t`` [s] for the reference samples ``r``,
    ``rd`` (:func:`tracking_loop`, from rest); ``prefilter``: the PID reads ``F r`` and
    ``F rd`` (:func:`reference_filter`) instead, F applied to each sample sequence by
    ``control.forced_response``."""
    if prefilter:
        F = reference_filter(params)
        r = control.forced_response(F, t, r).outputs
        rd = control.forced_response(F, t, rd).outputs
    loop = tracking_loop(delay, params, pade_order)
    return control.forced_response(loop, t, np.vstack([r, rd, np.zeros_like(r)])).outputs[0]


def open_loop(law: str, lam: float = 1.0, params=None, pade_order: int = 10, **options):
    """Return ratio ``L(s)`` at the input delay, with the delay removed (control.StateSpace).

    The loop is cut at the delay's output ``v`` (what enters the rotor lag): ``H = u/v`` and
    ``L = -H``, so the closed loop is ``1 + L(s) e^{-s d} = 0`` (negative-feedback convention
    of ``control.stability_margins``). The model delay of the sliding laws stays a Pade.
    """
    H = _close(_blocks(law, lam, params, pade_order, **options), ["v", "w"], ["u"])
    return control.ss(H.A, H.B[:, :1], -H.C, -H.D[:, :1], inputs=["v"], outputs=["-u"], states=H.state_labels)


def loop_response(law: str, w, lam: float = 1.0, params=None, **options):
    """``L(jw)`` of :func:`open_loop` with exact delays, for real ``w`` [rad/s]."""
    return loop_transfer(law, 1j * np.asarray(w, float), lam, params, **options)


def loop_transfer(
    law: str,
    s,
    lam: float = 1.0,
    params=None,
    *,
    estimator=True,
    drag=True,
    derivative_filter=True,
    extrapolation="pade",
    control_rate=CONTROL_RATE,
):
    """``L(s)`` of :func:`open_loop` in closed form, with EXACT delays (no Pade), at complex
    ``s`` [1/s]; the closed loop's characteristic equation is ``1 + L(s) e^{-s d} = 0``.

    Written directly from the transfer functions of the module docstring (independent of the
    state-space assembly)::

        phi = U2 / (Ix s^2),  U2 = v / (tau s + 1)
        phi_hat = [cf s + c/(s + c)] / (cf s + 1) phi       (phi_acc = c/(s+c) phi)
        pid:    u = -(kp + ki/s) phi_hat - kd s/(tau_d s + 1) ((1 - w) phi_hat + w phi)
        mfsmc:  u = -(phidd_hat + 2 lam s phi + lam^2 phi_hat) / (b_hat (1 - E G_m)),
                G_m = e^{-s d_m}/(tau_m s + 1),  E = 1 | 2 - e^{-sT} | 1 + T s
    """
    _check(law, extrapolation)
    r = roll_values(params)
    s = np.asarray(s, complex)
    phi = 1.0 / ((r.tau * s + 1.0) * r.Ix * s**2)  # per unit v
    if estimator:
        acc = (1.0 if not drag else (r.c / (s + r.c))) * phi
        phi_hat = (r.cf * s * phi + acc) / (r.cf * s + 1.0)
        phidd_hat = s / (r.ta * s + 1.0) * (s * phi)
    else:
        phi_hat, phidd_hat = phi, s**2 * phi
    if law == "pid":
        deriv = r.kd * s / (r.tau_d * s + 1.0) if derivative_filter else r.kd * s
        u = -(r.kp + r.ki / s) * phi_hat - deriv * ((1.0 - r.w) * phi_hat + r.w * phi)
    else:
        T = 1.0 / control_rate
        G_m = np.exp(-s * r.d_m) / (r.tau_m * s + 1.0)
        E = 1.0
        if law == "mfsmc_input":
            E = 2.0 - np.exp(-s * T) if extrapolation == "pade" else 1.0 + T * s
        Y = phidd_hat + 2.0 * lam * s * phi + lam**2 * phi_hat
        u = -Y / (r.b_hat * (1.0 - E * G_m))
    return -u


class Crossover(NamedTuple):
    w: float  # rad/s, gain crossover frequency
    phase_margin: float  # rad, in [0, 2 pi): pi + arg L(jw)
    delay: float  # s, phase_margin / w: the delay that puts this crossing on -1
    destabilising: bool  # |L| falls through 1 here: roots cross into the RHP as d grows


def gain_crossovers(law, lam=1.0, params=None, w_min=1e-3, w_max=1e3, n=6000, **options):
    """Every gain crossover ``|L(jw)| = 1`` of :func:`loop_response` in [w_min, w_max]."""
    w = np.logspace(math.log10(w_min), math.log10(w_max), n)

    def f(x):
        return np.log(np.abs(loop_response(law, np.atleast_1d(x), lam, params, **options)))[0]

    g = np.log(np.abs(loop_response(law, w, lam, params, **options)))
    out = []
    for i in np.nonzero(np.sign(g[1:]) != np.sign(g[:-1]))[0]:
        wc = brentq(f, w[i], w[i + 1], xtol=1e-12, rtol=1e-12)
        L = loop_response(law, np.array([wc]), lam, params, **options)[0]
        pm = float(np.mod(math.pi + np.angle(L), 2 * math.pi))
        out.append(Crossover(wc, pm, pm / wc, bool(g[i + 1] < g[i])))
    return out


def delay_margin_from_loop(law, lam=1.0, params=None, **options) -> float:
    """Classical delay margin ``min over crossovers of PM/w_c`` from the exact ``L(jw)`` [s].

    Valid as the first destabilising delay when the loop is stable at ``d = 0`` and has a
    single gain crossover (with several, a crossing may be stabilising; see
    :func:`gain_crossovers`).
    """
    cs = gain_crossovers(law, lam, params, **options)
    return min((c.delay for c in cs), default=math.nan)


# --------------------------------------------------------------------------------------------
# Poles and margins


def closed_loop_poles(law, delay, lam=1.0, params=None, pade_order=10, **options) -> np.ndarray:
    """Eigenvalues [1/s] of :func:`roll_loop`'s state matrix (Pade poles included)."""
    return np.linalg.eigvals(roll_loop(law, delay, lam, params, pade_order, **options).A)


def dominant_mode(law, delay, lam=1.0, params=None, pade_order=10, **options) -> tuple[float, float]:
    """(growth rate [1/s] = max real part of the closed-loop poles, frequency [Hz] of that pole)

    The Pade poles themselves are stable and fast (``|p| >~ order/d``); the rightmost pole is
    the physical one as long as it converges in the order (``tests/test_roll_loop_reference``).
    """
    p = closed_loop_poles(law, delay, lam, params, pade_order, **options)
    k = int(np.argmax(p.real))
    return float(p[k].real), float(abs(p[k].imag) / (2 * math.pi))


def delay_margin(
    law, lam=1.0, params=None, lo=0.0, hi=0.5, tol=1e-4, *, pade_order=10, n_scan=100, **options
) -> float:
    """Smallest input delay in [lo, hi] at which the loop becomes unstable (bisection on the
    dominant growth rate, after a coarse scan for the first sign change); nan if none.

    The scan uses ``n_scan`` equal steps (5 ms at the defaults), so an unstable window shorter
    than a step could be missed. Returns ``lo`` when the loop is already unstable at ``lo``.
    Units: seconds.
    """

    def growth(d):
        return dominant_mode(law, d, lam, params, pade_order, **options)[0]

    grid = np.linspace(lo, hi, n_scan + 1)
    prev = grid[0]
    if growth(prev) >= 0.0:
        return float(lo)
    for d in grid[1:]:
        if growth(d) >= 0.0:
            a, b = prev, d
            while b - a > tol:
                mid = 0.5 * (a + b)
                a, b = (a, mid) if growth(mid) >= 0.0 else (mid, b)
            return float(0.5 * (a + b))
        prev = d
    return math.nan
