"""Our plant (plant.py) against RotorPy's ``Multirotor``, an independent multirotor simulator.

RotorPy (PyPI ``rotorpy``, the ``test`` extra) integrates the full rigid body: position and
velocity in the world frame, a unit quaternion, body rates from Euler's equations
``I w' = M - w x I w``, moments from ``r_i x T_i e_z`` of its own rotor geometry. Our plant takes
the Euler rates for body rates (docs/model.md §1). Both get our constants, drag and aerodynamics
off (``kt = kr = 0``; RotorPy ``aero=False``), and the same constant per-rotor thrusts from
t = 0: the rotors start at their commands, so neither actuator model acts (ours lags thrust,
RotorPy rotor speed: the two lags agree only to first order in the step).

Conventions mapped (both sides checked by the single-axis steps):

* World frame: both z up (RotorPy's weight is ``-m g e_z``); ours x forward, y left.
* Body frame: both x forward, y left, z up (along the thrust).
* Rotors: our T1..T4 (front-left, front-right, rear-right, rear-left, X configuration) are
  RotorPy's r1..r4 at ``a (+1, +1)``, ``a (+1, -1)``, ``a (-1, -1)``, ``a (-1, +1)``, ``a = L/sqrt 2``;
  ``rotor_directions`` ``(+1, -1, +1, -1)`` is the sign of each rotor's reaction moment about +z
  (our front-left rotor spins CW and drives the body CCW: ``U4 = k (T1 - T2 + T3 - T4)``).
  RotorPy's yaw moment ``k_m w^2 = (k_m / k_eta) T``: ``k_eta = cf``, ``k_m = ct`` give our k.
* Attitude: RotorPy's quaternion is scalar-last (scipy's); our ``R = Rz(psi) Ry(theta) Rx(phi)``
  is scipy's intrinsic ``"ZYX"`` sequence, so ``as_euler("ZYX")`` returns (psi, theta, phi).

Expected agreement, stated before running:

* Roll, pitch, yaw and collective steps alone: one rotation axis at a time, the Euler rates are
  the body rates exactly, so the two models are the same ODE; what is left is integration error
  (our RK4 at 400 Hz, RotorPy's DOP853 at rtol 1e-11). Every group (angles, rates, position,
  velocity) within ``REL_TOL`` = 1e-6 of its response's size.
* Combined roll + pitch + yaw steps (0.1 rad each at T_END): with constant body moments and no
  drag, the body-rate ODE does not involve the attitude, and our angular equations are Euler's
  equations with (phid, thetad, psid) in place of (p, q, r); so RotorPy's body rates equal our
  Euler rates (within ``REL_TOL``), and RotorPy's angles are the exact ZYX kinematics
  ``phid = p + (q sphi + r cphi) tan theta``, ``thetad = q cphi - r sphi``,
  ``psid = (q sphi + r cphi) / cos theta`` integrated from our rates (within ``REL_TOL``). The
  size of our error, RotorPy minus ours, is to leading order ``dphi = int r theta``,
  ``dtheta = -int r phi``, ``dpsi = int q phi`` (about 5% of each angle for equal 0.1-rad
  motions): within ``LEADING_ORDER_TOL`` = 25% of it (third-order terms at 0.1 rad).
"""

from __future__ import annotations

import math

import jax
import numpy as np
import pytest
import rigid_body_reference as rb
from rotorpy.vehicles import multirotor  # the [test] extra
from scipy.integrate import simpson, solve_ivp
from scipy.interpolate import CubicSpline
from scipy.spatial.transform import Rotation

from mfsmc_jax.flight import plant
from mfsmc_jax.flight.plant import Inputs, PlantState, Rotors
from mfsmc_jax.params import ActuatorParams, QuadParams

P = QuadParams(kt=0.0, kr=0.0)  # drag off (kt_axial and kr_lin are off by default)
ACT = ActuatorParams()
DT = 1.0 / 400.0  # our control period, one RK4 step each (as the closed loop)
T_END = 1.0  # s
N = round(T_END / DT)
EVERY = 4  # RotorPy steps of 4 periods (10 ms); compared there
A = 0.1  # rad: each single-axis step reaches about A at T_END
REL_TOL = 1e-6  # of each group's response size (round-off and integration error only)
FLOOR = 1e-3  # rad, rad/s, m, m/s: a response smaller than this is judged against it
LEADING_ORDER_TOL = 0.25  # relative, the combined case's kinematic error against its leading order
ROTORPY_INTEGRATOR = {"method": "DOP853", "rtol": 1e-11, "atol": 1e-13}


def _rotorpy_params(p: QuadParams) -> dict:
    """RotorPy's dict of our plant (:func:`rigid_body_reference.to_rotorpy`); every rotor starts
    at its command, so the lag is unused in effect, and the speed bound is lifted."""
    return {**rb.to_rotorpy(p, ACT.tau), "rotor_speed_max": 1e4}


def _rotor_thrusts(dU: Inputs) -> np.ndarray:
    """Hover plus the input steps ``dU``, through our mixer's inverse: T1..T4 [N]."""
    U = Inputs(P.mass * P.g + dU.U1, dU.U2, dU.U3, dU.U4)
    return np.array([float(t) for t in plant.unmix(U, P)])


@jax.jit
def _our_flight(s0: PlantState, cmd: Rotors, p, act) -> PlantState:
    def tick(s, _):
        s = plant.advance_control_period(s, cmd, cmd, 0.0, DT, 1, p, act)
        return s, s

    return jax.lax.scan(tick, s0, None, length=N)[1]


def _ours(T: np.ndarray) -> np.ndarray:
    """Our plant from hover at the origin: (N + 1, 16) float64, t = 0, DT, ..., T_END."""
    with jax.enable_x64(True):
        s0 = PlantState(*(np.float64(v) for v in (0.0,) * 12 + tuple(T)))
        cmd = Rotors(*(np.float64(t) for t in T))
        traj = _our_flight(s0, cmd, P, ACT)
        rows = np.stack([np.asarray(c) for c in traj], axis=1)
    return np.vstack([np.array([float(v) for v in s0]), rows])


def _rotorpy(T: np.ndarray) -> dict:
    """RotorPy from hover at the origin, sampled every EVERY periods (t = 0 included)."""
    speeds = np.sqrt(T / P.cf)
    state = rb.rotorpy_rest(speeds)
    vehicle = multirotor.Multirotor(
        _rotorpy_params(P), state, "cmd_motor_speeds", aero=False, integrator_kwargs=ROTORPY_INTEGRATOR
    )
    out = {k: [] for k in ("x", "v", "euler", "w")}

    def record(s):
        out["x"].append(s["x"].copy())
        out["v"].append(s["v"].copy())
        out["euler"].append(Rotation.from_quat(s["q"]).as_euler("ZYX")[::-1])  # (phi, theta, psi)
        out["w"].append(s["w"].copy())

    record(state)
    for _ in range(N // EVERY):
        state = vehicle.step(state, {"cmd_motor_speeds": speeds}, EVERY * DT)
        record(state)
    return {k: np.array(v) for k, v in out.items()}


def _groups(ours: np.ndarray) -> dict:
    """Our trajectory at RotorPy's samples, grouped as RotorPy's state."""
    s = ours[::EVERY]
    return {"x": s[:, 0:3], "v": s[:, 6:9], "euler": s[:, 3:6], "w": s[:, 9:12]}


def _mismatch(got: np.ndarray, want: np.ndarray) -> tuple[float, float]:
    """(largest difference, response size of ``want``) of a (samples, 3) group."""
    return float(np.max(np.abs(got - want))), float(np.max(np.abs(want - want[0])))


def _assert_close(got: np.ndarray, want: np.ndarray, what: str) -> float:
    err, size = _mismatch(got, want)
    assert err <= REL_TOL * max(size, FLOOR), f"{what}: differs by {err:.3g}, response {size:.3g}"
    return err / max(size, FLOOR)


# Steps sized so that the angle reaches about A at T_END (angle = (dU / I) t^2 / 2), and a 2%
# collective step (z about 0.1 m at T_END).
ALPHA = 2.0 * A / T_END**2
STEPS = {
    "roll": Inputs(0.0, P.Ix * ALPHA, 0.0, 0.0),
    "pitch": Inputs(0.0, 0.0, P.Iy * ALPHA, 0.0),
    "yaw": Inputs(0.0, 0.0, 0.0, P.Iz * ALPHA),
    "collective": Inputs(0.02 * P.mass * P.g, 0.0, 0.0, 0.0),
}


@pytest.mark.parametrize("case", list(STEPS))
def test_single_axis_steps_match_rotorpy(case):
    """Roll, pitch, yaw-moment and collective steps from hover: the same trajectories."""
    T = _rotor_thrusts(STEPS[case])
    ours, ref = _groups(_ours(T)), _rotorpy(T)
    rel = {k: _assert_close(ours[k], ref[k], f"{case} {k}") for k in ref}
    print(case, {k: f"{v:.1e}" for k, v in rel.items()})
    # the step did what it says, in the documented direction (module docstring of plant.py)
    end = {k: v[-1] for k, v in ref.items()}
    if case == "roll":  # +phi: right side down, thrust toward -y
        assert end["euler"][0] == pytest.approx(A, rel=0.02) and end["x"][1] < -0.05
    elif case == "pitch":  # +theta: nose down, thrust toward +x
        assert end["euler"][1] == pytest.approx(A, rel=0.02) and end["x"][0] > 0.05
    elif case == "yaw":
        assert end["euler"][2] == pytest.approx(A, rel=0.02)
    else:
        assert end["x"][2] == pytest.approx(0.01 * P.g * T_END**2, rel=1e-6)


def _exact_kinematics(t: np.ndarray, rates: np.ndarray) -> np.ndarray:
    """ZYX Euler angles from body rates ``rates(t)`` (a cubic spline of the samples)."""
    spline = CubicSpline(t, rates)

    def f(tt, e):
        p, q, r = spline(tt)
        sphi, cphi = math.sin(e[0]), math.cos(e[0])
        w = q * sphi + r * cphi
        return [p + w * math.tan(e[1]), q * cphi - r * sphi, w / math.cos(e[1])]

    sol = solve_ivp(f, (t[0], t[-1]), [0.0, 0.0, 0.0], t_eval=t, method="DOP853", rtol=1e-12, atol=1e-14)
    return sol.y.T


def test_combined_motion_differs_by_the_small_angle_kinematics():
    """Roll, pitch and yaw steps together (0.1 rad each): equal body rates, and RotorPy's angles
    are the exact kinematics of our rates; our error is the leading-order term, about 5%."""
    T = _rotor_thrusts(Inputs(0.0, P.Ix * ALPHA, P.Iy * ALPHA, P.Iz * ALPHA))
    full = _ours(T)
    ours, ref = _groups(full), _rotorpy(T)
    rates = _assert_close(ref["w"], ours["w"], "body rates")  # RotorPy's w against our Euler rates
    t = DT * np.arange(N + 1)
    exact = _exact_kinematics(t, full[:, 9:12])[::EVERY]
    kin = _assert_close(ref["euler"], exact, "RotorPy's angles against the exact kinematics of our rates")
    print(f"relative mismatch: body rates {rates:.1e}, angles against exact kinematics {kin:.1e}")

    # the size of our error: leading order from our own trajectory (Simpson on the 400 Hz grid)
    phi, theta = full[:, 3], full[:, 4]
    q, r = full[:, 10], full[:, 11]
    leading = np.array([simpson(r * theta, x=t), -simpson(r * phi, x=t), simpson(q * phi, x=t)])
    error = ref["euler"][-1] - ours["euler"][-1]
    np.testing.assert_allclose(error, leading, rtol=LEADING_ORDER_TOL)
    rel = error / ours["euler"][-1]
    print("angles at T_END", ours["euler"][-1], "RotorPy - ours", error, "relative", rel)
    print("leading order", leading, "position difference", ref["x"][-1] - ours["x"][-1])
    assert np.all(np.abs(rel) > 100 * REL_TOL)  # a real difference, not round-off


# --------------------------------------------------------------------------------------------
# The drag figures docs/model.md quotes from RotorPy (its parameter table, plant.kt, kt_axial and
# kr_lin): RotorPy's rotor drag with its Hummingbird coefficients, on our vehicle at hover.


def test_rotorpy_rotor_drag_at_our_hover_is_the_documented_kt_kt_axial_and_kr_lin():
    """RotorPy's rotor drag ``H_i = -Omega_i diag(k_d, k_d, k_z) v_i`` (``v_i``: rotor i's air
    velocity, body frame) with its Hummingbird ``k_d``, ``k_z`` and our constants, at our hover
    rotor speeds, read off its ``compute_body_wrench`` for a small body airspeed or roll / pitch
    rate: the linear coefficients docs/model.md quotes. Pass rules, stated before running: the
    horizontal force per m/s "about 0.18" within 0.16-0.20 kg/s, the vertical "about 0.34" within
    0.32-0.36 kg/s (so ``kt_axial`` = their difference within 0.14-0.18), the roll and pitch
    moments per rad/s "about 4e-3" within 3.5e-3-4.5e-3 N m s, and their decay rates
    (moment / inertia) within 1.7-2.5 /s ("1.8-2.4"). The moments failed that rule: 5.35e-3 N m s
    both (``k_z sum Omega_i y_i^2``: the rate's vertical air velocity at each rotor), with decay
    rates 2.39 and 1.79 /s; docs/model.md now says about 5.3e-3, checked within 5.0e-3-5.6e-3."""
    from rotorpy.vehicles.hummingbird_params import quad_params as humming

    params = {**_rotorpy_params(P), **{k: humming[k] for k in ("k_d", "k_z")}}
    params.update(c_Dx=0.0, c_Dy=0.0, c_Dz=0.0, k_h=0.0, k_flap=0.0)  # rotor drag alone
    state = {"x": np.zeros(3), "v": np.zeros(3), "q": np.array([0.0, 0.0, 0.0, 1.0]), "w": np.zeros(3)}
    vehicle = multirotor.Multirotor(params, {**state, "wind": np.zeros(3), "rotor_speeds": np.zeros(4)})
    speeds = np.full(4, math.sqrt(P.mass * P.g / 4.0 / P.cf))  # hover, rad/s
    e = 1e-3  # m/s or rad/s: the wrench is linear in both, so any small value reads the slope

    def wrench(airspeed=(0.0, 0.0, 0.0), rates=(0.0, 0.0, 0.0)):
        return vehicle.compute_body_wrench(np.array(rates), speeds, np.array(airspeed))

    F0, M0 = wrench()
    horizontal = [-(wrench(airspeed=v)[0][i] - F0[i]) / e for i, v in ((0, (e, 0, 0)), (1, (0, e, 0)))]
    vertical = -(wrench(airspeed=(0, 0, e))[0][2] - F0[2]) / e
    roll = -(wrench(rates=(e, 0, 0))[1][0] - M0[0]) / e
    pitch = -(wrench(rates=(0, e, 0))[1][1] - M0[1]) / e
    print(
        f"RotorPy at our hover: kt {horizontal} kg/s, vertical {vertical:.4f} kg/s, "
        f"roll {roll:.3e} N m s ({roll / P.Ix:.2f} /s), pitch {pitch:.3e} N m s ({pitch / P.Iy:.2f} /s)"
    )
    assert horizontal[0] == pytest.approx(horizontal[1], rel=1e-9)
    assert 0.16 <= horizontal[0] <= 0.20
    assert 0.32 <= vertical <= 0.36 and 0.14 <= vertical - horizontal[0] <= 0.18
    for moment, inertia in ((roll, P.Ix), (pitch, P.Iy)):
        assert 5.0e-3 <= moment <= 5.6e-3
        assert 1.7 <= moment / inertia <= 2.5
