"""Four discrete PID controllers at the control rate (paper 4.2), one per z, phi, theta, psi.

For each channel, with ``e = r - y`` (reference minus estimate)::

    D_k = alpha D_{k-1} + (y_k - y_{k-1}) / (tau_d + T)        filtered derivative of y,
                                                                 alpha = tau_d / (tau_d + T)
    u_k = kp e_k + I_k - kd D_k
    I_{k+1} = I_k + ki T e_k   unless that pushes a saturated u further out (anti-windup)

The derivative acts on the measurement (no kick on reference steps). The altitude integrator
starts at the nominal hover thrust ``m_hat g`` (paper 4.3), so the vehicle holds hover from the
first tick. The output of each channel is clipped to what the rotors can deliver
(:func:`~mfsmc_jax.controllers.common.channel_bounds`). Default gains: :func:`~mfsmc_jax.params.pid_design`.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp

from mfsmc_jax.controllers.common import (
    ControlInputs,
    ControlLaw,
    Diagnostics,
    channel_bounds,
    no_diagnostics,
)
from mfsmc_jax.flight.estimator import Estimate
from mfsmc_jax.flight.plant import Inputs
from mfsmc_jax.params import Params, PIDAxis, SimConfig


class AxisState(NamedTuple):
    integral: jnp.ndarray  # I_k, in the channel's output units
    deriv: jnp.ndarray  # D_k, filtered rate of the measurement
    y_prev: jnp.ndarray  # y_{k-1}


class PIDState(NamedTuple):
    z: AxisState
    phi: AxisState
    theta: AxisState
    psi: AxisState


def init(est0: Estimate, params: Params, config: SimConfig) -> PIDState:
    del config
    zero = jnp.zeros_like(est0.z)
    hover = params.model.mass * params.model.g + zero
    return PIDState(
        AxisState(hover, zero, est0.z),
        AxisState(zero, zero, est0.phi),
        AxisState(zero, zero, est0.theta),
        AxisState(zero, zero, est0.psi),
    )


def axis_step(st: AxisState, r, y, g: PIDAxis, lo, hi, dt: float):
    """One PID channel: returns the clipped output and the new state."""
    e = r - y
    alpha = g.tau_d / (g.tau_d + dt)
    deriv = alpha * st.deriv + (y - st.y_prev) / (g.tau_d + dt)
    u = g.kp * e + st.integral - g.kd * deriv
    winding_up = ((u >= hi) & (e > 0.0)) | ((u <= lo) & (e < 0.0))
    integral = jnp.where(winding_up, st.integral, st.integral + g.ki * dt * e)
    return jnp.clip(u, lo, hi), AxisState(integral, deriv, y)


def step(st: PIDState, inputs: ControlInputs, params: Params, config: SimConfig) -> tuple[Inputs, PIDState]:
    est, ref = inputs
    dt = config.dt
    (l1, h1), (l2, h2), (l3, h3), (l4, h4) = channel_bounds(params.plant)
    g = params.pid
    u1, z = axis_step(st.z, ref.z.x, est.z, g.z, l1, h1, dt)
    u2, phi = axis_step(st.phi, ref.phi.x, est.phi, g.phi, l2, h2, dt)
    u3, theta = axis_step(st.theta, ref.theta.x, est.theta, g.theta, l3, h3, dt)
    u4, psi = axis_step(st.psi, ref.psi.x, est.psi, g.psi, l4, h4, dt)
    return Inputs(u1, u2, u3, u4), PIDState(z, phi, theta, psi)


def diagnostics(st: PIDState) -> Diagnostics:
    return no_diagnostics(st.z.integral)


LAW = ControlLaw("pid", init, step, diagnostics, ("pid",))
