"""Plant (plant.py) against mechanics and numerical analysis.

References used: exact equilibria (hover, free fall), the closed-form free fall with linear drag,
the rotor moments recomputed from the documented rotor positions (``r_i x T_i e_z``), the measured
convergence order of RK4 against a very fine float64 run of an independent textbook RK4 of the
16-state ODE (rotor lag included as an ODE), the analytic first-order rotor lag for
the exact fractional transport delay, and the sensor noise levels (for the substep count).

Everything numerical runs in float64 (``x64`` fixture), where RK4's error can be seen far below
float32 round-off. Float64 plant calls are either eager (a few dozen RK4 steps) or go through the
jitted helpers of this module, each compiled once.
"""

from __future__ import annotations

import math
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import mfsmc_jax as mj
from mfsmc_jax.flight import plant, sensors
from mfsmc_jax.flight.plant import Inputs, PlantState, Rotors
from mfsmc_jax.params import ActuatorParams, QuadParams, SensorParams

P = QuadParams()
ACT = ActuatorParams()
DT = 1.0 / 400.0
N_REPLAY = 2000  # ticks of every replay below (5 s at 400 Hz): one compile for all of them
BUF = 10  # delay-line length (SimConfig().buffer_len for max_delay = 20 ms)
T_HOVER = P.mass * P.g / 4.0


def _state(
    x=0.0,
    y=0.0,
    z=1.0,
    phi=0.0,
    theta=0.0,
    psi=0.0,
    xd=0.0,
    yd=0.0,
    zd=0.0,
    phid=0.0,
    thetad=0.0,
    psid=0.0,
    T=(T_HOVER,) * 4,
) -> PlantState:
    v = (x, y, z, phi, theta, psi, xd, yd, zd, phid, thetad, psid, *T)
    return PlantState(*(np.float64(a) for a in v))


def _rotors(values) -> Rotors:
    return Rotors(*(np.float64(a) for a in values))


def _vec(s) -> np.ndarray:
    return np.array([float(a) for a in s])


# --------------------------------------------------------------------------------------------
# Independent reference integrator and jitted float64 helpers (call them inside ``x64`` only)


def _ode(s: PlantState, cmd: Rotors, p, act) -> PlantState:
    """The 16-state ODE of docs/model.md §1-2: Eqs. 15-16 plus Tdot = (Tcmd - T) / tau."""
    acc = plant.rigid_body_accelerations(s, p)
    lag = tuple((c - t) / act.tau for c, t in zip(cmd, (s.T1, s.T2, s.T3, s.T4)))
    return PlantState(s.xd, s.yd, s.zd, s.phid, s.thetad, s.psid, *acc, *lag)


def _rk4(s: PlantState, cmd: Rotors, h, p, act) -> PlantState:
    """Textbook RK4 on :func:`_ode`, rotor lag included (not plant.py's exact-lag scheme)."""

    def ax(a, k, x):
        return PlantState(*(xi + a * ki for xi, ki in zip(x, k)))

    k1 = _ode(s, cmd, p, act)
    k2 = _ode(ax(0.5 * h, k1, s), cmd, p, act)
    k3 = _ode(ax(0.5 * h, k2, s), cmd, p, act)
    k4 = _ode(ax(h, k3, s), cmd, p, act)
    return PlantState(
        *(x + h / 6.0 * (a + 2.0 * b + 2.0 * c + d) for x, a, b, c, d in zip(s, k1, k2, k3, k4))
    )


@jax.jit
def _fine(s, cmd, duration, n, p, act):
    """``n`` (traced) reference RK4 steps of length ``duration / n`` with a constant command."""
    h = duration / n
    return jax.lax.fori_loop(0, n, lambda i, x: _rk4(x, cmd, h, p, act), s)


def _advance(s, before, after, switch, dt, substeps, p=P, act=ACT):
    """plant.advance_control_period, the code under test."""
    return plant.advance_control_period(s, before, after, switch, dt, substeps, p, act)


def _hold(s, cmd, duration, periods, substeps=1, p=P, act=ACT):
    """``periods`` control periods of ``duration / periods`` with a constant command (eager)."""
    for _ in range(periods):
        s = _advance(s, cmd, cmd, 0.0, duration / periods, substeps, p, act)
    return s


def _delayed_pieces(cmds: Rotors, delay, dt):
    """Per tick k: the commands before and after the switch, as the delay line delivers them."""
    m, switch = plant.delay_split(delay, dt)
    first = Rotors(*(c[0] for c in cmds))

    def push(line, cmd):
        before, after, line = plant.delay_push_read(line, cmd, m)
        return line, (before, after)

    _, (before, after) = jax.lax.scan(push, plant.delay_init(first, BUF), cmds)
    return before, after, switch


@partial(jax.jit, static_argnames=("substeps",))
def _replay(s0, cmds: Rotors, delay, p, act, substeps: int):
    """The plant path of the closed loop: delay line + ``advance_control_period``, open loop.

    ``cmds`` holds the saturated rotor commands issued at t_k (leaves of shape (N_REPLAY,)).
    Returns the states at t_1 ... t_N.
    """
    before, after, switch = _delayed_pieces(cmds, delay, DT)

    def tick(s, c):
        s = _advance(s, c[0], c[1], switch, DT, substeps, p, act)
        return s, s

    return jax.lax.scan(tick, s0, (before, after))[1]


@jax.jit
def _replay_fine(s0, cmds: Rotors, delay, n, p, act):
    """Reference for :func:`_replay`: each piece of each period in ``n`` reference RK4 steps."""
    before, after, switch = _delayed_pieces(cmds, delay, DT)

    def tick(s, c):
        s = _fine(s, c[0], switch, n, p, act)
        s = _fine(s, c[1], DT - switch, n, p, act)
        return s, s

    return jax.lax.scan(tick, s0, (before, after))[1]


def _step_commands(k0, old, new) -> Rotors:
    k = np.arange(N_REPLAY)
    return Rotors(*(np.where(k < k0, o, n).astype(np.float64) for o, n in zip(old, new)))


# --------------------------------------------------------------------------------------------
# Equilibria and exact solutions


def test_hover_is_an_exact_equilibrium(x64):
    """Level, at rest, rotors at m g / 4 and commanded there: nothing moves, at any yaw/position."""
    s0 = _state(x=0.3, y=-0.2, z=1.5, psi=0.7)
    acc = np.array([float(a) for a in plant.rigid_body_accelerations(s0, P)])
    np.testing.assert_allclose(acc, 0.0, rtol=0, atol=1e-14)
    cmds = _step_commands(0, [T_HOVER] * 4, [T_HOVER] * 4)
    states = _replay(s0, cmds, 0.003, P, ACT, substeps=1)  # 2000 periods = 5 s
    drift = np.max(np.abs(np.stack([np.asarray(a) for a in states]) - _vec(s0)[:, None]), axis=1)
    np.testing.assert_allclose(drift, 0.0, rtol=0, atol=1e-12)


@pytest.mark.parametrize("phi, theta, psi", [(0.0, 0.0, 0.0), (0.4, -0.3, 1.1)])
def test_free_fall_from_rest(phi, theta, psi, x64):
    """Zero thrust at zero velocity: zdd = -g whatever the attitude, nothing else accelerates."""
    s = _state(phi=phi, theta=theta, psi=psi, T=(0.0,) * 4)
    acc = np.array([float(a) for a in plant.rigid_body_accelerations(s, P)])
    np.testing.assert_allclose(acc, [0.0, 0.0, -P.g, 0.0, 0.0, 0.0], rtol=0, atol=1e-15)


def test_free_fall_with_drag_matches_closed_form(x64):
    """1 s of free fall with linear drag: v = -(g/c)(1 - e^{-ct}), c = k_t/m, and its integral."""
    s = _hold(_state(z=10.0, T=(0.0,) * 4), _rotors([0.0] * 4), 1.0, 40)
    c, t = P.kt / P.mass, 1.0
    v = -(P.g / c) * (1.0 - math.exp(-c * t))
    z = 10.0 - (P.g / c) * (t - (1.0 - math.exp(-c * t)) / c)
    # 40 RK4 steps of h = 25 ms, each off by about (c h)^5 / 120 * g / c = 1e-10
    assert float(s.zd) == pytest.approx(v, abs=1e-8)
    assert float(s.z) == pytest.approx(z, abs=1e-8)
    # without drag RK4 is exact for the parabola (to round-off)
    s = _hold(_state(z=10.0, T=(0.0,) * 4), _rotors([0.0] * 4), 1.0, 3, p=P._replace(kt=0.0))
    assert float(s.z) == pytest.approx(10.0 - P.g / 2, abs=1e-12)
    assert float(s.zd) == pytest.approx(-P.g, abs=1e-12)


def test_body_frame_drag_and_linear_rate_damping(x64, rng):
    """The options ``kt_axial`` and ``kr_lin`` against the matrix form they document: linear
    drag ``R diag(kt, kt, kt + kt_axial) R^T v`` (rotation matrix built here from the ZYX angles)
    and ``kr_lin`` on roll and pitch only; both zero give the isotropic default bit for bit."""
    p = P._replace(kt_axial=0.16, kr_lin=4e-3)
    for _ in range(3):
        ang, vel, rates = rng.normal(size=3) * 0.4, rng.normal(size=3), rng.normal(size=3)
        T = rng.uniform(0.5, 1.5, size=4)
        s = _state(
            phi=ang[0],
            theta=ang[1],
            psi=ang[2],
            xd=vel[0],
            yd=vel[1],
            zd=vel[2],
            phid=rates[0],
            thetad=rates[1],
            psid=rates[2],
            T=tuple(T),
        )
        acc = np.array([float(a) for a in plant.rigid_body_accelerations(s, p)])
        base = np.array([float(a) for a in plant.rigid_body_accelerations(s, P)])
        c, sn = np.cos(ang), np.sin(ang)
        Rx = np.array([[1, 0, 0], [0, c[0], -sn[0]], [0, sn[0], c[0]]])
        Ry = np.array([[c[1], 0, sn[1]], [0, 1, 0], [-sn[1], 0, c[1]]])
        Rz = np.array([[c[2], -sn[2], 0], [sn[2], c[2], 0], [0, 0, 1]])
        R = Rz @ Ry @ Rx
        K = np.diag([p.kt, p.kt, p.kt + p.kt_axial])
        # the default's isotropic drag kt v is in base; the option adds R K R^T v - kt v
        extra = -(R @ K @ R.T @ vel - p.kt * vel) / p.mass
        np.testing.assert_allclose(acc[:3] - base[:3], extra, rtol=1e-12, atol=1e-15)
        damp = -p.kr_lin * rates[:2] / np.array([P.Ix, P.Iy])
        np.testing.assert_allclose(acc[3:5] - base[3:5], damp, rtol=1e-12, atol=1e-15)
        assert acc[5] == base[5]
    zero = np.array(
        [float(a) for a in plant.rigid_body_accelerations(s, P._replace(kt_axial=0.0, kr_lin=0.0))]
    )
    assert np.array_equal(zero, base)


# --------------------------------------------------------------------------------------------
# Mixing, directions, saturation


def test_mix_unmix_round_trip(x64, rng):
    U = Inputs(*(jnp.asarray(v) for v in rng.normal(size=(4, 100)) * [[4.0], [0.1], [0.1], [0.01]]))
    back = plant.mix(plant.unmix(U, P), P)
    for a, b in zip(back, U):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=0, atol=1e-14)
    T = Rotors(*(jnp.asarray(v) for v in rng.uniform(0.0, 2.4, size=(4, 100))))
    back = plant.unmix(plant.mix(T, P), P)
    for a, b in zip(back, T):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=0, atol=1e-14)


def test_mixing_matches_rotor_geometry(x64, rng):
    """U2, U3 are the x and y components of sum r_i x (T_i e_z) for the documented rotor positions;
    U4 is +k T for the clockwise rotors (1, 3), -k T for the others (reaction torque)."""
    a = P.arm / math.sqrt(2.0)
    pos = np.array([[a, a, 0.0], [a, -a, 0.0], [-a, -a, 0.0], [-a, a, 0.0]])  # FL FR RR RL
    spin = np.array([1.0, -1.0, 1.0, -1.0])  # CW -> +z reaction on the body
    T = rng.uniform(0.0, 2.4, size=4)
    moment = np.sum(np.cross(pos, np.outer(T, [0.0, 0.0, 1.0])), axis=0)
    U = plant.mix(_rotors(T), P)
    assert float(U.U1) == pytest.approx(T.sum(), rel=1e-14)
    assert float(U.U2) == pytest.approx(moment[0], rel=1e-13)
    assert float(U.U3) == pytest.approx(moment[1], rel=1e-13)
    assert float(U.U4) == pytest.approx(P.ct / P.cf * np.dot(spin, T), rel=1e-13)


# axis index, which rotors carry more thrust (plant.py docstring), angle and lateral-velocity sign
DIRECTIONS = {
    "roll": (1, (0, 3), "phi", ("yd", -1.0)),  # left rotors up; thrust tilts to -y
    "pitch": (2, (2, 3), "theta", ("xd", +1.0)),  # rear rotors up, nose down; thrust to +x
    "yaw": (3, (0, 2), "psi", None),  # clockwise rotors (front-left, rear-right)
}


@pytest.mark.parametrize("axis", list(DIRECTIONS))
def test_positive_moment_turns_the_documented_way(axis, x64):
    i, strong, angle, lateral = DIRECTIONS[axis]
    M = [0.0, 0.01, 0.01, 0.002][i]  # N m
    u = [P.mass * P.g, 0.0, 0.0, 0.0]
    u[i] = M
    T = np.array([float(t) for t in plant.unmix(Inputs(*map(np.float64, u)), P)])
    weak = [j for j in range(4) if j not in strong]
    assert min(T[list(strong)]) > max(T[weak])
    np.testing.assert_allclose(T.sum(), P.mass * P.g, rtol=1e-14)
    # start level at rest with the rotors already at these thrusts and commanded to stay
    s0 = _state(T=T)
    s = _hold(s0, _rotors(T), 0.5, 50)
    inertia = {"phi": P.Ix, "theta": P.Iy, "psi": P.Iz}[angle]
    assert float(getattr(s, angle)) > 0.5 * (M / inertia) * 0.5**2 / 2  # turned the right way
    for other in {"phi", "theta", "psi"} - {angle}:
        assert float(getattr(s, other)) == pytest.approx(0.0, abs=1e-12)  # and only that way
    if lateral is not None:
        name, sign = lateral
        assert sign * float(getattr(s, name)) > 0.0


def test_saturation_clips_and_reports(x64):
    t_max = P.t_max
    inside = _rotors([0.0, 1.0, t_max, 2.0])
    out, hit = plant.saturate(inside, P)
    assert not bool(hit)
    np.testing.assert_array_equal(_vec(out), _vec(inside))
    for bad, expected in (
        ([-0.5, 1.0, 1.0, 1.0], [0.0, 1.0, 1.0, 1.0]),
        ([1.0, 1.0, 1.0, 3.0], [1.0, 1.0, 1.0, t_max]),
        ([-1.0, 9.0, 1.0, 1.0], [0.0, t_max, 1.0, 1.0]),
    ):
        out, hit = plant.saturate(_rotors(bad), P)
        assert bool(hit)
        np.testing.assert_array_equal(_vec(out), expected)


# --------------------------------------------------------------------------------------------
# RK4 convergence order


def _fitted_order(hs, errs) -> float:
    return float(np.polyfit(np.log(hs), np.log(errs), 1)[0])


# A manoeuvre with every state moving: tilted, spinning, drifting, rotors lagging toward a
# different command. The commanded moments have the sign of the rates, so no rate crosses zero
# (the rotational drag kr w|w| has a kink in its second derivative at w = 0; see the case below).
T_START = tuple(float(t) for t in plant.unmix(Inputs(3.8, 0.004, -0.004, 0.002), P))
C_A = tuple(float(t) for t in plant.unmix(Inputs(5.0, 0.03, -0.02, 0.01), P))
C_B = tuple(float(t) for t in plant.unmix(Inputs(3.0, 0.01, -0.03, 0.004), P))
MANOEUVRE = dict(
    x=0.1,
    y=-0.2,
    z=1.0,
    phi=0.3,
    theta=-0.2,
    psi=0.1,
    xd=0.5,
    yd=-0.3,
    zd=0.2,
    phid=2.0,
    thetad=-1.5,
    psid=1.0,
)
ORDER_CASES = {
    # name: (rotor start, command, kr, expected order)
    "rates keep their sign": (T_START, C_A, P.kr, 4.0),
    # the same rotors with kr = 0 make the pitch rate cross zero: fine without the kink.
    # (With kr > 0 and that crossing, the RHS is only C1 in time: the step that straddles the
    # crossing is locally O(h^3), and the measured order falls to 2.5-3 depending on where the
    # crossing lies in the step. That is the drag law's smoothness, not an integrator defect.)
    "rate crosses zero, kr = 0": ((0.8, 1.2, 1.0, 1.3), (1.5, 0.6, 1.3, 0.9), 0.0, 4.0),
}


@pytest.mark.parametrize("case", list(ORDER_CASES))
def test_rk4_order_fixed_horizon(case, x64):
    """A constant command over 0.2 s in 8..64 substeps (advance_control_period with no switch)
    against 8192 textbook RK4 steps of the 16-state ODE: fitted order 4 (measured 4.01, 4.03)."""
    t0, cmd, kr, expected = ORDER_CASES[case]
    p = P._replace(kr=kr)
    s0, c = _state(**MANOEUVRE, T=t0), _rotors(cmd)
    horizon = 0.2
    ref = _vec(_fine(s0, c, horizon, 8192, p, ACT))
    ns = (8, 16, 32, 64)
    errs = [np.max(np.abs(_vec(_advance(s0, c, c, 0.0, horizon, n, p)) - ref)) for n in ns]
    order = _fitted_order([horizon / n for n in ns], errs)
    print(f"{case}: errors {errs}, fitted order {order:.2f}")
    assert abs(order - expected) < 0.3
    assert errs[-1] < 1e-8  # and it does converge to the fine run


def _switching_run(s0, switch, dt, n_periods, substeps=None):
    """Commands alternating between two rotor sets, switching at ``switch`` inside every period.

    ``substeps=None``: the reference, each piece in 2048 textbook RK4 steps of the 16-state ODE.
    """
    ca, cb = _rotors(C_A), _rotors(C_B)
    s = s0
    for k in range(n_periods):
        before, after = (ca, cb) if k % 2 == 0 else (cb, ca)
        if substeps is None:
            s = _fine(_fine(s, before, switch, 2048, P, ACT), after, dt - switch, 2048, P, ACT)
        else:
            s = _advance(s, before, after, switch, dt, substeps)
    return _vec(s)


def test_rk4_order_with_command_switch_inside_each_period(x64):
    """advance_control_period with the rotor command jumping inside every period converges at
    least at second order, as plant.py documents.

    10 periods of dt = 20 ms; the switch sits at 0.37 of the first substep (so at the same place
    relative to the RK4 step for every substep count; the reference is recomputed for each).
    Measured with the current plant.py, which takes one RK4 step across the switch (the thrust,
    hence the acceleration, has a kink there): order 2.0. The velocities' local error at the
    switch step is O(h^2 |a - b| / (tau m)) (Simpson's rule on a kink; measured 2.0, positions
    3.0; exactly at 1/3 or 2/3 of the step the leading term happens to vanish). A scheme that
    splits the step at the switch (the first plant.py) measured 4.0 on the same manoeuvre. If the
    switch were misplaced or the two commands swapped, the error would not converge at all.
    """
    s0 = _state(**MANOEUVRE, T=T_START)
    dt, n_periods, ns = 0.02, 10, (1, 2, 4, 8)
    errs = []
    for n in ns:
        switch = 0.37 * dt / n
        ref = _switching_run(s0, switch, dt, n_periods)
        errs.append(np.max(np.abs(_switching_run(s0, switch, dt, n_periods, n) - ref)))
    order = _fitted_order([dt / n for n in ns], errs)
    print(f"errors {errs}, fitted order {order:.2f}")
    assert order > 1.8, f"order {order:.2f} with an in-period switch (errors {errs})"


@pytest.fixture(scope="module")
def default_flight(fly):
    """The default PID flight in float32, as the closed loop runs (set up before ``x64``)."""
    return fly(mj.default_params(), 0)[1]


def test_one_substep_is_enough_at_400_hz(default_flight, x64):
    """SimConfig.substeps = 1 against a fine reference, on the default closed-loop manoeuvre.

    The saturated rotor commands of the first 5 s of the default PID flight (climb, roll pulse,
    pitch sine, yaw ramp; default noise, bias and 3 ms delay) are replayed open loop through the
    delay line in float64, once as the closed loop integrates (``advance_control_period`` with one
    substep) and once with 64 reference RK4 steps per piece. Measured with the current plant.py
    (JAX 0.10, CPU), largest differences over the 5 s: 6.3e-8 m in z, 4.0e-8 rad in the angles,
    2.1e-8 rad/s in the rates, 1.9e-7 m/s^2 in specific force; against the sensor noise sigmas
    4e-3 m (sonar), 1e-3 rad (magnetometer), 3.5e-3 rad/s (gyro), 1.5e-3 m/s^2 (accelerometer)
    that is 1.6e-5, 4.0e-5, 6e-6 and 1.3e-4 of a sigma. Nearly all of it comes from the RK4 step
    that straddles the in-period command switch (with a 2-period or zero delay the same replay is
    off by about 1e-12 only). It is also far below the float32 round-off of the closed loop
    itself (about 4e-5 rad in roll after 3 s, see tests/test_reference_numpy.py). More substeps
    would buy nothing; the bound asserted is 1e-2 of a sigma.
    """
    params = mj.default_params()
    cols = default_flight
    assert cols["phi"].dtype == np.float32
    n = N_REPLAY
    U = Inputs(*(jnp.asarray(cols[f"U{i}"][:n], jnp.float64) for i in range(1, 5)))
    cmds, _ = plant.saturate(plant.unmix(U, P), P)
    names = PlantState._fields
    s0 = PlantState(*(np.float64(cols[f][0]) for f in names))
    one = _replay(s0, cmds, params.delay.input, P, ACT, substeps=1)
    ref = _replay_fine(s0, cmds, params.delay.input, 64, P, ACT)
    err = {f: float(np.max(np.abs(np.asarray(a) - np.asarray(b)))) for f, a, b in zip(names, one, ref)}

    # the replay is the flown manoeuvre (closed-loop float32 trace against the float64 replay),
    # within 3e-3 of the roll's range: the open-loop float64 replay of the float32 commands
    # drifts, 4.1e-4 rad by 5 s with the loop-shaped PID (range 0.30 rad), where the bound was
    # 1e-3 for the pole-placement PID's flight (changed after it failed on the new flight)
    flown, replay = cols["phi"][: n + 1], np.asarray(ref.phi)
    assert np.max(np.abs(replay[:-1] - flown[1:n])) < 3e-3 * np.ptp(cols["phi"])

    sp = SensorParams()
    acc_err = max(
        float(np.max(np.abs(np.asarray(a) - np.asarray(b))))
        for a, b in zip(sensors.ideal(one, P, sp)[3:6], sensors.ideal(ref, P, sp)[3:6])
    )
    ratios = {
        "z": err["z"] / sp.sonar_sigma,
        "angles": max(err["phi"], err["theta"], err["psi"]) / sp.mag_sigma,
        "rates": max(err["phid"], err["thetad"], err["psid"]) / sp.gyro_sigma,
        "specific force": acc_err / (sp.acc_sigma * P.g),
    }
    print("max |substeps=1 - fine|:", err, "specific force", acc_err, "ratio to sigma", ratios)
    for name, r in ratios.items():
        assert r < 1e-2, name


# --------------------------------------------------------------------------------------------
# Exact fractional transport delay


@pytest.mark.parametrize("periods", [0.0, 1.0, 1.2, 2.0, 2.7, 7.5])
def test_step_command_reaches_the_actuator_exactly_d_later(periods, x64):
    """A rotor command stepping at tick k0 leaves every rotor exactly at its old thrust until
    t_k0 + d, then the thrust follows T0 + dT (1 - exp(-(t - t_k0 - d) / tau)) (to RK4 accuracy,
    1e-12 here). A switch instant off by 1e-9 s would already show (dT 1e-9 / tau = 1.6e-9)."""
    d = periods * DT
    k0 = 10
    old = np.full(4, T_HOVER)
    new = old + np.array([0.3, -0.2, 0.1, 0.4])
    states = _replay(_state(), _step_commands(k0, old, new), d, P, ACT, substeps=1)
    t = DT * np.arange(1, N_REPLAY + 1)  # states[j] is at t_{j+1}
    elapsed = t - k0 * DT - d
    check = elapsed < 60 * DT  # up to 150 ms after the command reaches the rotors
    for i, name in enumerate(("T1", "T2", "T3", "T4")):
        T = np.asarray(getattr(states, name))
        waiting = check & (elapsed <= 1e-12)
        np.testing.assert_array_equal(T[waiting], old[i])  # exactly the old value
        moving = check & ~waiting
        assert moving.sum() >= 55
        expected = old[i] + (new[i] - old[i]) * (1.0 - np.exp(-elapsed[moving] / ACT.tau))
        np.testing.assert_allclose(T[moving], expected, rtol=0, atol=1e-12)


def test_delay_split_of_whole_periods_in_float32():
    """In float32 (as the closed loop runs), d = j periods must give m = j and no inner switch."""
    for j in range(9):
        m, switch = plant.delay_split(jnp.float32(j * DT), DT)
        assert int(m) == j
        assert float(switch) < 1e-6 * DT
    m, switch = plant.delay_split(jnp.float32(0.003), DT)  # the paper's 3 ms = 1.2 periods
    assert int(m) == 1 and float(switch) == pytest.approx(0.2 * DT, rel=1e-4)


def test_numpy_reference_plant_has_the_drag_options(x64, rng):
    """tests/reference_numpy.py's plant stays in step with the options (kt_axial, kr_lin)."""
    import reference_numpy

    p = P._replace(kt_axial=0.16, kr_lin=4e-3)
    ref = reference_numpy._Plant(p, ACT, 1)
    v = np.concatenate(
        [rng.normal(size=3), rng.normal(size=3) * 0.4, rng.normal(size=6), rng.uniform(0.5, 1.5, 4)]
    )
    lin, ang = ref.accelerations(v[:, None])
    acc = np.array([float(a) for a in plant.rigid_body_accelerations(PlantState(*v), p)])
    np.testing.assert_allclose(np.concatenate([lin[:, 0], ang[:, 0]]), acc, rtol=1e-12, atol=1e-14)
