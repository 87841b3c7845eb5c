"""Machinery shared by the sliding mode laws (docs/model.md §5).

Per controlled DOF x in (z, phi, theta, psi), with estimates x_hat and desired x_d::

    xt = x_hat - x_d,   S = xt' + lam xt,   S' = xt'' + lam xt'          (Eq. 2, n = 2)

Input gain of each channel (``x'' = f + b u``): ``b = cos(phi) cos(theta) / m`` for z (with the
estimated tilt), ``1/Ix``, ``1/Iy``, ``1/Iz`` for the angles. The laws know only
``b_l = b_nom (1 - unc) <= b <= b_u = b_nom (1 + unc)`` from the nominal model, and use
``b_hat = sqrt(b_u b_l)``, ``beta = sqrt(b_u / b_l)``.

Boundary layer (Eq. 8): ``phi' = K_layer - lam phi``, integrated exactly over each control period
with K held (so it stays positive), floored at ``phi_min``, and started at ``K(0)/lam``. The
switching term is ``(K - phi') sat(S / phi)``: with the paper's reading (``K_layer = K``) it is
``lam phi sat(S/phi)``; Slotine & Li's form uses ``K_layer = K_d``, the gain evaluated on the
desired trajectory (zero tracking error).

Actuator model (paper 4.2): the model-free laws need the applied inputs, which cannot be
measured. They estimate them per channel with the nominal delay ``model.delay`` and a first-order
lag ``model.tau`` (0.3 s against the plant's 0.25 s), propagated exactly over each period. The
command enters the model as the plant will apply it (:func:`applied_inputs`): unmixed to rotor
thrusts, each clipped to ``[0, t_max]`` and mixed back, the plant's own X mixing and rotor limit
(``params.plant``; the nominal model has no rotor limit of its own). Lag and delay are linear and
the same on every rotor, so lagging the mixed clipped command per channel is lagging each rotor.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax.numpy as jnp

from mfsmc_jax.controllers.common import (
    OUTPUT_LEAF,
    ControlInputs,
    ControlLaw,
    Diagnostics,
    channel_bounds,
    constant,
    coordinate,
    delay_line,
    no_diagnostics,
)
from mfsmc_jax.flight import plant
from mfsmc_jax.flight.estimator import Estimate
from mfsmc_jax.flight.plant import Inputs
from mfsmc_jax.flight.trajectory import Reference
from mfsmc_jax.names import DOFS
from mfsmc_jax.params import ModelParams, Params


class Channel(NamedTuple):
    """Errors and sliding variable of one DOF at one tick."""

    xt: jnp.ndarray
    xtd: jnp.ndarray
    xtdd: jnp.ndarray
    S: jnp.ndarray
    Sd: jnp.ndarray
    xdd_d: jnp.ndarray  # desired acceleration (feed-forward)


def channels(est: Estimate, ref: Reference, lam) -> tuple[Channel, ...]:
    """Sliding variables of z, phi, theta, psi."""
    out = []
    for name in DOFS:
        r = getattr(ref, name)
        xt = getattr(est, name) - r.x
        xtd = getattr(est, name + "d") - r.xd
        xtdd = getattr(est, name + "dd") - r.xdd
        out.append(Channel(xt, xtd, xtdd, xtd + lam * xt, xtdd + lam * xtd, r.xdd))
    return tuple(out)


def nominal_input_gains(est: Estimate, model: ModelParams):
    """b_nom of z, phi, theta, psi from the nominal model (z uses the estimated tilt)."""
    return (
        jnp.cos(est.phi) * jnp.cos(est.theta) / model.mass,
        1.0 / model.Ix + 0.0 * est.z,
        1.0 / model.Iy + 0.0 * est.z,
        1.0 / model.Iz + 0.0 * est.z,
    )


def gain_bounds(b_nom, uncertainty):
    """``(b_hat, beta)`` for ``b_l = b_nom (1-u)``, ``b_u = b_nom (1+u)``."""
    b_hat = b_nom * jnp.sqrt(1.0 - uncertainty**2)
    beta = jnp.sqrt((1.0 + uncertainty) / (1.0 - uncertainty))
    return b_hat, beta


def sat(S, phi):
    """``S/phi`` inside the boundary layer, ``sign(S)`` outside."""
    return jnp.clip(S / phi, -1.0, 1.0)


def layer_step(phi, K_layer, lam, dt: float, phi_min):
    """Exact solution of ``phi' = K_layer - lam phi`` over one period, floored at ``phi_min``."""
    target = K_layer / lam
    return jnp.maximum(target + (phi - target) * math.e ** (-lam * dt), phi_min)


# --------------------------------------------------------------------------------------------
# Controller-side actuator model


class ActuatorModel(NamedTuple):
    """Estimated applied inputs: ``now`` at t_k, ``prev`` at t_{k-1}, and the command history."""

    now: Inputs
    prev: Inputs
    line: plant.DelayLine


def actuator_model_init(u0: Inputs, buffer_len: int) -> ActuatorModel:
    return ActuatorModel(u0, u0, plant.delay_init(u0, buffer_len))


def actuator_model_step(am: ActuatorModel, cmd: Inputs, model: ModelParams, dt: float):
    """Propagate the estimate over ``[t_k, t_{k+1})`` after issuing ``cmd`` at t_k."""
    m, switch = plant.delay_split(model.delay, dt)
    before, after, line = plant.delay_push_read(am.line, cmd, m)
    a1 = jnp.exp(-switch / model.tau)
    a2 = jnp.exp(-(dt - switch) / model.tau)
    nxt = Inputs(*(ua + (ub + (x - ub) * a1 - ua) * a2 for x, ub, ua in zip(am.now, before, after)))
    return ActuatorModel(nxt, am.now, line)


def hover_inputs(params: Params, like) -> Inputs:
    """The nominal hover trim (m_hat g, 0, 0, 0): the controllers' belief before take-over."""
    zero = jnp.zeros_like(like)
    return Inputs(params.model.mass * params.model.g + zero, zero, zero, zero)


def applied_inputs(U: Inputs, params: Params) -> Inputs:
    """The inputs the plant applies for the command ``U``: ``mix(clip(unmix(U), 0, t_max))``.

    Where no rotor is clipped this returns ``U`` itself (not ``mix(unmix(U))``, which differs from
    ``U`` by round-off), so unsaturated flights and the linearisation at hover see the identity.
    """
    T, hit = plant.saturate(plant.unmix(U, params.plant), params.plant)
    return Inputs(*(jnp.where(hit, v, u) for v, u in zip(plant.mix(T, params.plant), U)))


def clip_inputs(u, params: Params) -> Inputs:
    return Inputs(*(jnp.clip(v, lo, hi) for v, (lo, hi) in zip(u, channel_bounds(params.plant))))


def nominal_drift(est: Estimate, model: ModelParams):
    """Drift f of ``x'' = f + b u`` from the nominal rigid-body model, Eqs. 15-16 without drag."""
    return (
        -model.g + 0.0 * est.z,
        (model.Iy - model.Iz) * est.thetad * est.psid / model.Ix,
        (model.Iz - model.Ix) * est.phid * est.psid / model.Iy,
        (model.Ix - model.Iy) * est.phid * est.thetad / model.Iz,
    )


class SlidingState(NamedTuple):
    act: ActuatorModel  # estimated applied inputs
    phi: tuple  # boundary-layer widths of z, phi, theta, psi
    started: jnp.ndarray  # False until the first tick has set phi = K(0)/lam
    diag: Diagnostics


class ChannelTerms(NamedTuple):
    """What a law contributes per channel: ``u = base - (K - phi') sat(S, phi) / b_hat``."""

    base: jnp.ndarray
    K: jnp.ndarray  # switching gain
    K_d: jnp.ndarray  # the same gain on the desired trajectory (Slotine & Li's layer)


def make_sliding_law(name: str, group: str, channel_terms, uses_actuator_model: bool):
    """Build the protocol functions of a boundary-layer sliding mode law.

    ``channel_terms(ch, b_hat, beta, u_now, u_prev, f_nom, gains) -> ChannelTerms`` is the law
    itself, per channel; this wrapper adds the boundary layer, clipping and the actuator model.
    """

    def init(est0: Estimate, params: Params, config) -> SlidingState:
        u0 = hover_inputs(params, est0.z)
        one = jnp.ones_like(est0.z)
        return SlidingState(
            act=actuator_model_init(u0, config.buffer_len),
            phi=(one,) * 4,
            started=jnp.zeros((), bool),
            diag=no_diagnostics(est0.z),
        )

    def step(st: SlidingState, inputs: ControlInputs, params: Params, config) -> tuple[Inputs, SlidingState]:
        est, ref = inputs
        g = getattr(params, group)
        dt = config.dt
        chs = channels(est, ref, g.lam)
        b_nom = nominal_input_gains(est, params.model)
        f_nom = nominal_drift(est, params.model)
        u, phis, phis_next = [], [], []
        for i in range(4):
            b_hat, beta = gain_bounds(b_nom[i], params.model.uncertainty)
            terms = channel_terms(chs[i], b_hat, beta, st.act.now[i], st.act.prev[i], f_nom[i], g)
            k_layer = terms.K if config.boundary_layer == "paper" else terms.K_d
            phi = jnp.maximum(jnp.where(st.started, st.phi[i], k_layer / g.lam), g.phi_min)
            phid = k_layer - g.lam * phi
            u.append(terms.base - (terms.K - phid) * sat(chs[i].S, phi) / b_hat)
            phis.append(phi)
            phis_next.append(layer_step(phi, k_layer, g.lam, dt, g.phi_min))
        U = clip_inputs(u, params)
        if uses_actuator_model:
            act = actuator_model_step(st.act, applied_inputs(U, params), params.model, dt)
        else:
            act = st.act
        diag = Diagnostics(tuple(c.S for c in chs), tuple(phis))
        return U, SlidingState(act, tuple(phis_next), jnp.ones((), bool), diag)

    def diagnostics(st: SlidingState) -> Diagnostics:
        return st.diag

    def linear(config) -> SlidingState:
        """Linear-analysis tags (the state's NamedTuples with :class:`Linear` leaves): the
        actuator model's floats and line per channel, the layer widths started as the first tick
        sets them, ``started`` True, the diagnostics an output."""
        del config
        act = ActuatorModel._make(
            (
                Inputs._make(coordinate(c) for c in range(4)),  # now
                Inputs._make(coordinate(c) for c in range(4)),  # prev
                delay_line("model.delay", frozen=not uses_actuator_model),  # line
            )
        )
        layer = tuple(coordinate(c, f"layer.{dof}", first_step=True) for c, dof in enumerate(DOFS))
        return SlidingState._make((act, layer, constant(first_step=True), OUTPUT_LEAF))

    return ControlLaw(name, init, step, diagnostics, (group, "model"), linear)
