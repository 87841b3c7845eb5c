"""The competitor a user would write instead: the PID closed loop under ``numba.njit(parallel=True)``.

    pip install -e '.[bench]'            # numba
    python benchmarks/numba_baseline.py [--batch 4096] [--duration 2] [--repeats 3]
                                        [--controllers pid mfsmc_state]

The same closed loop as the NumPy reference (``tests/reference_numpy.py``, written from
``docs/model.md``; this is a scalar port of it): sensors held between their samples (gyro,
accelerometer, magnetometer, sonar, with bias and noise), the estimator (low-pass altitude,
complementary filter, filtered angular accelerations, Levant's differentiator), the four PID
channels with anti-windup and clipping, the X mixing, the input delay (a ring buffer of rotor
commands, the switch inside the period), the rotor lag in closed form and RK4 substeps of the
rigid body; divergence freezes a flight. ``prange`` runs the flights over the cores; each
flight's ticks are a plain loop over scalars, so nothing is vectorised across flights unless
LLVM does it. Float64 and float32 (every state, parameter and constant of the loop in that type).

Where it differs from the JAX kernel, in Numba's favour: the noise is NumPy's generator inside
the loop (``np.random.standard_normal``, one per sensor sample, not per tick), the reference
trajectory and the sensor schedule are tables shared by all flights (computed before the loop),
and the metrics are the running ones (RMS, max, final, effort, saturation, chattering,
oscillation, divergence), without the growth fit (``growth_*``, ``tail_*``, ``t_limit_*``).

Checks before timing: fed the NumPy reference's standard normals, the float64 port's metrics
equal the reference's on 4 flights to 1e-9 relative (the reference itself agrees with the JAX
kernel to float32 round-off: tests/test_reference_numpy.py). Prints Numba ticks/s for both
dtypes and the JAX kernel's (``run_batch`` on all devices, same batch and duration), each the
best of ``--repeats`` runs after the compile, the contenders' runs alternating so that the
machine's load hits them alike; then ``ratio JAX/Numba at batch 4096:
<x>x`` (against the faster Numba dtype). The measured figures: ``docs/performance.md``.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

TESTS = Path(__file__).resolve().parents[1] / "tests"

# Per-flight parameter columns (the flight's row of PF), in this order.
COLUMNS = (
    "m",
    "Ix",
    "Iy",
    "Iz",
    "arm_a",
    "ct_cf",
    "g",
    "kt",
    "kr",
    "t_max",
    "act_tau",
    "sig_g",
    "sig_a",
    "sig_m",
    "sig_u",
    "bias_phi",
    "bias_theta",
    "bias_psi",
    "alt_tau",
    "cf_tau",
    "angacc_tau",
    "smd_L",
    "model_mg",
    "delay",
    "eval_start",
    "eval_end",
    "final_window",
    "tilt_limit",
    "z_error_limit",
    "rate_limit",
    "z0",
    "zd0",
    "phi0",
    "phid0",
    "theta0",
    "thetad0",
    "psi0",
    "psid0",
) + tuple(f"{g}_{c}" for c in ("z", "phi", "theta", "psi") for g in ("kp", "ki", "kd", "tau_d", "cw", "mw"))
COL = {name: i for i, name in enumerate(COLUMNS)}
METRICS = ("rms", "rms_est", "max", "final", "effort", "chatter", "osc")  # (4,) each, then sat, diverged
LEVANT = (1.1, 1.5, 2.0, 3.0, 5.0, 8.0)


def flight_columns(params, batch: int) -> np.ndarray:
    """The (batch, len(COLUMNS)) float64 parameter table of a ``Params`` with scalar leaves."""
    p, a, s, e, mp, o = (
        params.plant,
        params.actuator,
        params.sensors,
        params.estimator,
        params.metrics,
        params.initial,
    )
    sc = s.noise_scale
    values = {
        "m": p.mass * p.mass_scale,
        "Ix": p.Ix * p.inertia_scale,
        "Iy": p.Iy * p.inertia_scale,
        "Iz": p.Iz * p.inertia_scale,
        "arm_a": p.arm / math.sqrt(2.0),
        "ct_cf": p.ct / p.cf,
        "g": p.g,
        "kt": p.kt,
        "kr": p.kr,
        "t_max": p.t_max,
        "act_tau": a.tau,
        "sig_g": sc * s.gyro_sigma,
        "sig_a": sc * s.acc_sigma * p.g,
        "sig_m": sc * s.mag_sigma,
        "sig_u": sc * s.sonar_sigma,
        "bias_phi": s.gyro_bias_phi * s.gyro_bias_scale,
        "bias_theta": s.gyro_bias_theta * s.gyro_bias_scale,
        "bias_psi": s.gyro_bias_psi * s.gyro_bias_scale,
        "alt_tau": e.alt_tau,
        "cf_tau": e.cf_tau,
        "angacc_tau": e.angacc_tau,
        "smd_L": e.smd_L,
        "model_mg": params.model.mass * params.model.g,
        "delay": params.delay.input,
        "eval_start": mp.eval_start,
        "eval_end": mp.eval_end,
        "final_window": mp.final_window,
        "tilt_limit": mp.tilt_limit,
        "z_error_limit": mp.z_error_limit,
        "rate_limit": mp.rate_limit,
        "z0": o.z,
        "zd0": o.zd,
        "phi0": o.phi,
        "phid0": o.phid,
        "theta0": o.theta,
        "thetad0": o.thetad,
        "psi0": o.psi,
        "psid0": o.psid,
    }
    for c in ("z", "phi", "theta", "psi"):
        g = getattr(params.pid, c)
        for name, v in (
            ("kp", g.kp),
            ("ki", g.ki),
            ("kd", g.kd),
            ("tau_d", g.tau_d),
            ("cw", g.rate_weight),
            ("mw", g.measured_rate),
        ):
            values[f"{name}_{c}"] = v
    row = np.array([float(values[n]) for n in COLUMNS])
    return np.tile(row, (batch, 1))


def tables(params, config):
    """The shared tables: references and their rates (n_ticks, 4), the sensors' schedule
    (n_ticks, 4: gyro, accelerometer, magnetometer, sonar), as the NumPy reference makes them."""
    sys.path.insert(0, str(TESTS))
    from reference_numpy import _dof

    n, T = config.n_ticks, 1.0 / config.control_rate
    t = np.arange(n) * T
    traj = params.trajectory
    refs = np.stack([_dof(getattr(traj, d), t)[0] for d in ("z", "phi", "theta", "psi")], axis=1)
    rates = np.stack([_dof(getattr(traj, d), t)[1] for d in ("z", "phi", "theta", "psi")], axis=1)
    s = params.sensors
    due = np.ones((n, 4), np.bool_)
    for j, rate in enumerate((s.gyro_rate, s.acc_rate, s.mag_rate, s.sonar_rate)):
        count = np.floor(np.arange(n) * (float(rate) * T) + 1e-4)
        due[1:, j] = count[1:] > count[:-1]
    return refs, rates, due


def make_kernel(dtype):
    """The njit(parallel=True) closed loop in ``dtype`` (np.float32 or np.float64)."""
    import numba

    F = dtype
    zero, half, one, two, six = F(0.0), F(0.5), F(1.0), F(2.0), F(6.0)
    lam = np.array(LEVANT, dtype=F)
    SIGNS_INV = np.linalg.inv(
        np.array([[1, 1, 1, 1], [1, -1, -1, 1], [-1, -1, 1, 1], [1, -1, 1, -1]], dtype=np.float64)
    ).astype(F)

    @numba.njit(inline="always")
    def accel(X, Tr, m, Ix, Iy, Iz, a, k, g, kt, kr, out):
        """Linear and angular accelerations (Eqs. 15-16 with drag) into out[0:6]."""
        U1 = Tr[0] + Tr[1] + Tr[2] + Tr[3]
        U2 = a * (Tr[0] - Tr[1] - Tr[2] + Tr[3])
        U3 = a * (-Tr[0] - Tr[1] + Tr[2] + Tr[3])
        U4 = k * (Tr[0] - Tr[1] + Tr[2] - Tr[3])
        cph, sph = math.cos(X[3]), math.sin(X[3])
        cth, sth = math.cos(X[4]), math.sin(X[4])
        cps, sps = math.cos(X[5]), math.sin(X[5])
        # R e_z with R = Rz(psi) Ry(theta) Rx(phi)
        ex = cps * sth * cph + sps * sph
        ey = sps * sth * cph - cps * sph
        ez = cth * cph
        f = U1 / m
        c = kt / m
        out[0] = f * ex - c * X[6]
        out[1] = f * ey - c * X[7]
        out[2] = f * ez - g - c * X[8]
        p, q, r = X[9], X[10], X[11]
        out[3] = (U2 + (Iy - Iz) * q * r - kr * p * abs(p)) / Ix
        out[4] = (U3 + (Iz - Ix) * p * r - kr * q * abs(q)) / Iy
        out[5] = (U4 + (Ix - Iy) * p * q - kr * r * abs(r)) / Iz

    @numba.njit(inline="always")
    def thrust(T0, before, after, ts, tau, t, out):
        for i in range(4):
            if t <= ts:
                d = math.exp(-t / tau)
                out[i] = T0[i] * d + before[i] * (one - d)
            else:
                d0 = math.exp(-ts / tau)
                at = T0[i] * d0 + before[i] * (one - d0)
                d = math.exp(-(t - ts) / tau)
                out[i] = at * d + after[i] * (one - d)

    @numba.njit(parallel=True, fastmath=False)
    def run(PF, refs, rates, due, noise, use_noise, T, duration, substeps, order, seed):
        B = PF.shape[0]
        n_ticks = refs.shape[0]
        out = np.zeros((B, 30), dtype=F)
        for b in numba.prange(B):
            np.random.seed(seed + b)
            P = PF[b]
            m, Ix, Iy, Iz = P[0], P[1], P[2], P[3]
            a, k, g, kt, kr, t_max, tau = P[4], P[5], P[6], P[7], P[8], P[9], P[10]
            sig = np.empty(8, F)
            sig[0] = sig[1] = sig[2] = P[11]
            sig[3] = sig[4] = sig[5] = P[12]
            sig[6], sig[7] = P[13], P[14]
            bias = np.empty(3, F)
            bias[0], bias[1], bias[2] = P[15], P[16], P[17]
            a_alt = P[18] / (P[18] + T)
            a_cf = P[19] / (P[19] + T)
            a_acc = P[20] / (P[20] + T)
            L = P[21]
            eval_start, eval_end, final_window = P[24], P[25], P[26]
            tilt, zlim, rlim = P[27], P[28], P[29]
            kp, ki, kd = np.empty(4, F), np.empty(4, F), np.empty(4, F)
            td, cw, mw, ad = np.empty(4, F), np.empty(4, F), np.empty(4, F), np.empty(4, F)
            for c in range(4):
                base = 38 + 6 * c
                kp[c], ki[c], kd[c], td[c], cw[c], mw[c] = (
                    P[base],
                    P[base + 1],
                    P[base + 2],
                    P[base + 3],
                    P[base + 4],
                    P[base + 5],
                )
                ad[c] = td[c] / (td[c] + T)
            hi = np.empty(4, F)
            # channel limits: U1 in [0, 4 Tmax]; each moment from two rotors at Tmax, two at 0
            hi[0], hi[1], hi[2], hi[3] = two * two * t_max, two * a * t_max, two * a * t_max, two * k * t_max
            lo = -hi
            lo[0] = zero

            X = np.zeros(16, F)
            X[2], X[8] = refs[0, 0] + P[30], rates[0, 0] + P[31]
            X[3], X[9] = refs[0, 1] + P[32], rates[0, 1] + P[33]
            X[4], X[10] = refs[0, 2] + P[34], rates[0, 2] + P[35]
            X[5], X[11] = refs[0, 3] + P[36], rates[0, 3] + P[37]
            for i in range(4):
                X[12 + i] = m * g / F(4.0)
            held = np.zeros(8, F)
            alt = X[2]
            ang = X[3:6].copy()
            angacc = np.zeros(3, F)
            gyro_prev = X[9:12] + bias
            smd = np.zeros(order + 1, F)
            smd[0], smd[1] = X[2], X[8]
            corr = np.empty(order + 1, F)
            new = np.empty(order + 1, F)
            integ = np.zeros(4, F)
            integ[0] = P[22]
            deriv = np.zeros(4, F)
            y_prev = np.empty(4, F)
            y_prev[0], y_prev[1], y_prev[2], y_prev[3] = X[2], X[3], X[4], X[5]
            ratio = P[23] / T
            m_del = int(math.floor(ratio + 1e-6))
            ts = min(max(ratio - m_del, zero), one) * T
            n_hist = m_del + 2
            hist = np.empty((n_hist, 4), F)
            for j in range(n_hist):
                hist[j, :] = X[12:16]
            hover = m * g
            y = np.empty(4, F)
            yr = np.empty(4, F)
            U = np.empty(4, F)
            u_prev = np.empty(4, F)
            u_prev[0] = X[12] + X[13] + X[14] + X[15]
            u_prev[1] = a * (X[12] - X[13] - X[14] + X[15])
            u_prev[2] = a * (-X[12] - X[13] + X[14] + X[15])
            u_prev[3] = k * (X[12] - X[13] + X[14] - X[15])
            acc6 = np.empty(6, F)
            Y = np.empty(12, F)
            Z = np.empty(16, F)
            K = np.empty((4, 12), F)
            Tr = np.empty(4, F)
            T0 = np.empty(4, F)
            sq_t, sq_e, sq_u = np.zeros(4, F), np.zeros(4, F), np.zeros(4, F)
            mx, last, tv = np.zeros(4, F), np.zeros(4, F), np.zeros(4, F)
            fin_first, fin_tv = np.zeros(4, F), np.zeros(4, F)
            err = np.empty(4, F)
            n_eval, n_sat = zero, zero
            fin_started, diverged = False, False
            final_from = duration - final_window
            for kk in range(n_ticks):
                t = F(kk) * T
                # sensors: a sample where due, else held
                if due[kk, 0] or due[kk, 1] or due[kk, 2] or due[kk, 3]:
                    accel(X, X[12:16], m, Ix, Iy, Iz, a, k, g, kt, kr, acc6)
                    sx, sy, sz = acc6[0], acc6[1], acc6[2] + g
                    cph, sph = math.cos(X[3]), math.sin(X[3])
                    cth, sth = math.cos(X[4]), math.sin(X[4])
                    cps, sps = math.cos(X[5]), math.sin(X[5])
                    # R^T s, R = Rz Ry Rx
                    x1 = cps * sx + sps * sy
                    y1 = -sps * sx + cps * sy
                    bx = cth * x1 - sth * sz
                    z2 = sth * x1 + cth * sz
                    by = cph * y1 + sph * z2
                    bz = -sph * y1 + cph * z2
                    for j in range(8):
                        grp = 0 if j < 3 else (1 if j < 6 else (2 if j == 6 else 3))
                        if due[kk, grp]:
                            if j < 3:
                                clean = X[9 + j] + bias[j]
                            elif j == 3:
                                clean = bx
                            elif j == 4:
                                clean = by
                            elif j == 5:
                                clean = bz
                            elif j == 6:
                                clean = X[5]
                            else:
                                clean = X[2] / (cph * cth)
                            nz = F(noise[kk, j, b]) if use_noise else F(np.random.standard_normal())
                            held[j] = clean + sig[j] * nz
                # estimator
                phi_acc = math.atan2(held[4], held[5])
                theta_acc = math.atan2(-held[3], math.hypot(held[4], held[5]))
                alt = a_alt * alt + (one - a_alt) * held[7]
                ang[0] = a_cf * (ang[0] + T * held[0]) + (one - a_cf) * phi_acc
                ang[1] = a_cf * (ang[1] + T * held[1]) + (one - a_cf) * theta_acc
                ang[2] = a_cf * (ang[2] + T * held[2]) + (one - a_cf) * held[6]
                for j in range(3):
                    angacc[j] = a_acc * angacc[j] + (held[j] - gyro_prev[j]) / (P[20] + T)
                    gyro_prev[j] = held[j]
                y[0], y[1], y[2], y[3] = alt, ang[0], ang[1], ang[2]
                yr[0], yr[1], yr[2], yr[3] = smd[1], held[0], held[1], held[2]
                # Levant differentiator (Livne-Levant step), outputs read before it
                v = alt
                for i in range(order + 1):
                    r = order - i
                    e = smd[i] - v
                    gain = lam[r] * L ** (one / F(r + 1))
                    s_e = one if e > 0 else (-one if e < 0 else zero)
                    corr[i] = -gain * abs(e) ** (F(r) / F(r + 1)) * s_e
                    if i < order:
                        v = corr[i] + smd[i + 1]
                for i in range(order + 1):
                    new[i] = smd[i] + T * corr[i]
                    fac = one
                    tp = one
                    for j in range(1, order - i + 1):
                        fac *= F(j)
                        tp *= T
                        new[i] += tp / fac * smd[i + j]
                smd[:] = new
                # PID
                for c in range(4):
                    ec = refs[kk, c] - y[c]
                    deriv[c] = ad[c] * deriv[c] + ((one - mw[c]) * (y[c] - y_prev[c]) + mw[c] * T * yr[c]) / (
                        td[c] + T
                    )
                    y_prev[c] = y[c]
                    u = kp[c] * ec + integ[c] + kd[c] * (cw[c] * rates[kk, c] - deriv[c])
                    if not ((u >= hi[c] and ec > 0) or (u <= lo[c] and ec < 0)):
                        integ[c] += ki[c] * T * ec
                    U[c] = min(max(u, lo[c]), hi[c])
                # rotor commands, delay line
                sat = False
                slot = kk % n_hist
                for i in range(4):
                    raw = (
                        SIGNS_INV[i, 0] * U[0]
                        + SIGNS_INV[i, 1] * U[1] / a
                        + SIGNS_INV[i, 2] * U[2] / a
                        + SIGNS_INV[i, 3] * U[3] / k
                    )
                    sat = sat or raw < 0 or raw > t_max
                    hist[slot, i] = min(max(raw, zero), t_max)
                after = hist[(kk - m_del) % n_hist]
                before = hist[(kk - m_del - 1) % n_hist]
                # metrics and divergence at t_k
                bad = False
                for i in range(12):
                    if not math.isfinite(X[i]):
                        bad = True
                for c in range(4):
                    err[c] = X[2 + c] - refs[kk, c]
                bad = bad or abs(X[3]) > tilt or abs(X[4]) > tilt or abs(err[0]) > zlim
                bad = bad or abs(X[9]) > rlim or abs(X[10]) > rlim or abs(X[11]) > rlim
                alive = not (diverged or bad)
                if alive:
                    w = one if (t >= eval_start and t <= eval_end) else zero
                    n_eval += w
                    n_sat += w * (one if sat else zero)
                    in_final = t >= final_from
                    for c in range(4):
                        sq_t[c] += w * err[c] * err[c]
                        ee = y[c] - refs[kk, c]
                        sq_e[c] += w * ee * ee
                        eff = U[c] - hover if c == 0 else U[c]
                        sq_u[c] += w * eff * eff
                        if in_final and fin_started:
                            fin_tv[c] += abs(err[c] - last[c])
                        if in_final and not fin_started:
                            fin_first[c] = err[c]
                        mx[c] = max(mx[c], abs(err[c]))
                        last[c] = err[c]
                        tv[c] += w * abs(U[c] - u_prev[c])
                        u_prev[c] = U[c]
                    fin_started = fin_started or in_final
                diverged = diverged or bad
                if diverged:
                    continue
                # plant over [t_k, t_k+1): RK4 substeps, the rotor lag exact
                T0[:] = X[12:16]
                h = T / F(substeps)
                Y[:] = X[:12]
                for j in range(substeps):
                    t0 = F(j) * h
                    for st in range(4):
                        ts_ = t0 + (zero if st == 0 else (h if st == 3 else half * h))
                        for i in range(12):
                            if st == 0:
                                Z[i] = Y[i]
                            elif st == 3:
                                Z[i] = Y[i] + h * K[2, i]
                            else:
                                Z[i] = Y[i] + half * h * K[st - 1, i]
                        thrust(T0, before, after, ts, tau, ts_, Tr)
                        accel(Z, Tr, m, Ix, Iy, Iz, a, k, g, kt, kr, acc6)
                        for i in range(6):
                            K[st, i] = Z[6 + i]
                            K[st, 6 + i] = acc6[i]
                    for i in range(12):
                        Y[i] += h / six * (K[0, i] + two * K[1, i] + two * K[2, i] + K[3, i])
                X[:12] = Y
                thrust(T0, before, after, ts, tau, T, Tr)
                X[12:16] = Tr
            cnt = max(n_eval, one)
            window = min(final_window, duration)
            for c in range(4):
                out[b, c] = math.sqrt(sq_t[c] / cnt)
                out[b, 4 + c] = math.sqrt(sq_e[c] / cnt)
                out[b, 8 + c] = mx[c]
                out[b, 12 + c] = last[c]
                out[b, 16 + c] = math.sqrt(sq_u[c] / cnt)
                out[b, 20 + c] = tv[c] / (cnt * T)
                out[b, 24 + c] = max(fin_tv[c] - abs(last[c] - fin_first[c]), zero) / window
            out[b, 28] = n_sat / cnt
            out[b, 29] = one if diverged else zero
        return out

    return run


def named(out: np.ndarray) -> dict[str, np.ndarray]:
    """The kernel's (B, 30) output as the schema's metric names (tests/reference_numpy.py)."""
    names = [
        f"{p}_U{i + 1}" if p in ("effort", "chatter") else f"{p}_{d}"
        for p in METRICS
        for i, d in enumerate(("z", "phi", "theta", "psi"))
    ]
    res = {n: out[:, i] for i, n in enumerate(names)}
    res["sat_frac"], res["diverged"] = out[:, 28], out[:, 29] > 0.5
    return res


def run_numba(kernel, params, config, batch, dtype, noise=None, seed=0):
    refs, rates, due = tables(params, config)
    PF = flight_columns(params, batch).astype(dtype)
    use = noise is not None
    nz = noise if use else np.zeros((1, 8, 1))
    T = dtype(1.0 / config.control_rate)
    out = kernel(
        PF,
        refs.astype(dtype),
        rates.astype(dtype),
        due,
        nz,
        use,
        T,
        dtype(config.duration),
        config.substeps,
        config.smd_order,
        seed,
    )
    return named(np.asarray(out, dtype=np.float64))


def check_against_reference(kernel, params, jnoise_keys=4) -> float:
    """Largest relative difference of the float64 port's metrics from the NumPy reference's on
    ``jnoise_keys`` flights of 2 s fed the same normals."""
    sys.path.insert(0, str(TESTS))
    from reference_numpy import simulate_numpy

    import mfsmc_jax as mj

    cfg = mj.SimConfig(controller="pid", duration=2.0)
    rng = np.random.default_rng(5)
    noise = rng.standard_normal((cfg.n_ticks, 8, jnoise_keys))
    ref = simulate_numpy(params, noise, cfg)
    ours = run_numba(kernel, params, cfg, jnoise_keys, np.float64, noise=noise)
    worst = 0.0
    for name, v in ours.items():
        r = np.asarray(ref[name]).astype(np.float64)
        scale = np.maximum(np.abs(r), 1e-12)
        worst = max(worst, float(np.max(np.abs(np.asarray(v).astype(np.float64) - r) / scale)))
    return worst


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--batch", type=int, default=4096)
    ap.add_argument("--duration", type=float, default=2.0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--controllers", nargs="+", default=["pid", "mfsmc_state"])
    args = ap.parse_args()
    print(f"load: {' '.join(f'{v:.2f}' for v in os.getloadavg())} (1/5/15 min), {os.cpu_count()} cores")

    from mfsmc_jax.engine.parallel import use_cpu_devices

    use_cpu_devices()
    import jax
    import numba

    import mfsmc_jax as mj
    from mfsmc_jax.engine.parallel import run_batch

    base = mj.default_params()
    kernels = {np.float64: make_kernel(np.float64), np.float32: make_kernel(np.float32)}
    worst = check_against_reference(kernels[np.float64], base)
    print(
        f"Numba float64 port vs the NumPy reference, 4 flights of 2 s, same normals: max rel diff {worst:.1e}"
    )
    if worst > 1e-9:
        sys.exit("the Numba port does not fly the reference's closed loop")

    cfg = mj.SimConfig(controller="pid", duration=args.duration)
    b, ticks = args.batch, args.batch * cfg.n_ticks
    n_dev = len(jax.local_devices())
    print(
        f"batch {b}, {cfg.n_ticks} ticks per flight, numba {numba.__version__} on {numba.get_num_threads()} threads"
    )
    contenders = {}  # name -> a call that flies the batch once
    for dtype, kernel in kernels.items():
        contenders[f"Numba pid {np.dtype(dtype).name}"] = lambda k=kernel, d=dtype: run_numba(
            k, base, cfg, b, d
        )
    params = jax.tree.map(lambda x: np.full((b,), x, np.float32), base)
    for law in args.controllers:
        lcfg = mj.SimConfig(controller=law, duration=args.duration)
        contenders[f"JAX {law} float32"] = lambda c=lcfg: run_batch(params, np.arange(b), 0, c, n_dev)
    for name, fly in contenders.items():  # compile (Numba: the float64 kernel is compiled already)
        t0 = time.perf_counter()
        fly()
        print(f"  {name}: first call {time.perf_counter() - t0:.1f} s (compile and one run)")
    # the runs alternate, so that a change of the machine's load hits every contender alike
    runs: dict[str, list[float]] = {name: [] for name in contenders}
    for _ in range(args.repeats):
        for name, fly in contenders.items():
            t0 = time.perf_counter()
            fly()
            runs[name].append(time.perf_counter() - t0)
    rate = {name: ticks / min(r) for name, r in runs.items()}
    for name, r in rate.items():
        print(f"  {name}: {r:,.0f} ticks/s (best of {args.repeats})")
    best_numba = max(v for k, v in rate.items() if k.startswith("Numba"))
    for law in args.controllers:
        print(
            f"ratio JAX/Numba at batch {b}: {rate[f'JAX {law} float32'] / best_numba:.2f}x  "
            f"({law} against Numba's PID in its faster dtype)"
        )
    print(f"load after: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
