"""Streaming flight metrics, accumulated in the scan carry (no per-tick storage).

The paper's figure of merit is the RMS (quadratic mean) of the TRUE tracking errors of z, phi,
theta and psi (section 4.4); they are accumulated over the evaluation window
``[metrics.eval_start, metrics.eval_end]`` at the control ticks, until the flight diverges.
Also kept: the RMS of the estimated errors (what the controller sees), the largest and the final
true errors, the RMS control effort (U1 about the true hover thrust, U2..U4 about zero), and the
fraction of ticks in which at least one rotor command was clipped.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp

from mfsmc_jax.params import MetricParams

DOFS = ("z", "phi", "theta", "psi")


class Accumulators(NamedTuple):
    n_eval: jnp.ndarray  # ticks counted in the window
    sq_true: tuple  # sums of squared true errors, per DOF
    sq_est: tuple  # sums of squared estimated errors, per DOF
    max_true: tuple  # max |true error| per DOF (whole flight)
    last_true: tuple  # true error at the latest tick before divergence, per DOF
    sq_effort: tuple  # sums of squared (U1 - m g, U2, U3, U4)
    n_sat: jnp.ndarray  # ticks in the window with a clipped rotor command
    diverged: jnp.ndarray  # bool
    t_fail: jnp.ndarray  # time of divergence [s], inf if none


class FlightMetrics(NamedTuple):
    """Per-flight results. Errors in m (z) and rad (angles); effort in N (U1) and N m."""

    rms_z: jnp.ndarray
    rms_phi: jnp.ndarray
    rms_theta: jnp.ndarray
    rms_psi: jnp.ndarray
    rms_est_z: jnp.ndarray
    rms_est_phi: jnp.ndarray
    rms_est_theta: jnp.ndarray
    rms_est_psi: jnp.ndarray
    max_z: jnp.ndarray
    max_phi: jnp.ndarray
    max_theta: jnp.ndarray
    max_psi: jnp.ndarray
    final_z: jnp.ndarray
    final_phi: jnp.ndarray
    final_theta: jnp.ndarray
    final_psi: jnp.ndarray
    effort_U1: jnp.ndarray
    effort_U2: jnp.ndarray
    effort_U3: jnp.ndarray
    effort_U4: jnp.ndarray
    sat_frac: jnp.ndarray
    diverged: jnp.ndarray
    t_fail: jnp.ndarray


def init(like) -> Accumulators:
    z = jnp.zeros_like(like)
    four = (z, z, z, z)
    return Accumulators(z, four, four, four, four, four, z, jnp.zeros((), bool), z + jnp.inf)


def is_diverged(true_err: tuple, states: tuple, phi, theta, mp: MetricParams):
    """Non-finite state, tilt beyond ``tilt_limit`` or altitude error beyond ``z_error_limit``."""
    bad = jnp.zeros((), bool)
    for s in states:
        bad = bad | ~jnp.isfinite(s)
    bad = bad | (jnp.abs(phi) > mp.tilt_limit) | (jnp.abs(theta) > mp.tilt_limit)
    return bad | (jnp.abs(true_err[0]) > mp.z_error_limit)


def update(acc: Accumulators, t, true_err, est_err, effort, saturated, diverged_now, mp):
    """Add one tick. ``diverged_now`` is this tick's check; ticks after divergence add nothing."""
    alive = ~(acc.diverged | diverged_now)
    inside = alive & (t >= mp.eval_start) & (t <= mp.eval_end)
    w = inside.astype(acc.n_eval.dtype)
    safe = lambda v: jnp.where(alive, v, 0.0)  # noqa: E731 - keeps NaNs out of the sums
    return Accumulators(
        n_eval=acc.n_eval + w,
        sq_true=tuple(a + w * safe(e) ** 2 for a, e in zip(acc.sq_true, true_err)),
        sq_est=tuple(a + w * safe(e) ** 2 for a, e in zip(acc.sq_est, est_err)),
        max_true=tuple(
            jnp.where(alive, jnp.maximum(a, jnp.abs(e)), a) for a, e in zip(acc.max_true, true_err)
        ),
        last_true=tuple(jnp.where(alive, e, a) for a, e in zip(acc.last_true, true_err)),
        sq_effort=tuple(a + w * safe(u) ** 2 for a, u in zip(acc.sq_effort, effort)),
        n_sat=acc.n_sat + w * saturated,
        diverged=acc.diverged | diverged_now,
        t_fail=jnp.where(~acc.diverged & diverged_now, t, acc.t_fail),
    )


def finalize(acc: Accumulators) -> FlightMetrics:
    n = jnp.maximum(acc.n_eval, 1.0)
    rms = lambda sums: tuple(jnp.sqrt(s / n) for s in sums)  # noqa: E731
    return FlightMetrics(
        *rms(acc.sq_true),
        *rms(acc.sq_est),
        *acc.max_true,
        *acc.last_true,
        *rms(acc.sq_effort),
        acc.n_sat / n,
        acc.diverged,
        acc.t_fail,
    )
