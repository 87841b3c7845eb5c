"""The reference filter: every law's reference passed through the estimator's nominal model.

With ``SimConfig.reference_filter = "estimator"`` each control law reads, instead of the desired
trajectory ``r``, the trajectory that the estimator would output if the TRUE state followed
``r`` exactly: ``r_f = E(s) r`` (a two-degree-of-freedom structure, docs/model.md §5.1). A law
that drives its estimate onto ``r_f`` then drives the true state onto ``r``. For every law the
loop is unchanged; only its reference path is.

Roll and pitch: the accelerometer angle lags the true tilt through the translational drag,
``phi_acc = c/(s + c) phi`` with ``c = kt/m`` (docs/model.md §4), and the complementary filter
``phi_hat = tau s/(tau s + 1) phi + 1/(tau s + 1) phi_acc`` (``tau = estimator.cf_tau``) passes
that lag on::

    E(s) = (tau s^2 + tau c s + c) / ((tau s + 1)(s + c)) = 1 - s G(s),
    G(s) = 1 / (tau s^2 + (tau c + 1) s + c),

so ``r_f = r - w`` with ``w = G(s) r'``. The nominal drag rate is ``c = model.kt / model.mass``
(what the designer believes; the plant's ``plant.kt`` may differ), ``tau`` the estimator's own
(known exactly). z and yaw: identity (the sonar's low-pass and the magnetometer carry no drag
lag; the altitude low-pass's 0.1 s lag is left to the loop, as without the filter).

Discretisation: the state ``(w, w')`` of ``tau w'' + (tau c + 1) w' + c w = r'`` in backward
Euler at the control period T, the estimator's own convention (flight/estimator.py), driven by
the analytic ``r'_k``; the filtered reference's rate and acceleration are exact functions of
that state and of ``r', r''``: ``r_f' = r' - w'``, ``r_f'' = r'' - w''`` with
``w'' = (r' - (tau c + 1) w' - c w) / tau``. The state starts at zero (``r_f(0) = r(0)``, as the
estimator starts on the true state); on a reference at rest it stays there.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp

from mfsmc_jax.flight.trajectory import Ref, Reference
from mfsmc_jax.params import REFERENCE_FILTERS, Params, SimConfig


class Lag(NamedTuple):
    """``(w, w')`` of one filtered angle [rad, rad/s]."""

    w: jnp.ndarray
    wd: jnp.ndarray


class PrefilterState(NamedTuple):
    phi: Lag
    theta: Lag


def enabled(config: SimConfig) -> bool:
    if config.reference_filter not in REFERENCE_FILTERS:
        raise ValueError(
            f"reference_filter {config.reference_filter!r} (allowed: {', '.join(REFERENCE_FILTERS)})"
        )
    return config.reference_filter == "estimator"


def init(like, config: SimConfig) -> PrefilterState | tuple:
    """Zero state shaped like ``like`` (a scalar of the flight), or ``()`` when the filter is off
    (the carry then holds nothing for it)."""
    if not enabled(config):
        return ()
    zero = jnp.zeros_like(like)
    return PrefilterState(Lag(zero, zero), Lag(zero, zero))


def drag_rate(params: Params):
    """The nominal drag rate ``c = model.kt / model.mass`` [1/s]."""
    return params.model.kt / params.model.mass


def lag_step(st: Lag, ref: Ref, c, tau, dt: float) -> tuple[Ref, Lag]:
    """One backward-Euler step of ``w = G(s) r'``; the filtered reference ``E(s) r``."""
    a1 = (tau * c + 1.0) / tau  # w'' = (r' - c w)/tau - a1 w'
    a0 = c / tau
    u = ref.xd / tau
    # (I - T A) x_k = x_{k-1} + T B u_k with A = [[0, 1], [-a0, -a1]], B = [0, 1]^T
    m11 = 1.0 + dt * a1
    det = m11 + dt * dt * a0
    r1 = st.w
    r2 = st.wd + dt * u
    w = (m11 * r1 + dt * r2) / det
    wd = (r2 - dt * a0 * r1) / det
    wdd = u - a0 * w - a1 * wd
    return Ref(ref.x - w, ref.xd - wd, ref.xdd - wdd), Lag(w, wd)


def step(st: PrefilterState | tuple, ref: Reference, params: Params, config: SimConfig):
    """The reference a law reads at this tick, and the new state (``ref`` itself when off)."""
    if not enabled(config):
        return ref, st
    assert isinstance(st, PrefilterState)
    c, tau, dt = drag_rate(params), params.estimator.cf_tau, config.dt
    phi, s_phi = lag_step(st.phi, ref.phi, c, tau, dt)
    theta, s_theta = lag_step(st.theta, ref.theta, c, tau, dt)
    return Reference(ref.z, phi, theta, ref.psi), PrefilterState(s_phi, s_theta)
