"""The JAX flight against the independent NumPy float64 loop (tests/reference_numpy.py).

Both run the default PID flight (noise, gyro bias, delay) fed the same standard normals. Two
comparisons:

* JAX in float32 (how it is used) against NumPy float64, with tolerances set from the measured
  float32 round-off (see ``TOL_F32``);
* JAX in float64 (``jax.enable_x64``) against NumPy, which must agree to round-off (1e-9 of the
  signal range; measured 1e-12 to 3e-12). This one is the sharp test: any modelling difference,
  even a 0.1 ms change of the delay, is orders of magnitude above its tolerance.
"""

from __future__ import annotations

import jax
import numpy as np
import pytest
import reference_numpy
from jax_noise import noise_for
from reference_numpy import METRIC_NAMES, simulate_numpy

import mfsmc_jax as mj
from mfsmc_jax.flight import noise
from mfsmc_jax.flight.closed_loop import block_len
from mfsmc_jax.flight.metrics import FlightMetrics

CONFIG = mj.SimConfig(duration=3.0)  # 1200 ticks at 400 Hz
PERIOD = CONFIG.dt
# (PRNG seed, input delay [s]): 3 ms = 1.2 periods (the paper's), 7.1 ms = 2.84 periods, none.
CASES = ((0, 0.003), (1, 0.0071), (2, 0.0))

# Tolerance on max |jax - numpy| over the flight, as a fraction of the signal's range (peak to
# peak) in the JAX trace. Measured with float32 JAX over 8 keys x 4 delays (0, 2.5, 3, 7.1 ms),
# 3 s flights: z, psi, U1, U4 up to 4.4e-4; phi, theta, U2, U3 up to 3.6e-3. The roll/pitch
# channels are 10x worse because the moments are differences of four rotor thrusts of about 1.05 N
# held in float32 (ulp 1.2e-7 N): the rounding of the rotor states alone, applied to the float64
# loop, reproduces the 4e-5 rad attitude error (absolute, after 3 s). Tolerances: 2.5-3x the
# worst measured value.
TOL_F32 = {
    "z": 1e-3,
    "psi": 1e-3,
    "U1": 1e-3,
    "U4": 1e-3,
    "phi": 1e-2,
    "theta": 1e-2,
    "U2": 1e-2,
    "U3": 1e-2,
}
SIGNALS = tuple(TOL_F32)
# Metrics, relative: measured up to 2.7e-3 (rms_theta, rms_est_theta; max/final theta 2.3e-3;
# osc_phi 2.4e-3), the z, psi and U metrics below 5e-4.
METRIC_RTOL_F32 = 1e-2
METRIC_ATOL_F32 = 1e-6  # osc_* only [m/s, rad/s]: an oscillation of amplitude A, f Hz scores 4 A f
TOL_F64 = 1e-9  # float64 against float64: measured 3e-12 of the range


def _params(delay):
    p = mj.default_params()
    return p._replace(delay=p.delay._replace(input=delay))


def _jax_flight(seed: int, delay: float):
    res = mj.simulate_jit(_params(delay), jax.random.key(seed), CONFIG, trace_every=1)
    cols = {k: np.asarray(v, np.float64) for k, v in mj.trace_columns(res.trace).items()}
    mets = {f: np.asarray(getattr(res.metrics, f), np.float64) for f in FlightMetrics._fields}
    return cols, mets


def _worst(jax_cols, np_trace, b: int, tol: dict) -> dict:
    """max |jax - numpy| / (tol * range) per signal of flight b: <= 1 passes."""
    out = {}
    for name, t in tol.items():
        a = jax_cols[name]
        out[name] = np.max(np.abs(a - np_trace[name][:, b])) / (t * np.ptp(a))
    return out


@pytest.fixture(scope="module")
def f32():
    """The CASES in float32 JAX, and in ONE NumPy batch (per-flight delays as a (3,) leaf)."""
    jax_runs = [_jax_flight(s, d) for s, d in CASES]
    keys = jax.numpy.stack([jax.random.key(s) for s, _ in CASES])
    noise = noise_for(keys, CONFIG.n_ticks)
    ref = simulate_numpy(_params(np.array([d for _, d in CASES])), noise, CONFIG, trace=True)
    return jax_runs, ref, noise


# Changes the float64 comparison must catch: 0.1 ms more delay, 1% more pitch gyro bias.
CHANGES_F64 = (("delay.input", 1e-4), ("sensors.gyro_bias_theta", 1e-4))


def _stressed(p):
    """Roll PID gains x300 (rotors clipped most of the time) and a 0.1 m altitude-error bound
    (crossed during the climb): exercises saturation, divergence and the freeze; and the PID's
    derivative from the gyro (roll) and half from it (pitch), the paths the default leaves out."""
    phi = p.pid.phi._replace(kp=300 * p.pid.phi.kp, kd=300 * p.pid.phi.kd, measured_rate=1.0)
    theta = p.pid.theta._replace(measured_rate=0.5)
    return p._replace(pid=p.pid._replace(phi=phi, theta=theta), metrics=p.metrics._replace(z_error_limit=0.1))


@pytest.fixture(scope="module")
def f64():
    """Case (1, 7.1 ms) with JAX in float64 (its own normals, in float64), as is and stressed;
    in NumPy as one batch of Params: the flight, the CHANGES_F64 one at a time, the stressed."""
    seed, delay = CASES[1]
    p = _params(delay)
    with jax.enable_x64(True):
        cols, mets = _jax_flight(seed, delay)
        stressed = mj.simulate_jit(_stressed(p), jax.random.key(seed), CONFIG, trace_every=1)
        noise = noise_for(jax.random.key(seed), CONFIG.n_ticks)
    assert noise.dtype == np.float64 and cols["z"].dtype == np.float64
    s_cols = {k: np.asarray(v) for k, v in mj.trace_columns(stressed.trace).items()}
    s_mets = {f: np.asarray(getattr(stressed.metrics, f)) for f in FlightMetrics._fields}
    batch = [p] + [mj.replace_path(p, a, mj.get_path(p, a) + c) for a, c in CHANGES_F64]
    batch.append(_stressed(p))
    ref = simulate_numpy(batch, np.repeat(noise, len(batch), axis=2), CONFIG, trace=True)
    return {"flight": (cols, mets), "stressed": (s_cols, s_mets)}, ref


def test_metric_names_match_flight_metrics():
    assert METRIC_NAMES == FlightMetrics._fields


@pytest.mark.parametrize("duration", [3.0, 0.5, 0.0125, 0.3025, 1.0 / 400, 7 / 400])
def test_the_references_block_grid_is_the_closed_loops(duration):
    """Growth windows begin on the JAX loop's block grid, which the reference computes itself."""
    config = mj.SimConfig(duration=duration)
    assert reference_numpy.block_grid(config) == block_len(config)


def test_noise_for_is_the_flights_noise(f32):
    drawn = f32[2]
    assert drawn.shape == (CONFIG.n_ticks, 8, len(CASES))
    for b, (seed, _) in enumerate(CASES):
        for k in (0, 1, CONFIG.n_ticks - 1):
            expected = np.asarray(noise.tick_noise(jax.random.key(seed), k))
            np.testing.assert_array_equal(drawn[k, :, b], expected)


@pytest.mark.parametrize("case", range(len(CASES)), ids=[f"seed{s}-delay{d}" for s, d in CASES])
def test_traces_agree_float32(f32, case):
    (jax_runs, ref, _), (seed, delay) = f32, CASES[case]
    worst = _worst(jax_runs[case][0], ref["trace"], case, TOL_F32)
    bad = {k: round(v, 2) for k, v in worst.items() if v > 1.0}
    assert not bad, f"seed {seed}, delay {delay}: error / tolerance {bad}"


@pytest.mark.parametrize("case", range(len(CASES)), ids=[f"seed{s}-delay{d}" for s, d in CASES])
def test_metrics_agree_float32(f32, case):
    (jax_runs, ref, _), (seed, delay) = f32, CASES[case]
    mets = jax_runs[case][1]
    for name in METRIC_NAMES:
        # osc_* of a monotone settle is a round-off-sized difference of two path lengths (0 in
        # float64, ~1e-8 rad/s in float32), hence the absolute floor; NaN (no boundary layer
        # in a PID) must match NaN.
        atol = METRIC_ATOL_F32 if name.startswith("osc_") else 0.0
        np.testing.assert_allclose(
            mets[name],
            ref[name][case],
            rtol=METRIC_RTOL_F32,
            atol=atol,
            err_msg=f"{name}, seed {seed}, delay {delay}",
        )
    assert mets["sat_frac"] == 0.0 and not mets["diverged"] and np.isinf(mets["t_fail"])


def test_float32_comparison_has_teeth(f32):
    """One period more delay in the NumPy flights: z, psi, U1 and U4 then miss the tolerance
    (measured with the loop-shaped default PID: 1.5x, 5.1x, 3.4x, 2.9x, against <= 0.07x with
    the same delay; with the first release's pole-placement PID z missed by > 2x)."""
    jax_runs, _, noise = f32
    later = np.array([d for _, d in CASES]) + PERIOD
    ref = simulate_numpy(_params(later), noise, CONFIG, trace=True)
    for case, (seed, delay) in enumerate(CASES):
        worst = _worst(jax_runs[case][0], ref["trace"], case, TOL_F32)
        assert min(worst["z"], worst["psi"], worst["U1"], worst["U4"]) > 1.2, (seed, delay, worst)


@pytest.mark.parametrize("which, b", [("flight", 0), ("stressed", 1 + len(CHANGES_F64))])
def test_float64_jax_agrees_to_roundoff(f64, which, b):
    runs, ref = f64
    cols, mets = runs[which]
    tol = dict.fromkeys(
        SIGNALS
        + ("x", "y", "z_est", "zd_est", "zdd_est", "phi_est", "phidd_est", "theta_est", "psi_est", "T1"),
        TOL_F64,
    )
    worst = _worst(cols, ref["trace"], b, tol)
    assert max(worst.values()) <= 1.0, worst
    for name in METRIC_NAMES:  # measured: 1e-13 relative; osc_theta is 1e-18 against 0
        np.testing.assert_allclose(mets[name], ref[name][b], rtol=1e-9, atol=1e-13, err_msg=name)
    if which == "stressed":  # it did what it is there for (measured: 1.1675 s, 0.87)
        assert mets["diverged"] and 1.0 < mets["t_fail"] < 3.0 and mets["sat_frac"] > 0.1


@pytest.mark.parametrize("i", range(len(CHANGES_F64)), ids=[c[0] for c in CHANGES_F64])
def test_float64_comparison_has_teeth(f64, i):
    """Each of CHANGES_F64 puts the trace far (>1e3x) beyond the float64 tolerance."""
    cols, _ = f64[0]["flight"]
    worst = _worst(cols, f64[1]["trace"], 1 + i, dict.fromkeys(SIGNALS, TOL_F64))
    assert max(worst.values()) > 1e3, (CHANGES_F64[i], worst)


@pytest.mark.parametrize("z_limit", [0.05, 0.07])
def test_a_diverged_flights_last_window_is_the_one_it_diverged_in(z_limit):
    """The stressed flight with 0.5 s growth windows and a tighter altitude bound diverges over
    half a window into a window that is not the flight's last (measured: t_fail 0.81 s and
    0.94 s): that window is its last one (metrics' docstring: the final, possibly partial, window
    counts with half a window of ticks), so the tail metrics agree with the NumPy reference to
    round-off, like the flights above. Until issue 11's second round the JAX window was emptied
    at the next window boundary after divergence, and tail_std, t_limit and tail_frac came from
    the window before it (this test failed for both bounds)."""
    seed, delay = CASES[1]
    p = _stressed(_params(delay))
    p = p._replace(metrics=p.metrics._replace(z_error_limit=z_limit, growth_window=0.5))
    with jax.enable_x64(True):
        res = mj.simulate_jit(p, jax.random.key(seed), CONFIG, trace_every=1)
        drawn = noise_for(jax.random.key(seed), CONFIG.n_ticks)
    ref = simulate_numpy(p, drawn, CONFIG)
    t_fail = float(res.metrics.t_fail)
    assert 0.25 <= t_fail % 0.5 and t_fail < CONFIG.duration - 0.5  # the case it is there for
    for name in METRIC_NAMES:
        got = np.asarray(getattr(res.metrics, name), np.float64)
        np.testing.assert_allclose(got, ref[name][0], rtol=1e-9, atol=1e-13, err_msg=name)


def test_windows_of_part_blocks_open_on_the_block_grid():
    """Growth windows of 0.3025 s (121 ticks, not a whole number of 8-tick blocks) begin at the
    first tick of a block, in JAX (metrics.open_window) as in the NumPy reference: the metrics
    agree to round-off. Teeth: the reference's windows by tick time (a grid of 1) give other
    tail metrics."""
    seed, delay = CASES[1]
    p = _params(delay)
    p = p._replace(metrics=p.metrics._replace(growth_window=0.3025, growth_min_windows=3.0))
    with jax.enable_x64(True):
        res = mj.simulate_jit(p, jax.random.key(seed), CONFIG, trace_every=1)
        drawn = noise_for(jax.random.key(seed), CONFIG.n_ticks)
    ref = simulate_numpy(p, drawn, CONFIG, trace=True)
    for name in METRIC_NAMES:
        got = np.asarray(getattr(res.metrics, name), np.float64)
        np.testing.assert_allclose(got, ref[name][0], rtol=1e-9, atol=1e-13, err_msg=name)
    assert float(res.metrics.tail_std_phi) > 0.0  # windows closed (the reference moves: no fit in 3 s)
    tr = ref["trace"]
    errors = np.stack([tr[d] - tr[f"{d}_ref"] for d in ("z", "phi", "theta", "psi")], axis=1)
    alive = np.ones((CONFIG.n_ticks, 1), bool)
    moving = np.zeros((CONFIG.n_ticks, 4, 1), bool)
    by_grid = {
        g: reference_numpy._growth(errors, alive, moving, CONFIG.dt, p.metrics, CONFIG.duration, g)
        for g in (8, 1)
    }
    assert by_grid[8]["tail_std_phi"][0] == pytest.approx(
        ref["tail_std_phi"][0], rel=1e-12
    )  # the same errors
    assert abs(by_grid[1]["tail_std_phi"][0] / ref["tail_std_phi"][0] - 1.0) > 1e-6
