"""Sensor models (paper 4.3, docs/model.md §3), each a zero-order hold at its own rate.

=============  ==========================================================  ====================
sensor         signal                                                      noise sigma
=============  ==========================================================  ====================
gyroscope      body rates + bias x gyro_bias_scale (see below)               gyro_sigma [rad/s]
accelerometer  specific force in the body frame, ``R^T (a + g e_z)``        acc_sigma [g]
magnetometer   yaw angle psi                                               mag_sigma [rad]
ultrasonic     slant range to a flat floor, ``z / (cos phi cos theta)``     sonar_sigma [m]
=============  ==========================================================  ====================

The gyroscope measures the body angular velocity in both plant models (``SimConfig.kinematics``):
in the paper's ``"euler_rates"`` model the body rates ARE the Euler rates (phid, thetad, psid), so
it reads them, as before; in ``"rigid_body"`` it reads ``(p, q, r) = W eta'``
(:func:`mfsmc_jax.flight.plant.body_rates`), which the estimator integrates as Euler rates (the
small-angle reading then lives in the estimator, as on a real vehicle).

The altitude slot ``sonar`` is a downward range sensor by default (ultrasonic, or the
time-of-flight ranger of a Crazyflie's Flow deck: the same slant range); with
``SimConfig.altitude_sensor = "barometer"`` it measures ``z`` itself (a pressure altitude, no
tilt term). Without a magnetometer (``SimConfig.yaw_sensor = "gyro"``) the ``mag_psi`` slot is
still sampled, so the noise streams do not depend on the sensor set, but the estimator does not
read it.

All sigmas are multiplied by ``noise_scale``. A sensor with rate ``r`` samples at the control
ticks where ``floor(k r / f_c)`` increases (tick 0 included), and holds its value in between. The
standard normals of tick k are a function of the flight's key and k alone
(:func:`mfsmc_jax.flight.noise.block_noise`), so a flight's noise does not depend on how flights
are batched, chunked or sharded.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp

from mfsmc_jax.flight.plant import PlantState, Trig, body_rates, rigid_body_accelerations, trig
from mfsmc_jax.params import Params, QuadParams, SensorParams, SimConfig


class Measurement(NamedTuple):
    """Held sensor outputs: gyro rates [rad/s], specific force [m/s^2], yaw [rad], range [m]."""

    gyro_phi: jnp.ndarray
    gyro_theta: jnp.ndarray
    gyro_psi: jnp.ndarray
    acc_x: jnp.ndarray
    acc_y: jnp.ndarray
    acc_z: jnp.ndarray
    mag_psi: jnp.ndarray
    sonar: jnp.ndarray


class SensorInputs(NamedTuple):
    """What the sensors read at tick ``k``: the true state, its accelerations, this tick's noise."""

    plant: PlantState
    accel: tuple  # true accelerations of ``plant`` (:func:`~mfsmc_jax.flight.plant.accelerations`)
    noise: jnp.ndarray  # (N_NOISE,) standard normals of this tick (:mod:`mfsmc_jax.flight.noise`)
    k: jnp.ndarray  # control tick index
    trig: Trig | None = None  # sines and cosines of ``plant``'s angles, when the caller has them


def samples_at(k, rate, control_rate: float):
    """Whether a sensor of ``rate`` [Hz] takes a new sample at control tick ``k``."""
    ratio = rate / control_rate
    now = jnp.floor(k * ratio + 1e-4)
    before = jnp.floor((k - 1) * ratio + 1e-4)
    return (k == 0) | (now > before)


def ideal(
    s: PlantState,
    p: QuadParams,
    sp: SensorParams,
    acc=None,
    tr: Trig | None = None,
    kinematics: str = "euler_rates",
    altitude_sensor: str = "range",
) -> Measurement:
    """Noise-free sensor signals of the current true state (gyro bias included).

    ``acc``: the true accelerations of ``s`` (:func:`~mfsmc_jax.flight.plant.accelerations`) and
    ``tr`` the sines and cosines of its angles, when the caller has computed them already.
    ``kinematics`` (static): the plant model, which sets what the gyro reads; ``altitude_sensor``
    (static): what the ``sonar`` slot measures (module docstring).
    """
    tr = trig(s) if tr is None else tr
    xdd, ydd, zdd, *_ = rigid_body_accelerations(s, p, tr, kinematics) if acc is None else acc
    sphi, cphi, sth, cth, spsi, cpsi = tr
    ax, ay, az = xdd, ydd, zdd + p.g
    # R^T a with R = Rz(psi) Ry(theta) Rx(phi): rows of R^T are the columns of R.
    r11, r21, r31 = cth * cpsi, cth * spsi, -sth
    r12 = sphi * sth * cpsi - cphi * spsi
    r22 = sphi * sth * spsi + cphi * cpsi
    r32 = sphi * cth
    r13 = cphi * sth * cpsi + sphi * spsi
    r23 = cphi * sth * spsi - sphi * cpsi
    r33 = cphi * cth
    rates = (s.phid, s.thetad, s.psid) if kinematics == "euler_rates" else body_rates(s, tr)
    return Measurement(
        gyro_phi=rates[0] + sp.gyro_bias_scale * sp.gyro_bias_phi,
        gyro_theta=rates[1] + sp.gyro_bias_scale * sp.gyro_bias_theta,
        gyro_psi=rates[2] + sp.gyro_bias_scale * sp.gyro_bias_psi,
        acc_x=r11 * ax + r21 * ay + r31 * az,
        acc_y=r12 * ax + r22 * ay + r32 * az,
        acc_z=r13 * ax + r23 * ay + r33 * az,
        mag_psi=s.psi,
        sonar=s.z if altitude_sensor == "barometer" else s.z / (cphi * cth),
    )


def init(s: PlantState, params: Params, config: SimConfig) -> Measurement:
    """Held outputs before the first tick (overwritten at tick 0, when every sensor samples)."""
    return ideal(
        s, params.plant, params.sensors, kinematics=config.kinematics, altitude_sensor=config.altitude_sensor
    )


def step(
    held: Measurement, inputs: SensorInputs, params: Params, config: SimConfig
) -> tuple[Measurement, Measurement]:
    """Sensor outputs at tick ``k``: a fresh noisy sample where a sensor is due, else the hold.

    Returns ``(output, new_state)``, both the held measurements (the hold is the sensors' state).
    """
    p, sp, noise, k = params.plant, params.sensors, inputs.noise, inputs.k
    control_rate = config.control_rate
    clean = ideal(inputs.plant, p, sp, inputs.accel, inputs.trig, config.kinematics, config.altitude_sensor)
    sc = sp.noise_scale
    sig_g, sig_a = sc * sp.gyro_sigma, sc * sp.acc_sigma * p.g
    noisy = Measurement(
        clean.gyro_phi + sig_g * noise[0],
        clean.gyro_theta + sig_g * noise[1],
        clean.gyro_psi + sig_g * noise[2],
        clean.acc_x + sig_a * noise[3],
        clean.acc_y + sig_a * noise[4],
        clean.acc_z + sig_a * noise[5],
        clean.mag_psi + sc * sp.mag_sigma * noise[6],
        clean.sonar + sc * sp.sonar_sigma * noise[7],
    )
    g = samples_at(k, sp.gyro_rate, control_rate)
    a = samples_at(k, sp.acc_rate, control_rate)
    m = samples_at(k, sp.mag_rate, control_rate)
    u = samples_at(k, sp.sonar_rate, control_rate)
    due = (g, g, g, a, a, a, m, u)
    new = Measurement(*(jnp.where(d, n, h) for d, n, h in zip(due, noisy, held)))
    return new, new
