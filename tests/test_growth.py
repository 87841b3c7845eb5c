"""The envelope growth estimate of mfsmc_jax.flight.metrics and the growth-aware classes of
mfsmc_jax.analysis.stability, on signals whose growth rate is known analytically, and on closed-loop
flights against the independent python-control model of the roll loop."""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd
import pytest
from reference_numpy import _growth

from mfsmc_jax.analysis import stability
from mfsmc_jax.flight import metrics
from mfsmc_jax.params import MetricParams

DT = 1.0 / 400.0


@functools.cache
def _estimator(duration: float):
    """A jitted ``(sigma, freq, offset, amp, phase, moving_until) -> (growth, tail_std, t_limit)``
    of the metrics' growth accumulators fed ``e = offset + amp e^{sigma t} cos(2 pi f t + phase)``
    (``freq = 0``: the real mode ``offset + amp e^{sigma t}``) on all four DOFs."""
    mp = MetricParams()
    n = int(round(duration / DT))

    def run(sigma, freq, offset, amp, phase, moving_until):
        def body(acc, k):
            t = k * DT
            e = offset + amp * jnp.exp(sigma * t) * jnp.cos(2 * jnp.pi * freq * t + phase)
            z = jnp.zeros(())
            errs = (e,) * 4
            moving = (t < moving_until,) * 4
            sig = metrics.TickSignals(
                t, errs, errs, (z,) * 4, (z,) * 4, jnp.zeros((), bool), (z,) * 4, (z,) * 4, moving
            )
            acc = metrics.open_window(acc, t, mp, duration, DT)
            return metrics.update(acc, sig, jnp.zeros((), bool), mp, duration), None

        acc, _ = jax.lax.scan(body, metrics.init((jnp.zeros(()),) * 4), jnp.arange(n))
        g, se, tail, t_lim, _ = metrics.growth_results(acc.growth, mp, DT, duration, acc.diverged)
        return g[0], tail[0], t_lim[0], se[0]

    return jax.jit(run)


def growth_of(sigma, freq=0.68, offset=0.0, amp=0.01, phase=0.3, moving_until=-1.0, duration=30.0):
    """``(growth, tail_std, t_limit)`` of the first DOF (:func:`_estimator`)."""
    out = _estimator(duration)(sigma, freq, offset, amp, phase, moving_until)
    return tuple(float(v) for v in out[:3])


def growth_and_se(sigma, freq, phase, duration):
    g, _, _, se = _estimator(duration)(sigma, freq, 0.0, 0.01, phase, -1.0)
    return float(g), float(se)


@pytest.mark.parametrize("sigma", [-0.3, -0.05, 0.07, 0.2, 0.5])
@pytest.mark.parametrize("phase", [0.0, 1.3])
def test_growth_of_a_known_oscillating_mode_within_20_percent(sigma, phase):
    """e = A e^{sigma t} cos(2 pi 0.68 t + p), the roll mode's frequency at its delay margin."""
    g, _, _ = growth_of(sigma, phase=phase)
    assert g == pytest.approx(sigma, rel=0.2)


@pytest.mark.parametrize("sigma", [-0.3, 0.07, 0.3])
def test_growth_of_a_known_real_mode_on_an_offset(sigma):
    g, _, _ = growth_of(sigma, freq=0.0, offset=0.3)
    assert g == pytest.approx(sigma, rel=0.05)


def test_sustained_oscillation_and_settling_onto_an_offset_do_not_grow():
    g0, tail, _ = growth_of(0.0, amp=0.05)
    assert abs(g0) < 0.02 and tail > 0.01  # above the floor, yet not growing
    # c (1 - e^{-t/2}): the level rises toward an offset, the spread inside a window decays
    g, _, _ = growth_of(-0.5, freq=0.0, offset=0.06, amp=-0.06)
    assert g < -0.4


def test_windows_with_a_moving_reference_are_left_out():
    """Only quiet windows count; with fewer than growth_min_windows the estimate is NaN."""
    all_quiet, _, _ = growth_of(0.1)
    late, _, _ = growth_of(0.1, moving_until=20.0)  # 10 quiet windows of the 15 in the span
    assert late == pytest.approx(all_quiet, rel=0.1)
    short, _, _ = growth_of(0.1, moving_until=25.0)  # 5 quiet windows
    assert math.isnan(short)


@pytest.mark.parametrize("duration", [20.5, 20.75])
def test_growth_at_durations_that_are_not_whole_windows(duration):
    """The fit takes whole windows only, so a flight's partial last window does not bias it.

    Tolerances fixed before measuring: the real mode ``0.3 + 0.01 e^{0.1 t}``, whose whole
    windows give the slope exactly, within 1 % (with the partial window at its nominal centre it
    read 0.061 at 20.5 s and 0.084 at 20.75 s); the 0.68 Hz mode within the 20 % of
    :func:`test_growth_of_a_known_oscillating_mode_within_20_percent`; and the NumPy reference's
    direct computation of the same definition to 1e-3.
    """
    g, _, _ = growth_of(0.1, freq=0.0, offset=0.3, duration=duration)
    assert g == pytest.approx(0.1, rel=0.01)
    for phase in (0.0, 1.3):
        g, _, _ = growth_of(0.1, phase=phase, duration=duration)
        assert g == pytest.approx(0.1, rel=0.2), phase
        t = np.arange(int(round(duration / DT))) * DT
        e = 0.01 * np.exp(0.1 * t) * np.cos(2 * np.pi * 0.68 * t + phase)
        errors = np.repeat(e[:, None, None], 4, axis=1)
        ref = _growth(
            errors, np.ones((len(t), 1), bool), np.zeros_like(errors, bool), DT, MetricParams(), duration, 1
        )
        assert g == pytest.approx(ref["growth_z"][0], rel=1e-3), phase


@pytest.mark.slow
@pytest.mark.parametrize("sigma", [-0.1, 0.1])
def test_slow_mode_over_three_periods(sigma):
    """A 0.1 Hz mode (the PID's own ringing) over a 30 s fit span (60 s flight, 3 periods):
    within the 20 % of the 0.68 Hz test at four phases (measured: within 16 % for |sigma| 0.05
    to 0.1; over one period, a 10 s span, sigma = +-0.05 read -+0.022, module docstring of
    mfsmc_jax.flight.metrics)."""
    for phase in (0.0, 0.8, 1.6, 2.4):
        g, _, _ = growth_of(sigma, freq=0.1, phase=phase, duration=60.0)
        assert g == pytest.approx(sigma, rel=0.2), phase


@pytest.mark.parametrize("sigma", [-0.05, 0.05])
def test_slow_mode_over_one_period_reports_its_uncertainty(sigma):
    """A 0.1 Hz mode over a 10 s fit span (20 s flight, one period) cannot be resolved (a slope of
    the wrong sign is possible, module docstring of mfsmc_jax.flight.metrics): its standard error
    says so, above half the 0.05 /s growth threshold at every phase; a 0.68 Hz mode over the same
    span is within 20 % with a standard error under 0.025 /s; a 2 Hz one under 0.005 /s (bounds
    fixed before the runs)."""
    for phase in (0.0, 0.8, 1.6, 2.4):
        _, se = growth_and_se(sigma, 0.1, phase, 20.0)
        assert se > 0.025, (phase, se)
        g, se = growth_and_se(sigma, 0.68, phase, 20.0)
        assert g == pytest.approx(sigma, abs=0.2 * abs(sigma)) and se < 0.025, (phase, g, se)
        g, se = growth_and_se(sigma, 2.0, phase, 20.0)
        assert g == pytest.approx(sigma, abs=0.2 * abs(sigma)) and se < 0.005, (phase, g, se)


def test_growth_se_matches_the_least_squares_standard_error():
    """The accumulators' standard error equals the textbook one of ``numpy.polyfit(cov=True)``
    (the NumPy reference's) on a mode whose log spread is not a straight line (a 0.2 Hz mode
    over a 30 s span)."""
    g, se = growth_and_se(0.05, 0.2, 0.4, 60.0)
    duration, W = 60.0, 1.0
    t = np.arange(int(round(duration / DT))) * DT
    e = 0.01 * np.exp(0.05 * t) * np.cos(2 * np.pi * 0.2 * t + 0.4)
    j = np.floor((t + 0.5 * DT) / W).astype(int)
    fit = np.arange(30, 60)
    y = np.log([e[j == k].std() for k in fit])
    tc = (fit + 0.5) * W - 30.0
    (b, _), cov = np.polyfit(tc, y, 1, cov="unscaled")
    resid = y - np.polyval(np.polyfit(tc, y, 1), tc)
    want = math.sqrt(cov[0, 0] * (resid @ resid) / (len(tc) - 2))
    assert se == pytest.approx(want, rel=1e-3) and g == pytest.approx(b, rel=1e-3)


def test_t_limit_of_a_drift():
    """A drift of 0.2 m/s in z sitting at 4 m: about (5 - 4.x) / 0.2 s to the 5 m limit."""
    _, _, t_lim = growth_of(0.0, freq=0.0, offset=0.0, amp=0.0)
    assert math.isinf(t_lim)
    mp = MetricParams()
    n = int(round(20.0 / DT))

    @jax.jit
    def run():
        def body(acc, k):
            t = k * DT
            e = 0.2 * t  # 4 m at 20 s
            z = jnp.zeros(())
            sig = metrics.TickSignals(
                t,
                (e, z, z, z),
                (e, z, z, z),
                (z,) * 4,
                (z,) * 4,
                jnp.zeros((), bool),
                (z,) * 4,
                (z,) * 4,
                (jnp.zeros((), bool),) * 4,
            )
            acc = metrics.open_window(acc, t, mp, 20.0, DT)
            return metrics.update(acc, sig, jnp.zeros((), bool), mp, 20.0), None

        acc, _ = jax.lax.scan(body, metrics.init((jnp.zeros(()),) * 4), jnp.arange(n))
        return metrics.growth_results(acc.growth, mp, DT, 20.0, acc.diverged)

    _, _, _, t_limit, tail_frac = run()
    rms_last = 0.2 * 19.5  # RMS of the last window is about its midpoint value
    assert float(t_limit[0]) == pytest.approx((5.0 - rms_last) / 0.2, rel=0.05)
    assert float(tail_frac[0]) == pytest.approx(rms_last / 5.0, rel=0.01)
    assert math.isinf(float(t_limit[3])) and float(tail_frac[3]) == 0.0  # yaw has no limit


# --------------------------------------------------------------------------------------------
# Classes


def _row(**kw):
    base = {
        "diverged": False,
        **{f"osc_{d}": 0.0 for d in stability.DOFS},
        **{f"growth_{d}": 0.0 for d in stability.DOFS},
        **{f"growth_se_{d}": 0.0 for d in stability.DOFS},
        **{f"tail_std_{d}": 0.0 for d in stability.DOFS},
        **{f"t_limit_{d}": math.inf for d in stability.DOFS},
        **{f"tail_frac_{d}": 0.0 for d in stability.DOFS},
    }
    base.update(kw)
    return base


def test_classes_and_causes_in_order_of_precedence():
    c = stability.Classify()
    rows = pd.DataFrame(
        [
            _row(),
            _row(diverged=True, growth_phi=1.0, tail_std_phi=1.0),
            _row(growth_phi=0.2, tail_std_phi=0.05, osc_phi=1.0),
            _row(growth_phi=0.2, tail_std_phi=0.001),  # below the noise floor
            _row(growth_z=0.04, tail_std_z=1.0),  # below the rate threshold
            _row(t_limit_z=2.0),
            _row(osc_theta=0.2),
            _row(growth_psi=math.nan, tail_std_psi=0.5),
            _row(tail_frac_z=0.9, osc_z=5.0),  # ends near the 5 m limit, wildly: not merely marginal
        ]
    )
    status, cause = stability.classify_causes(rows, c)
    assert list(status) == [
        "stable",
        "unstable",
        "unstable",
        "stable",
        "stable",
        "unstable",
        "marginal",
        "stable",
        "unstable",
    ]
    assert list(cause) == [
        "",
        "diverged",
        "growing phi",
        "",
        "",
        "drifting z",
        "oscillating theta",
        "",
        "drifting z",
    ]


def test_growth_within_two_standard_errors_of_the_threshold_is_unresolved():
    """growing needs growth - 2 se > growth_rate; short of that (but above the rate and the floor)
    the flight is marginal, 'growth unresolved', unless a drift makes it unstable; a table without
    growth_se columns classes as before (se = 0)."""
    rows = pd.DataFrame(
        [
            _row(growth_phi=0.2, growth_se_phi=0.01, tail_std_phi=0.05),  # 0.18 > 0.05: growing
            _row(growth_phi=0.1, growth_se_phi=0.03, tail_std_phi=0.05),  # 0.04 < 0.05: unresolved
            _row(growth_phi=0.1, growth_se_phi=0.03, tail_std_phi=0.05, t_limit_phi=2.0),  # drifting
            _row(growth_phi=0.1, growth_se_phi=0.03, tail_std_phi=0.001),  # below the floor
        ]
    )
    status, cause = stability.classify_causes(rows)
    assert list(status) == ["unstable", "marginal", "unstable", "stable"]
    assert list(cause) == ["growing phi", "growth unresolved phi", "drifting phi", ""]
    legacy = rows.drop(columns=[f"growth_se_{d}" for d in stability.DOFS])
    assert list(stability.classify(legacy))[:2] == ["unstable", "unstable"]


def test_old_tables_without_growth_columns_still_classify():
    t = pd.DataFrame([{"diverged": False, "osc_z": 0.0, "osc_phi": 0.5, "osc_theta": 0.0, "osc_psi": 0.0}])
    assert stability.classify(t).iloc[0] == "marginal"


def test_surely_reads_the_interval_or_a_repeated_flight():
    """7/8 stable is surely stable (Wilson lower bound 0.53), 6/8 is not (0.41); two copies of one
    flight (a configuration without randomness) are as sure as their one flight."""
    s, u = "stable", "unstable"
    assert stability.group_stability([s] * 7 + [u]).surely("stable")
    assert not stability.group_stability([s] * 6 + [u] * 2).surely("stable")
    assert not stability.group_stability([s, s]).surely("stable")
    twins = pd.DataFrame({"rms_z": [0.1, 0.1], "rms_phi": [np.nan, np.nan]})
    assert stability.repeated_flights(twins) and not stability.repeated_flights(
        twins.assign(rms_z=[0.1, 0.2])
    )
    assert stability.group_stability([s, s], repeated=True).surely("stable")
    assert stability.group_stability([u, u], repeated=True).surely_not_stable()
    assert not stability.group_stability([s, u], repeated=True).surely_not_stable()


def test_the_group_rule_on_hand_made_status_lists():
    """stable when more than half are stable, else the class more than half have, else mixed."""
    s, m, u = "stable", "marginal", "unstable"
    assert stability.group_class([s] * 4 + [m] * 3 + [u] * 3) == "mixed"  # a plurality is not enough
    assert stability.group_class([s] * 6 + [u] * 4) == "stable"
    assert stability.group_class([s] * 3 + [u] * 7) == "unstable"
    assert stability.group_class([s] * 5 + [m] * 5) == "mixed"  # an even split is not stable
    assert stability.group_class([s, u]) == "mixed"
    assert stability.group_class([m] * 3 + [s] * 2) == "marginal"
    assert stability.group_class([]) == "n/a"


def test_wilson_interval_against_scipy():
    from scipy.stats import binomtest

    for k, n in ((0, 8), (3, 8), (7, 8), (8, 8), (1, 1), (40, 100), (255, 256)):
        ref = binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
        lo, hi = stability.wilson(k, n)
        assert lo == pytest.approx(ref.low, abs=1e-12) and hi == pytest.approx(ref.high, abs=1e-12)
    assert all(math.isnan(v) for v in stability.wilson(0, 0))


def test_group_stability_reads_the_interval():
    g = stability.group_stability(["stable"] * 7 + ["unstable"])  # 7/8: [0.53, 0.98]
    assert g.status == "stable" and g.surely("stable") and not g.surely_not_stable()
    g = stability.group_stability(["stable"] * 6 + ["unstable"] * 2)  # 6/8: [0.41, 0.93]
    assert g.status == "stable" and not g.surely("stable")
    g = stability.group_stability(["unstable"] * 6 + ["marginal"] * 2)  # 0/8 stable: hi 0.32
    assert g.status == "unstable" and g.surely_not_stable() and not g.surely("unstable")
    assert g.text() == "unstable (0/8 stable [0.00, 0.32])"


def test_plots_report_and_margin_use_the_one_rule():
    from mfsmc_jax import plotting as plots
    from mfsmc_jax import report

    t = pd.DataFrame({"a": [1.0, 1.0], "b": [0.0, 0.0], "status": ["stable", "unstable"]})
    assert plots.dominant_status(t, "a", "b").iloc[0, 0] == "mixed"
    assert report.group_class is stability.group_class
    assert report.wilson is stability.wilson
    # the margin search's stable side is the rule's "stable"
    for statuses in (
        ["stable", "unstable"],
        ["stable"] * 2 + ["marginal"],
        ["stable"] * 3 + ["unstable"] * 4,
    ):
        frac = stability.stable_fraction(statuses)
        assert bool(stability.on_stable_side(frac)) == (stability.group_class(statuses) == "stable")


def test_rms_population_names_its_flights():
    t = pd.DataFrame({"diverged": [False, True, False, True, False]})
    pop = stability.rms_population(t)
    assert pop.mask.tolist() == [True, False, True, False, True]
    assert pop.label == "RMS over 3 of 5 flights (not diverged; 2 diverged)"
    assert pop.diverged_fraction == pytest.approx(0.4)


# --------------------------------------------------------------------------------------------
# Closed loop


def test_growing_roll_mode_past_the_delay_margin_is_unstable(roll_reference):
    """mfsmc_state (lam = 1), noise-free hover, a 0.005 rad roll offset, 30 s: past the margin of
    the independent python-control model the roll envelope grows at about its dominant rate and
    the flight is classed unstable (growing phi) before it reaches any limit; inside the margin
    it is stable."""
    import mfsmc_jax as mj

    base = mj.default_params()
    p = base._replace(
        trajectory=mj.hover_trajectory(1.0),
        initial=base.initial._replace(phi=0.005),
        sensors=base.sensors._replace(noise_scale=0.0, gyro_bias_scale=0.0),
    )
    cfg = mj.SimConfig(controller="mfsmc_state", duration=30.0, max_delay=0.25)
    delays = np.array([0.17, 0.215], np.float32)
    batch = jax.tree.map(lambda x: np.full((len(delays),), x, np.float32), p)
    batch = batch._replace(delay=batch.delay._replace(input=delays))
    keys = jax.vmap(jax.random.key)(jnp.arange(len(delays)))
    m = mj.simulate_batch(batch, keys, cfg)
    table = pd.DataFrame({f: np.asarray(getattr(m, f), float) for f in m._fields})
    status, cause = stability.classify_causes(table)
    assert list(status) == ["stable", "unstable"], table.T
    assert cause.iloc[1] == "growing phi" and not table["diverged"].iloc[1]
    expected, _ = roll_reference.dominant_mode("mfsmc_state", 0.215)
    assert expected > 0.1
    assert table["growth_phi"].iloc[1] == pytest.approx(expected, rel=0.2)


@pytest.mark.parametrize("law", ["pid", "mfsmc_state"])
def test_no_false_alarm_on_noisy_hovers(law):
    """16 seeds of a 20 s hover at the paper's conditions (3 ms, datasheet noise, 0.01 rad/s
    bias): none is classed unstable (benchmarks/false_alarms.py runs the full check: 256 flights
    of the default scenario and 128 hovers of 30 s, four laws)."""
    import mfsmc_jax as mj

    base = mj.default_params()
    p = base._replace(trajectory=mj.hover_trajectory(1.0))
    cfg = mj.SimConfig(controller=law, duration=20.0)
    n = 16
    batch = jax.tree.map(lambda x: np.full((n,), x, np.float32), p)
    keys = jax.vmap(jax.random.key)(jnp.arange(n) + 100)
    m = mj.simulate_batch(batch, keys, cfg)
    table = pd.DataFrame({f: np.asarray(getattr(m, f), float) for f in m._fields})
    assert np.isfinite(table["growth_phi"]).all()  # 10 quiet windows: the fit is made
    assert (table["growth_se_phi"] > 0).all()
    status, cause = stability.classify_causes(table)
    assert (status == "stable").all(), cause.value_counts()


def test_streaming_growth_equals_the_direct_numpy_computation():
    """The scan-carry accumulators against the NumPy reference's (tests/reference_numpy.py) two-pass, polyfit version, on a
    growing oscillation about an offset with a reference that moves for the first 12 s."""

    sigma, f, c, amp, ph, until, T = 0.12, 0.4, 0.2, 0.01, 0.7, 12.0, 30.0
    g, tail, t_lim = growth_of(sigma, freq=f, offset=c, amp=amp, phase=ph, moving_until=until, duration=T)
    t = np.arange(int(round(T / DT))) * DT
    e = c + amp * np.exp(sigma * t) * np.cos(2 * np.pi * f * t + ph)
    errors = np.repeat(e[:, None, None], 4, axis=1)
    moving = np.repeat((t < until)[:, None, None], 4, axis=1)
    # grid 1: growth_of opens windows at every tick (the same windows as any block grid for 1 s)
    ref = _growth(errors, np.ones((len(t), 1), bool), moving, DT, MetricParams(), T, 1)
    assert g == pytest.approx(ref["growth_z"][0], rel=1e-3)
    assert tail == pytest.approx(ref["tail_std_z"][0], rel=1e-3)
    assert t_lim == pytest.approx(ref["t_limit_z"][0], rel=1e-3)
    assert math.isfinite(g) and math.isfinite(t_lim)  # the comparison has something to compare


def test_windows_opened_once_per_block_are_the_windows_opened_at_every_tick():
    """The closed loop opens growth windows at the first tick of each block only
    (``metrics.open_window`` once per block of 8 ticks): for windows of whole blocks (0.1 s = 40
    ticks, the shortest allowed) bit for bit the accumulators of checking at every tick, with a
    divergence 1.53 s into the 2 s flight (after which no window opens)."""
    mp = MetricParams(growth_window=0.1, growth_min_windows=3.0)
    duration, n = 2.0, 800

    def run(per_block: bool):
        def tick(acc, k):
            t = k * DT
            e = 0.01 * jnp.exp(0.4 * t) * jnp.cos(2 * jnp.pi * 3.1 * t + 0.2) + 0.002 * jnp.sin(37.0 * t)
            z = jnp.zeros(())
            sig = metrics.TickSignals(
                t,
                (e, 2 * e, -e, z),
                (e,) * 4,
                (z,) * 4,
                (z,) * 4,
                jnp.zeros((), bool),
                (z,) * 4,
                (z,) * 4,
                (t < 0.3,) * 4,
            )
            if not per_block:
                acc = metrics.open_window(acc, t, mp, duration, DT)
            return metrics.update(acc, sig, t >= 1.53, mp, duration)

        def block(acc, j):
            if per_block:
                acc = metrics.open_window(acc, j * 8 * DT, mp, duration, DT)
            return jax.lax.fori_loop(0, 8, lambda i, a: tick(a, j * 8 + i), acc), None

        acc, _ = jax.lax.scan(block, metrics.init((jnp.zeros(()),) * 4), jnp.arange(n // 8))
        return acc, metrics.growth_results(acc.growth, mp, DT, duration, acc.diverged)

    every_tick, per_block = jax.jit(run, static_argnums=0)(False), jax.jit(run, static_argnums=0)(True)
    for a, b in zip(jax.tree.leaves(every_tick), jax.tree.leaves(per_block)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    # the fit span's windows before the divergence, 1.0 .. 1.5 s (the 12 ticks after 1.5 s: not half a window)
    assert float(every_tick[0].growth.fit_n[0]) == 5
    assert np.isfinite(float(every_tick[1][0][0]))
