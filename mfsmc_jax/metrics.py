"""Streaming flight metrics, accumulated in the scan carry (no per-tick storage).

The paper's figure of merit is the RMS (quadratic mean) of the TRUE tracking errors of z, phi,
theta and psi (section 4.4); they are accumulated over the evaluation window
``[metrics.eval_start, metrics.eval_end]`` at the control ticks, until the flight diverges.
Also kept: the RMS of the estimated errors (what the controller sees), the largest and the final
true errors, the RMS control effort (U1 about the true hover thrust, U2..U4 about zero), and the
fraction of ticks in which at least one rotor command was clipped.

For the sliding mode laws (and where meaningful for all): a chattering index per channel, the
total variation of the controller output per second, ``sum_k |U_k - U_{k-1}| / T_window``
[N/s, N m/s]; the mean boundary-layer width per DOF and the fraction of ticks with the sliding
variable inside it, ``|S| <= phi`` (NaN for laws without a boundary layer).

For the stability classification: an oscillation index per DOF over the last ``final_window``
seconds of the flight, the excess total variation of the true tracking error per second,
``(sum_k |e_k - e_{k-1}| - |e_end - e_start|) / final_window`` [m/s, rad/s]. A monotone settle
(however slow) scores 0; an oscillation of amplitude A and frequency f scores about ``4 A f``;
chattering and noise-driven jitter score what they add to the path length.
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
    u_prev: tuple  # U1..U4 of the previous tick
    tv: tuple  # total variation of U1..U4 in the window
    bl_sum: tuple  # sums of boundary-layer widths, per DOF
    n_in_layer: tuple  # ticks with |S| <= phi, per DOF
    fin_started: jnp.ndarray  # bool: the final window has begun
    fin_first: tuple  # true error at the first tick of the final window, per DOF
    fin_tv: tuple  # total variation of the true error inside the final window, per DOF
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
    chatter_U1: jnp.ndarray
    chatter_U2: jnp.ndarray
    chatter_U3: jnp.ndarray
    chatter_U4: jnp.ndarray
    bl_width_z: jnp.ndarray
    bl_width_phi: jnp.ndarray
    bl_width_theta: jnp.ndarray
    bl_width_psi: jnp.ndarray
    in_layer_z: jnp.ndarray
    in_layer_phi: jnp.ndarray
    in_layer_theta: jnp.ndarray
    in_layer_psi: jnp.ndarray
    osc_z: jnp.ndarray
    osc_phi: jnp.ndarray
    osc_theta: jnp.ndarray
    osc_psi: jnp.ndarray
    diverged: jnp.ndarray
    t_fail: jnp.ndarray


def init(u0: tuple) -> Accumulators:
    """Empty accumulators; ``u0`` is the trim input (U1..U4) before the first tick."""
    z = jnp.zeros_like(u0[0])
    four = (z, z, z, z)
    return Accumulators(
        z, four, four, four, four, four, z, tuple(u0), four, four, four,
        jnp.zeros((), bool), four, four, jnp.zeros((), bool), z + jnp.inf,
    )  # fmt: skip


def is_diverged(true_err: tuple, states: tuple, mp: MetricParams):
    """Non-finite state, tilt beyond ``tilt_limit``, an Euler rate beyond ``rate_limit`` or the
    altitude error beyond ``z_error_limit``. ``states``: the 12 rigid-body states of plant.py."""
    bad = jnp.zeros((), bool)
    for s in states:
        bad = bad | ~jnp.isfinite(s)
    phi, theta = states[3], states[4]
    bad = bad | (jnp.abs(phi) > mp.tilt_limit) | (jnp.abs(theta) > mp.tilt_limit)
    for rate in states[9:12]:
        bad = bad | (jnp.abs(rate) > mp.rate_limit)
    return bad | (jnp.abs(true_err[0]) > mp.z_error_limit)


class TickSignals(NamedTuple):
    """What one tick contributes to the metrics."""

    t: jnp.ndarray  # s
    true_err: tuple  # true minus desired z, phi, theta, psi
    est_err: tuple  # estimated minus desired
    effort: tuple  # U1 - m g, U2, U3, U4
    U: tuple  # U1..U4
    saturated: jnp.ndarray  # a rotor command was clipped
    S: tuple  # sliding variables (NaN where n/a)
    layer: tuple  # boundary-layer widths (NaN where n/a)


def update(acc: Accumulators, sig: TickSignals, diverged_now, mp: MetricParams, t_end: float):
    """Add one tick. ``diverged_now`` is this tick's check; ticks after divergence add nothing."""
    t, true_err, est_err, effort = sig.t, sig.true_err, sig.est_err, sig.effort
    alive = ~(acc.diverged | diverged_now)
    inside = alive & (t >= mp.eval_start) & (t <= mp.eval_end)
    w = inside.astype(acc.n_eval.dtype)
    in_final = alive & (t >= t_end - mp.final_window)
    step_in_final = (in_final & acc.fin_started).astype(w.dtype)
    safe = lambda v: jnp.where(alive, v, 0.0)  # noqa: E731 - keeps NaNs out of the sums
    in_layer = tuple((jnp.abs(s) <= p).astype(w.dtype) for s, p in zip(sig.S, sig.layer))
    return Accumulators(
        n_eval=acc.n_eval + w,
        sq_true=tuple(a + w * safe(e) ** 2 for a, e in zip(acc.sq_true, true_err)),
        sq_est=tuple(a + w * safe(e) ** 2 for a, e in zip(acc.sq_est, est_err)),
        max_true=tuple(
            jnp.where(alive, jnp.maximum(a, jnp.abs(e)), a) for a, e in zip(acc.max_true, true_err)
        ),
        last_true=tuple(jnp.where(alive, e, a) for a, e in zip(acc.last_true, true_err)),
        sq_effort=tuple(a + w * safe(u) ** 2 for a, u in zip(acc.sq_effort, effort)),
        n_sat=acc.n_sat + w * sig.saturated,
        u_prev=tuple(jnp.where(alive, u, a) for a, u in zip(acc.u_prev, sig.U)),
        tv=tuple(a + w * safe(jnp.abs(u - p)) for a, u, p in zip(acc.tv, sig.U, acc.u_prev)),
        bl_sum=tuple(a + w * safe(p) for a, p in zip(acc.bl_sum, sig.layer)),
        n_in_layer=tuple(a + w * f for a, f in zip(acc.n_in_layer, in_layer)),
        fin_started=acc.fin_started | in_final,
        fin_first=tuple(
            jnp.where(in_final & ~acc.fin_started, e, a) for a, e in zip(acc.fin_first, true_err)
        ),
        fin_tv=tuple(
            a + step_in_final * safe(jnp.abs(e - p))
            for a, e, p in zip(acc.fin_tv, true_err, acc.last_true)
        ),
        diverged=acc.diverged | diverged_now,
        t_fail=jnp.where(~acc.diverged & diverged_now, t, acc.t_fail),
    )


def finalize(acc: Accumulators, dt: float, final_window) -> FlightMetrics:
    n = jnp.maximum(acc.n_eval, 1.0)
    rms = lambda sums: tuple(jnp.sqrt(s / n) for s in sums)  # noqa: E731
    counted = acc.n_eval > 0  # a flight that diverged at once has no window to average over
    layer = tuple(jnp.where(counted, b / n, jnp.nan) for b in acc.bl_sum)
    frac_in = tuple(jnp.where(jnp.isnan(b), jnp.nan, c / n) for b, c in zip(layer, acc.n_in_layer))
    osc = tuple(
        jnp.maximum(tv - jnp.abs(last - first), 0.0) / final_window
        for tv, first, last in zip(acc.fin_tv, acc.fin_first, acc.last_true)
    )
    return FlightMetrics(
        *rms(acc.sq_true),
        *rms(acc.sq_est),
        *acc.max_true,
        *acc.last_true,
        *rms(acc.sq_effort),
        acc.n_sat / n,
        *(v / (n * dt) for v in acc.tv),
        *layer,
        *frac_in,
        *osc,
        acc.diverged,
        acc.t_fail,
    )
