"""Levant's model-free arbitrary-order sliding mode control (paper 2.1-2.2, its ref [18]).

The quasi-continuous controllers of Levant (2005) need only the relative degree r of the output
``s = x - x_d``; no model, no bounds. With ``s, s', s''`` from the estimates and
``beta`` weighting the powers of |s|::

    r = 2:  Psi = (s' + beta |s|^{1/2} sign s) / (|s'| + beta |s|^{1/2})
    r = 3:  N   = |s'| + beta |s|^{2/3}
            Psi = (s'' + 2 N^{-1/2} (s' + beta |s|^{2/3} sign s)) / (|s''| + 2 N^{1/2})

Both lie in [-1, 1] and are continuous except at the origin (set to 0 there). Each channel then
applies ``u = c - alpha h Psi`` around the centre c of its range with half-width h
(:class:`~mfsmc_jax.params.HOSMParams`); with the rotor lag the true relative degree from U to
x is 3, with perfect actuators 2 (``SimConfig.hosm_order``). The paper found this law unstable
under small delays and estimation errors.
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
from mfsmc_jax.controllers.sliding import channels
from mfsmc_jax.flight.plant import Inputs
from mfsmc_jax.params import HOSMParams

_TINY = 1e-12


def psi2(s, sd, beta):
    """Quasi-continuous r = 2 law, in [-1, 1]."""
    root = beta * jnp.sqrt(jnp.abs(s))
    return (sd + root * jnp.sign(s)) / (jnp.abs(sd) + root + _TINY)


def psi3(s, sd, sdd, beta):
    """Quasi-continuous r = 3 law, in [-1, 1]."""
    p = beta * jnp.abs(s) ** (2.0 / 3.0)
    n = jnp.abs(sd) + p
    num = sdd + 2.0 * (sd + p * jnp.sign(s)) / jnp.sqrt(n + _TINY)
    return num / (jnp.abs(sdd) + 2.0 * jnp.sqrt(n) + _TINY)


class HOSMState(NamedTuple):
    diag: Diagnostics


def init(est0, params, config) -> HOSMState:
    del params, config
    return HOSMState(no_diagnostics(est0.z))


def step(st: HOSMState, inputs: ControlInputs, params, config) -> tuple[Inputs, HOSMState]:
    del st
    est, ref = inputs
    g: HOSMParams = params.hosm
    chs = channels(est, ref, 0.0)
    u = []
    for i, ((lo, hi), ch) in enumerate(zip(channel_bounds(params.plant), chs)):
        if config.hosm_order == 2:
            psi = psi2(ch.xt, ch.xtd, g.beta)
        else:
            psi = psi3(ch.xt, ch.xtd, ch.xtdd, g.beta)
        alpha = g.alpha_z if i == 0 else g.alpha_att
        u.append(0.5 * (lo + hi) - alpha * 0.5 * (hi - lo) * psi)
    nan = jnp.full_like(est.z, jnp.nan)
    diag = Diagnostics(tuple(ch.xt for ch in chs), (nan,) * 4)
    return Inputs(*u), HOSMState(diag)


def diagnostics(st: HOSMState) -> Diagnostics:
    return st.diag


NOT_LINEAR = (
    "not differentiable at its operating point (Levant's quasi-continuous law uses |s|^(1/2) and "
    "|s'| in a ratio that is 0/0 at s = s' = 0): it has no Jacobian at hover"
)

LAW = ControlLaw("hosm", init, step, diagnostics, ("hosm",), not_linear=NOT_LINEAR)
