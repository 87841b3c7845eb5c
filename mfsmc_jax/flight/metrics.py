"""Streaming flight metrics, accumulated in the scan carry (no per-tick storage).

The paper's figure of merit is the RMS (quadratic mean) of the TRUE tracking errors of z, phi,
theta and psi (section 4.4); they are accumulated over the evaluation window
``[metrics.eval_start, metrics.eval_end]`` at the control ticks, until the flight diverges.
Also kept: the RMS of the estimated errors (what the controller sees), the RMS of the
estimation errors (estimate minus true state, ``rms_obs``: zero with ``feedback = "true"``), the largest and the final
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

For growth (:mod:`mfsmc_jax.analysis.stability` turns these into classes): the flight is cut into windows
of ``growth_window`` seconds (``W``, at least 0.1 s; a window begins at the first tick of the
closed loop's block of ticks at or after ``j W``, :func:`open_window`: the tick ``j W`` itself when
W is a whole number of blocks, as the defaults are, e.g. 1 s = 50 blocks of 8 ticks at 400 Hz,
otherwise up to a block minus one tick later); at the end of each window the log of the
standard deviation of each DOF's true error over it, ``y_j = log std_j``, is taken, and the windows that start in
the last ``growth_span`` (a fraction) of the flight enter a least-squares line
``y = a + sigma t`` through the window centres. Its slope ``growth_<dof> = sigma`` [1/s] is the
exponential growth rate of the error's envelope: for ``e = c + A e^{sigma t} cos(omega t + p)``
the window's standard deviation is ``A e^{sigma t}`` times a factor that depends only weakly on
the window's phase when the fit spans several periods, and for a real mode ``e = c + A e^{sigma t}``
it is ``A sigma W e^{sigma t} / sqrt 12``: either way the slope is sigma
(``tests/test_growth.py`` checks known rates). The standard deviation, not the RMS, so that an
error that settles onto a constant offset (the attitude offsets of a gyro bias) does not count as
growth: its within-window spread decays. Only windows in which the DOF's reference stays constant
enter its fit, so that a manoeuvre's tracking transient is not taken for growth; and a fit needs at
least ``growth_min_windows`` of them (default 8, i.e. 8 s), because a mode whose period is long
against the fit cannot be told from growth (a decaying ringing fitted over less than about one
period can read as a positive slope). With fewer the DOF has no growth estimate (NaN): the default
10 s scenario, whose references move until 8.5 s, has none; stability maps fly hovers of 20-30 s.
The fit takes whole windows only: a window still open at the end (a flight whose duration is no
multiple of W, or the window a flight diverged in) does not enter it, since a shorter window's
spread and centre differ from a whole one's (a real mode ``0.3 + 0.01 e^{0.1 t}`` read 0.061 /s
at 20.5 s and 0.084 at 20.75 s when the partial window entered with the nominal centre; whole
windows: 0.100). Each fit also gives the standard error of its slope from the residuals,
``growth_se_<dof>`` [1/s]: the noise's window-to-window scatter of the log spread and a mode too
slow for the span (whose log spread is a curve, not a line) both show in it. Slow modes: at 0.1 Hz
(the PID's own ringing) the fit is within 16 % of sigma over a 30 s span (3 periods); over a 10 s
span (one period) it can take the wrong sign (sigma = +-0.05 read -+0.022), with se 0.03 to 0.08
/s. The noise alone gives noisy 20 s hovers se 0.05 to 0.1 /s (30 s: 0.02 to 0.06), as large as
a slow mode's, so se cannot tell the two apart; a slope within 2 se of the growth threshold is
not resolved either way, and :mod:`mfsmc_jax.analysis.stability` calls it so. For the tail numbers below the final, possibly partial, window
counts when it holds at least half a window of ticks (for a flight that diverged, the window it
diverged in, with its ticks before divergence).
``tail_std_<dof>`` is that standard deviation in the last window (compared with the noise floor),
and ``t_limit_<dof>`` [s] the time the error's level would take to reach its divergence limit at
the trend of the RMS of the last two windows, ``(limit - rms_last) / ((rms_last - rms_prev) / W)``,
inf when it is not rising, and ``tail_frac_<dof>`` that last window's RMS error as a fraction of
the limit (0 for yaw): the limit is ``z_error_limit`` for z, ``tilt_limit`` for roll and pitch (the
error stands for the angle, as the references are small) and none for yaw. Sums inside a window are
taken about the window's first error, so a large offset costs no float32 precision in the spread.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax.numpy as jnp

from mfsmc_jax.names import CHANNELS, DOFS, METRIC_NAMES
from mfsmc_jax.params import MetricParams


class Accumulators(NamedTuple):
    n_eval: jnp.ndarray  # ticks counted in the window
    sq_true: tuple  # sums of squared true errors, per DOF
    sq_est: tuple  # sums of squared estimated errors, per DOF
    sq_obs: tuple  # sums of squared estimation errors (estimate - true), per DOF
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
    growth: GrowthAccumulators


class GrowthAccumulators(NamedTuple):
    """Windowed log-spread line fit of the true errors (module docstring)."""

    win: jnp.ndarray  # index of the current window
    win_e0: tuple  # first true error of the current window, per DOF
    win_s: tuple  # sums of (e - e0) in the current window, per DOF
    win_sq: tuple  # sums of (e - e0)^2, per DOF
    win_n: jnp.ndarray  # ticks in the current window
    win_busy: tuple  # 1.0 where the DOF's reference moved in the current window, per DOF
    fit_n: tuple  # windows in the fit, per DOF
    fit_t: tuple  # sums of window centre times (from the fit start), per DOF
    fit_tt: tuple  # sums of their squares, per DOF
    fit_y0: tuple  # log std of the fit's first window, per DOF (the sums below are about it)
    fit_y: tuple  # sums of y = log std - fit_y0, per DOF
    fit_ty: tuple  # sums of t y, per DOF
    fit_yy: tuple  # sums of y^2, per DOF
    last_std: tuple  # standard deviation in the last closed window, per DOF
    last_rms: tuple  # RMS of the last closed window, per DOF
    prev_rms: tuple  # RMS of the window before it, per DOF


class FlightMetrics(NamedTuple):
    """Per-flight results, one scalar per field (a leading batch axis under ``vmap``): the
    fields of the metric schema :data:`mfsmc_jax.names.METRIC_FAMILIES`, in its order, with its
    units (:func:`mfsmc_jax.names.metric_unit`): errors in m (z) and rad (angles), effort in N
    (U1) and N m (U2..U4)."""

    rms_z: jnp.ndarray
    rms_phi: jnp.ndarray
    rms_theta: jnp.ndarray
    rms_psi: jnp.ndarray
    rms_est_z: jnp.ndarray
    rms_est_phi: jnp.ndarray
    rms_est_theta: jnp.ndarray
    rms_est_psi: jnp.ndarray
    rms_obs_z: jnp.ndarray
    rms_obs_phi: jnp.ndarray
    rms_obs_theta: jnp.ndarray
    rms_obs_psi: jnp.ndarray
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
    growth_z: jnp.ndarray
    growth_phi: jnp.ndarray
    growth_theta: jnp.ndarray
    growth_psi: jnp.ndarray
    growth_se_z: jnp.ndarray
    growth_se_phi: jnp.ndarray
    growth_se_theta: jnp.ndarray
    growth_se_psi: jnp.ndarray
    tail_std_z: jnp.ndarray
    tail_std_phi: jnp.ndarray
    tail_std_theta: jnp.ndarray
    tail_std_psi: jnp.ndarray
    t_limit_z: jnp.ndarray
    t_limit_phi: jnp.ndarray
    t_limit_theta: jnp.ndarray
    t_limit_psi: jnp.ndarray
    tail_frac_z: jnp.ndarray
    tail_frac_phi: jnp.ndarray
    tail_frac_theta: jnp.ndarray
    tail_frac_psi: jnp.ndarray
    diverged: jnp.ndarray
    t_fail: jnp.ndarray


if FlightMetrics._fields != METRIC_NAMES:
    raise ImportError("FlightMetrics' fields are not the metric schema's (mfsmc_jax.names.METRIC_FAMILIES)")


def init(u0: tuple) -> Accumulators:
    """Empty accumulators; ``u0`` is the trim input (U1..U4) before the first tick."""
    z = jnp.zeros_like(u0[0])
    four = (z, z, z, z)
    fields: dict[str, Any] = {f: four for f in GrowthAccumulators._fields}
    growth = GrowthAccumulators(**{**fields, "win": z, "win_n": z})
    return Accumulators(
        n_eval=z,
        sq_true=four,
        sq_est=four,
        sq_obs=four,
        max_true=four,
        last_true=four,
        sq_effort=four,
        n_sat=z,
        u_prev=tuple(u0),
        tv=four,
        bl_sum=four,
        n_in_layer=four,
        fin_started=jnp.zeros((), bool),
        fin_first=four,
        fin_tv=four,
        diverged=jnp.zeros((), bool),
        t_fail=z + jnp.inf,
        growth=growth,
    )


def _close_window(g: GrowthAccumulators, close, mp: MetricParams, t_end: float, whole: Any = True):
    """``g`` with its current window closed where ``close`` (a bool) holds: the window's log
    spread enters the fit if the window is ``whole`` and starts in the fit span; the level trend
    moves on."""
    W = mp.growth_window
    fit_start = t_end * (1.0 - mp.growth_span)
    n = jnp.maximum(g.win_n, 1.0)
    mean = tuple(s / n for s in g.win_s)  # of e - e0
    std = tuple(jnp.sqrt(jnp.maximum(sq / n - m * m, 0.0)) for sq, m in zip(g.win_sq, mean))
    rms = tuple(jnp.sqrt((e0 + m) ** 2 + d * d) for e0, m, d in zip(g.win_e0, mean, std))
    use = close & whole & (g.win * W >= fit_start - 1e-6)
    w = tuple(use.astype(n.dtype) * (1.0 - b) for b in g.win_busy)  # quiet windows only
    tc = (g.win + 0.5) * W - fit_start
    logs = tuple(jnp.log(d + 1e-30) for d in std)
    # about the first window's value, so that the residual sum of squares keeps float32 digits
    y0 = tuple(jnp.where((n0 == 0) & (v > 0), u, a) for n0, v, u, a in zip(g.fit_n, w, logs, g.fit_y0))
    y = tuple(u - a for u, a in zip(logs, y0))
    pick = lambda new, old: jnp.where(close, new, old)  # noqa: E731
    return g._replace(
        fit_n=tuple(a + v for a, v in zip(g.fit_n, w)),
        fit_t=tuple(a + v * tc for a, v in zip(g.fit_t, w)),
        fit_tt=tuple(a + v * tc * tc for a, v in zip(g.fit_tt, w)),
        fit_y0=y0,
        fit_y=tuple(a + v * u for a, v, u in zip(g.fit_y, w, y)),
        fit_ty=tuple(a + v * tc * u for a, v, u in zip(g.fit_ty, w, y)),
        fit_yy=tuple(a + v * u * u for a, v, u in zip(g.fit_yy, w, y)),
        last_std=tuple(pick(d, a) for d, a in zip(std, g.last_std)),
        last_rms=tuple(pick(r, a) for r, a in zip(rms, g.last_rms)),
        prev_rms=tuple(pick(a, b) for a, b in zip(g.last_rms, g.prev_rms)),
    )


def open_window(
    acc: Accumulators, t, mp: MetricParams, t_end: float, dt: float, when: Any = True
) -> Accumulators:
    """Before the tick at time ``t`` [s]: where that tick begins a new growth window (and
    ``when`` holds), close the current one (its log spread enters the fit, module docstring)
    and start an empty one.

    The closed loop calls this at the first tick of each block of ticks only
    (:func:`mfsmc_jax.flight.closed_loop.block_len`), so a window's statistics (square roots and a
    logarithm per DOF) cost once per block, not per tick, and no window's sums need to be kept
    aside while the next one fills: windows begin on the block grid (module docstring).
    """
    g = acc.growth
    win = jnp.floor((t + 0.5 * dt) / mp.growth_window)
    new = when & ~acc.diverged & (win > g.win)
    g = _close_window(g, new & (g.win_n > 0), mp, t_end)
    empty = lambda x: jnp.where(new, jnp.zeros_like(x), x)  # noqa: E731
    g = g._replace(
        win=jnp.where(new, win, g.win),
        win_s=tuple(map(empty, g.win_s)),
        win_sq=tuple(map(empty, g.win_sq)),
        win_n=empty(g.win_n),
        win_busy=tuple(map(empty, g.win_busy)),
    )
    return acc._replace(growth=g)


def _growth_update(g: GrowthAccumulators, true_err, moving, alive) -> GrowthAccumulators:
    """Add one tick to the current growth window (opened by :func:`open_window`)."""
    fresh = g.win_n == 0  # the window's first tick: its errors are taken about this one's
    w = alive.astype(g.win_n.dtype)
    keep = jnp.where(fresh, 0.0, 1.0)
    e = tuple(jnp.where(alive, v, 0.0) for v in true_err)
    e0 = tuple(jnp.where(fresh & alive, v, a) for v, a in zip(e, g.win_e0))
    return g._replace(
        win_e0=e0,
        win_s=tuple(keep * a + w * (v - b) for a, v, b in zip(g.win_s, e, e0)),
        win_sq=tuple(keep * a + w * (v - b) ** 2 for a, v, b in zip(g.win_sq, e, e0)),
        win_n=keep * g.win_n + w,
        win_busy=tuple(jnp.maximum(keep * b, m.astype(w.dtype)) for b, m in zip(g.win_busy, moving)),
    )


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
    moving: tuple  # bool per DOF: its reference is not constant at this tick


def update(acc: Accumulators, sig: TickSignals, diverged_now, mp: MetricParams, t_end: float):
    """Add one tick. ``diverged_now`` is this tick's check; ticks after divergence add nothing.
    ``t_end``: the flight's duration [s]. The growth window the tick belongs to is opened before,
    by :func:`open_window`."""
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
        sq_obs=tuple(a + w * safe(e - x) ** 2 for a, e, x in zip(acc.sq_obs, est_err, true_err)),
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
            a + step_in_final * safe(jnp.abs(e - p)) for a, e, p in zip(acc.fin_tv, true_err, acc.last_true)
        ),
        diverged=acc.diverged | diverged_now,
        t_fail=jnp.where(~acc.diverged & diverged_now, t, acc.t_fail),
        growth=_growth_update(acc.growth, true_err, sig.moving, alive),
    )


def growth_results(g: GrowthAccumulators, mp: MetricParams, dt: float, t_end: float, diverged):
    """``(growth, growth_se, tail_std, t_limit, tail_frac)``, each a tuple over z, phi, theta, psi
    (module docstring). ``diverged``: the flight's flag (bool); the window still open at the end
    enters the fit only when the flight did not diverge and reaches the window's end ``(j + 1) W``.

    With ``n`` windows at centres ``t_j`` and log spreads ``y_j``: slope
    ``b = (n S_ty - S_t S_y) / (n S_tt - S_t^2)``, its standard error from the residuals
    ``se = sqrt(RSS / ((n - 2) S_xx))``, ``S_xx = S_tt - S_t^2 / n``,
    ``RSS = S_yy - S_y^2 / n - b (S_ty - S_t S_y / n)``. Both are NaN with fewer than
    ``max(growth_min_windows, 3)`` windows.
    """
    half = g.win_n * dt >= 0.5 * mp.growth_window
    whole = ~diverged & ((g.win + 1.0) * mp.growth_window <= t_end + 0.5 * dt)
    g = _close_window(g, half, mp, t_end, whole)
    growth, growth_se = [], []
    for n, st, stt, y, ty, yy in zip(g.fit_n, g.fit_t, g.fit_tt, g.fit_y, g.fit_ty, g.fit_yy):
        den = n * stt - st**2
        ok = (n >= jnp.maximum(mp.growth_min_windows, 3.0)) & (den > 0)
        n_ = jnp.where(ok, n, 3.0)
        slope = (n * ty - st * y) / jnp.where(ok, den, 1.0)
        sxx = jnp.where(ok, den / n_, 1.0)
        rss = jnp.maximum(yy - y * y / n_ - slope * (ty - st * y / n_), 0.0)
        se = jnp.where(ok, jnp.sqrt(rss / ((n_ - 2.0) * sxx)), jnp.nan)
        growth.append(jnp.where(ok, slope, jnp.nan))
        growth_se.append(se)
    limits = (mp.z_error_limit, mp.tilt_limit, mp.tilt_limit, jnp.inf)
    t_limit, frac = [], []
    for last, prev, lim in zip(g.last_rms, g.prev_rms, limits):
        frac.append(last / lim)
        trend = (last - prev) / mp.growth_window
        t_lim = jnp.where(trend > 0, jnp.maximum(lim - last, 0.0) / jnp.where(trend > 0, trend, 1.0), jnp.inf)
        t_limit.append(t_lim)
    return tuple(growth), tuple(growth_se), tuple(g.last_std), tuple(t_limit), tuple(frac)


def finalize(acc: Accumulators, dt: float, final_window, mp: MetricParams, t_end: float) -> FlightMetrics:
    """The flight's metrics from its accumulators after the last tick (module docstring).
    ``dt``: the control period [s]; ``final_window``: the oscillation index's window [s] (at most
    the flight's duration); ``t_end``: the duration [s]."""
    growth, growth_se, tail, t_limit, tail_frac = growth_results(acc.growth, mp, dt, t_end, acc.diverged)
    n = jnp.maximum(acc.n_eval, 1.0)
    rms = lambda sums: tuple(jnp.sqrt(s / n) for s in sums)  # noqa: E731
    counted = acc.n_eval > 0  # a flight that diverged at once has no window to average over
    layer = tuple(jnp.where(counted, b / n, jnp.nan) for b in acc.bl_sum)
    frac_in = tuple(jnp.where(jnp.isnan(b), jnp.nan, c / n) for b, c in zip(layer, acc.n_in_layer))
    osc = tuple(
        jnp.maximum(tv - jnp.abs(last - first), 0.0) / final_window
        for tv, first, last in zip(acc.fin_tv, acc.fin_first, acc.last_true)
    )
    per_dof = {
        "rms": rms(acc.sq_true),
        "rms_est": rms(acc.sq_est),
        "rms_obs": rms(acc.sq_obs),
        "max": acc.max_true,
        "final": acc.last_true,
        "bl_width": layer,
        "in_layer": frac_in,
        "osc": osc,
        "growth": growth,
        "growth_se": growth_se,
        "tail_std": tail,
        "t_limit": t_limit,
        "tail_frac": tail_frac,
    }
    per_channel = {"effort": rms(acc.sq_effort), "chatter": tuple(v / (n * dt) for v in acc.tv)}
    fields = {f"{p}_{d}": v for p, values in per_dof.items() for d, v in zip(DOFS, values, strict=True)}
    fields |= {
        f"{p}_{c}": v for p, values in per_channel.items() for c, v in zip(CHANNELS, values, strict=True)
    }
    return FlightMetrics(**fields, sat_frac=acc.n_sat / n, diverged=acc.diverged, t_fail=acc.t_fail)
