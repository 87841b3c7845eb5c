"""Independent NumPy float64 reference of the closed-loop PID flight (tests and benchmark baseline).

Written from ``docs/model.md`` sections 1-5 and the module docstrings, not from the JAX
functions; it imports nothing from :mod:`mfsmc_jax` but the parameter types
(:mod:`mfsmc_jax.params`) and the names of the DOFs and metrics (:mod:`mfsmc_jax.names`), and
takes the sensors' standard normals as input (``tests/jax_noise.py`` draws the JAX flights'
own). A batch of B flights runs together: every signal is a float64 array whose last axis is the flight (shape
``(B,)``, or ``(n, B)`` for n stacked signals), and a Python ``for`` loop walks the ticks.

One tick k, ``t_k = k T`` with ``T = 1 / control_rate``:

1. sensors: a sensor of rate r samples where ``floor(k r T + 1e-4)`` increases (and at k = 0),
   otherwise holds. Gyro ``w + c b + s_g n`` (c = gyro_bias_scale); accelerometer
   ``R^T (a + g e_z) + s_a g n`` with ``R = Rz(psi) Ry(theta) Rx(phi)`` (body to earth) and ``a``
   the true acceleration of Eq. 15 at the current state; magnetometer ``psi + s_m n``;
   ultrasonic ``z / (cos phi cos theta) + s_u n``. n: the given standard normals.
2. estimator, backward Euler with ``alpha = tau / (tau + T)``: low-pass
   ``y = alpha y + (1 - alpha) u``; complementary filter (Eq. 17)
   ``a = alpha (a + T w) + (1 - alpha) meas``; filtered derivative
   ``y = alpha y + (u - u_prev) / (tau + T)``; Levant differentiator on the altitude estimate,
   Livne-Levant update, its output read before the update. All start converged on the true
   initial state: filters on the initial altitude and angles, the differentiator on (z, zd, 0..),
   the derivative filters at 0 with the initial gyro reading (true rates + bias) as previous one.
3. PID per channel (z, phi, theta, psi): ``e = r - y``,
   ``D = alpha D + ((1 - w)(y - y_prev) + w T y')/(tau_d + T)`` (``w`` the measured-rate weight,
   ``y'`` the estimator's rate output),
   ``u = kp e + I + kd (c r' - D)`` (``c`` the rate weight, ``r'`` the reference rate);
   ``I += ki T e`` unless u is at a channel limit and e pushes it further
   out; output clipped to the channel limits.
4. rotor commands ``T_cmd = clip(M^-1 U, 0, t_max)`` (M the X mixing matrix of plant.py).
5. plant: the actuator sees ``T_cmd[k-m-1]`` on ``[t_k, t_k + f T)`` and ``T_cmd[k-m]`` after,
   where ``d = (m + f) T`` is the input delay; rotor thrusts follow their first-order lag in
   closed form, and the 12 rigid-body states take ``substeps`` RK4 steps over the period with
   each stage seeing the exact thrust of its time.
6. metrics (metrics.py) at ``t_k``, over the ticks in ``[eval_start, eval_end]``: RMS of the
   true and estimated errors, RMS effort (U1 about the true ``m g``), fraction of ticks with a
   clipped rotor, chattering ``sum |U_k - U_{k-1}| / (n T)`` (U_{-1} the trim); over the whole
   flight: max and last true error; over ``t >= duration - final_window``: the oscillation index
   ``(sum |e_k - e_{k-1}| - |e_last - e_first|) / min(final_window, duration)``. The PID has no
   boundary layer, so ``bl_width_*`` and ``in_layer_*`` are NaN. A flight whose state is
   non-finite, tilted beyond ``tilt_limit``, spinning faster than ``rate_limit`` about an axis or
   with ``|z - z_ref| > z_error_limit`` is frozen
   from that tick on and adds nothing more to its metrics.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, cast

import numpy as np

from mfsmc_jax.names import DOFS, METRIC_NAMES
from mfsmc_jax.params import MIN_GROWTH_WINDOW, Params, SimConfig

__all__ = ["METRIC_NAMES", "block_grid", "simulate_numpy"]

STATE_NAMES = (
    "x",
    "y",
    "z",
    "phi",
    "theta",
    "psi",
    "xd",
    "yd",
    "zd",
    "phid",
    "thetad",
    "psid",
    "T1",
    "T2",
    "T3",
    "T4",
)
EST_NAMES = (
    "z",
    "zd",
    "zdd",
    "phi",
    "phid",
    "phidd",
    "theta",
    "thetad",
    "thetadd",
    "psi",
    "psid",
    "psidd",
)

# Sign pattern of the X mixing (plant.py): U = diag(1, a, a, k) SIGNS T, a = L/sqrt 2, k = Ct/Cf.
SIGNS = np.array(
    [[1.0, 1.0, 1.0, 1.0], [1.0, -1.0, -1.0, 1.0], [-1.0, -1.0, 1.0, 1.0], [1.0, -1.0, 1.0, -1.0]]
)
SIGNS_INV = np.linalg.inv(SIGNS)

LEVANT_LAMBDAS = (1.1, 1.5, 2.0, 3.0, 5.0, 8.0)  # lambda_0, lambda_1, ... (docs/model.md §4)


# --------------------------------------------------------------------------------------------
# Parameters


def _map_leaves(tree: Any, fn: Callable) -> Any:
    """Map ``fn`` over the float leaves of a NamedTuple/tuple tree."""
    if hasattr(tree, "_fields"):
        return type(tree)(*(_map_leaves(v, fn) for v in tree))
    if isinstance(tree, tuple):
        return tuple(_map_leaves(v, fn) for v in tree)
    return fn(tree)


def _stack(trees: list) -> Any:
    """Stack a list of parameter trees of float leaves into one tree of (B,) leaves."""
    first = trees[0]
    if hasattr(first, "_fields"):
        return type(first)(*(_stack([t[i] for t in trees]) for i in range(len(first))))
    if isinstance(first, tuple):
        return tuple(_stack([t[i] for t in trees]) for i in range(len(first)))
    return np.array([float(t) for t in trees])


def _prepare(params: Params | list, batch: int) -> Params:
    """Every leaf as a float64 array of shape () or (batch,)."""
    if isinstance(params, list) or (isinstance(params, tuple) and not hasattr(params, "_fields")):
        params = _stack(list(params))

    def leaf(v):
        a = np.asarray(v, dtype=np.float64)
        if a.shape not in ((), (batch,)):
            raise ValueError(f"parameter leaf of shape {a.shape}: expected () or ({batch},)")
        return a

    return _map_leaves(params, leaf)


def _rows(values, batch: int) -> np.ndarray:
    """Stack scalars or (B,) arrays into an (n, B) array."""
    return np.stack([np.broadcast_to(np.asarray(v, dtype=np.float64), (batch,)) for v in values])


# --------------------------------------------------------------------------------------------
# Trajectory (values and rates; the PID needs no accelerations)


def _quintic(u):
    """s(u) = 10u^3 - 15u^4 + 6u^5 on [0, 1] (0 below, 1 above) and ds/du."""
    c = np.clip(u, 0.0, 1.0)
    return c**3 * (10.0 - 15.0 * c + 6.0 * c * c), 30.0 * c * c * (1.0 - c) ** 2


def _quintic_area(u):
    """Integral of s from 0 to u: c^4 (5/2 - 3c + c^2) with c = clip(u, 0, 1), plus max(u-1, 0)."""
    c = np.clip(u, 0.0, 1.0)
    return c**4 * (2.5 - 3.0 * c + c * c) + np.maximum(u - 1.0, 0.0)


def _dof(traj, t):
    """Desired value and rate of one DOF at times t (any shape broadcasting with the leaves)."""
    x = traj.base + 0.0 * t
    xd = 0.0 * x
    for st in traj.steps:  # amp s((t - t0)/duration)
        s, ds = _quintic((t - st.t0) / st.duration)
        x, xd = x + st.amp * s, xd + st.amp * ds / st.duration
    for rp in traj.ramps:  # rate on [t0, t1], corners rounded: x' = rate (s(u0) - s(u1))
        u0, u1 = (t - rp.t0) / rp.blend, (t - rp.t1) / rp.blend
        x = x + rp.rate * rp.blend * (_quintic_area(u0) - _quintic_area(u1))
        xd = xd + rp.rate * (_quintic(u0)[0] - _quintic(u1)[0])
    for sn in traj.sines:  # amp env(t) sin(2 pi f (t - t0))
        w0 = 2.0 * math.pi * sn.freq
        a, da = _quintic((t - sn.t0) / sn.fade)
        b, db = _quintic((t - sn.t1 + sn.fade) / sn.fade)
        env, denv = a - b, (da - db) / sn.fade
        ph = w0 * (t - sn.t0)
        x = x + sn.amp * env * np.sin(ph)
        xd = xd + sn.amp * (denv * np.sin(ph) + env * w0 * np.cos(ph))
    return x, xd


# --------------------------------------------------------------------------------------------
# Plant


def _rotate_to_earth(v, phi, theta, psi):
    """R v with R = Rz(psi) Ry(theta) Rx(phi), applied as three elementary rotations."""
    x, y, z = v
    c, s = np.cos(phi), np.sin(phi)
    y, z = c * y - s * z, s * y + c * z
    c, s = np.cos(theta), np.sin(theta)
    x, z = c * x + s * z, -s * x + c * z
    c, s = np.cos(psi), np.sin(psi)
    x, y = c * x - s * y, s * x + c * y
    return x, y, z


def _rotation_matrices(phi, theta, psi):
    """R = Rz(psi) @ Ry(theta) @ Rx(phi), shape (B, 3, 3)."""

    def elementary(angle, i, j):
        r = np.zeros(angle.shape + (3, 3))
        r[:, 0, 0] = r[:, 1, 1] = r[:, 2, 2] = 1.0
        c, s = np.cos(angle), np.sin(angle)
        r[:, i, i], r[:, j, j], r[:, i, j], r[:, j, i] = c, c, -s, s
        return r

    return elementary(psi, 0, 1) @ elementary(theta, 2, 0) @ elementary(phi, 1, 2)


class _Plant:
    """True-plant constants and the state derivative; X is (16, B): rows in STATE_NAMES order."""

    def __init__(self, p, act, batch):
        self.m = p.mass * p.mass_scale
        self.inertia = _rows((p.Ix * p.inertia_scale, p.Iy * p.inertia_scale, p.Iz * p.inertia_scale), batch)
        a = p.arm / math.sqrt(2.0)
        self.scale = _rows((1.0, a, a, p.ct / p.cf), batch)  # U = scale * (SIGNS @ T)
        self.g, self.kt, self.kr, self.t_max = p.g, p.kt, p.kr, p.t_max
        self.kt_axial, self.kr_lin = p.kt_axial, p.kr_lin
        self.tau = act.tau
        # Channel limits: U1 in [0, 4 Tmax]; each moment from two rotors at Tmax, two at 0.
        self.hi = _rows((2.0, a, a, p.ct / p.cf), batch) * 2.0 * p.t_max
        self.lo = -self.hi
        self.lo[0] = 0.0

    def mix(self, T):
        return self.scale * (SIGNS @ T)

    def unmix(self, U):
        return SIGNS_INV @ (U / self.scale)

    def accelerations(self, X):
        """Linear (3, B) and angular (3, B) accelerations of Eqs. 15-16 with drag."""
        U = self.mix(X[12:16])
        f = U[0] / self.m
        ex, ey, ez = _rotate_to_earth((0.0, 0.0, 1.0), X[3], X[4], X[5])
        c = self.kt / self.m
        lin = np.stack((f * ex - c * X[6], f * ey - c * X[7], f * ez - self.g - c * X[8]))
        # body-frame drag along the rotor axis b3 = (ex, ey, ez): kt_axial (b3 . v) b3 / m
        lin = lin - (self.kt_axial / self.m) * (ex * X[6] + ey * X[7] + ez * X[8]) * np.stack((ex, ey, ez))
        w = X[9:12]
        Ix, Iy, Iz = self.inertia
        coupling = np.stack(((Iy - Iz) * w[1] * w[2], (Iz - Ix) * w[0] * w[2], (Ix - Iy) * w[0] * w[1]))
        damping = self.kr * w * np.abs(w) + self.kr_lin * w * np.array([[1.0], [1.0], [0.0]])
        ang = (U[1:4] + coupling - damping) / self.inertia
        return lin, ang

    def thrust_at(self, T0, before, after, t_switch, t):
        """Rotor thrusts t seconds into the period: exact first-order lag, command switching."""
        t = np.asarray(t, dtype=float)
        early = T0 * np.exp(-t / self.tau) + before * (1.0 - np.exp(-t / self.tau))
        at_switch = T0 * np.exp(-t_switch / self.tau) + before * (1.0 - np.exp(-t_switch / self.tau))
        late_decay = np.exp(-(t - t_switch) / self.tau)
        late = at_switch * late_decay + after * (1.0 - late_decay)
        return np.where(t <= t_switch, early, late)

    def advance(self, X, before, after, t_switch, dt, n):
        """One control period: exact rotor lag, n RK4 steps of the 12 rigid-body states.

        Each RK4 stage evaluates the accelerations with the exact thrust of its own time.
        """
        T0 = X[12:16].copy()
        h = dt / n

        def rigid_rates(Y, t):
            Z = np.concatenate([Y, self.thrust_at(T0, before, after, t_switch, t)])
            lin, ang = self.accelerations(Z)
            return np.concatenate([Y[6:12], lin, ang])

        Y = X[:12]
        for j in range(n):
            t = j * h
            k1 = rigid_rates(Y, t)
            k2 = rigid_rates(Y + 0.5 * h * k1, t + 0.5 * h)
            k3 = rigid_rates(Y + 0.5 * h * k2, t + 0.5 * h)
            k4 = rigid_rates(Y + h * k3, t + h)
            Y = Y + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        return np.concatenate([Y, self.thrust_at(T0, before, after, t_switch, dt)])


# --------------------------------------------------------------------------------------------
# Estimator pieces


def _levant(zs: np.ndarray, f, L, T: float) -> np.ndarray:
    """Livne-Levant step of Levant's recursive differentiator of order n = len(zs) - 1.

    With ``v_{-1} = f``: ``phi_i = -lam_{n-i} L^{1/(n-i+1)} |e_i|^{(n-i)/(n-i+1)} sign(e_i)``,
    ``e_i = z_i - v_{i-1}``, ``v_i = phi_i + z_{i+1}`` (i < n), ``phi_n = -lam_0 L sign(e_n)``;
    ``z_i <- z_i + T phi_i + sum_{j=1}^{n-i} T^j / j! z_{i+j}``.
    """
    n = zs.shape[0] - 1
    corr = np.empty_like(zs)
    v = f
    for i in range(n + 1):
        r = n - i  # remaining order
        e = zs[i] - v
        gain = LEVANT_LAMBDAS[r] * L ** (1.0 / (r + 1))
        corr[i] = -gain * np.abs(e) ** (r / (r + 1)) * np.sign(e)
        if i < n:
            v = corr[i] + zs[i + 1]
    new = zs + T * corr
    for i in range(n):
        for j in range(1, n - i + 1):
            new[i] += T**j / math.factorial(j) * zs[i + j]
    return new


# --------------------------------------------------------------------------------------------
# Closed loop


MAX_BLOCK = 8  # the JAX loop's longest block of ticks (flight/closed_loop.py)


def block_grid(config: SimConfig) -> int:
    """Ticks per block of the JAX loop, whose first ticks growth windows begin at: the largest
    divisor of ``n_ticks`` up to MAX_BLOCK and to ``MIN_GROWTH_WINDOW`` seconds of ticks."""
    longest = max(1, min(MAX_BLOCK, int(MIN_GROWTH_WINDOW * config.control_rate + 1e-9)))
    n = config.n_ticks
    return max(b for b in range(1, min(n, longest) + 1) if n % b == 0)


def simulate_numpy(
    params: Params | list,
    noise: np.ndarray | Callable[[int], np.ndarray],
    config: SimConfig,
    trace: bool = False,
) -> dict[str, np.ndarray]:
    """Run B PID flights of ``config.n_ticks`` ticks in float64.

    Args:
        params: one :class:`Params` whose leaves are floats or (B,) arrays, or a list of B Params.
        noise: the sensors' standard normals, shape (n_ticks, 8, B): row k for tick k, in the
            order gyro phi, theta, psi; accelerometer x, y, z; magnetometer; ultrasonic (the JAX
            flights' own: ``tests/jax_noise.py``), or a function of the tick k returning its
            (8, B) normals.
        config: static settings (controller must be "pid"; control_rate, duration, substeps,
            smd_order and feedback, "estimated" or "true", are used; the delay history is sized
            from the delays themselves).
        trace: also return every tick's signals under ``"trace"``: a dict of (n_ticks, B) arrays
            named as ``closed_loop.trace_columns`` names them (t, true states, ``<name>_est``,
            ``<dof>_ref``, U1..U4).

    Returns:
        dict of the metrics (:data:`METRIC_NAMES`, the schema's, in its order), each of shape
        (B,), and ``"trace"`` on request.
    """
    if config.controller != "pid":
        raise ValueError(f"the NumPy reference runs the PID only, not {config.controller!r}")
    feedback = getattr(config, "feedback", "estimated")
    if feedback not in ("estimated", "true"):
        raise ValueError(f"feedback must be 'estimated' or 'true', not {feedback!r}")
    n_ticks = config.n_ticks
    if callable(noise):
        first = np.asarray(noise(0))  # called once per tick: a generator may draw fresh normals
        noise_at = lambda k: first if k == 0 else noise(k)  # noqa: E731
    else:
        if np.shape(noise)[0] < n_ticks:
            raise ValueError(f"noise has {np.shape(noise)[0]} ticks, the flight {n_ticks}")
        first, noise_at = noise[0], noise.__getitem__
    B = np.shape(first)[-1]
    P = _prepare(params, B)
    T = 1.0 / config.control_rate
    pl = _Plant(P.plant, P.actuator, B)
    sp, ep, mp = P.sensors, P.estimator, P.metrics

    # Reference table (n_ticks, B) per DOF; t as float64 ticks.
    t_all = np.arange(n_ticks)[:, None] * T
    traj = P.trajectory
    refs = [np.broadcast_to(_dof(getattr(traj, d), t_all)[0], (n_ticks, B)) for d in DOFS]
    ref_rates = [np.broadcast_to(_dof(getattr(traj, d), t_all)[1], (n_ticks, B)) for d in DOFS]
    moving = np.stack([np.abs(_dof(getattr(traj, d), t_all)[1]) > 1e-9 for d in DOFS], axis=1)
    ref0 = [_dof(getattr(traj, d), np.zeros(1)) for d in DOFS]

    # Initial state: hover trim on the reference at t = 0 plus offsets; rotors at m g / 4.
    o = P.initial
    X = np.zeros((16, B))
    X[2], X[8] = ref0[0][0] + o.z, ref0[0][1] + o.zd
    offsets = ((o.phi, o.phid), (o.theta, o.thetad), (o.psi, o.psid))
    for i, (off, offd) in enumerate(offsets):
        X[3 + i], X[9 + i] = ref0[1 + i][0] + off, ref0[1 + i][1] + offd
    X[12:16] = pl.m * pl.g / 4.0

    # Sensor schedule (4 groups: gyro, acc, mag, sonar) and noise sigmas.
    kk = np.arange(n_ticks)[:, None]
    due = []
    for rate in (sp.gyro_rate, sp.acc_rate, sp.mag_rate, sp.sonar_rate):
        count = np.floor(kk * (rate * T) + 1e-4) * np.ones(B)
        d = np.ones((n_ticks, B), bool)
        d[1:] = count[1:] > count[:-1]
        due.append(d)
    due = np.stack(due, axis=1)[:, [0, 0, 0, 1, 1, 1, 2, 3]]  # (n_ticks, 8, B)
    any_due = cast(np.ndarray, due.any(axis=(1, 2)))  # (n_ticks,)
    sc = sp.noise_scale
    sigma = _rows(
        [sc * sp.gyro_sigma] * 3
        + [sc * sp.acc_sigma * P.plant.g] * 3
        + [sc * sp.mag_sigma, sc * sp.sonar_sigma],
        B,
    )
    bias = _rows((sp.gyro_bias_phi, sp.gyro_bias_theta, sp.gyro_bias_psi), B)
    bias = bias * sp.gyro_bias_scale
    held = np.zeros((8, B))

    # Estimator, converged on the true initial state.
    a_alt = ep.alt_tau / (ep.alt_tau + T)
    a_cf = ep.cf_tau / (ep.cf_tau + T)
    a_acc = ep.angacc_tau / (ep.angacc_tau + T)
    alt = X[2].copy()
    ang = X[3:6].copy()  # complementary filter outputs phi, theta, psi
    angacc = np.zeros((3, B))
    gyro_prev = X[9:12] + bias  # the noise-free reading before the first tick
    n = config.smd_order
    smd = np.zeros((n + 1, B))
    smd[0], smd[1] = X[2], X[8]

    # PID (channels z, phi, theta, psi as rows).
    gains = [P.pid.z, P.pid.phi, P.pid.theta, P.pid.psi]
    kp, ki, kd = (_rows([getattr(g, f) for g in gains], B) for f in ("kp", "ki", "kd"))
    tau_d = _rows([g.tau_d for g in gains], B)
    c_rate = _rows([g.rate_weight for g in gains], B)
    w_rate = _rows([g.measured_rate for g in gains], B)
    a_d = tau_d / (tau_d + T)
    integ = np.zeros((4, B))
    integ[0] = P.model.mass * P.model.g
    deriv = np.zeros((4, B))
    y_prev = np.stack((X[2], X[3], X[4], X[5]))

    # Delay: d = (m + f) T; history of rotor commands by tick, pre-filled with the trim.
    ratio = np.broadcast_to(P.delay.input / T, (B,))
    m_del = np.floor(ratio + 1e-6).astype(np.int64)
    switch = np.clip(ratio - m_del, 0.0, 1.0) * T
    n_hist = int(m_del.max()) + 2
    hist = np.repeat(X[12:16][None], n_hist, axis=0)  # (n_hist, 4, B)
    cols = np.arange(B)

    # Metrics.
    hover = pl.m * pl.g
    n_eval = np.zeros(B)
    sq_true, sq_est, sq_eff = np.zeros((4, B)), np.zeros((4, B)), np.zeros((4, B))
    sq_obs = np.zeros((4, B))
    max_true, last_true = np.zeros((4, B)), np.zeros((4, B))
    n_sat = np.zeros(B)
    u_prev = pl.mix(X[12:16])  # the trim input before the first tick
    tv = np.zeros((4, B))
    final_from = config.duration - mp.final_window
    fin_started = np.zeros(B, bool)
    fin_first, fin_tv = np.zeros((4, B)), np.zeros((4, B))
    diverged = np.zeros(B, bool)
    t_fail = np.full(B, np.inf)
    errors, alive_at = np.zeros((n_ticks, 4, B)), np.zeros((n_ticks, B), bool)  # growth, after

    rec = {}
    if trace:
        names = [
            "t",
            *STATE_NAMES,
            *(f"{e}_est" for e in EST_NAMES),
            *(f"{d}_ref" for d in DOFS),
            "U1",
            "U2",
            "U3",
            "U4",
        ]
        rec = {name: np.empty((n_ticks, B)) for name in names}

    with np.errstate(all="ignore"):  # diverged flights may go non-finite; they are masked
        for k in range(n_ticks):
            t = k * T
            r = np.stack([refs[0][k], refs[1][k], refs[2][k], refs[3][k]])
            r_rate = np.stack([ref_rates[0][k], ref_rates[1][k], ref_rates[2][k], ref_rates[3][k]])

            # Sensors (zero-order holds).
            if any_due[k]:
                lin, _ = pl.accelerations(X)
                spec = lin.copy()
                spec[2] += pl.g
                R = _rotation_matrices(X[3], X[4], X[5])
                body = np.einsum("bji,jb->ib", R, spec)  # R^T (a + g e_z)
                clean = np.concatenate(
                    (X[9:12] + bias, body, X[5][None], (X[2] / (np.cos(X[3]) * np.cos(X[4])))[None])
                )
                held = np.where(due[k], clean + sigma * noise_at(k), held)
            gyro, acc = held[0:3], held[3:6]

            # Estimator.
            phi_acc = np.arctan2(acc[1], acc[2])
            theta_acc = np.arctan2(-acc[0], np.hypot(acc[1], acc[2]))
            alt = a_alt * alt + (1.0 - a_alt) * held[7]
            meas = np.stack((phi_acc, theta_acc, held[6]))
            ang = a_cf * (ang + T * gyro) + (1.0 - a_cf) * meas
            angacc = a_acc * angacc + (gyro - gyro_prev) / (ep.angacc_tau + T)
            gyro_prev = gyro
            zdd_est = smd[2] if n >= 2 else np.zeros(B)
            # What the controller sees, rows in EST_NAMES order (z, zd, zdd, phi, phid, ...);
            # the differentiator's outputs are its states before this tick's update.
            est = np.stack(
                (
                    alt,
                    smd[1],
                    zdd_est,
                    ang[0],
                    gyro[0],
                    angacc[0],
                    ang[1],
                    gyro[1],
                    angacc[1],
                    ang[2],
                    gyro[2],
                    angacc[2],
                )
            )
            smd = _levant(smd, alt, ep.smd_L, T)
            if feedback == "true":  # perfect state knowledge replaces the estimate
                lin, angd = pl.accelerations(X)
                est = np.stack(
                    (X[2], X[8], lin[2], X[3], X[9], angd[0], X[4], X[10], angd[1], X[5], X[11], angd[2])
                )

            # PID.
            y = est[0::3]  # z, phi, theta, psi
            y_rate = est[1::3]  # zd (differentiator), the three gyro rates
            e = r - y
            deriv = a_d * deriv + ((1.0 - w_rate) * (y - y_prev) + w_rate * T * y_rate) / (tau_d + T)
            y_prev = y
            u = kp * e + integ + kd * (c_rate * r_rate - deriv)
            hold = ((u >= pl.hi) & (e > 0.0)) | ((u <= pl.lo) & (e < 0.0))
            integ = np.where(hold, integ, integ + ki * T * e)
            U = np.clip(u, pl.lo, pl.hi)

            # Rotor commands and the delayed pair.
            raw = pl.unmix(U)
            sat = ((raw < 0.0) | (raw > pl.t_max)).any(axis=0)
            hist[k % n_hist] = np.clip(raw, 0.0, pl.t_max)
            cmd_after = hist[(k - m_del) % n_hist, :, cols].T
            cmd_before = hist[(k - m_del - 1) % n_hist, :, cols].T

            # Metrics and divergence at t_k.
            err = X[2:6] - r
            est_err = y - r
            bad = (~np.isfinite(X[:12])).any(axis=0)
            bad |= (np.abs(X[3]) > mp.tilt_limit) | (np.abs(X[4]) > mp.tilt_limit)
            bad |= np.abs(err[0]) > mp.z_error_limit
            bad |= (np.abs(X[9:12]) > mp.rate_limit).any(axis=0)
            alive = ~(diverged | bad)
            w = (alive & (t >= mp.eval_start) & (t <= mp.eval_end)).astype(np.float64)
            err0, est0 = np.where(alive, err, 0.0), np.where(alive, est_err, 0.0)
            effort = np.stack((U[0] - hover, U[1], U[2], U[3]))
            n_eval += w
            sq_true += w * err0**2
            sq_est += w * est0**2
            sq_obs += w * np.where(alive, y - X[2:6], 0.0) ** 2
            sq_eff += w * np.where(alive, effort, 0.0) ** 2
            in_final = alive & (t >= final_from)
            fin_tv += (in_final & fin_started) * np.where(alive, np.abs(err - last_true), 0.0)
            fin_first = np.where(in_final & ~fin_started, err, fin_first)
            fin_started |= in_final
            max_true = np.where(alive, np.maximum(max_true, np.abs(err)), max_true)
            last_true = np.where(alive, err, last_true)
            n_sat += w * sat
            tv += w * np.where(alive, np.abs(U - u_prev), 0.0)
            u_prev = np.where(alive, U, u_prev)
            t_fail = np.where(~diverged & bad, t, t_fail)
            diverged = diverged | bad
            errors[k], alive_at[k] = err, alive

            if trace:
                rec["t"][k] = t
                for i, name in enumerate(STATE_NAMES):
                    rec[name][k] = X[i]
                for i, name in enumerate(EST_NAMES):
                    rec[f"{name}_est"][k] = est[i]
                for i, d in enumerate(DOFS):
                    rec[f"{d}_ref"][k] = r[i]
                for i in range(4):
                    rec[f"U{i + 1}"][k] = U[i]

            # Plant over [t_k, t_k+1): the delayed command switches `switch` into the period.
            X_new = pl.advance(X, cmd_before, cmd_after, switch, T, config.substeps)
            X = np.where(diverged, X, X_new)

    cnt = np.maximum(n_eval, 1.0)
    out = {}
    for prefix, sums in (("rms_", sq_true), ("rms_est_", sq_est), ("rms_obs_", sq_obs)):
        for i, d in enumerate(DOFS):
            out[prefix + d] = np.sqrt(sums[i] / cnt)
    for i, d in enumerate(DOFS):
        out["max_" + d] = max_true[i]
    for i, d in enumerate(DOFS):
        out["final_" + d] = last_true[i]
    for i in range(4):
        out[f"effort_U{i + 1}"] = np.sqrt(sq_eff[i] / cnt)
    out["sat_frac"] = n_sat / cnt
    for i in range(4):
        out[f"chatter_U{i + 1}"] = tv[i] / (cnt * T)
    for prefix in ("bl_width_", "in_layer_"):  # no boundary layer in a PID
        for d in DOFS:
            out[prefix + d] = np.full(B, np.nan)
    window = np.minimum(mp.final_window, config.duration)
    for i, d in enumerate(DOFS):
        out["osc_" + d] = np.maximum(fin_tv[i] - np.abs(last_true[i] - fin_first[i]), 0.0) / window
    moving = np.broadcast_to(moving, (n_ticks, 4, B))
    out.update(_growth(errors, alive_at, moving, T, mp, config.duration, block_grid(config)))
    out["diverged"] = diverged
    out["t_fail"] = t_fail
    if set(out) != set(METRIC_NAMES):
        raise AssertionError(f"metrics {sorted(set(out) ^ set(METRIC_NAMES))}: not the schema's")
    out = {name: out[name] for name in METRIC_NAMES}
    if trace:
        out["trace"] = rec
    return out


def _growth(errors, alive, moving, T: float, mp, duration: float, grid: int) -> dict[str, np.ndarray]:
    """growth_*, tail_std_*, t_limit_* and tail_frac_* from the whole error history, after the flight.

    The same definitions as mfsmc_jax/flight/metrics.py, computed the direct way: windows of
    ``growth_window`` seconds by the time of the first tick of each block of ``grid`` ticks (the
    closed loop's blocks: a window begins at a block's start), each window's standard deviation (two-pass) and RMS of
    the error over its ticks before divergence, a least-squares line (``numpy.polyfit``) through
    the log standard deviations of the windows that start in the fit span and whose reference is
    constant and which the flight covers whole (alive on all its ticks, and the flight lasting to
    the window's end); for tail_std, t_limit and tail_frac the last window (the flight's last alive
    one) counts when it holds half a window of ticks. ``errors``:
    (ticks, 4, B); ``alive``: (ticks, B); ``moving``: (ticks, 4, B).
    """
    n_ticks, _, B = errors.shape
    per = lambda v: np.broadcast_to(np.asarray(v, np.float64), (B,))  # noqa: E731 - per flight
    Ws, spans, needs = per(mp.growth_window), per(mp.growth_span), per(mp.growth_min_windows)
    lims = (per(mp.z_error_limit), per(mp.tilt_limit), per(mp.tilt_limit), per(math.inf))
    names = ("growth", "growth_se", "tail_std", "t_limit", "tail_frac")
    out = {f"{m}_{d}": np.full(B, np.nan) for m in names for d in DOFS}
    t_block = (np.arange(n_ticks) // grid) * grid * T  # each tick's block start
    for b in range(B):
        W, fit_start = float(Ws[b]), duration * (1.0 - float(spans[b]))
        need = max(float(needs[b]), 3.0)
        win = np.floor((t_block + 0.5 * T) / W).astype(int)
        # the final window is the last one the flight was alive in (a diverged flight's
        # metrics stop at its divergence), so it may be partial for either reason
        final = int(win[alive[:, b]].max()) if alive[:, b].any() else -1
        for i, d in enumerate(DOFS):
            stats = []  # (window, std, rms, busy)
            for j in range(win[-1] + 1):
                sel = (win == j) & alive[:, b]
                n = int(sel.sum())
                last = j == final
                if n == 0 or (last and n * T < 0.5 * W):
                    continue
                e = errors[sel, i, b]
                busy = bool(moving[win == j, i, b].any())
                stats.append((j, e.std(), math.sqrt(float(np.mean(e * e))), busy))
            # the fit takes whole windows only: every tick of the window alive, and the flight
            # reaching the window's end (j + 1) W
            whole = {j for j in range(win[-1] + 1) if alive[win == j, b].all()}
            whole -= {j for j in whole if j == win[-1] and (j + 1) * W > duration + 0.5 * T}
            fit = [
                (j, sd) for j, sd, _, busy in stats if j * W >= fit_start - 1e-6 and not busy and j in whole
            ]
            if len(fit) >= need:
                tc = np.array([(j + 0.5) * W - fit_start for j, _ in fit])
                y = np.log(np.array([sd for _, sd in fit]) + 1e-30)
                slope, icpt = np.polyfit(tc, y, 1)
                resid = y - (icpt + slope * tc)
                se = math.sqrt((resid @ resid) / ((len(tc) - 2) * np.sum((tc - tc.mean()) ** 2)))
                out[f"growth_se_{d}"][b] = se
                out[f"growth_{d}"][b] = slope
            last_std = stats[-1][1] if stats else 0.0
            rms = [0.0, 0.0] + [r for _, _, r, _ in stats]  # as the accumulators start at 0
            r_last, r_prev = rms[-1], rms[-2]
            trend = (r_last - r_prev) / W
            out[f"tail_std_{d}"][b] = last_std
            lim = float(lims[i][b])
            out[f"t_limit_{d}"][b] = max(lim - r_last, 0.0) / trend if trend > 0 else math.inf
            out[f"tail_frac_{d}"][b] = r_last / lim
    return out
