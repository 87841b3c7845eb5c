"""Control laws: one contract over every law, and invariants of the sliding mode laws.

* The contract (STYLE 10), parametrised over :data:`mfsmc_jax.controllers.LAWS`: each law jits,
  vmaps over its own gain (three gain values and two scenarios in ONE compile), stays finite,
  holds hover from an initial offset and tracks the default trajectory on the ideal plant with
  perfect state knowledge. "Tracks" is measured against not tracking at all: the RMS error must
  be many times smaller than the RMS of the reference's own deviation from its start value.
* With perfect state knowledge the state-based MFSMC's drift estimate ``f_hat = x'' - b u``
  equals the plant's drift of Eqs. 15-16 (drag written out here), and its actuator model
  reproduces the applied inputs when it matches the plant.
* The model-based SMC reaches its boundary layer no later than the sliding condition predicts.
* Levant's HOSM under a few milliseconds of delay: the paper's qualitative finding.

Flights are short (2-8 s) and every law compiles once per scenario (module-scoped fixtures).
"""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mfsmc_jax import controllers
from mfsmc_jax.controllers import LAWS, sliding
from mfsmc_jax.controllers.mfsmc import f_hat
from mfsmc_jax.controllers.pid_design import pole_placement_pid
from mfsmc_jax.flight import closed_loop, plant
from mfsmc_jax.flight.closed_loop import simulate_batch
from mfsmc_jax.flight.plant import PlantState, Rotors
from mfsmc_jax.flight.trajectory import reference
from mfsmc_jax.params import (
    SimConfig,
    default_params,
    get_path,
    ideal_conditions,
    leaf_paths,
    replace_path,
)

SEED = 0  # every PRNG key below derives from it
DOFS = ("z", "phi", "theta", "psi")
EPS32 = float(np.finfo(np.float32).eps)


def stack(trees):
    """Stack a list of equally shaped parameter pytrees into one batched pytree (leading axis)."""
    return jax.tree.map(lambda *xs: jnp.stack([jnp.asarray(x, jnp.float32) for x in xs]), *trees)


def ideal_params(law: str):
    """The ideal plant (no noise, bias or delay; 0.02 s rotors, known to the controllers).

    The PID's gains come from the pole placement (:func:`pole_placement_pid`, derivative on the
    estimate), applied to the ideal model (0.02 s), as a designer would: the loop-shaped default
    is designed for the paper's 0.3 s actuator model and estimator.
    """
    p = ideal_conditions(default_params())
    if law == "pid":
        p = p._replace(pid=pole_placement_pid(p.model))
    return p


def still_trajectory(traj):
    """The trajectory with every amplitude and rate zeroed: hover, but the same pytree shape."""
    for path in leaf_paths(traj):
        if path.endswith(".amp") or path.endswith(".rate"):
            traj = replace_path(traj, path, 0.0)
    return traj


def not_tracking_rms(p, config: SimConfig) -> dict:
    """RMS over the flight's ticks of ``x_d(t) - x_d(0)``: the error of holding the start value."""
    t = jnp.arange(config.n_ticks) * config.dt
    ref = jax.vmap(lambda tt: reference(p.trajectory, tt))(t)
    out = {}
    for name in DOFS:
        x = np.asarray(getattr(ref, name).x, np.float64)
        out[name] = float(np.sqrt(np.mean((x - x[0]) ** 2)))
    return out


# --------------------------------------------------------------------------------------------
# The contract, over every law

CONTRACT_CONFIG = dict(feedback="true", duration=8.0)
GAIN = {  # the gain each law's batch varies, and the factors applied to its default
    "pid": ("pid.z.kp", "pid.phi.kp", "pid.theta.kp", "pid.psi.kp"),
    "mfsmc_input": ("mfsmc.lam",),
    "mfsmc_state": ("mfsmc.lam",),
    "hosm": ("hosm.alpha_att",),
    "smc": ("smc.lam",),
}
FACTORS = (0.7, 1.0, 1.4)
HOVER_OFFSET = dict(z=0.2, phi=0.1, theta=-0.1, psi=0.15)  # m, rad

# Tracking: RMS true error <= (not-tracking RMS) / ratio, per DOF. Set at a third to a half of
# the worst ratio measured over the three gains (in the docstring of test_law_contract); a law
# that does not track (zero or wrong-signed correction, no feed-forward) scores about 1. The
# SMC's altitude is the exception: its boundary layer leaves a steady offset (2.0 at lam x 0.7).
TRACK_RATIO = {
    "pid": dict(z=12.0, phi=5.0, theta=4.0, psi=30.0),
    "mfsmc_input": dict(z=50.0, phi=30.0, theta=20.0, psi=100.0),
    "mfsmc_state": dict(z=50.0, phi=30.0, theta=20.0, psi=100.0),
    "hosm": dict(z=200.0, phi=15.0, theta=8.0, psi=100.0),
    "smc": dict(z=1.5, phi=30.0, theta=20.0, psi=100.0),  # z: see test_smc_altitude_offset
}
# Hover: |final error| <= fraction * |initial offset| after 8 s
# (except the SMC's z: see test_smc_altitude_offset).
HOVER_FRACTION = 0.05


@functools.cache
def contract_inputs(law: str):
    """``(config, base params, stacked flight params, keys)`` of :func:`contract_flights`."""
    config = SimConfig(controller=law, **CONTRACT_CONFIG)
    base = ideal_params(law)
    hover = base._replace(
        trajectory=still_trajectory(base.trajectory),
        initial=base.initial._replace(**HOVER_OFFSET),
    )
    flights = []
    for scenario in (base, hover):
        for f in FACTORS:
            p = scenario
            for path in GAIN[law]:
                p = replace_path(p, path, f * get_path(p, path))
            flights.append(p)
    keys = jax.random.split(jax.random.key(SEED), len(flights))
    return config, base, stack(flights), keys


@functools.cache
def contract_flights(law: str):
    """One batched, jitted run per law: FACTORS x (default trajectory, hover from an offset).

    Returns ``(config, base params, metrics as NumPy, number of new compiles)``; cached so the
    tests that use the same flights share them.
    """
    config, base, flights, keys = contract_inputs(law)
    before = simulate_batch._cache_size()
    m = simulate_batch(flights, keys, config)
    compiles = simulate_batch._cache_size() - before
    return config, base, jax.tree.map(np.asarray, m), compiles


@pytest.fixture(scope="module", params=list(LAWS))
def contract_run(request):
    return (request.param, *contract_flights(request.param))


def test_law_contract(contract_run):
    """Every law: one compile for a batch over its gain; finite; holds hover; tracks.

    Measured (8 s, ideal plant, true feedback), ratio = not-tracking RMS / RMS error for the gain
    factors 0.7 / 1 / 1.4 (not-tracking RMS: z 0.398 m, phi 0.0578, theta 0.0265, psi 0.205 rad):

    ===========  ===============  =============  ==============  ===============
    law          z                phi            theta           psi
    ===========  ===============  =============  ==============  ===============
    pid          29 / 35 / 42     13 / 16 / 20   8.6 / 10 / 13   70 / 87 / 104
    mfsmc_input  143 / 176 / 220  82 / 92 / 106  48 / 56 / 69    375 / 466 / 583
    mfsmc_state  126 / 155 / 194  72 / 81 / 94   42 / 49 / 61    330 / 410 / 513
    hosm         802 / 804 / 809  46 / 39 / 33   24 / 21 / 18    377 / 336 / 299
    smc          2.0 / 3.3 / 5.5  70 / 83 / 98   47 / 57 / 71    231 / 316 / 436
    ===========  ===============  =============  ==============  ===============

    (HOSM's gain is its relay amplitude: a larger one chatters more.) Hover from the offsets
    (0.2 m, 0.1, -0.1, 0.15 rad): every final error below 5e-3 (m, rad) except the SMC's
    altitude, which settles 0.38 / 0.198 / 0.101 m high (see :func:`test_smc_altitude_offset`).
    ``pytest -s`` prints the numbers.
    """
    law, config, base, m, compiles = contract_run
    n = len(FACTORS)
    assert compiles <= 1, f"{law}: {compiles} compiles for one batch"
    for field in m._fields:
        if field.startswith(("bl_width", "in_layer", "growth_", "t_limit_")) or field == "t_fail":
            continue  # NaN: no boundary layer, or too short to fit growth; inf: nothing fails
        assert np.all(np.isfinite(getattr(m, field))), f"{law}: {field} = {getattr(m, field)}"
    assert not m.diverged.any(), f"{law}: diverged at {m.t_fail}"
    for dof in DOFS:  # perfect feedback: the estimate the law reads is the truth
        assert np.all(getattr(m, f"rms_obs_{dof}") == 0.0), (law, dof)

    # Different gains give different flights: the law reads its gain as a traced leaf.
    assert len(set(np.round(m.rms_phi[:n], 12))) == n, f"{law}: gain has no effect"

    base_rms = not_tracking_rms(base, config)
    print(f"\n{law}: tracking ratio (not-tracking RMS / RMS error) for factors {FACTORS}")
    for dof in DOFS:
        rms = getattr(m, f"rms_{dof}")[:n]
        ratio = base_rms[dof] / rms
        print(f"  {dof:5s} rms {np.array2string(rms, precision=5)}  ratio {np.round(ratio, 1)}")
        assert np.all(ratio >= TRACK_RATIO[law][dof]), (law, dof, rms, base_rms[dof])

    print(f"{law}: hover final errors (offsets {HOVER_OFFSET})")
    for dof in DOFS:
        final = getattr(m, f"final_{dof}")[n:]
        print(f"  {dof:5s} final {np.array2string(final, precision=5)}")
        if law == "smc" and dof == "z":
            continue
        assert np.all(np.abs(final) <= HOVER_FRACTION * abs(HOVER_OFFSET[dof])), (law, dof, final)


def test_smc_altitude_offset():
    """The model-based SMC holds hover with the steady altitude offset its boundary layer allows.

    Inside the layer the paper's reading gives ``(K - phi') sat(S/phi) = lam S``. At rest
    (``f = f_nom = -g``, no drag at zero speed, tilt known exactly) ``x'' = -g + r (g - lam S)``
    with ``r = b / b_hat = 1 / sqrt(1 - unc^2)`` (``b_hat = sqrt(b_u b_l)`` underestimates the
    true gain even with an exact model), so the equilibrium is ``S = (1 - 1/r) g / lam`` and
    ``xt = S / lam = (1 - sqrt(1 - unc^2)) g / lam^2``: 0.198 m for unc = 0.2, lam = 1. It is
    within Slotine & Li's guarantee ``|xt| <= phi / lam`` (the mean layer width of z is
    8.4 m/s at lam = 1: K is dominated by ``beta sigma g``).
    Measured: 0.1983 m (lam = 1, 8 s), 0.1015 m (lam = 1.4); lam = 0.7 has not settled in 8 s.
    """
    _, base, m, _ = contract_flights("smc")
    n = len(FACTORS)
    unc = base.model.uncertainty
    for f, final in zip(FACTORS[1:], m.final_z[n + 1 :]):
        lam = f * base.smc.lam
        expected = (1.0 - math.sqrt(1.0 - unc**2)) * base.plant.g / lam**2
        assert final == pytest.approx(expected, rel=0.02), (lam, final, expected)


# --------------------------------------------------------------------------------------------
# State-based MFSMC: f_hat is the true drift under perfect state knowledge


def random_plant_states(key, n: int, t_max: float) -> PlantState:
    """``n`` random states: angles up to 0.6 rad, rates 3 rad/s, speeds 2 m/s, rotors in range."""
    k = jax.random.split(key, 5)

    def u(kk, lim):
        return jax.random.uniform(kk, (3, n), minval=-lim, maxval=lim)

    pos, ang, vel, rates = u(k[0], 5.0), u(k[1], 0.6), u(k[2], 2.0), u(k[3], 3.0)
    rotors = jax.random.uniform(k[4], (4, n), minval=0.0, maxval=t_max)
    return PlantState(*pos, *ang, *vel, *rates, *rotors)


def test_f_hat_is_true_drift():
    """``f_hat(x'', b, u) = x'' - b u`` equals the drift f of Eqs. 15-16 with drag, for exact b.

    The drift written out (true mass m and inertias; kt, kr drag of :class:`QuadParams`)::

        f_z     = -g - kt zd / m
        f_phi   = ((Iy - Iz) thetad psid - kr phid |phid|) / Ix
        f_theta = ((Iz - Ix) phid psid - kr thetad |thetad|) / Iy
        f_psi   = ((Ix - Iy) phid thetad - kr psid |psid|) / Iz

    with input gains ``b = cos phi cos theta / m, 1/Ix, 1/Iy, 1/Iz``. The law's own gain (the
    nominal model set to the plant, ``uncertainty = 0``, through ``sliding.gain_bounds``) must be
    that b. Tolerance: 16 float32 ulps of the sum of the terms; measured below 1 ulp.
    """
    p = default_params()
    qp = p.plant._replace(mass_scale=1.1, inertia_scale=0.9)  # a plant unlike the nominal model
    m = plant.true_mass(qp)
    Ix, Iy, Iz = plant.true_inertia(qp)
    model = p.model._replace(mass=m, Ix=Ix, Iy=Iy, Iz=Iz, g=qp.g, uncertainty=0.0)

    s = random_plant_states(jax.random.key(SEED), 1000, qp.t_max)
    est = closed_loop.true_estimate(s, plant.rigid_body_accelerations(s, qp))
    u = plant.mix(Rotors(s.T1, s.T2, s.T3, s.T4), qp)
    xdd = (est.zdd, est.phidd, est.thetadd, est.psidd)

    b_true = (jnp.cos(s.phi) * jnp.cos(s.theta) / m, 1.0 / Ix, 1.0 / Iy, 1.0 / Iz)
    f_true = (
        -qp.g - qp.kt * s.zd / m,
        ((Iy - Iz) * s.thetad * s.psid - qp.kr * s.phid * jnp.abs(s.phid)) / Ix,
        ((Iz - Ix) * s.phid * s.psid - qp.kr * s.thetad * jnp.abs(s.thetad)) / Iy,
        ((Ix - Iy) * s.phid * s.thetad - qp.kr * s.psid * jnp.abs(s.psid)) / Iz,
    )
    for dof, b_nom, b, a, ui, f in zip(DOFS, sliding.nominal_input_gains(est, model), b_true, xdd, u, f_true):
        b_hat, beta = sliding.gain_bounds(b_nom, model.uncertainty)
        assert float(beta) == 1.0
        np.testing.assert_allclose(b_hat, b + 0.0 * s.z, rtol=4 * EPS32, err_msg=dof)
        got = f_hat(a, b_hat, ui)
        scale = jnp.abs(a) + jnp.abs(b * ui) + jnp.abs(f)
        worst = float(jnp.max(jnp.abs(got - f) / scale))
        print(f"{dof}: |f_hat - f| <= {worst / EPS32:.2f} ulps of the terms")
        assert worst <= 16 * EPS32, f"{dof}: |f_hat - f| = {worst / EPS32:.1f} ulps of the terms"


def _model_and_applied_inputs(params, key, config):
    """One flight: ``(ticks with a clipped rotor, diverged, (the actuator model's U per tick,
    the plant's applied U per tick))``."""
    tick = closed_loop.make_tick(params, key, config)

    def body(c, k):
        c, _ = tick(c, k)
        s = c.plant
        applied = plant.mix(Rotors(s.T1, s.T2, s.T3, s.T4), params.plant)
        return c, (jnp.stack(c.ctrl.act.now), jnp.stack(applied))

    c0 = closed_loop.initial_carry(params, config)
    carry, out = jax.lax.scan(body, c0, jnp.arange(config.n_ticks))
    return carry.acc.n_sat, carry.acc.diverged, out


def test_actuator_model_matches_applied_inputs():
    """With a model equal to the plant, the state-based MFSMC's ``act.now`` is the applied input.

    Closed loop with perfect state knowledge, model.tau = actuator.tau (0.25 s), model.delay =
    delay.input (3 ms, 1.2 periods, so the split of a period is exercised), model mass = plant
    mass (the same trim), rotor limit raised so nothing saturates. After every tick,
    ``carry.ctrl.act.now`` (estimated input at t_{k+1}) is compared with ``mix`` of the true rotor
    thrusts at t_{k+1}. The plant integrates the lag per rotor with RK4, the model exactly per
    channel, so they agree to round-off: tolerance 64 float32 ulps of each channel's scale
    (mix coefficient x 4 hover thrusts); measured 3-9 ulps over 4 s. Two mismatched models must
    miss by far more (measured, worst channel: the paper's tau_hat = 0.3 s 67000 ulps, no
    delay 5500 ulps; required 30 x the tolerance).
    """
    config = SimConfig(controller="mfsmc_state", feedback="true", duration=4.0)
    p = default_params()
    p = p._replace(
        plant=p.plant._replace(t_max=100.0),
        model=p.model._replace(tau=p.actuator.tau, delay=p.delay.input, uncertainty=1e-3),
    )
    cases = (p, replace_path(p, "model.tau", 0.3), replace_path(p, "model.delay", 0.0))
    key = jax.random.key(SEED)

    run = functools.partial(_model_and_applied_inputs, key=key, config=config)
    n_sat, diverged, (model_u, true_u) = jax.jit(jax.vmap(run))(stack(cases))
    assert not np.any(diverged) and not np.any(n_sat)
    a = p.plant.arm / math.sqrt(2.0)
    k = p.plant.ct / p.plant.cf
    scale = np.array([1.0, a, a, k]) * float(plant.hover_thrust(p.plant))
    err = np.max(np.abs(np.asarray(model_u) - np.asarray(true_u)), axis=1) / scale  # (case, ch)
    print("\nactuator model error / channel scale, in float32 ulps (matched, tau 0.3, no delay):")
    print(np.array2string(err / EPS32, precision=1))
    assert np.all(err[0] <= 64 * EPS32), err[0] / EPS32
    assert np.all(err[1:].max(axis=1) >= 30 * 64 * EPS32), err[1:] / EPS32


def test_applied_inputs_clip_per_rotor():
    """The actuator model's input is the plant's applied input: per rotor, after unmixing.

    Reference by hand, in float64: rotor thrusts from the X pattern of ``flight/plant.py``'s
    docstring solved with ``numpy.linalg.solve``, clipped to ``[0, t_max]``, mixed back. Commands
    (made from chosen rotor thrusts): inside every limit (returned bit for bit), one rotor above
    ``t_max``, one rotor below zero, and both at once. Per-channel clipping leaves all of the
    saturating ones unchanged (each is inside every channel's range, checked), so it misses by
    the amounts printed.
    """
    p = default_params()
    q = p.plant
    a, k, t_max = q.arm / math.sqrt(2.0), q.ct / q.cf, q.t_max
    M = np.array([[1, 1, 1, 1], [a, -a, -a, a], [-a, -a, a, a], [k, -k, k, -k]], np.float64)
    rotor_thrusts = (  # [N], t_max = 2.4 N, hover 1.05 N per rotor
        (1.1, 1.0, 0.9, 1.05),  # no rotor clipped
        (2.8, 1.0, 0.6, 1.4),  # rotor 1 above t_max
        (-0.5, 1.0, 1.0, 1.2),  # rotor 1 below zero
        (3.0, -0.3, 2.0, 1.0),  # rotor 1 above, rotor 2 below
    )
    commands = [tuple(float(v) for v in np.float32(M @ np.array(T))) for T in rotor_thrusts]
    for i, c in enumerate(commands):
        U = plant.Inputs(*(jnp.float32(v) for v in c))
        got = np.array([float(v) for v in sliding.applied_inputs(U, p)])
        T = np.linalg.solve(M, np.array(c, np.float64))
        want = M @ np.clip(T, 0.0, t_max)
        chan = np.array([float(v) for v in sliding.clip_inputs(U, p)])
        scale = np.array([1.0, a, a, k]) * 4.0 * t_max
        err = np.max(np.abs(got - want) / scale)
        print(
            f"command {i}: rotors {np.round(T, 3)}; per-channel clip misses by "
            f"{np.max(np.abs(chan - want) / scale):.3g} of the channel ranges, per rotor {err:.1e}"
        )
        assert err <= 8 * EPS32, (i, got, want)
        if np.all((T >= 0.0) & (T <= t_max)):
            assert np.array_equal(got, np.asarray(c, np.float32)), "unclipped command must pass exactly"
        else:
            np.testing.assert_array_equal(chan, np.asarray(c, np.float32))  # inside channel limits
            assert np.max(np.abs(chan - want) / scale) > 100 * err + 1e-3


def test_actuator_model_matches_applied_inputs_under_saturation():
    """The matched model of :func:`test_actuator_model_matches_applied_inputs`, now saturating.

    Same closed loop (model = plant: tau 0.25 s, delay 3 ms, mass) but the rotor limit lowered to
    1.1 x the hover thrust per rotor and an initial roll offset of 0.3 rad, so rotors clip on
    247 of the 800 ticks (``n_sat > 0``, checked). ``act.now`` must still equal ``mix`` of the true
    rotor thrusts to round-off at every tick: the same 64-ulp tolerance as the unsaturated test.
    """
    config = SimConfig(controller="mfsmc_state", feedback="true", duration=2.0)
    p = default_params()
    p = p._replace(
        plant=p.plant._replace(t_max=1.1 * float(plant.hover_thrust(p.plant)) / 4.0),
        model=p.model._replace(tau=p.actuator.tau, delay=p.delay.input, uncertainty=1e-3),
        initial=p.initial._replace(phi=0.3),
    )
    key = jax.random.key(SEED)

    run = functools.partial(_model_and_applied_inputs, key=key, config=config)
    n_sat, diverged, (model_u, true_u) = jax.jit(run)(p)
    print(f"\nsaturated ticks: {int(n_sat)} of {config.n_ticks}")
    assert int(n_sat) > 0 and not bool(diverged)
    a = p.plant.arm / math.sqrt(2.0)
    k = p.plant.ct / p.plant.cf
    scale = np.array([1.0, a, a, k]) * float(plant.hover_thrust(p.plant))
    err = np.max(np.abs(np.asarray(model_u) - np.asarray(true_u)), axis=0) / scale  # (ch,)
    print("actuator model error / channel scale, in float32 ulps:", np.array2string(err / EPS32, precision=1))
    assert np.all(err <= 64 * EPS32), err / EPS32


# --------------------------------------------------------------------------------------------
# Model-based SMC: reaching the boundary layer


REACH_OFFSETS = (  # initial offsets; (rad, rad/s)
    dict(phi=0.3),
    dict(phi=-0.3),
    dict(theta=0.3),
    dict(psi=0.5),
    dict(phi=0.2, theta=-0.2, psi=0.3),
)


@pytest.mark.parametrize("layer", ["paper", "slotine"])
def test_smc_reaches_layer_in_time(layer):
    r"""SMC reaches ``|S| <= phi`` no later than the sliding condition guarantees.

    Derivation for this implementation (:mod:`mfsmc_jax.controllers.sliding`, :mod:`.smc`), per
    attitude channel, relative degree 2 (``x'' = f + b u``), with ``A = -f_nom + xdd_d - lam xt'``,
    ``r = b / b_hat`` and ``u = (A - G sat(S/phi)) / b_hat``, G the switching gain::

        S' = xt'' + lam xt' = (f - f_nom) + (r - 1) A - r G sat(S/phi)

    Outside the layer sat = sign S. The paper's layer has ``phi' = K - lam phi`` and
    ``G = K - phi' = lam phi``; the distance to the layer ``D = |S| - phi`` then obeys::

        D' = (f - f_nom) sgn S + (r - 1) A sgn S - r lam phi - K + lam phi
           <= |f - f_nom| + |r - 1| |A| - K + (1 - r) lam phi
           <= -beta eta                       (K = (beta-1)|A| + beta sigma|f_nom| + beta eta)

    using ``|r - 1| <= beta - 1`` (r in [1/beta, beta]), ``|f - f_nom| <= sigma |f_nom|`` (here the
    plant's drag is switched off so the nominal model is exact, f = f_nom) and ``r >= 1`` (true
    here: the model is exact and ``b_hat = b sqrt(1 - unc^2)``, so r = 1.0206). Slotine's layer
    (``phi' = K_d - lam phi``, ``G = K - K_d + lam phi``) gives the same with an extra
    ``(r-1)(beta-1) lam |xt'|``, 0.5 % of ``lam |xt'|``, negligible. Note the guaranteed rate is
    ``beta eta`` and not ``K``: with ``G = lam phi`` the layer grows towards ``K / lam`` while S
    shrinks, and they close at about ``beta eta`` (0.18 rad/s) -- measured reaching is only 5-10 %
    faster than the bound. So ``D(t) <= D(0) - beta eta t`` and ``t_reach <= D(0) / (beta eta)``.

    The simulated plant is not exactly relative degree 2: the ideal rotors lag by
    ``tau_a = 0.02 s`` and the law samples at 400 Hz, so the bound is shifted by
    ``t_lag = tau_a + T``. Measured (both layers alike): t_reach 0.6025 s against the bound
    0.633 s for |S(0)| = 0.3; 1.5375 s (paper) / 1.5275 s (slotine) against 1.722 s for
    |S(0)| = 0.5; 0.105 s against 0.089 + 0.0225 s for |S(0)| = 0.2 (phi(0) = 0.184); the
    pointwise excess of D over ``D(0) - beta eta t`` at most 0.0032 = beta eta x 0.0175 s.
    Once inside, S stays inside the layer.
    """
    config = SimConfig(controller="smc", feedback="true", duration=2.0, boundary_layer=layer)
    p = ideal_conditions(default_params())
    p = p._replace(plant=p.plant._replace(kt=0.0, kr=0.0))
    law = controllers.get("smc")
    key = jax.random.key(SEED)

    def run(params):
        tick = closed_loop.make_tick(params, key, config)

        def body(c, k):
            c, row = tick(c, k)
            d = law.diagnostics(c.ctrl)  # S and phi at t_k (this tick's estimate)
            return c, (row.t, jnp.stack(d.S), jnp.stack(d.phi))

        c0 = closed_loop.initial_carry(params, config)
        return jax.lax.scan(body, c0, jnp.arange(config.n_ticks))[1]

    flights = [p._replace(initial=p.initial._replace(**o)) for o in REACH_OFFSETS]
    t, S, phi = (np.asarray(v, np.float64) for v in jax.jit(jax.vmap(run))(stack(flights)))
    t = t[0]
    _, beta = sliding.gain_bounds(1.0, p.model.uncertainty)
    rate = float(beta) * p.smc.eta
    t_lag = p.actuator.tau + config.dt
    checked = 0
    print(f"\nsmc ({layer} layer): reaching times, guaranteed rate beta eta = {rate:.4f}")
    for offset, s_i, phi_i in zip(REACH_OFFSETS, S, phi):
        for ch in range(1, 4):  # the attitude channels; z starts inside its 8 m/s layer
            D = np.abs(s_i[:, ch]) - phi_i[:, ch]
            if D[0] <= 0.0:
                continue  # this channel starts inside
            bound = D[0] / rate
            assert bound + t_lag < t[-1], "flight too short for the bound"
            inside = D <= 0.0
            t_reach = t[np.argmax(inside)] if inside.any() else np.inf
            print(
                f"  {offset} {DOFS[ch]}: |S(0)| {abs(s_i[0, ch]):.3f} phi(0) {phi_i[0, ch]:.3f}"
                f"  t_reach {t_reach:.4f} s  bound {bound:.4f} s (+ lag {t_lag:.4f})"
            )
            assert t_reach <= bound + t_lag, (offset, DOFS[ch], t_reach, bound)
            before = t < t_reach
            excess = D[before] - (D[0] - rate * np.maximum(t[before] - t_lag, 0.0))
            assert np.all(excess <= 1e-6), (offset, DOFS[ch], excess.max())
            after = t >= t_reach + t_lag
            assert np.all(D[after] <= 1e-6 * phi_i[after, ch]), (offset, DOFS[ch], D[after].max())
            checked += 1
    assert checked >= 6


# --------------------------------------------------------------------------------------------
# Levant's HOSM under small delays


def with_delay(p, d: float):
    """Input delay d [s], known to the controllers' model (HOSM itself ignores the model)."""
    return p._replace(delay=p.delay._replace(input=d), model=p.model._replace(delay=d))


def test_hosm_under_paper_conditions_and_delay():
    """Levant's r = 2 quasi-continuous HOSM does not hold the attitude under the paper's conditions.

    Paper conditions (default_params: 0.25 s rotor lag, noisy sensors with gyro bias, the
    estimator) with input delays 0, 3, 6 ms, the same noise key for all three, 8 s. The paper
    reports a loss of stability under small delays or estimation errors. Here the law does not
    diverge (|phi| stays below the 1.2 rad limit) but falls into a sustained oscillation of
    about 0.25-0.3 rad whose RMS angle errors are two to five times those of not tracking the
    reference at all, growing with the delay. Measured: RMS phi 0.117 / 0.129 / 0.145 rad,
    RMS theta 0.103 / 0.116 / 0.128 rad (not tracking: 0.058, 0.027), max |phi error| 0.25 /
    0.26 / 0.28 rad; RMS z 0.60 / 0.49 / 0.70 m (not tracking: 0.40 m). For comparison the
    state-based MFSMC reaches RMS phi about 0.027 under the same conditions
    (benchmarks/paper_conditions.py).
    """
    config = SimConfig(controller="hosm", duration=8.0)
    p = default_params()
    delays = (0.0, 0.003, 0.006)
    flights = stack([with_delay(p, d) for d in delays])
    keys = jnp.stack([jax.random.key(SEED)] * len(delays))
    m = jax.tree.map(np.asarray, simulate_batch(flights, keys, config))
    still = not_tracking_rms(p, config)
    print(f"\nhosm, paper conditions, delays {delays} s:")
    for f in ("rms_z", "rms_phi", "rms_theta", "rms_psi", "max_phi", "chatter_U2", "diverged"):
        print(f"  {f:10s} {np.array2string(getattr(m, f), precision=4)}")
    print(f"  not tracking: {still}")
    assert np.all(np.isfinite(m.rms_phi))
    for dof in ("phi", "theta"):
        rms = getattr(m, f"rms_{dof}")
        assert np.all(rms >= 1.5 * still[dof]), (dof, rms, still[dof])  # worse than hovering
        assert np.all(np.diff(rms) > 0.0), (dof, rms)  # and worse with every delay step
    assert np.all(m.max_phi >= 0.15), m.max_phi  # a large sustained oscillation


def test_hosm_ideal_plant_degrades_with_delay():
    """On the ideal plant with perfect state knowledge, HOSM's errors grow steeply with delay.

    The contract's configuration and batch size (so a cached compile is reused). Delays 0, 1,
    2, 3, 4.5, 6 ms, 8 s. Measured: RMS phi 0.0015 / 0.0020 / 0.0027 / 0.0033 / 0.0044 / 0.0055
    rad (x3.7 from 0 to 6 ms), theta 0.0013 ... 0.0045 (x3.5), while the relay's chattering
    index of U2 falls from 2.6 to 1.6 N m/s: the loop stays stable but its precision is set by
    the delay, not by the law.
    """
    config = SimConfig(controller="hosm", **CONTRACT_CONFIG)
    p = ideal_params("hosm")
    delays = (0.0, 0.001, 0.002, 0.003, 0.0045, 0.006)
    keys = jnp.stack([jax.random.key(SEED)] * len(delays))
    flights = stack([with_delay(p, d) for d in delays])
    m = jax.tree.map(np.asarray, simulate_batch(flights, keys, config))
    print(f"\nhosm, ideal plant, true feedback, delays {delays} s:")
    for f in ("rms_z", "rms_phi", "rms_theta", "rms_psi", "chatter_U2"):
        print(f"  {f:10s} {np.array2string(getattr(m, f), precision=5)}")
    assert not m.diverged.any()
    for dof in ("phi", "theta"):
        rms = getattr(m, f"rms_{dof}")
        assert np.all(np.diff(rms) > 0.0), (dof, rms)
        assert rms[-1] >= 2.5 * rms[0], (dof, rms)


@pytest.mark.parametrize("law", ["mfsmc_input", "mfsmc_state", "hosm", "smc"])
def test_the_engines_xla_options_change_no_bit_of_a_sliding_law(law):
    """The sliding laws' kernels compiled with the engine's XLA options
    (``engine.parallel.compiler_options()``: copy insertion with region analysis) give the
    contract's flights (8 s, gains scaled, two scenarios) bit for bit as the plain compile
    (``simulate_batch``, shared with the contract tests): one extra compile per law. The PID's
    kernel: tests/test_closed_loop.py."""
    from mfsmc_jax.engine import parallel

    config, _, flights, keys = contract_inputs(law)
    plain = contract_flights(law)[2]
    options = parallel.compiler_options()
    assert options == parallel.CPU_COMPILER_OPTIONS  # the suite runs on CPU
    kernel = jax.jit(simulate_batch.__wrapped__, static_argnames=("config",), compiler_options=options)
    with_options = jax.tree.map(np.asarray, kernel(flights, keys, config))
    for name in plain._fields:
        np.testing.assert_array_equal(getattr(with_options, name), getattr(plain, name), err_msg=name)
    assert np.ptp(plain.rms_phi) > 0  # the flights differ: a real comparison
