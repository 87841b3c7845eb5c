"""An LQR control law as an mfsmc-jax plugin: copy this file to start a law of your own.

Load it with ``--plugin path/to/lqr.py`` on any command, or ``plugins = ["lqr"]`` in a scenario
(with this file's folder on ``PYTHONPATH``), then ``controller = "lqr"``; its gains are the table
``[laws.lqr]`` (``--set laws.lqr.q_z=2``, sweep axes ``"laws.lqr.q_z"``, ``tune`` ...).

**Design.** Each channel c in (z, phi, theta, psi) is the hover linearisation of the scenario's
NOMINAL model (``params.model``, what the controller believes; no AR.Drone constant here)::

    p' = v,   v' = b u_a - d v,   u_a' = (u - u_a) / tau,      p = y - r, v = y' - r'

with ``b = 1/m, d = kt/m`` for z and ``b = 1/I, d = 0`` for the angles (u the channel's deviation
from its feed-forward ``u_ff``: ``m (g + r'') + kt r'`` for z, ``I r''`` for the angles), ``tau`` the
nominal rotor lag (``model.tau``). Discretised by zero-order hold at the control period T, with an
integral of the error ``i_{k+1} = i_k + T p_k``; state ``x = (p, v, u_a, i)``. The gain is the
discrete LQR of ``sum x' Q x + R u^2`` with ``Q = diag(q_pos, q_rate, 0, q_int)``, from the
discrete algebraic Riccati equation (:func:`scipy.linalg.solve_discrete_are`)::

    P = A'PA - A'PB (R + B'PB)^-1 B'PA + Q,      K = (R + B'PB)^-1 B'PA,      u = u_ff - K x

The nominal delay is not modelled. ``u_a`` is not measured: the law propagates its own copy with
the nominal lag, exactly as the design's model does (``u_a <- a u_a + (1 - a) u``, a = exp(-T/tau),
u the clipped command). The thrust is divided by ``cos(phi) cos(theta)`` (tilt compensation).

**Where the design runs.** In ``init``, once per flight, on the flight's own nominal model and
weights (a sweep may vary both), through :func:`jax.pure_callback` into SciPy (one DARE per
distinct row of a batch); the tick only multiplies by the stored gains.

**Gains** (``params.laws.lqr``): the weights, z and attitude (phi, theta, psi share them; the
channel's inertia sets the gain). Units: q_pos [1/unit^2], q_rate [s^2/unit^2], q_int
[1/(unit^2 s^2)], r [1/N^2 or 1/(N m)^2]; only ratios matter. Defaults: close to the shipped PID's
bandwidth (about 1 rad/s), chosen by hand; not tuned.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from mfsmc_jax.controllers.common import (
    ControlInputs,
    ControlLaw,
    channel_bounds,
    constant,
    coordinate,
    no_diagnostics,
)
from mfsmc_jax.flight.plant import Inputs
from mfsmc_jax.params import POSITIVE, Interval

__version__ = "0.1.0"


class LQRGains(NamedTuple):
    """The LQR weights (defaults: float, as a plugin law's gains must be)."""

    q_z: float = 0.3
    q_zd: float = 1.0
    q_zi: float = 0.01
    r_z: float = 1.0
    q_att: float = 3e-5
    q_attd: float = 2e-4
    q_atti: float = 2e-6
    r_att: float = 1.0


LIMITS = {"q_*": Interval(0.0), "r_*": POSITIVE}  # Q >= 0, R > 0


class ChannelState(NamedTuple):
    ua: jnp.ndarray  # the law's estimate of the applied input (channel units: N or N m)
    integral: jnp.ndarray  # i, integral of the error p [unit s]


class LQRState(NamedTuple):
    z: ChannelState
    phi: ChannelState
    theta: ChannelState
    psi: ChannelState
    K: jnp.ndarray  # (4, 4): row c the gains (p, v, u_a, i) of channel c


# --------------------------------------------------------------------------------------------
# The design (NumPy / SciPy, float64)


def channel_model(b: float, d: float, tau: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Discrete ``(A, B)`` of one channel, state ``(p, v, u_a, i)``: ZOH of ``(p, v, u_a)`` at
    period ``dt``, the integral by ``i += dt p``."""
    from scipy.linalg import expm

    Ac = np.array([[0.0, 1.0, 0.0], [0.0, -d, b], [0.0, 0.0, -1.0 / tau]])
    Bc = np.array([[0.0], [0.0], [1.0 / tau]])
    M = np.zeros((4, 4))
    M[:3, :3], M[:3, 3:] = Ac, Bc
    E = expm(M * dt)
    A = np.zeros((4, 4))
    A[:3, :3] = E[:3, :3]
    A[3, 0], A[3, 3] = dt, 1.0
    B = np.zeros((4, 1))
    B[:3] = E[:3, 3:]
    return A, B


def hover_channels(model, dt: float) -> list[tuple[np.ndarray, np.ndarray]]:
    """``(A, B)`` of z, phi, theta, psi from a nominal model (anything with mass, Ix, Iy, Iz, kt,
    tau)."""
    m, tau = float(model.mass), float(model.tau)
    inputs = [(1.0 / m, float(model.kt) / m)] + [
        (1.0 / float(getattr(model, i)), 0.0) for i in ("Ix", "Iy", "Iz")
    ]
    return [channel_model(b, d, tau, dt) for b, d in inputs]


def weights(gains) -> list[tuple[np.ndarray, float]]:
    """``(Q, R)`` of each channel."""
    z = (np.diag([gains.q_z, gains.q_zd, 0.0, gains.q_zi]), float(gains.r_z))
    att = (np.diag([gains.q_att, gains.q_attd, 0.0, gains.q_atti]), float(gains.r_att))
    return [z, att, att, att]


def design(model, gains, dt: float) -> np.ndarray:
    """The (4, 4) gains, row c the channel's ``K`` (float64)."""
    from scipy.linalg import solve_discrete_are

    rows = []
    for (A, B), (Q, R) in zip(hover_channels(model, dt), weights(gains)):
        P = solve_discrete_are(A, B, Q, np.array([[R]]))
        rows.append(np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)[0])
    return np.array(rows)


_MODEL_FIELDS = ("mass", "Ix", "Iy", "Iz", "kt", "tau")


def _design_rows(dt: float, *columns) -> np.ndarray:
    """``design`` for each row of a batch (columns: the model's fields, then the gains), once per
    distinct row."""
    cols = [np.asarray(c, dtype=np.float64) for c in columns]
    shape = cols[0].shape
    table = np.stack([c.reshape(-1) for c in cols], axis=1)
    unique, inverse = np.unique(table, axis=0, return_inverse=True)
    n = len(_MODEL_FIELDS)
    Ks = []
    for row in unique:
        model = dict(zip(_MODEL_FIELDS, row[:n]))
        Ks.append(design(NamedModel(**model), LQRGains(*row[n:]), dt))
    out = np.stack(Ks)[np.asarray(inverse).reshape(-1)]
    return out.reshape(shape + (4, 4)).astype(np.float32)


class NamedModel(NamedTuple):
    mass: float
    Ix: float
    Iy: float
    Iz: float
    kt: float
    tau: float


# --------------------------------------------------------------------------------------------
# The law


def init(est0, params, config) -> LQRState:
    zero = jnp.zeros_like(est0.z)
    m = params.model
    args = [getattr(m, f) + zero for f in _MODEL_FIELDS] + [g + zero for g in params.laws.lqr]
    K = jax.pure_callback(
        lambda *a: _design_rows(config.dt, *a),
        jax.ShapeDtypeStruct(zero.shape + (4, 4), jnp.float32),
        *args,
        vmap_method="broadcast_all",
    )
    hover = ChannelState(m.mass * m.g + zero, zero)
    return LQRState(hover, ChannelState(zero, zero), ChannelState(zero, zero), ChannelState(zero, zero), K)


def step(st: LQRState, inputs: ControlInputs, params, config):
    est, ref = inputs
    dt, m = config.dt, params.model
    a = jnp.exp(-dt / m.tau)
    bounds = channel_bounds(params.plant)
    tilt = jnp.cos(est.phi) * jnp.cos(est.theta)
    chans = (
        (st.z, ref.z, est.z, est.zd, m.mass * (m.g + ref.z.xdd) + m.kt * ref.z.xd),
        (st.phi, ref.phi, est.phi, est.phid, m.Ix * ref.phi.xdd),
        (st.theta, ref.theta, est.theta, est.thetad, m.Iy * ref.theta.xdd),
        (st.psi, ref.psi, est.psi, est.psid, m.Iz * ref.psi.xdd),
    )
    us, new = [], []
    for c, (cs, r, y, yd, u_ff) in enumerate(chans):
        p, v = y - r.x, yd - r.xd
        k = st.K[..., c, :]
        u = u_ff - (k[..., 0] * p + k[..., 1] * v + k[..., 2] * (cs.ua - u_ff) + k[..., 3] * cs.integral)
        if c == 0:
            u = u / tilt
        lo, hi = bounds[c]
        u = jnp.clip(u, lo, hi)
        us.append(u)
        new.append(ChannelState(a * cs.ua + (1.0 - a) * u, cs.integral + dt * p))
    return Inputs(*us), LQRState._make([*new, st.K])


def diagnostics(st: LQRState):
    return no_diagnostics(st.z.ua)


def linear(config) -> LQRState:
    """Linear-analysis tags: each channel's two states are coordinates of it; the gains are held."""
    del config
    return LQRState._make([*(ChannelState._make([coordinate(c)] * 2) for c in range(4)), constant()])


LAW = ControlLaw("lqr", init, step, diagnostics, ("model",), linear, gains=LQRGains, limits=LIMITS)
LAWS = (LAW,)  # what mfsmc-jax reads: every law this module declares
