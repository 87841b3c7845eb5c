"""References for the plant's exact rigid body (``SimConfig.kinematics = "rigid_body"``).

Shared by ``tests/test_rigid_body.py`` and ``benchmarks/rigid_body.py``:

* :func:`from_rotorpy`, THE mapping of a RotorPy parameter dict (``rotorpy.vehicles.*_params``)
  to our parameters, by dotted path; :func:`to_rotorpy`, ours to RotorPy's (for a vehicle
  RotorPy has no file of, the AR.Drone 2.0).
* Manoeuvres (:data:`MANOEUVRES`): per-rotor thrust schedules, piecewise constant, the rotors at
  their commands at every switch, so neither actuator model acts (ours lags thrust, RotorPy rotor
  speed: the two agree only to first order in a step).
* Three integrations of a manoeuvre, each returning the same samples (every :data:`EVERY`
  control periods): ours (:func:`ours`, ``plant.advance_control_period``, RK4 at 400 Hz, either
  kinematics, float64 by default), an independent scipy integration of the rigid body in
  rotation-matrix form ``R' = R hat(w)`` with Euler's equations and the moments from the rotor
  geometry (:func:`scipy_rigid_body`, DOP853 at rtol 1e-12), and RotorPy's ``Multirotor``
  (:func:`rotorpy_flight`, its quaternion, ``aero=False``, DOP853 at rtol 1e-11).

Drag is off in all three (ours ``kt = kr = kt_axial = kr_lin = 0``; RotorPy ``aero=False``): the
rigid body is what is compared. The samples: position ``x``, velocity ``v`` (world frame), ZYX
angles ``euler`` = (phi, theta, psi) and body rates ``w`` = (p, q, r) (ours from the Euler rates,
``plant.body_rates``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import partial

import jax
import numpy as np
from scipy.integrate import solve_ivp
from scipy.spatial.transform import Rotation

from mfsmc_jax.flight import plant
from mfsmc_jax.flight.plant import Inputs, PlantState, Rotors
from mfsmc_jax.params import ActuatorParams, QuadParams

DT = 1.0 / 400.0  # our control period, one RK4 step each (as the closed loop)
EVERY = 4  # samples every 4 periods (10 ms, RotorPy's step)
G = 9.81  # RotorPy's gravity (hard-coded there)
GROUPS = {
    "x": ("x", "y", "z"),
    "v": ("xd", "yd", "zd"),
    "euler": ("phi", "theta", "psi"),
    "w": ("p", "q", "r"),
}
SCIPY_TOL = {"method": "DOP853", "rtol": 1e-12, "atol": 1e-14}
ROTORPY_TOL = {"method": "DOP853", "rtol": 1e-11, "atol": 1e-13}
NO_DRAG = {"plant.kt": 0.0, "plant.kr": 0.0, "plant.kt_axial": 0.0, "plant.kr_lin": 0.0}


# --------------------------------------------------------------------------------------------
# Parameters


def from_rotorpy(qp: dict) -> dict[str, float]:
    """Our parameters (dotted paths) of a RotorPy parameter dict; the one mapping.

    Exact (the rigid body and rotors): ``plant.mass``, ``Ix, Iy, Iz`` (RotorPy's products of
    inertia must be 0), ``plant.arm`` (the rotors' distance from the centre: RotorPy's four
    ``rotor_pos`` must be our X layout, front-left, front-right, rear-right, rear-left at
    ``arm (+-1, +-1, 0) / sqrt 2``, and ``rotor_directions`` (1, -1, 1, -1), our mixer's),
    ``plant.cf = k_eta``, ``plant.ct = k_m`` (our yaw moment ``(ct/cf) T`` is its ``k_m w^2``),
    ``plant.g`` = 9.81 (RotorPy's), ``plant.t_max = k_eta rotor_speed_max^2``.

    First order: ``actuator.tau = tau_m``. RotorPy lags the rotor SPEED, ``w' = (w_c - w)/tau_m``;
    with ``T = k_eta w^2`` a small thrust step lags with the same time constant, a large one not.

    Linearised at hover (rotor speed ``W = sqrt(m g / (4 k_eta))``), RotorPy's rotor drag
    ``H_i = -W diag(k_d, k_d, k_z) v_i`` on each rotor's body-frame air velocity ``v_i``:
    ``plant.kt = 4 k_d W`` (horizontal, body frame), ``plant.kt_axial = 4 (k_z - k_d) W`` (along
    the rotor axis; NEGATIVE when ``k_z < k_d``, as for RotorPy's Crazyflie, which our limits
    refuse), ``plant.kr_lin = 2 k_z W arm^2`` (roll and pitch rate damping), ``plant.kr = 0`` (no
    quadratic rotational drag in RotorPy). No counterpart in our plant: its yaw damping from rotor
    drag ``4 k_d W arm^2`` [N m s], the parasitic drag ``c_D`` (quadratic in the airspeed), the
    translational lift ``k_h`` and the flapping moment ``k_flap``.
    """
    for k in ("Ixy", "Ixz", "Iyz"):
        if qp.get(k, 0.0) != 0.0:
            raise ValueError(f"{k} = {qp[k]}: our plant has principal axes only (products of inertia 0)")
    if qp.get("num_rotors", 4) != 4:
        raise ValueError(f"num_rotors = {qp['num_rotors']}: our plant is a quadrotor")
    pos = [np.asarray(qp["rotor_pos"][f"r{i}"], float) for i in range(1, 5)]
    arm = float(np.linalg.norm(pos[0]))
    a = arm / math.sqrt(2.0)
    layout = [(a, a, 0.0), (a, -a, 0.0), (-a, -a, 0.0), (-a, a, 0.0)]
    if not all(np.allclose(r, want, rtol=1e-9, atol=1e-12) for r, want in zip(pos, layout)):
        raise ValueError(f"rotor_pos {pos}: not our X layout (FL, FR, RR, RL at arm/sqrt 2)")
    if list(np.asarray(qp["rotor_directions"])) != [1, -1, 1, -1]:
        raise ValueError(f"rotor_directions {qp['rotor_directions']}: ours are (1, -1, 1, -1)")
    m, k_eta = float(qp["mass"]), float(qp["k_eta"])
    hover = math.sqrt(m * G / (4.0 * k_eta))
    k_d, k_z = float(qp.get("k_d", 0.0)), float(qp.get("k_z", 0.0))
    return {
        "plant.mass": m,
        "plant.Ix": float(qp["Ixx"]),
        "plant.Iy": float(qp["Iyy"]),
        "plant.Iz": float(qp["Izz"]),
        "plant.arm": arm,
        "plant.cf": k_eta,
        "plant.ct": float(qp["k_m"]),
        "plant.g": G,
        "plant.t_max": k_eta * float(qp["rotor_speed_max"]) ** 2,
        "actuator.tau": float(qp["tau_m"]),
        "plant.kt": 4.0 * k_d * hover,
        "plant.kt_axial": 4.0 * (k_z - k_d) * hover,
        "plant.kr_lin": 2.0 * k_z * hover * arm**2,
        "plant.kr": 0.0,
    }


def to_rotorpy(p: QuadParams, tau: float) -> dict:
    """RotorPy's parameter dict of our plant ``p`` (rigid body and rotors; no aerodynamics)."""
    a = p.arm / math.sqrt(2.0)
    return {
        "mass": p.mass,
        "Ixx": p.Ix,
        "Iyy": p.Iy,
        "Izz": p.Iz,
        "Ixy": 0.0,
        "Ixz": 0.0,
        "Iyz": 0.0,
        "num_rotors": 4,
        "rotor_pos": {
            "r1": np.array([a, a, 0.0]),
            "r2": np.array([a, -a, 0.0]),
            "r3": np.array([-a, -a, 0.0]),
            "r4": np.array([-a, a, 0.0]),
        },
        "rotor_directions": np.array([1, -1, 1, -1]),
        "k_eta": p.cf,
        "k_m": p.ct,
        "tau_m": tau,
        "rotor_speed_min": 0.0,
        "rotor_speed_max": math.sqrt(p.t_max / p.cf),
    }


def plant_of(values: dict[str, float]) -> QuadParams:
    """Our ``QuadParams`` from :func:`from_rotorpy`'s values, drag off (the comparison's plant)."""
    fields = {k.split(".", 1)[1]: v for k, v in {**values, **NO_DRAG}.items() if k.startswith("plant.")}
    return QuadParams(**fields)


def vehicles() -> dict[str, tuple[QuadParams, dict]]:
    """The compared vehicles: ``name -> (our plant, RotorPy's dict)``, drag off. ``ardrone2``: our
    constants (RotorPy has no file of it); ``crazyflie``, ``hummingbird``: RotorPy's own files,
    mapped by :func:`from_rotorpy`."""
    from rotorpy.vehicles.crazyflie_params import quad_params as crazyflie
    from rotorpy.vehicles.hummingbird_params import quad_params as hummingbird

    ours = QuadParams(kt=0.0, kr=0.0)
    out = {"ardrone2": (ours, to_rotorpy(ours, ActuatorParams().tau))}
    for name, qp in (("crazyflie", crazyflie), ("hummingbird", hummingbird)):
        out[name] = (plant_of(from_rotorpy(qp)), qp)
    return out


# --------------------------------------------------------------------------------------------
# Manoeuvres


@dataclass(frozen=True)
class Manoeuvre:
    """Piecewise-constant generalised inputs: segment ``j`` holds hover thrust plus ``dU``
    ``(dU1 / (m g), dU2..dU4 / (I A))`` for ``seconds[j]``; ``amp`` A [rad] scales the moments."""

    amp: float
    seconds: tuple[float, ...]
    steps: tuple[tuple[float, float, float, float], ...]  # per segment: thrust fraction, moment signs


def _step(axis: int, amp: float) -> Manoeuvre:
    # a constant moment for 1 s: that axis alone reaches amp (angle = (M / I) t^2 / 2)
    row = [0.0, 0.0, 0.0, 0.0]
    row[axis] = 0.02 if axis == 0 else 2.0
    return Manoeuvre(amp, (1.0,), (tuple(row),))


def _combined(amp: float) -> Manoeuvre:
    # roll, pitch and yaw doublets together: each axis alone would rotate to amp over 1 s and
    # stop (+4 amp I for 0.5 s, -4 amp I for 0.5 s), then 0.5 s with no moment
    return Manoeuvre(
        amp, (0.5, 0.5, 0.5), ((0.0, 4.0, 4.0, 4.0), (0.0, -4.0, -4.0, -4.0), (0.0, 0.0, 0.0, 0.0))
    )


MANOEUVRES = {
    "roll_step": _step(1, 0.35),
    "pitch_step": _step(2, 0.35),
    "yaw_step": _step(3, 0.35),
    "collective_step": _step(0, 0.35),  # +2% hover thrust (amp unused)
    "combined_0.1": _combined(0.1),
    "combined_0.35": _combined(0.35),
}


def thrust_schedule(man: Manoeuvre, p: QuadParams) -> np.ndarray:
    """Rotor thrusts per control period, ``(n_periods, 4)`` [N], through our mixer's inverse."""
    rows = []
    for sec, (f, m2, m3, m4) in zip(man.seconds, man.steps):
        a = man.amp
        U = Inputs(p.mass * p.g * (1.0 + f), m2 * p.Ix * a, m3 * p.Iy * a, m4 * p.Iz * a)
        T = np.array([float(t) for t in plant.unmix(U, p)])
        rows.append(np.tile(T, (round(sec / DT), 1)))
    return np.vstack(rows)


# --------------------------------------------------------------------------------------------
# Integrations


@partial(jax.jit, static_argnames=("kinematics",))
def _our_flight(s0: PlantState, cmds, p: QuadParams, act: ActuatorParams, kinematics: str):
    def tick(s, cmd):
        T = Rotors(cmd[0], cmd[1], cmd[2], cmd[3])
        s = s._replace(T1=T.T1, T2=T.T2, T3=T.T3, T4=T.T4)  # the rotors jump to the command
        s = plant.advance_control_period(s, T, T, 0.0, DT, 1, p, act, kinematics=kinematics)
        return s, s

    return jax.lax.scan(tick, s0, cmds)[1]


def _samples(x, v, euler, w) -> dict[str, np.ndarray]:
    return {"x": np.asarray(x), "v": np.asarray(v), "euler": np.asarray(euler), "w": np.asarray(w)}


def ours(T: np.ndarray, p: QuadParams, kinematics: str, x64: bool = True) -> dict[str, np.ndarray]:
    """Our plant through the schedule ``T`` from hover at rest, sampled every EVERY periods."""
    dtype = np.float64 if x64 else np.float32
    with jax.enable_x64(x64):
        pp = QuadParams(*(dtype(v) for v in p))
        s0 = PlantState(*(dtype(v) for v in (0.0,) * 12 + tuple(T[0])))
        traj = _our_flight(s0, T.astype(dtype), pp, ActuatorParams(dtype(0.25)), kinematics)
        rows = np.stack([np.asarray(c, np.float64) for c in traj], axis=1)
    rows = np.vstack([np.array([float(v) for v in s0]), rows])[::EVERY]
    s = PlantState(*rows.T)
    tr = plant.Trig(
        np.sin(s.phi), np.cos(s.phi), np.sin(s.theta), np.cos(s.theta), np.sin(s.psi), np.cos(s.psi)
    )
    w = np.stack(plant.body_rates(s, tr), axis=1)
    return _samples(rows[:, 0:3], rows[:, 6:9], rows[:, 3:6], w)


def _hat(w):
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def scipy_rigid_body(T: np.ndarray, qp: dict) -> dict[str, np.ndarray]:
    """The rigid body in rotation-matrix form, from RotorPy's parameter dict ``qp`` (its rotor
    geometry and coefficients, not our mixer), integrated segment by segment with scipy's DOP853
    at rtol 1e-12: ``x' = v``, ``m v' = R (sum T_i) e_z - m g e_z``, ``R' = R hat(w)``,
    ``I w' = M - w x I w``, ``M = sum r_i x T_i e_z + dir_i (k_m / k_eta) T_i e_z``."""
    m = float(qp["mass"])
    inertia = np.diag([qp["Ixx"], qp["Iyy"], qp["Izz"]]).astype(float)
    inv = np.linalg.inv(inertia)
    pos = [np.asarray(qp["rotor_pos"][f"r{i}"], float) for i in range(1, 5)]
    dirs = np.asarray(qp["rotor_directions"], float)
    k = qp["k_m"] / qp["k_eta"]
    ez = np.array([0.0, 0.0, 1.0])

    def rhs(_t, y, thrusts):
        R, w = y[6:15].reshape(3, 3), y[15:18]
        M = sum(np.cross(r, t * ez) + d * k * t * ez for r, t, d in zip(pos, thrusts, dirs))
        v_dot = R @ (np.sum(thrusts) * ez) / m - G * ez
        return np.concatenate([y[3:6], v_dot, (R @ _hat(w)).ravel(), inv @ (M - np.cross(w, inertia @ w))])

    y = np.concatenate([np.zeros(6), np.eye(3).ravel(), np.zeros(3)])
    out = [y]
    # segments of equal thrust, integrated as one ODE each, sampled every EVERY periods
    edges = [0] + [i for i in range(1, len(T)) if np.any(T[i] != T[i - 1])] + [len(T)]
    for a, b in zip(edges[:-1], edges[1:]):
        t_eval = DT * np.arange(a, b + 1, EVERY)[1:]
        sol = solve_ivp(rhs, (DT * a, DT * b), y, t_eval=t_eval, args=(T[a],), **SCIPY_TOL)
        out.extend(sol.y.T)
        y = sol.y[:, -1]
    Y = np.array(out)
    euler = Rotation.from_matrix(Y[:, 6:15].reshape(-1, 3, 3)).as_euler("ZYX")[:, ::-1]
    return _samples(Y[:, 0:3], Y[:, 3:6], euler, Y[:, 15:18])


def rotorpy_rest(rotor_speeds: np.ndarray) -> dict:
    """RotorPy's state dict at the origin, level and at rest, no wind, the rotors at ``rotor_speeds``
    (every array its own: RotorPy's steps may write into them)."""
    state = {k: np.zeros(3) for k in ("x", "v", "w", "wind")}
    return {**state, "q": np.array([0.0, 0.0, 0.0, 1.0]), "rotor_speeds": np.array(rotor_speeds, dtype=float)}


def rotorpy_flight(T: np.ndarray, qp: dict) -> dict[str, np.ndarray]:
    """RotorPy's ``Multirotor`` (``aero=False``) through the schedule, a step of EVERY periods at a
    time; at each step the rotor speeds are set to the command (``sqrt(T / k_eta)``), so its
    motor lag never acts (the schedule switches on its steps)."""
    from rotorpy.vehicles import multirotor

    params = {**qp, "rotor_speed_max": 1e5}  # no clip of the command (ours does not clip here)
    speeds = np.sqrt(T / qp["k_eta"])
    state = rotorpy_rest(speeds[0])
    vehicle = multirotor.Multirotor(
        params, state, "cmd_motor_speeds", aero=False, integrator_kwargs=ROTORPY_TOL
    )
    rows = [dict(state)]
    for i in range(0, len(T), EVERY):
        assert np.all(speeds[i : i + EVERY] == speeds[i]), "the schedule switches between RotorPy's steps"
        state = {**state, "rotor_speeds": speeds[i].copy()}
        state = vehicle.step(state, {"cmd_motor_speeds": speeds[i]}, EVERY * DT)
        rows.append(state)
    euler = np.array([Rotation.from_quat(s["q"]).as_euler("ZYX")[::-1] for s in rows])
    return _samples([s["x"] for s in rows], [s["v"] for s in rows], euler, [s["w"] for s in rows])


def max_errors(got: dict, want: dict) -> dict[str, float]:
    """Largest absolute difference per state (12 names: x y z, xd yd zd, phi theta psi, p q r)."""
    out = {}
    for g, names in GROUPS.items():
        err = np.max(np.abs(got[g] - want[g]), axis=0)
        out.update({n: float(e) for n, e in zip(names, err)})
    return out


def response_sizes(want: dict) -> dict[str, float]:
    """Largest absolute value per state over the flight (the reference's response size)."""
    out = {}
    for g, names in GROUPS.items():
        out.update({n: float(e) for n, e in zip(names, np.max(np.abs(want[g]), axis=0))})
    return out
