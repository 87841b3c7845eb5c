"""Closed loop (closed_loop.py): compile once, batch faithfully, fail gracefully, and reproduce
the paper's PID finding (section 4.3: the Euler angles settle at -tau b = -0.01 rad).

Every flight here uses the session's one configuration (``flight_config``, 15 s at 400 Hz):
``simulate_jit`` (every tick traced) and ``simulate_batch`` (batches of 4, and one of 2) each
compile once for the whole file.

A finding that shaped the attitude tests: under the first release's pole-placement PID (all
poles at -1/(4 tau_hat) = -0.83 rad/s, ``controllers.pid_design.pole_placement_pid``) with the
default gyro bias, roll and pitch do NOT simply settle at -tau b; they ring around it, lightly
damped, with a period of about 10.7 s. The roll (pitch) estimate mixes the gyro with the
accelerometer angle, and a tilted vehicle's accelerometer angle only follows the true tilt
through the translational-drag lag m / k_t = 1.7 s; that slow PID barely damps the coupling. The
linearised loop (built below from docs/model.md §1-5, not from the code) has its slowest pair at
-0.024 +- 0.584j rad/s: period 10.75 s, decay time 42 s (test_roll_ringing_is_the_predicted_slow_mode
flies that PID). The loop-shaped default PID damps it (slowest mode 4.9 s on its design model);
the offset tests average over t in [5, 15] s.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import mfsmc_jax as mj

TAU_B = 1.0 * 0.01  # cf_tau * default gyro bias [rad]
CORE_METRICS = (
    [f"{k}_{d}" for k in ("rms", "rms_est", "max", "final") for d in ("z", "phi", "theta", "psi")]
    + [f"effort_U{i}" for i in range(1, 5)]
    + ["sat_frac", "t_fail"]
)  # the metrics every law has (bl_width_* etc. are NaN by design for the PID)


def _set(p: mj.Params, **paths) -> mj.Params:
    for path, value in paths.items():
        p = mj.replace_path(p, path.replace("__", "."), value)
    return p


def _stack(trees):
    return jax.tree.map(lambda *xs: jnp.stack([jnp.asarray(x) for x in xs]), *trees)


def _keys(seeds):
    print(f"jax seeds = {list(seeds)}")
    return jnp.stack([jax.random.PRNGKey(s) for s in seeds])


def _as_dict(m, i=None):
    return {k: np.asarray(v) if i is None else np.asarray(v)[i] for k, v in m._asdict().items()}


def _hover(**paths) -> mj.Params:
    return _set(mj.default_params()._replace(trajectory=mj.hover_trajectory()), **paths)


# Four different flights: seeds, delays and gyro biases all differ.
BASE = mj.default_params()
POLE_PLACEMENT = BASE._replace(pid=mj.pole_placement_pid(BASE.model))
FLIGHTS = [
    (BASE, 3),
    (_set(BASE, delay__input=0.0071, sensors__gyro_bias_phi=0.0), 4),
    (_set(BASE, delay__input=0.0, sensors__gyro_bias_phi=-0.02), 5),
    (_set(BASE, delay__input=0.0045, sensors__gyro_bias_psi=0.03, sensors__noise_scale=2.0), 6),
]


@pytest.fixture(scope="module")
def batch4(flight_config):
    """The four flights in one batch, and the number of compiles the first two batches caused."""
    before = mj.simulate_batch._cache_size()
    params, keys = _stack([p for p, _ in FLIGHTS]), _keys([s for _, s in FLIGHTS])
    first = mj.simulate_batch(params, keys, flight_config)
    after_first = mj.simulate_batch._cache_size()
    # new values of every kind (seeds, delays, biases, gains): must not compile again
    other = [
        _set(
            p,
            delay__input=0.001 * (i + 1),
            pid__phi__kp=p.pid.phi.kp * 1.1,
            sensors__gyro_bias_theta=-0.005 * i,
        )
        for i, (p, _) in enumerate(FLIGHTS)
    ]
    mj.simulate_batch(_stack(other), _keys([11, 12, 13, 14]), flight_config)
    after_second = mj.simulate_batch._cache_size()
    return _as_dict(first), (before, after_first, after_second)


def test_a_batch_of_different_flights_is_one_compile(batch4):
    _, (before, after_first, after_second) = batch4
    assert after_first - before <= 1  # 0 if an earlier test compiled this shape already
    assert after_first >= 1
    assert after_second == after_first


def test_batched_flights_match_single_flights(batch4, fly):
    """Each flight of the batch against the same flight run alone (``simulate_jit``).

    Not bitwise: XLA vectorises the batched program across flights and float32 round-off then
    differs at the last bit, which the closed loop amplifies. Measured over 15 s: RMS, max and
    effort metrics agree to 1e-4 relative, final errors and oscillation indices to 3.3e-5
    absolute (m, rad), against flight-to-flight differences of 1e-2 relative and more.
    ``t_limit_*`` (a distance over a trend) is compared as its inverse, the trend, to 1e-4 /s
    absolute: where the trend is nearly zero it is thousands of seconds and its round-off
    relative error large (rule changed after it failed with the loop-shaped PID: t_limit_theta
    8346 s batched against 8196 s alone; the classifier only asks whether it is below 10 s).
    """
    batch, _ = batch4
    for i, (p, seed) in enumerate(FLIGHTS):
        single, _ = fly(p, seed)
        for name in batch:
            a, b = batch[name][i], single[name]
            if a.dtype == bool:
                assert a == b, name
            elif name.startswith("t_limit_"):
                np.testing.assert_allclose(1.0 / a, 1.0 / b, rtol=0, atol=1e-4, err_msg=name)
            else:
                np.testing.assert_allclose(a, b, rtol=1e-3, atol=1e-4, equal_nan=True, err_msg=name)
    # and the flights are distinguishable at that tolerance
    assert abs(batch["rms_phi"][0] - batch["rms_phi"][1]) > 1e-3 * batch["rms_phi"][0]


def test_same_seed_same_numbers_whatever_the_batch_position_or_size(batch4, flight_config):
    """Bitwise: a flight's metrics do not depend on where it sits in a batch, nor on the batch
    size (the sensor noise of tick k comes from fold_in(flight key, k))."""
    batch, _ = batch4
    perm = [2, 0, 3, 1]
    shuffled = mj.simulate_batch(
        _stack([FLIGHTS[i][0] for i in perm]), _keys([FLIGHTS[i][1] for i in perm]), flight_config
    )
    for j, i in enumerate(perm):
        for name, v in _as_dict(shuffled, j).items():
            np.testing.assert_array_equal(v, batch[name][i], err_msg=name)
    pair = mj.simulate_batch(
        _stack([FLIGHTS[i][0] for i in (1, 3)]),
        _keys([FLIGHTS[i][1] for i in (1, 3)]),
        flight_config,
    )
    for j, i in enumerate((1, 3)):
        for name, v in _as_dict(pair, j).items():
            np.testing.assert_array_equal(v, batch[name][i], err_msg=name)


def test_the_engines_xla_options_change_no_bit(batch4, flight_config):
    """The engine's kernels compile with ``engine.parallel.compiler_options()`` (XLA's copy
    insertion with region analysis: fewer buffer copies in the tick's loop). The same four 15 s
    flights compiled with them equal the plain compile's, bit for bit."""
    from mfsmc_jax.engine import parallel

    batch, _ = batch4
    options = parallel.compiler_options()
    assert options == parallel.CPU_COMPILER_OPTIONS  # the suite runs on CPU
    with_options = jax.jit(
        mj.simulate_batch.__wrapped__, static_argnames=("config",), compiler_options=options
    )
    params, keys = _stack([p for p, _ in FLIGHTS]), _keys([s for _, s in FLIGHTS])
    for name, v in _as_dict(with_options(params, keys, flight_config)).items():
        np.testing.assert_array_equal(v, batch[name], err_msg=name)


def test_ideal_hover_stays_on_the_reference(fly):
    """No noise, no bias, no delay, started in trim: nothing moves, true or estimated (measured:
    exactly zero in float32; asserted below 1e-6)."""
    p = _hover(
        sensors__noise_scale=0.0,
        sensors__gyro_bias_phi=0.0,
        sensors__gyro_bias_theta=0.0,
        sensors__gyro_bias_psi=0.0,
        delay__input=0.0,
    )
    m, c = fly(p, 0)
    for name in (
        "x",
        "y",
        "phi",
        "theta",
        "psi",
        "xd",
        "yd",
        "zd",
        "phid",
        "thetad",
        "psid",
        "phi_est",
        "theta_est",
        "psi_est",
        "zd_est",
        "zdd_est",
        "phidd_est",
    ):
        assert np.max(np.abs(c[name])) < 1e-6, name
    assert np.max(np.abs(c["z"] - 1.0)) < 1e-6
    assert np.max(np.abs(c["z_est"] - 1.0)) < 1e-6
    assert not m["diverged"] and m["max_z"] < 1e-6 and m["max_phi"] < 1e-6


def _window_means(c, names, t0=5.0):
    w = c["t"] >= t0
    return {n: float(np.mean(c[n][w])) for n in names}


ANGLES = ("phi", "theta", "psi")


def test_pid_gyro_bias_leaves_the_true_angles_at_minus_tau_b(fly):
    """Paper 4.3 (Fig. 1): PID drives the ESTIMATED angles to zero, so with a constant gyro bias
    b the TRUE angles settle at -tau b = -0.01 rad. Default noise, bias, 3 ms delay, hover.

    Mean over t in [5, 15] s (one period of the roll/pitch ringing, module docstring). Measured
    for seeds 0-3: roll and pitch -0.0091 to -0.0093 (the ringing biases a one-period mean by
    about 9%), yaw -0.0098 to -0.0101; estimates within 4.3e-4 of zero. Asserted: roll, pitch
    within 15% and yaw within 5% of -tau b; estimates within 0.1 tau b of zero.
    """
    m, c = fly(_hover(), 1)
    means = _window_means(c, ANGLES + tuple(a + "_est" for a in ANGLES))
    print(means)
    for a, rel in (("phi", 0.15), ("theta", 0.15), ("psi", 0.05)):
        assert means[a] == pytest.approx(-TAU_B, rel=rel), a
        assert abs(means[a + "_est"]) < 0.1 * TAU_B, a
    assert not m["diverged"]


def test_per_axis_biases_give_per_axis_offsets(fly):
    """Biases (0.02, -0.01, 0.005) rad/s -> true angles at (-0.02, +0.01, -0.005) rad."""
    bias = {"phi": 0.02, "theta": -0.01, "psi": 0.005}
    p = _hover(**{f"sensors__gyro_bias_{a}": b for a, b in bias.items()})
    _, c = fly(p, 2)
    means = _window_means(c, ANGLES + tuple(a + "_est" for a in ANGLES))
    print(means)
    for a, rel in (("phi", 0.15), ("theta", 0.15), ("psi", 0.05)):
        assert means[a] == pytest.approx(-1.0 * bias[a], rel=rel), a
        assert abs(means[a + "_est"]) < 0.2 * abs(bias[a]), a


def _linearised_roll_loop() -> np.ndarray:
    """Eigenvalues of the continuous roll loop at hover, from docs/model.md §1-5.

    States: phi, p, U (moment, lag tau_a), v (lateral velocity), e (complementary-filter
    estimate), I (PID integral), D (filtered derivative of e). Linearised: v' = g phi - (k_t/m) v;
    the accelerometer angle is (k_t / (m g)) v; e' = p + b + (acc angle - e) / tau_cf;
    Uc = -kp e + I - kd D, I' = -ki e, D' = (e' - D) / tau_d. Delay and sampling are neglected.
    """
    p = POLE_PLACEMENT
    q, g = p.plant, p.pid.phi
    m, ix, kt, grav = q.mass, q.Ix, q.kt, q.g
    ta, tcf, td = p.actuator.tau, p.estimator.cf_tau, g.tau_d
    phi, rate, u, v, e, integ, d = range(7)
    A = np.zeros((7, 7))
    A[phi, rate] = 1.0
    A[rate, u] = 1.0 / ix
    A[v, phi], A[v, v] = grav, -kt / m
    A[e, rate], A[e, v], A[e, e] = 1.0, kt / (m * grav) / tcf, -1.0 / tcf
    A[integ, e] = -g.ki
    A[d, :] = A[e, :] / td
    A[d, d] -= 1.0 / td
    A[u, e], A[u, integ], A[u, d], A[u, u] = -g.kp / ta, 1.0 / ta, -g.kd / ta, -1.0 / ta
    return np.linalg.eigvals(A)


def test_roll_ringing_is_the_predicted_slow_mode(fly):
    """Noise-free hover with the default bias and the pole-placement PID: roll crosses -tau b every half period of the
    linearised loop's slowest mode (10.75 s), and decays about as slowly (model: amplitude
    x 0.88 per half period; measured 5.27 s and 5.38 s half periods, amplitude ratio 0.92)."""
    ev = _linearised_roll_loop()
    slow = ev[np.argmax(ev.real)]
    period = 2 * np.pi / abs(slow.imag)
    assert 10.0 < period < 11.5 and -1.0 / slow.real > 20.0  # the model's own verdict
    _, c = fly(_hover(sensors__noise_scale=0.0)._replace(pid=POLE_PLACEMENT.pid), 0)
    t, x = c["t"], c["phi"] + TAU_B
    i = np.nonzero(np.sign(x[1:]) != np.sign(x[:-1]))[0]
    crossings = t[i] - x[i] * (t[i + 1] - t[i]) / (x[i + 1] - x[i])
    assert len(crossings) == 3  # in 15 s
    np.testing.assert_allclose(np.diff(crossings), period / 2, rtol=0.05)
    # one extremum per half period; the second is smaller by about exp(real part * period / 2)
    a1 = np.max(np.abs(x[(t > crossings[0]) & (t < crossings[1])]))
    a2 = np.max(np.abs(x[(t > crossings[1]) & (t < crossings[2])]))
    assert a2 / a1 == pytest.approx(np.exp(slow.real * period / 2), abs=0.08)


def test_divergence_is_data_not_an_exception(flight_config, batch4):
    """A batch with two healthy flights, one with absurd roll gains (kp x 1000, no D) and one whose
    state turns non-finite (a 1e19 rad/s initial roll rate, rate limit lifted): the bad ones are
    flagged with a finite t_fail and finite metrics, the healthy ones are bitwise what they are
    in a batch without the bad ones."""
    healthy = [FLIGHTS[0], FLIGHTS[1]]
    pid = BASE.pid
    absurd = BASE._replace(pid=pid._replace(phi=pid.phi._replace(kp=pid.phi.kp * 1e3, kd=0.0)))
    blow_up = _set(BASE, initial__phid=1e19, metrics__rate_limit=1e38)
    flights = [healthy[0], (absurd, 21), healthy[1], (blow_up, 22)]
    got = _as_dict(
        mj.simulate_batch(_stack([p for p, _ in flights]), _keys([s for _, s in flights]), flight_config)
    )
    np.testing.assert_array_equal(got["diverged"], [False, True, False, True])
    assert np.isinf(got["t_fail"][0]) and np.isinf(got["t_fail"][2])
    assert 0.0 < got["t_fail"][1] < flight_config.duration  # tilts past the limit after a while
    assert 0.0 <= got["t_fail"][3] <= 0.01  # non-finite after the first period
    for name in CORE_METRICS:
        if name != "t_fail":
            assert np.all(np.isfinite(got[name])), name
    reference, _ = batch4
    for name in got:
        for i, j in ((0, 0), (2, 1)):
            np.testing.assert_array_equal(got[name][i], reference[name][j], err_msg=name)


def test_diverging_single_flight(fly):
    """A huge initial tilt rate flips the vehicle: diverged, finite t_fail, finite metrics."""
    m, c = fly(_set(BASE, initial__phi=1.0, initial__phid=8.0), 0)
    assert m["diverged"] and np.isfinite(m["t_fail"]) and m["t_fail"] < 0.5
    for name in CORE_METRICS:
        if name != "t_fail":
            assert np.isfinite(m[name]), name
    # frozen from the divergence on: the recorded state no longer changes
    after = c["t"] > m["t_fail"] + 0.01
    assert np.ptp(c["phi"][after]) == 0.0


@pytest.mark.parametrize(
    "rate, duration", [(400.0, 10.0), (400.0, 2.0075), (75.0, 3.0), (400.0, 0.0175), (5.0, 2.0)]
)
def test_block_len_divides_the_flight_and_holds_no_two_growth_windows(rate, duration):
    """simulate's blocks: equal (a divisor of n_ticks), at most MAX_BLOCK ticks and at most
    MIN_GROWTH_WINDOW seconds long, and the longest such (one tick where a tick is longer)."""
    from mfsmc_jax.flight.closed_loop import MAX_BLOCK, block_len
    from mfsmc_jax.params import MIN_GROWTH_WINDOW

    cfg = mj.SimConfig(control_rate=rate, duration=duration)
    b, n = block_len(cfg), cfg.n_ticks
    ok = [c for c in range(1, MAX_BLOCK + 1) if n % c == 0 and c / rate <= MIN_GROWTH_WINDOW + 1e-12]
    assert b == max(ok or [1])
