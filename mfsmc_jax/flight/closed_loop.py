"""One closed-loop flight: a 400 Hz tick wiring the parts, and ``simulate`` = ``lax.scan`` over it.

One tick k (t_k = k T)::

    ref_k   = reference(t_k)                                   analytic trajectory
    meas_k  = sensors(plant(t_k), noise_k)                     each sensor on its own ticks
    est_k   = estimator(meas_k)
    U_k     = controller(est_k, ref_k)                         U1..U4
    Tcmd_k  = saturate(unmix(U_k))                             per rotor, [0, t_max]
    plant(t_{k+1}) = RK4 over [t_k, t_{k+1}) with the delayed command u(t - d)
    metrics += true and estimated errors at t_k, effort, saturation, divergence

``simulate`` works on ONE flight with scalar leaves; batch it with ``jax.vmap`` over ``params``
and ``key`` (see :func:`simulate_batch`). The control law, rate, duration, substeps, buffer size
and differentiator order are static (:class:`~mfsmc_jax.params.SimConfig`); every float in
:class:`~mfsmc_jax.params.Params` is traced, so new values never recompile.

A flight that diverges (:func:`mfsmc_jax.flight.metrics.is_diverged`) is frozen at the state in which the
divergence was detected (which may be non-finite): its metrics cover the ticks before divergence
and carry ``diverged`` and ``t_fail``.
"""

from __future__ import annotations

from functools import partial
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from mfsmc_jax import controllers
from mfsmc_jax.controllers.common import ControlInputs
from mfsmc_jax.flight import estimator, metrics, plant, sensors
from mfsmc_jax.flight.plant import PlantState, Rotors
from mfsmc_jax.flight.trajectory import reference
from mfsmc_jax.names import DOFS, STATE_NAMES
from mfsmc_jax.params import Params, SimConfig


class Carry(NamedTuple):
    plant: PlantState
    delay: plant.DelayLine
    held: sensors.Measurement
    est: estimator.EstimatorState
    ctrl: Any
    acc: metrics.Accumulators


class TraceRow(NamedTuple):
    """Signals recorded at a traced tick (see ``trace_columns`` for the names)."""

    t: jnp.ndarray
    plant: PlantState
    est: estimator.Estimate
    ref: tuple  # z, phi, theta, psi desired values
    U: plant.Inputs


class FlightResult(NamedTuple):
    metrics: metrics.FlightMetrics
    trace: TraceRow | None  # leaves of shape (n_rows,) when requested


def initial_plant_state(params: Params) -> PlantState:
    """Hover trim on the reference at t = 0 plus the configured offsets; rotors at m g / 4."""
    r = reference(params.trajectory, 0.0)
    o = params.initial
    zero = jnp.zeros_like(jnp.asarray(r.z.x))
    t_hover = plant.hover_thrust(params.plant) / 4.0 + zero
    return PlantState(
        x=zero,
        y=zero,
        z=r.z.x + o.z,
        phi=r.phi.x + o.phi,
        theta=r.theta.x + o.theta,
        psi=r.psi.x + o.psi,
        xd=zero,
        yd=zero,
        zd=r.z.xd + o.zd,
        phid=r.phi.xd + o.phid,
        thetad=r.theta.xd + o.thetad,
        psid=r.psi.xd + o.psid,
        T1=t_hover,
        T2=t_hover,
        T3=t_hover,
        T4=t_hover,
    )


def _initial_estimate(s: PlantState) -> estimator.Estimate:
    zero = jnp.zeros_like(s.z)
    return estimator.Estimate(
        s.z, s.zd, zero, s.phi, s.phid, zero, s.theta, s.thetad, zero, s.psi, s.psid, zero
    )


def true_estimate(s: PlantState, acc) -> estimator.Estimate:
    """Perfect state knowledge: the true z, angles, their rates and accelerations ``acc``."""
    _, _, zdd, phidd, thetadd, psidd = acc
    return estimator.Estimate(
        s.z, s.zd, zdd, s.phi, s.phid, phidd, s.theta, s.thetad, thetadd, s.psi, s.psid, psidd
    )


def initial_carry(params: Params, config: SimConfig) -> Carry:
    law = controllers.get(config.controller)
    s0 = initial_plant_state(params)
    trim = Rotors(s0.T1, s0.T2, s0.T3, s0.T4)
    held = sensors.init(s0, params, config)
    return Carry(
        plant=s0,
        delay=plant.delay_init(trim, config.buffer_len),
        held=held,
        est=estimator.init(estimator.EstimatorStart(s0, held), params, config),
        ctrl=law.init(_initial_estimate(s0), params, config),
        acc=metrics.init(plant.mix(trim, params.plant)),
    )


def make_tick(params: Params, key, config: SimConfig, differentiator=None):
    """The body of the scan for one flight: ``tick(carry, k) -> (carry, TraceRow)``.

    ``differentiator``: replaces the estimator's altitude differentiator (see
    :func:`mfsmc_jax.flight.estimator.step`); ``None`` for the flight's own.
    """
    law = controllers.get(config.controller)
    dt = config.dt
    m_delay, switch = plant.delay_split(params.delay.input, dt)

    def tick(c: Carry, k):
        t = k * dt
        ref = reference(params.trajectory, t)
        s = c.plant
        noise = sensors.tick_noise(key, k)
        accel = plant.rigid_body_accelerations(s, params.plant)  # accelerometer, RK4 stage 1
        meas, held = sensors.step(c.held, sensors.SensorInputs(s, accel, noise, k), params, config)
        est, est_state = estimator.step(c.est, meas, params, config, differentiator)
        if config.feedback == "true":
            est = true_estimate(s, accel)
        U, ctrl = law.step(c.ctrl, ControlInputs(est, ref), params, config)
        cmd, saturated = plant.saturate(plant.unmix(U, params.plant), params.plant)
        cmd_before, cmd_after, line = plant.delay_push_read(c.delay, cmd, m_delay)

        refs = (ref.z.x, ref.phi.x, ref.theta.x, ref.psi.x)
        true_err = tuple(x - r for x, r in zip((s.z, s.phi, s.theta, s.psi), refs))
        est_err = tuple(x - r for x, r in zip((est.z, est.phi, est.theta, est.psi), refs))
        effort = (U.U1 - plant.hover_thrust(params.plant), U.U2, U.U3, U.U4)
        bad = metrics.is_diverged(true_err, s[:12], params.metrics)
        diag = law.diagnostics(ctrl)
        moving = tuple((jnp.abs(d.xd) + jnp.abs(d.xdd)) > 1e-9 for d in (ref.z, ref.phi, ref.theta, ref.psi))
        signals = metrics.TickSignals(t, true_err, est_err, effort, U, saturated, diag.S, diag.phi, moving)
        acc = metrics.update(c.acc, signals, bad, params.metrics, config.duration, dt)

        nxt = plant.advance_control_period(
            s,
            cmd_before,
            cmd_after,
            switch,
            dt,
            config.substeps,
            params.plant,
            params.actuator,
            accel,
        )
        frozen = acc.diverged
        nxt = PlantState(*(jnp.where(frozen, a, b) for a, b in zip(s, nxt)))
        row = TraceRow(t, s, est, refs, U)
        return Carry(nxt, line, held, est_state, ctrl, acc), row

    return tick


def simulate(params: Params, key, config: SimConfig, trace_every: int = 0) -> FlightResult:
    """Run one flight of ``config.n_ticks`` control ticks.

    Args:
        params: float parameters of this flight (a pytree of scalars).
        key: the flight's PRNG key; sensor noise of tick k is drawn from ``fold_in(key, k)``.
        config: static settings.
        trace_every: 0 for metrics only; n > 0 also records every n-th tick (t = 0, nT, 2nT ...).

    Returns:
        FlightResult with :class:`~mfsmc_jax.flight.metrics.FlightMetrics` and, on request, a TraceRow of
        arrays.
    """
    tick = make_tick(params, key, config)
    carry = initial_carry(params, config)
    n = config.n_ticks
    window = jnp.minimum(params.metrics.final_window, config.duration)
    if trace_every <= 0:
        carry, _ = jax.lax.scan(lambda c, k: (tick(c, k)[0], None), carry, jnp.arange(n))
        return FlightResult(
            metrics.finalize(carry.acc, config.dt, window, params.metrics, config.duration), None
        )

    n_rows, rest = divmod(n, trace_every)

    def block(c, j):
        ks = j * trace_every + jnp.arange(trace_every)
        c, row = tick(c, ks[0])
        c, _ = jax.lax.scan(lambda cc, k: (tick(cc, k)[0], None), c, ks[1:])
        return c, row

    carry, rows = jax.lax.scan(block, carry, jnp.arange(n_rows))
    if rest:
        ks = n_rows * trace_every + jnp.arange(rest)
        carry, _ = jax.lax.scan(lambda c, k: (tick(c, k)[0], None), carry, ks)
    return FlightResult(metrics.finalize(carry.acc, config.dt, window, params.metrics, config.duration), rows)


simulate_jit = jax.jit(simulate, static_argnames=("config", "trace_every"))


@partial(jax.jit, static_argnames=("config",))
def simulate_batch(params: Params, keys, config: SimConfig) -> metrics.FlightMetrics:
    """Metrics of a batch of flights: every leaf of ``params`` and ``keys`` has a leading axis."""
    return jax.vmap(lambda p, k: simulate(p, k, config).metrics)(params, keys)


def trace_columns(trace: TraceRow) -> dict[str, Any]:
    """Flatten a trace into named columns: t, true states, ``<name>_est``, ``<dof>_ref``, U1..U4."""
    cols: dict[str, Any] = {"t": trace.t}
    for name in STATE_NAMES:
        cols[name] = getattr(trace.plant, name)
    for name in ("T1", "T2", "T3", "T4"):
        cols[name] = getattr(trace.plant, name)
    for name in estimator.Estimate._fields:
        cols[f"{name}_est"] = getattr(trace.est, name)
    for name, v in zip(DOFS, trace.ref):
        cols[f"{name}_ref"] = v
    for name in plant.Inputs._fields:
        cols[name] = getattr(trace.U, name)
    return cols
