"""State estimator (paper 4.1, docs/model.md §4), run at the control rate T = 1/f_c.

Discretisation: every first-order filter uses the backward-Euler (implicit) form, which keeps
the exact steady-state gains of the continuous filters:

* low-pass ``1/(tau s + 1)``:  ``y_k = alpha y_{k-1} + (1 - alpha) u_k``, ``alpha = tau/(tau+T)``;
* complementary filter (Eq. 17): ``a_k = alpha (a_{k-1} + T rate_k) + (1 - alpha) meas_k``;
  with a constant gyro bias b its steady state is ``a - meas = tau b`` exactly;
* filtered derivative ``s/(tau s + 1)``: ``y_k = alpha y_{k-1} + (u_k - u_{k-1}) / (tau + T)``.

Signals: altitude = low-passed ultrasonic range (no tilt correction, as in the paper); roll and
pitch measurements from the accelerometer assuming no linear acceleration,
``phi_acc = atan2(a_y, a_z)``, ``theta_acc = atan2(-a_x, sqrt(a_y^2 + a_z^2))``; yaw measurement
from the magnetometer (without one, ``SimConfig.yaw_sensor = "gyro"``: the integrated gyro rate,
``psi_k = psi_{k-1} + T gyro_k``, the limit ``cf_tau -> inf`` of Eq. 17, so a gyro bias b makes
the yaw drift at b); angular rates are the gyro readings; angular accelerations the filtered
derivative of the gyro readings; vertical velocity and acceleration come from a Levant
sliding-mode differentiator of order n on the altitude estimate (:func:`smd_step`).
Yaw is not wrapped: flights stay far from +-pi.

The estimator starts converged on the initial true state (its filters hold the initial altitude
and attitude, the differentiator (z, zd, 0, ...), the angular-acceleration filters zero): the
gyro-bias offset then builds up over ``cf_tau``.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax.numpy as jnp

from mfsmc_jax.flight.plant import PlantState
from mfsmc_jax.flight.sensors import Measurement
from mfsmc_jax.params import LEVANT_GAINS, Params, SimConfig


class Estimate(NamedTuple):
    """What the controllers see: each controlled DOF with its first two derivatives, z [m, m/s,
    m/s^2] and the Euler angles [rad, rad/s, rad/s^2]."""

    z: jnp.ndarray
    zd: jnp.ndarray
    zdd: jnp.ndarray
    phi: jnp.ndarray
    phid: jnp.ndarray
    phidd: jnp.ndarray
    theta: jnp.ndarray
    thetad: jnp.ndarray
    thetadd: jnp.ndarray
    psi: jnp.ndarray
    psid: jnp.ndarray
    psidd: jnp.ndarray


class EstimatorStart(NamedTuple):
    """What the estimator starts from: the true initial state and its noise-free readings."""

    plant: PlantState
    held: Measurement


class EstimatorState(NamedTuple):
    alt: jnp.ndarray  # low-passed range [m]
    phi: jnp.ndarray  # complementary filter outputs [rad]
    theta: jnp.ndarray
    psi: jnp.ndarray
    acc_phi: jnp.ndarray  # filtered derivatives of the gyro [rad/s^2]
    acc_theta: jnp.ndarray
    acc_psi: jnp.ndarray
    gyro_prev: tuple  # previous gyro readings (3) [rad/s]
    smd: tuple  # differentiator states z_0..z_n (z_i estimates the i-th derivative)


def lowpass(y_prev, u, tau, dt: float):
    """Backward-Euler first-order low-pass ``1/(tau s + 1)``."""
    alpha = tau / (tau + dt)
    return alpha * y_prev + (1.0 - alpha) * u


def complementary(a_prev, rate, meas, tau, dt: float):
    """Eq. 17, ``tau/(tau s+1) rate + 1/(tau s+1) meas``, backward Euler."""
    alpha = tau / (tau + dt)
    return alpha * (a_prev + dt * rate) + (1.0 - alpha) * meas


def filtered_derivative(y_prev, u, u_prev, tau, dt: float):
    """Backward-Euler ``s/(tau s + 1)``."""
    alpha = tau / (tau + dt)
    return alpha * y_prev + (u - u_prev) / (tau + dt)


def _signed_power(e, p: float):
    """``|e|^p sign(e)`` for ``0 < p < 1``: ``sqrt`` for p = 1/2, else ``exp(p log|e|)``, which
    costs less than ``power`` on CPU (docs/performance.md); 0 at e = 0 either way."""
    a = jnp.abs(e)
    if p == 0.5:
        return jnp.sign(e) * jnp.sqrt(a)
    return jnp.sign(e) * jnp.exp(p * jnp.log(a))


def smd_step(z: tuple, f, L, dt: float, signed_power=None) -> tuple:
    """One Livne-Levant step of Levant's recursive sliding-mode differentiator of order n.

    Continuous form, with ``v_{-1} = f`` and ``n = len(z) - 1``::

        z_i' = v_i = -lam_{n-i} L^{1/(n-i+1)} |z_i - v_{i-1}|^{(n-i)/(n-i+1)} sign(z_i - v_{i-1})
                     + z_{i+1}                                   (i < n)
        z_n' = v_n = -lam_0 L sign(z_n - v_{n-1})

    ``L`` bounds ``|f^(n+1)|``. The discrete update adds the Taylor terms of the chain of
    integrators (Livne & Levant 2014): ``z_i[k+1] = z_i[k] + T phi_i
    + sum_{j=1}^{n-i} T^j/j! z_{i+j}[k]``, where ``phi_i = v_i - z_{i+1}`` is the correction.
    For n = 1 this is explicit Euler. Theoretical accuracy without noise:
    ``|z_i - f^(i)| <= mu_i L T^{n+1-i}``.

    ``signed_power(e, p, i)``: replaces level i's ``|e|^p sign e`` (``p = 0`` for the last
    level's sign); the linear analysis passes a describing-function stand-in
    (:func:`mfsmc_jax.analysis.linear.describing_function_step`).
    """
    n = len(z) - 1
    if n + 1 > len(LEVANT_GAINS):
        raise ValueError(f"differentiator order {n} > {len(LEVANT_GAINS) - 1} is not supported")
    corrections = []
    v_prev = f
    for i in range(n + 1):
        lam = LEVANT_GAINS[n - i]
        e = z[i] - v_prev
        if i < n:
            p = (n - i) / (n - i + 1)
            power = _signed_power(e, p) if signed_power is None else signed_power(e, p, i)
            phi = -lam * L ** (1.0 / (n - i + 1)) * power
            v_prev = phi + z[i + 1]
        else:
            phi = -lam * L * (jnp.sign(e) if signed_power is None else signed_power(e, 0.0, i))
        corrections.append(phi)
    out = []
    for i in range(n + 1):
        taylor = sum(dt**j / math.factorial(j) * z[i + j] for j in range(1, n - i + 1))
        out.append(z[i] + dt * corrections[i] + taylor)
    return tuple(out)


def init(start: EstimatorStart, params: Params, config: SimConfig) -> EstimatorState:
    """Estimator converged on the true initial state (module docstring).

    ``start.held``: the noise-free sensor readings of that state, whose gyro values (bias
    included) serve as the previous reading of the angular-acceleration filters. The
    differentiator has ``config.smd_order + 1`` levels.
    """
    del params
    s, m0, order = start.plant, start.held, config.smd_order
    zero = jnp.zeros_like(s.z)
    return EstimatorState(
        alt=s.z,
        phi=s.phi,
        theta=s.theta,
        psi=s.psi,
        acc_phi=zero,
        acc_theta=zero,
        acc_psi=zero,
        gyro_prev=(m0.gyro_phi, m0.gyro_theta, m0.gyro_psi),
        smd=(s.z, s.zd) + tuple(zero for _ in range(order - 1)),
    )


_TAN_PI_8 = math.tan(math.pi / 8)
_TAN_3PI_8 = math.tan(3 * math.pi / 8)


def _atan(t):
    """arctan in float32: Cephes' ``atanf`` (reduction to ``|t| <= tan(pi/8)``, a degree-9 odd
    polynomial)."""
    a = jnp.abs(t)
    big = a > _TAN_3PI_8
    mid = (a > _TAN_PI_8) & ~big
    x = jnp.where(big, -1.0 / jnp.where(big, a, 1.0), jnp.where(mid, (a - 1.0) / (a + 1.0), a))
    base = jnp.where(big, math.pi / 2, jnp.where(mid, math.pi / 4, 0.0))
    z = x * x
    poly = (((8.05374449538e-2 * z - 1.38776856032e-1) * z + 1.99777106478e-1) * z - 3.33329491539e-1) * z
    return jnp.sign(t) * (base + x + poly * x)


def atan2(y, x):
    """``arctan2(y, x)`` [rad], in ``[-pi, pi]``. In float32 by :func:`_atan` with the quadrant
    restored, to 2 float32 ulps of pi over all quadrants (``tests/test_estimator.py``), as XLA's
    ``atan2`` runs element by element on CPU (docs/performance.md); in float64 XLA's ``atan2``."""
    if jnp.result_type(y, x) != jnp.float32:
        return jnp.arctan2(y, x)
    r = _atan(y / jnp.where(x == 0.0, 1.0, x))
    r = jnp.where(x == 0.0, jnp.sign(y) * (math.pi / 2), r)
    return jnp.where(x >= 0.0, r, jnp.where(y >= 0.0, r + math.pi, r - math.pi))


def accelerometer_attitude(m: Measurement):
    """Roll and pitch from the specific force, assuming no linear acceleration [rad]."""
    phi = atan2(m.acc_y, m.acc_z)
    theta = atan2(-m.acc_x, jnp.sqrt(m.acc_y**2 + m.acc_z**2))
    return phi, theta


def step(
    st: EstimatorState, m: Measurement, params: Params, config: SimConfig, differentiator=None
) -> tuple[Estimate, EstimatorState]:
    """Update every filter with the held measurements of this tick; return the new estimate.

    Reads ``params.estimator`` and the control period ``config.dt`` [s].
    ``differentiator(z, f, L, dt) -> z``: the altitude differentiator's update, :func:`smd_step`
    unless given (the linear analysis, :mod:`mfsmc_jax.analysis.linear`, passes a linear stand-in).
    """
    p, dt = params.estimator, config.dt
    phi_acc, theta_acc = accelerometer_attitude(m)
    alt = lowpass(st.alt, m.sonar, p.alt_tau, dt)
    phi = complementary(st.phi, m.gyro_phi, phi_acc, p.cf_tau, dt)
    theta = complementary(st.theta, m.gyro_theta, theta_acc, p.cf_tau, dt)
    if config.yaw_sensor == "gyro":  # no magnetometer: dead reckoning on the gyro
        psi = st.psi + dt * m.gyro_psi
    else:
        psi = complementary(st.psi, m.gyro_psi, m.mag_psi, p.cf_tau, dt)
    gp, gt, gs = st.gyro_prev
    acc_phi = filtered_derivative(st.acc_phi, m.gyro_phi, gp, p.angacc_tau, dt)
    acc_theta = filtered_derivative(st.acc_theta, m.gyro_theta, gt, p.angacc_tau, dt)
    acc_psi = filtered_derivative(st.acc_psi, m.gyro_psi, gs, p.angacc_tau, dt)
    # z_i[k] estimates the i-th derivative at t_k; the update with alt_k gives z_i[k+1].
    zd = st.smd[1]
    zdd = st.smd[2] if len(st.smd) > 2 else jnp.zeros_like(alt)
    smd = (differentiator or smd_step)(st.smd, alt, p.smd_L, dt)
    est = Estimate(
        z=alt,
        zd=zd,
        zdd=zdd,
        phi=phi,
        phid=m.gyro_phi,
        phidd=acc_phi,
        theta=theta,
        thetad=m.gyro_theta,
        thetadd=acc_theta,
        psi=psi,
        psid=m.gyro_psi,
        psidd=acc_psi,
    )
    new = EstimatorState(
        alt,
        phi,
        theta,
        psi,
        acc_phi,
        acc_theta,
        acc_psi,
        (m.gyro_phi, m.gyro_theta, m.gyro_psi),
        smd,
    )
    return est, new
