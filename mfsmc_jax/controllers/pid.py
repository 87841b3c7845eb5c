"""Four discrete PID controllers at the control rate (paper 4.2), one per z, phi, theta, psi.

For each channel, with ``e = r - y`` (reference minus estimate) and ``y'`` the estimator's rate
output for the DOF (the gyro for phi, theta, psi; the sliding-mode differentiator for z)::

    D_k = alpha D_{k-1} + [(1 - w) (y_k - y_{k-1}) + w T y'_k] / (tau_d + T)
                                          filtered rate, alpha = tau_d / (tau_d + T)
    u_k = kp e_k + I_k + kd (c r'_k - D_k)       r'_k the reference's analytic rate
    I_{k+1} = I_k + ki T e_k   unless that pushes a saturated u further out (anti-windup)

``w = measured_rate`` blends the difference of the estimate (0) with the measured rate (1), both
through the same first-order filter; ``c = rate_weight`` is the derivative's set-point weight
(0: derivative on the measurement only; the trajectories are smooth, so ``c = 1`` gives no
kick). The altitude integrator starts at the nominal hover thrust ``m_hat g`` (paper 4.3), so the
vehicle holds hover from the first tick. The output of each channel is clipped to what the rotors
can deliver (:func:`~mfsmc_jax.controllers.common.channel_bounds`). Default gains and weights:
:data:`~mfsmc_jax.params.DEFAULT_PID` (designed in :mod:`~mfsmc_jax.controllers.pid_design`).
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp

from mfsmc_jax.controllers.common import (
    ControlInputs,
    ControlLaw,
    Diagnostics,
    channel_bounds,
    coordinate,
    no_diagnostics,
)
from mfsmc_jax.flight.estimator import Estimate
from mfsmc_jax.flight.plant import Inputs
from mfsmc_jax.flight.trajectory import Ref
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


def axis_step(st: AxisState, ref: Ref, y, rate, g: PIDAxis, lo, hi, dt: float):
    """One PID channel (estimate ``y``, measured rate ``rate``): the clipped output and the new state."""
    e = ref.x - y
    alpha = g.tau_d / (g.tau_d + dt)
    w = g.measured_rate
    # where, not a product: with w = 0 the law does not read the rate at all (its derivatives
    # stay finite where the rate's are not: the sliding-mode differentiator at zero error)
    measured = jnp.where(w > 0.0, w * dt * rate, 0.0)
    deriv = alpha * st.deriv + ((1.0 - w) * (y - st.y_prev) + measured) / (g.tau_d + dt)
    u = g.kp * e + st.integral + g.kd * (g.rate_weight * ref.xd - deriv)
    winding_up = ((u >= hi) & (e > 0.0)) | ((u <= lo) & (e < 0.0))
    integral = jnp.where(winding_up, st.integral, st.integral + g.ki * dt * e)
    return jnp.clip(u, lo, hi), AxisState(integral, deriv, y)


def step(st: PIDState, inputs: ControlInputs, params: Params, config: SimConfig) -> tuple[Inputs, PIDState]:
    est, ref = inputs
    dt = config.dt
    (l1, h1), (l2, h2), (l3, h3), (l4, h4) = channel_bounds(params.plant)
    g = params.pid
    u1, z = axis_step(st.z, ref.z, est.z, est.zd, g.z, l1, h1, dt)
    u2, phi = axis_step(st.phi, ref.phi, est.phi, est.phid, g.phi, l2, h2, dt)
    u3, theta = axis_step(st.theta, ref.theta, est.theta, est.thetad, g.theta, l3, h3, dt)
    u4, psi = axis_step(st.psi, ref.psi, est.psi, est.psid, g.psi, l4, h4, dt)
    return Inputs(u1, u2, u3, u4), PIDState(z, phi, theta, psi)


def diagnostics(st: PIDState) -> Diagnostics:
    return no_diagnostics(st.z.integral)


def linear(config: SimConfig) -> PIDState:
    """Linear-analysis tags: every float of a channel is a coordinate of that channel."""
    del config
    return PIDState._make(AxisState._make((coordinate(c),) * 3) for c in range(4))


LAW = ControlLaw("pid", init, step, diagnostics, ("pid",), linear)
