"""One closed-loop flight: a 400 Hz tick wiring the parts, and ``simulate`` = ``lax.scan`` over it.

One tick k (t_k = k T)::

    ref_k   = reference(t_k)                                   analytic trajectory
    noise_k = normals(flight key, k)                           counter-based (flight/noise.py)
    meas_k  = sensors(plant(t_k), noise_k)                     each sensor on its own ticks
    est_k   = estimator(meas_k)
    rl_k    = prefilter(ref_k)                                 ref_k itself unless reference_filter
    U_k     = controller(est_k, rl_k)                          U1..U4
    Tcmd_k  = saturate(unmix(U_k))                             per rotor, [0, t_max]
    plant(t_{k+1}) = RK4 over [t_k, t_{k+1}) with the delayed command u(t - d)
    metrics += true and estimated errors at t_k, effort, saturation, divergence

``simulate`` works on ONE flight with scalar leaves; batch it with ``jax.vmap`` over ``params``
and ``key`` (see :func:`simulate_batch`). It runs the ticks in blocks of up to ``MAX_BLOCK``:
what a tick reads that depends on k alone (``ref_k``, ``noise_k``: :class:`TickInputs`) is drawn
for the whole block as arrays before the block's ticks run, and the carry holds the sines and
cosines of the plant's angles, made once per tick where the angles are. Both are for speed on
CPU, where XLA's fusion would otherwise evaluate each sine and cosine again in every fused kernel
that reads it, and the noise costs less drawn for many ticks at once (docs/performance.md). A tick's inputs do
not depend on the block they are drawn in (``tests/test_noise.py``), and the block length on
nothing but the config (:func:`block_len`). The control law, rate, duration, substeps, buffer size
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
from mfsmc_jax.flight import estimator, metrics, noise, plant, prefilter, sensors
from mfsmc_jax.flight.plant import PlantState, Rotors
from mfsmc_jax.flight.trajectory import Reference, reference
from mfsmc_jax.names import DOFS, STATE_NAMES
from mfsmc_jax.params import MIN_GROWTH_WINDOW, Params, SimConfig

# The most ticks whose inputs (TickInputs) are drawn at once: a block's inputs must stay small
# against the carry and parameters that the cache holds (parallel.sub_batch).
MAX_BLOCK = 8


class Carry(NamedTuple):
    plant: PlantState
    trig: plant.Trig  # sines and cosines of plant's angles (derived: plant.trig(plant))
    delay: plant.DelayLine
    held: sensors.Measurement
    est: estimator.EstimatorState
    ctrl: Any
    acc: metrics.Accumulators
    pref: Any = ()  # the reference filter's state (flight/prefilter.py); () when it is off


class TickInputs(NamedTuple):
    """What tick k reads that depends on k alone (:func:`tick_inputs`)."""

    k: jnp.ndarray  # control tick index (int32)
    ref: Reference  # the reference at t_k
    noise: jnp.ndarray  # (N_NOISE,) standard normals (:func:`mfsmc_jax.flight.noise.block_noise`)


def tick_inputs(params: Params, key, ks, config: SimConfig) -> TickInputs:
    """The inputs of ticks ``ks`` (int array of shape (K,)) of one flight: leaves with a leading
    axis of length K."""
    ks = jnp.asarray(ks, jnp.int32)
    return TickInputs(ks, reference(params.trajectory, ks * config.dt), noise.block_noise(key, ks))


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
        trig=plant.trig(s0),
        delay=plant.delay_init(trim, config.buffer_len),
        held=held,
        est=estimator.init(estimator.EstimatorStart(s0, held), params, config),
        ctrl=law.init(_initial_estimate(s0), params, config),
        acc=metrics.init(plant.mix(trim, params.plant)),
        pref=prefilter.init(s0.z, config),
    )


def make_step(params: Params, config: SimConfig, differentiator=None, open_windows: bool = True):
    """The body of the scan for one flight: ``step(carry, inputs: TickInputs) -> (carry, TraceRow)``.

    ``differentiator``: replaces the estimator's altitude differentiator (see
    :func:`mfsmc_jax.flight.estimator.step`); ``None`` for the flight's own. ``open_windows``: the
    tick opens the metrics' growth windows itself where it is the first of a block
    (:func:`block_len`, :func:`mfsmc_jax.flight.metrics.open_window`); ``False`` for a caller that
    does that once per block.
    """
    law = controllers.get(config.controller)
    dt = config.dt
    grid = block_len(config)
    m_delay, switch = plant.delay_split(params.delay.input, dt)

    def step(c: Carry, inputs: TickInputs):
        k, ref, noise_k = inputs
        t = k * dt
        s, tr = c.plant, c.trig
        accel = plant.rigid_body_accelerations(
            s, params.plant, tr, config.kinematics
        )  # accelerometer, RK4 stage 1
        sensed = sensors.SensorInputs(s, accel, noise_k, k, tr)
        meas, held = sensors.step(c.held, sensed, params, config)
        est, est_state = estimator.step(c.est, meas, params, config, differentiator)
        if config.feedback == "true":
            est = true_estimate(s, accel)
        law_ref, pref = prefilter.step(c.pref, ref, params, config)
        U, ctrl = law.step(c.ctrl, ControlInputs(est, law_ref), params, config)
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
        acc = c.acc
        if open_windows:
            acc = metrics.open_window(acc, t, params.metrics, config.duration, dt, when=k % grid == 0)
        acc = metrics.update(acc, signals, bad, params.metrics, config.duration)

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
            tr,
            config.kinematics,
        )
        frozen = acc.diverged
        nxt = PlantState(*(jnp.where(frozen, a, b) for a, b in zip(s, nxt)))
        row = TraceRow(t, s, est, refs, U)
        return Carry(nxt, plant.trig(nxt), line, held, est_state, ctrl, acc, pref), row

    return step


def make_tick(params: Params, key, config: SimConfig, differentiator=None, noise_free: bool = False):
    """One tick on its own: ``tick(carry, k) -> (carry, TraceRow)``, drawing tick k's inputs
    (:func:`tick_inputs`) itself, the same inputs as :func:`simulate`'s blocks, for analyses
    that step the loop tick by tick. ``noise_free``: zeros for the normals, for analyses whose
    flights have no noise (the linear analysis: the hash would only add to its compile time)."""
    step = make_step(params, config, differentiator)

    def tick(c: Carry, k):
        inputs = jax.tree.map(lambda x: x[0], tick_inputs(params, key, jnp.reshape(k, (1,)), config))
        if noise_free:  # the unused hash is dead code to XLA
            inputs = inputs._replace(noise=jnp.zeros_like(inputs.noise))
        return step(c, inputs)

    return tick


def block_len(config: SimConfig) -> int:
    """Ticks per block of :func:`simulate`: the largest divisor of ``n_ticks`` up to MAX_BLOCK and
    to ``MIN_GROWTH_WINDOW`` seconds (so that every growth window spans at least one block, and
    every block has the same length: the loop body is compiled once). Growth windows begin on
    this grid (:mod:`mfsmc_jax.flight.metrics`), in traced and untraced flights alike."""
    longest = max(1, min(MAX_BLOCK, int(MIN_GROWTH_WINDOW * config.control_rate + 1e-9)))
    n = config.n_ticks
    return max(b for b in range(1, min(n, longest) + 1) if n % b == 0)


def _run_ticks(step, c: Carry, params: Params, key, ks, config: SimConfig) -> Carry:
    """Run the ticks ``ks`` (consecutive), their inputs drawn as one block."""
    inputs = tick_inputs(params, key, ks, config)
    return jax.lax.scan(lambda cc, x: (step(cc, x)[0], None), c, inputs)[0]


def simulate(params: Params, key, config: SimConfig, trace_every: int = 0) -> FlightResult:
    """Run one flight of ``config.n_ticks`` control ticks.

    Args:
        params: float parameters of this flight (a pytree of scalars).
        key: the flight's PRNG key (threefry); the sensor noise of tick k is a function of it
            and k (:func:`mfsmc_jax.flight.noise.block_noise`).
        config: static settings.
        trace_every: 0 for metrics only; n > 0 also records every n-th tick (t = 0, nT, 2nT ...).

    Returns:
        FlightResult with :class:`~mfsmc_jax.flight.metrics.FlightMetrics` and, on request, a TraceRow of
        arrays.
    """
    carry = initial_carry(params, config)
    n = config.n_ticks
    window = jnp.minimum(params.metrics.final_window, config.duration)
    if trace_every <= 0:
        size = block_len(config)
        step = make_step(params, config, open_windows=False)

        def block(c, j):
            k0 = j * size
            acc = metrics.open_window(c.acc, k0 * config.dt, params.metrics, config.duration, config.dt)
            return _run_ticks(step, c._replace(acc=acc), params, key, k0 + jnp.arange(size), config), None

        carry, _ = jax.lax.scan(block, carry, jnp.arange(n // size))
        return FlightResult(
            metrics.finalize(carry.acc, config.dt, window, params.metrics, config.duration), None
        )

    step = make_step(params, config)
    n_rows, rest = divmod(n, trace_every)

    def traced_block(c, j):
        inputs = tick_inputs(params, key, j * trace_every + jnp.arange(trace_every), config)
        c, row = step(c, jax.tree.map(lambda x: x[0], inputs))
        c, _ = jax.lax.scan(lambda cc, x: (step(cc, x)[0], None), c, jax.tree.map(lambda x: x[1:], inputs))
        return c, row

    carry, rows = jax.lax.scan(traced_block, carry, jnp.arange(n_rows))
    if rest:
        carry = _run_ticks(step, carry, params, key, n_rows * trace_every + jnp.arange(rest), config)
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
