"""Desired trajectories with analytic first and second derivatives.

Each controlled DOF (z, phi, theta, psi) follows ``base + sum(components)``, where the components
are smooth steps, ramps with rounded corners and faded sines (:mod:`mfsmc_jax.params`). All are at
least C2, so the references, their rates and accelerations are continuous and the controllers'
feed-forward terms (``xdd_d`` in Eq. 13) are exact.

The smooth step uses the quintic ``s(u) = 10u^3 - 15u^4 + 6u^5`` on ``u in [0, 1]``, whose first
and second derivatives vanish at both ends.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import jax.numpy as jnp

from mfsmc_jax.params import DofTrajectory, Ramp, Sine, Step, Trajectory


class Ref(NamedTuple):
    """Desired value, rate and acceleration of one DOF at one time."""

    x: jnp.ndarray
    xd: jnp.ndarray
    xdd: jnp.ndarray


class Reference(NamedTuple):
    """Desired z, phi, theta, psi at one time."""

    z: Ref
    phi: Ref
    theta: Ref
    psi: Ref


def smoothstep(u):
    """Quintic smooth step s(u), s'(u), s''(u) for any u (clamped to 0 below, 1 above)."""
    c = jnp.clip(u, 0.0, 1.0)
    inside = (u > 0.0) & (u < 1.0)
    s = c**3 * (10.0 - 15.0 * c + 6.0 * c * c)
    ds = jnp.where(inside, 30.0 * c**2 * (1.0 - c) ** 2, 0.0)
    dds = jnp.where(inside, 60.0 * c * (1.0 - c) * (1.0 - 2.0 * c), 0.0)
    return s, ds, dds


def _smoothstep_integral(u):
    """I(u) = integral of s from 0 to u: 0 below 0, 2.5u^4 - 3u^5 + u^6 on [0, 1], u - 1/2 above."""
    c = jnp.clip(u, 0.0, 1.0)
    inner = c**4 * (2.5 - 3.0 * c + c * c)
    return jnp.where(u > 1.0, u - 0.5, inner)


def _step(c: Step, t) -> Ref:
    s, ds, dds = smoothstep((t - c.t0) / c.duration)
    return Ref(c.amp * s, c.amp * ds / c.duration, c.amp * dds / c.duration**2)


def _ramp(c: Ramp, t) -> Ref:
    """Velocity ``rate (s((t-t0)/b) - s((t-t1)/b))``; its integral is the position."""
    u0, u1 = (t - c.t0) / c.blend, (t - c.t1) / c.blend
    s0, ds0, _ = smoothstep(u0)
    s1, ds1, _ = smoothstep(u1)
    x = c.rate * c.blend * (_smoothstep_integral(u0) - _smoothstep_integral(u1))
    return Ref(x, c.rate * (s0 - s1), c.rate * (ds0 - ds1) / c.blend)


def _sine(c: Sine, t) -> Ref:
    """``amp w(t) sin(w0 (t - t0))`` with envelope ``w = s((t-t0)/fade) - s((t-t1+fade)/fade)``."""
    w0 = 2.0 * jnp.pi * c.freq
    a, da, dda = smoothstep((t - c.t0) / c.fade)
    b, db, ddb = smoothstep((t - c.t1 + c.fade) / c.fade)
    env, denv, ddenv = a - b, (da - db) / c.fade, (dda - ddb) / c.fade**2
    ph = w0 * (t - c.t0)
    sn, cs = jnp.sin(ph), jnp.cos(ph)
    x = env * sn
    xd = denv * sn + env * w0 * cs
    xdd = ddenv * sn + 2.0 * denv * w0 * cs - env * w0**2 * sn
    return Ref(c.amp * x, c.amp * xd, c.amp * xdd)


def dof_reference(traj: DofTrajectory, t) -> Ref:
    """Value, rate and acceleration of one DOF's trajectory at time ``t`` [s]."""
    x = jnp.asarray(traj.base, dtype=jnp.result_type(float)) + 0.0 * t
    xd = jnp.zeros_like(x)
    xdd = jnp.zeros_like(x)
    parts: list[tuple[Any, Callable[[Any, Any], Ref]]] = [(c, _step) for c in traj.steps]
    parts += [(c, _ramp) for c in traj.ramps]
    parts += [(c, _sine) for c in traj.sines]
    for comp, fn in parts:
        r = fn(comp, t)
        x, xd, xdd = x + r.x, xd + r.xd, xdd + r.xdd
    return Ref(x, xd, xdd)


def reference(traj: Trajectory, t) -> Reference:
    """Desired z [m], phi, theta, psi [rad] with their first two derivatives at time ``t``."""
    return Reference(
        dof_reference(traj.z, t),
        dof_reference(traj.phi, t),
        dof_reference(traj.theta, t),
        dof_reference(traj.psi, t),
    )
