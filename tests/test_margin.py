"""Margin search: bisection on known functions, one real crossing against a dense evaluation,
rows without a crossing, the flights-used count, outputs, the figure and the CLI's mistakes.

Every flight here is one law (pid) on one static configuration and one batch size (1 point x 2
seeds), so the module compiles ONE flight kernel; the CLI run goes through ``main()`` in-process
(device setup and compile cache patched out) and reuses it.
"""

from __future__ import annotations

import json
import math
import sys
import tomllib
import types
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from mfsmc_jax import cli
from mfsmc_jax.analysis import stability
from mfsmc_jax.cli import margin as margin_command
from mfsmc_jax.config import ConfigError
from mfsmc_jax.engine import margin

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / "sweeps" / "margins.toml"

# A 5 s PID hover whose initial roll offset is the search axis: stable for small offsets, gone
# (tilt beyond metrics.tilt_limit, or still far off at the end) for large ones.
REAL = """
[scenario]
duration = 5.0
[scenario.trajectory.z]
steps = []
[scenario.trajectory.phi]
steps = []
[scenario.trajectory.theta]
sines = []
[scenario.trajectory.psi]
ramps = []
[sweep]
controllers = ["pid"]
seeds = 2
seed = 5
"""
AXIS, LO, HI, TOL = "initial.phi", 0.0, 1.6, 0.05


# --------------------------------------------------------------------------------------------
# Bisection on synthetic stable fractions (no flights)


def _step_fractions(thresholds: np.ndarray, increasing: bool = False):
    """evaluate(points, values): fraction of a point's 'seeds' stable, seed s stable below
    thresholds[p, s] (or above it with ``increasing``); records each call."""
    calls = []

    def evaluate(points, values):
        calls.append((np.asarray(points).copy(), np.asarray(values).copy()))
        t = thresholds[np.asarray(points)]
        v = np.asarray(values)[:, None]
        return ((v > t) if increasing else (v < t)).mean(axis=1)

    return evaluate, calls


def _true_crossing(thresholds_row: np.ndarray) -> tuple[float, float]:
    """The interval where more than half of the seeds stop being stable (v < t stable)."""
    t = np.sort(thresholds_row)[::-1]
    k = len(t) // 2  # the (k+1)-th largest threshold: below it more than half are stable
    return float(t[k]), float(t[k])


def test_bisection_finds_known_crossings_of_many_points_at_once():
    rng = np.random.default_rng(3)
    n, seeds = 7, 8
    centres = np.linspace(0.05, 0.35, n)
    thresholds = centres[:, None] + rng.normal(0, 0.01, (n, seeds))
    evaluate, calls = _step_fractions(thresholds)
    lo, hi, tol = 0.0, 0.4, 0.4 / 64
    res = margin.bisect(evaluate, n, lo, hi, tol)
    assert res.steps == margin.n_steps(lo, hi, tol) == 6
    assert len(calls) == 1 + res.steps  # the ends in one call, then one call per step
    assert len(calls[0][0]) == 2 * n and all(len(p) == n for p, _ in calls[1:])
    assert (res.crossing == "found").all()
    assert np.all(res.hi - res.lo <= tol + 1e-12)
    for p in range(n):
        x, _ = _true_crossing(thresholds[p])
        assert res.lo[p] <= x <= res.hi[p], (p, x, res.lo[p], res.hi[p])
        assert res.critical[p] == pytest.approx(0.5 * (res.lo[p] + res.hi[p]))
    assert np.all(stability.on_stable_side(res.f_lo)) and not np.any(margin.on_stable_side(res.f_hi))
    np.testing.assert_array_equal(res.evaluations, 2 + res.steps)


def test_bisection_handles_an_increasing_crossing_and_a_tighter_tol():
    thresholds = np.array([[0.6, 0.62, 0.64, 0.66]])
    evaluate, _ = _step_fractions(thresholds, increasing=True)  # unstable low, stable high
    res = margin.bisect(evaluate, 1, 0.0, 1.0, 0.001)
    assert res.steps == 10 and res.crossing[0] == "found"
    # 3 of 4 stable (more than half) from 0.64 up; 2 of 4 (a tie) is not stable.
    assert res.lo[0] <= 0.64 <= res.hi[0] and res.hi[0] - res.lo[0] <= 0.001
    assert res.f_lo[0] <= 0.5 < res.f_hi[0]


def test_rows_without_a_crossing_stop_after_the_ends():
    thresholds = np.array([[5.0, 5.0], [-1.0, -1.0], [0.2, 0.3]])  # stable, unstable, crossing
    evaluate, calls = _step_fractions(thresholds)
    res = margin.bisect(evaluate, 3, 0.0, 1.0, 0.1)
    assert list(res.crossing) == ["stable throughout", "unstable throughout", "found"]
    assert np.isnan(res.critical[:2]).all() and math.isfinite(res.critical[2])
    assert list(res.evaluations) == [2, 2, 2 + res.steps]
    assert all(list(p) == [2] for p, _ in calls[1:])  # only the crossing point keeps bisecting
    assert (res.lo[:2] == 0.0).all() and (res.hi[:2] == 1.0).all()  # the bracket stays [A, B]
    assert list(res.f_lo[:2]) == [1.0, 0.0] and list(res.f_hi[:2]) == [1.0, 0.0]


def test_two_crossings_look_like_none_as_documented():
    """A stable island inside [A, B] with unstable ends: bisection sees the ends only."""

    def island(points, values):
        v = np.asarray(values)
        return ((v > 0.3) & (v < 0.6)).astype(float)

    res = margin.bisect(island, 1, 0.0, 1.0, 0.01)
    assert res.crossing[0] == "unstable throughout" and res.steps == 0


def test_counts_and_argument_checks():
    assert margin.n_steps(0, 0.4, 0.4 / 64) == 6
    assert margin.n_steps(0, 1, 0.3) == 2  # 1 -> 0.5 -> 0.25
    assert margin.dense_values(0, 0.4, 0.4 / 64) == 65
    assert margin.dense_values(0, 1, 0.3) == 5  # spacing <= 0.3: 0, 0.25, ..., 1
    for lo, hi, tol in ((1.0, 1.0, 0.1), (0.0, 1.0, 0.0), (0.0, 1.0, 1.0)):
        with pytest.raises(ValueError):
            margin.bisect(lambda p, v: np.ones(len(p)), 1, lo, hi, tol)


# --------------------------------------------------------------------------------------------
# The 95% interval of the critical value (synthetic per-seed critical values)


def test_median_ci_ranks_are_the_binomial_order_statistics():
    """Hand values: n = 8 -> the range (k = 1), 1 - 2/256; n = 20 -> k = 6,
    1 - 2 (1 + 20 + 190 + 1140 + 4845 + 15504) / 2^20; n = 5 cannot reach 95% (1 - 2/32)."""
    assert margin.median_ci_ranks(8) == (1, pytest.approx(1 - 2 / 256))
    assert margin.median_ci_ranks(6) == (1, pytest.approx(1 - 2 / 64))
    assert margin.median_ci_ranks(20) == (6, pytest.approx(1 - 2 * 21700 / 2**20))
    assert margin.median_ci_ranks(5) is None and margin.median_ci_ranks(1) is None


@pytest.mark.parametrize("increasing", [False, True])
def test_interval_ends_are_the_order_statistics_of_the_seeds(increasing):
    """Per-seed critical values known exactly: the interval's ends are c_(k) and c_(n+1-k)
    (k = 6 of 20, k = 1 of 8), each within one tol outside; a row whose lowest seed switches
    below A gets A; rows without a crossing and a 5-seed search get NaN."""
    rng = np.random.default_rng(11)
    lo, hi, tol = 0.0, 1.0, 1.0 / 128
    for n, k in ((20, 6), (8, 1)):
        c = rng.uniform(0.2, 0.8, (5, n))
        c[1, 0] = -0.5  # one seed below A: with k = 1 of 8 the lower end is beyond the range
        c[2] = 5.0 if not increasing else -5.0  # no crossing: stable throughout
        evaluate, _ = _step_fractions(c, increasing)
        main = margin.bisect(evaluate, len(c), lo, hi, tol)
        low, high = margin.median_interval(evaluate, main, n, lo, hi, tol)
        assert main.crossing[2] == "stable throughout" and np.isnan([low[2], high[2]]).all()
        for p in (0, 1, 3, 4):
            srt = np.sort(c[p])
            want_lo, want_hi = srt[k - 1], srt[n - k]
            assert low[p] <= main.critical[p] <= high[p]
            if want_lo < lo:
                assert low[p] == lo, (n, p)
            else:
                assert want_lo - tol <= low[p] <= want_lo, (n, p, low[p], want_lo)
            assert want_hi <= high[p] <= want_hi + tol, (n, p, high[p], want_hi)
        assert n != 8 or low[1] == lo
    c = rng.uniform(0.2, 0.8, (3, 5))
    evaluate, _ = _step_fractions(c, increasing)
    main = margin.bisect(evaluate, 3, lo, hi, tol)
    assert np.isnan(margin.median_interval(evaluate, main, 5, lo, hi, tol)).all()


def test_interval_covers_the_true_median_in_about_95_percent():
    """Per-seed critical values drawn from known distributions; the rule, fixed before the run:
    over 300 repetitions (points of one search) the interval covers the true median in at least
    90% (nominal 95.9% for 20 seeds, 99.2% for 8; 90% is 3-4 standard errors below). The long
    run: benchmarks/margin_ci_coverage.py, whose stored result the next test reads."""
    rng = np.random.default_rng(2024)
    for n, draw, median, increasing in (
        (20, lambda shape: rng.normal(0.3, 0.05, shape), 0.3, False),
        (8, lambda shape: 0.2 * np.exp(rng.normal(0.0, 0.4, shape)), 0.2, True),
    ):
        c = draw((300, n))
        evaluate, _ = _step_fractions(c, increasing)
        main = margin.bisect(evaluate, len(c), 0.0, 1.0, 1.0 / 64)
        low, high = margin.median_interval(evaluate, main, n, 0.0, 1.0, 1.0 / 64)
        assert (main.crossing == "found").all()
        covered = float(np.mean((low <= median) & (median <= high)))
        print(f"n = {n}: coverage {covered:.3f}, mean width {np.mean(high - low):.3f}")
        assert covered >= 0.90, (n, covered)
        assert np.mean(high - low) < 0.5 * (np.max(c) - np.min(c))  # an interval, not the range


def test_stored_coverage_benchmark_passes():
    """benchmarks/margin_ci_coverage.json (4000 repetitions per case): every case's coverage at
    least its nominal coverage minus 3 binomial standard errors, for the ranks the code uses now."""
    stored = json.loads((ROOT / "benchmarks" / "margin_ci_coverage.json").read_text())
    rows = stored["rows"]
    assert {(r["seeds"], r["increasing"]) for r in rows} >= {
        (n, d) for n in (6, 8, 12, 20, 32) for d in (False, True)
    }
    for r in rows:
        k, nominal = margin.median_ci_ranks(r["seeds"])
        assert (r["k"], r["nominal"]) == (k, pytest.approx(nominal)), r
        floor = nominal - 3.0 * math.sqrt(nominal * (1.0 - nominal) / r["found"])
        assert r["found"] >= 1000 and r["coverage"] >= floor, r


# --------------------------------------------------------------------------------------------
# The shipped config (validation only)


def test_shipped_config_validates_with_pid_searched_once():
    s = margin.load(SHIPPED, "delay.input", 0.0, 0.4)
    assert s.controllers == ("pid", "mfsmc_input", "mfsmc_state")
    plans = {p.law: p for p in s.plans}
    assert plans["pid"].unread == ("mfsmc.lam",) and plans["pid"].n_points == 1
    assert plans["mfsmc_state"].n_points == 5 and plans["mfsmc_state"].unread == ()
    assert all(p.sweep.config.max_delay == 0.4 for p in s.plans)
    assert any("max_delay raised" in n for n in s.notes)
    assert s.tol == pytest.approx(0.4 / 64) and s.steps == 6
    assert s.dense_flights == 11 * 8 * 65 and s.max_flights == 11 * 8 * 8
    raw = tomllib.loads(SHIPPED.read_text())
    assert raw["scenario"]["duration"] == 30.0 and raw["scenario"]["initial"]["phi"] == 0.05
    assert "mfsmc-jax margin sweeps/margins.toml --axis delay.input" in SHIPPED.read_text()


def test_sweep_overrides_apply_once_before_the_laws_plans():
    """``--set sweep.controllers=[...]`` picks the laws (each law's plan is not given the
    override again, which reset its controllers to the list and refused the config's mfsmc.lam
    grid with pid: found in issue 35); ``sweep.seeds`` and a grid axis set by ``--set`` reach
    every plan."""
    sets = ('sweep.controllers=["pid", "mfsmc_state"]', "sweep.seeds=3", "sweep.grid.mfsmc.lam=[0.5, 1.0]")
    s = margin.load(SHIPPED, "delay.input", 0.0, 0.4, overrides=sets)
    plans = {p.law: p for p in s.plans}
    assert s.controllers == ("pid", "mfsmc_state") == tuple(plans)
    assert [p.sweep.controllers for p in s.plans] == [("pid",), ("mfsmc_state",)]
    assert plans["pid"].unread == ("mfsmc.lam",) and plans["mfsmc_state"].n_points == 2
    assert all(p.sweep.seeds == 3 for p in s.plans) and s.seeds == 3
    with pytest.raises(ConfigError, match=r"sweep\.controllers"):
        margin.load(SHIPPED, "delay.input", 0.0, 0.4, overrides=('sweep.controllers=["nope"]',))


# --------------------------------------------------------------------------------------------
# One real search


@pytest.fixture(scope="module")
def real_config(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("margin") / "real.toml"
    path.write_text(REAL)
    return path


@pytest.fixture(scope="module")
def real(real_config):
    search = margin.load(real_config, AXIS, LO, HI, TOL)
    return search, margin.run(search)


@pytest.mark.slow
def test_real_search_brackets_the_dense_crossing(real):
    search, result = real
    row = result.table.iloc[0]
    assert row["crossing"] == "found", result.table.T
    assert row["critical_hi"] - row["critical_lo"] <= TOL + 1e-12
    assert row["stable_lo"] > 0.5 >= row["stable_hi"]
    # The same flights (common random numbers) on a dense grid of the search axis.
    plan = search.plans[0]
    dense = np.linspace(LO, HI, 17)
    runner = margin.Runner(search, plan)
    frac = runner(np.zeros(len(dense), dtype=int), dense)
    stable = stability.on_stable_side(frac)
    assert stable[0] and not stable[-1], frac  # the dense grid shows the crossing too
    k = int(np.argmin(stable))  # first dense value on the unstable side
    assert stable[:k].all() and not stable[k:].any(), frac  # one crossing on this grid
    lo_d, hi_d = dense[k - 1], dense[k]
    # The bisection's bracket lies inside the dense grid's crossing interval.
    assert lo_d <= row["critical_lo"] and row["critical_hi"] <= hi_d, (lo_d, hi_d, row)
    assert runner.size == 2  # one batch size: the kernel of the search was reused


def test_flights_used_and_common_random_numbers(real):
    search, result = real
    seeds, steps = search.seeds, search.steps
    assert steps == margin.n_steps(LO, HI, TOL) == 5
    assert result.table["flights"].iloc[0] == seeds * (2 + steps)
    assert result.flights_used == len(result.flights) == seeds * (2 + steps)
    assert search.dense_flights == 1 * seeds * (math.ceil((HI - LO) / TOL) + 1)
    fl = result.flights
    assert set(fl["flight"]) == {0, 1} and list(fl["seed"][:2]) == [0, 1]  # same flights each step
    assert fl.groupby("step")[AXIS].nunique().max() <= 2  # step 0: A and B
    assert {"status", "cause", "rms_phi", "osc_phi", "diverged"} <= set(fl.columns)
    assert result.padding == 0 and result.kernel_calls == 2 + steps


@pytest.mark.slow
def test_real_search_with_an_interval_from_each_seeds_own_flights(tmp_path):
    """Six seeds (k = 1: the interval spans the seeds' own critical values). Each seed's own
    switch is bracketed by the values flown (stable at one, not at the next, read from the
    flights table): the interval must hold every seed's bracket's inner edge and lie within one
    tol outside the outermost ones; no (point, value) is flown twice, and ``flights`` counts them."""
    path = tmp_path / "six.toml"
    path.write_text(REAL.replace("seeds = 2", "seeds = 6"))
    search = margin.load(path, AXIS, LO, HI, TOL)
    result = margin.run(search)
    row = result.table.iloc[0]
    assert row["crossing"] == "found"
    fl = result.flights
    assert not fl.duplicated(["point", AXIS, "seed"]).any()
    assert row["flights"] == len(fl) == result.flights_used
    assert set(fl["search"]) <= {"critical", "ci_few", "ci_many"} and (fl["search"] == "critical").any()
    first_unstable, last_stable = [], []
    for _, seed in fl.groupby("seed"):
        stable = seed[seed["status"] == "stable"][AXIS]
        other = seed[seed["status"] != "stable"][AXIS]
        assert stable.max() < other.min()  # one switch per seed, stable below it (this axis)
        last_stable.append(stable.max())
        first_unstable.append(other.min())
    assert row["critical_ci_low"] <= min(first_unstable) and row["critical_ci_high"] >= max(last_stable)
    assert (
        row["critical_ci_low"] >= min(last_stable) - TOL
        and row["critical_ci_high"] <= max(first_unstable) + TOL
    )
    assert row["critical_ci_low"] <= row["critical"] <= row["critical_ci_high"]
    assert "95% CI [" in margin.summary(result)
    assert margin.manifest(result)["critical_ci"]["ranks"] == [1, 6]


def test_no_crossing_row_on_the_same_flights(real_config):
    search = margin.load(real_config, AXIS, 0.0, 0.1, 0.01)
    result = margin.run(search)
    row = result.table.iloc[0]
    assert row["crossing"] == "stable throughout" and math.isnan(row["critical"])
    assert (row["critical_lo"], row["critical_hi"]) == (0.0, 0.1)
    assert row["flights"] == result.flights_used == 2 * search.seeds
    assert "none in [0, 0.1] (stable throughout)" in margin.summary(result)


@pytest.fixture(scope="module")
def cli_run(real_config, tmp_path_factory):
    """``mfsmc-jax margin`` in-process on the real config (same kernel as the fixtures above)."""
    import mfsmc_jax.engine.parallel as parallel

    out = tmp_path_factory.mktemp("cli") / "out"
    argv = [
        "margin",
        str(real_config),
        "--axis",
        AXIS,
        "--lo",
        str(LO),
        "--hi",
        str(HI),
        "--tol",
        str(TOL),
        "--out",
        str(out),
        "--devices",
        "1",
        "--quiet",
    ]
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(parallel, "use_cpu_devices", lambda n=None: None)
        mp.setattr(margin_command, "enable_compilation_cache", lambda: None)
        import contextlib
        import io

        stdout, stderr = io.StringIO(), io.StringIO()
        with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
            status = cli.main(argv)
    return status, stdout.getvalue(), stderr.getvalue(), out


@pytest.mark.slow
def test_cli_writes_margins_manifest_and_figure(cli_run, real):
    status, stdout, stderr, out = cli_run
    assert status == 0, stderr
    table = pd.read_parquet(out / "margins.parquet")
    assert list(table.columns) == ["controller", *margin.MARGIN_COLUMNS]
    pd.testing.assert_frame_equal(table, real[1].table, check_exact=True)  # the same as the API run
    manifest = json.loads((out / "manifest.json").read_text())
    for key in ("config", "axis", "lo", "hi", "tol", "versions", "flights_used", "dense_grid_flights"):
        assert key in manifest, key
    assert manifest["axis"] == AXIS and manifest["tol"] == TOL
    assert manifest["kind"] == "margin"  # the folder's kind (mfsmc_jax.engine.folders)
    assert manifest["flights_used"] == real[1].flights_used
    assert manifest["dense_grid_flights"] == real[0].dense_flights
    assert {"jax", "numpy", "mfsmc_jax"} <= set(manifest["versions"])
    assert (out / "margins.png").stat().st_size > 0 and (out / "flights.parquet").exists()
    assert (
        f"flights used: {real[1].flights_used} (a dense grid of the same resolution would "
        f"need {real[0].dense_flights})"
    ) in stdout
    assert "pid" in stdout and "critical initial.phi" in stdout


def test_ctrl_c_exits_130_with_one_line(real_config, tmp_path, monkeypatch, capsys):
    import mfsmc_jax.engine.parallel as parallel

    def interrupt(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(parallel, "use_cpu_devices", lambda n=None: None)
    monkeypatch.setattr(margin_command, "enable_compilation_cache", lambda: None)
    monkeypatch.setattr(margin, "run", interrupt)
    out = tmp_path / "out"
    status = cli.main(
        [
            "margin",
            str(real_config),
            "--axis",
            AXIS,
            "--lo",
            "0",
            "--hi",
            "1",
            "--out",
            str(out),
            "--devices",
            "1",
        ]
    )
    err = capsys.readouterr().err
    assert status == 130
    assert err.strip().splitlines()[-1].startswith("interrupted") and "Traceback" not in err
    assert not out.exists()


# --------------------------------------------------------------------------------------------
# Linear prediction


def test_linear_prediction_with_a_stand_in_module(real_config, monkeypatch):
    """The --linear path on a fake mfsmc_jax.analysis.linear whose attitude rate lin_growth_att
    crosses 0 at 0.3 and whose altitude stand-in lin_growth_z crosses at 0.7 (its maximum
    lin_growth would cross at 0.3 too: the runner must read the named column)."""
    fake = types.ModuleType("mfsmc_jax.analysis.linear")
    seen = []

    def analyse(params, config, *, batched=True):
        phi = np.asarray(params.initial.phi, dtype=np.float64)
        seen.append(phi.shape)
        return {"lin_growth_att": phi - 0.3, "lin_growth_z": phi - 0.73, "lin_growth": phi - 0.3}

    fake.analyse = analyse
    monkeypatch.setitem(sys.modules, "mfsmc_jax.analysis.linear", fake)
    import mfsmc_jax.analysis

    monkeypatch.setattr(mfsmc_jax.analysis, "linear", fake, raising=False)
    search = margin.load(real_config, AXIS, LO, HI, TOL, linear=True)
    runner = margin.LinearRunner(search, search.plans[0])
    res = margin.bisect(runner, 1, LO, HI, TOL)
    assert runner.column == "lin_growth_att"
    assert res.crossing[0] == "found" and res.lo[0] <= 0.3 <= res.hi[0]
    assert set(seen) == {(margin.LinearRunner.batch,)}  # whole padded batches per call
    z = margin.bisect(margin.LinearRunner(search, search.plans[0], "lin_growth_z"), 1, LO, HI, TOL)
    assert z.crossing[0] == "found" and z.lo[0] <= 0.73 <= z.hi[0]
    assert dict(margin.LINEAR_GROWTH) == {"": "lin_growth_att", "_z_stand_in": "lin_growth_z"}


def test_linear_with_hosm_fails_before_anything_runs(tmp_path, capsys):
    path = tmp_path / "hosm.toml"
    path.write_text('[sweep]\ncontrollers = ["pid", "hosm"]\nseeds = 1\n')
    out = tmp_path / "out"
    status = cli.main(
        [
            "margin",
            str(path),
            "--axis",
            "delay.input",
            "--lo",
            "0",
            "--hi",
            "0.01",
            "--out",
            str(out),
            "--linear",
        ]
    )
    lines = capsys.readouterr().err.splitlines()
    assert status == 2 and len(lines) == 1 and lines[0].startswith("error: --linear")
    assert "hosm" in lines[0] and not out.exists()


@pytest.mark.slow
def test_linear_analysis_serves_the_search(real_config):
    """The real linear analysis: the hover trim has no initial offset, so initial.phi cannot
    move lin_growth and the row has no linear crossing (two analysis calls, one compile)."""
    search = margin.load(real_config, AXIS, LO, HI, TOL, linear=True)
    runner = margin.LinearRunner(search, search.plans[0])
    g = runner.growth(np.array([0, 0]), np.array([LO, HI]))
    assert np.isfinite(g).all() and g[0, 0] == pytest.approx(g[1, 0])
    res = margin.bisect(runner, 1, LO, HI, TOL)
    assert res.crossing[0] in ("stable throughout", "unstable throughout") and res.steps == 0


# --------------------------------------------------------------------------------------------
# The figure


def test_margin_figure_lines_bars_and_unread_axes(tmp_path):
    from mfsmc_jax.plotting.margin import margin_figure

    lam = [0.5, 1.0, 2.0]
    rows = [
        dict(
            controller="pid",
            **{"mfsmc.lam": np.nan},
            critical=0.36,
            critical_lo=0.35,
            critical_hi=0.37,
            crossing="found",
            lin_critical=0.3,
        ),
        *[
            dict(
                controller="mfsmc_state",
                **{"mfsmc.lam": v},
                critical=c,
                critical_lo=c - 0.01,
                critical_hi=c + 0.01,
                crossing=k,
                lin_critical=c,
            )
            for v, c, k in zip(lam, [0.2, np.nan, 0.1], ["found", "stable throughout", "found"])
        ],
    ]
    table = pd.DataFrame(rows).assign(stable_lo=1.0, stable_hi=0.0, flights=16, lin_crossing="found")
    fig = margin_figure(table, "delay.input", lo=0.0, hi=0.4, title="t")
    assert fig.x == "mfsmc.lam" and fig.margins is table
    ax = fig.figure.get_axes()[0]
    assert ax.get_ylabel().startswith("critical input delay")
    assert ax.get_ylim()[0] < 0.0 < 0.4 < ax.get_ylim()[1]
    fig.figure.savefig(tmp_path / "m.png")
    assert (tmp_path / "m.png").stat().st_size > 0
    # The bars: the 95% interval where a row has one, the bracket where it has none.
    from mfsmc_jax.plotting.margin import error_bar

    with_ci = table.assign(
        critical_ci_low=[0.3, 0.15, np.nan, np.nan], critical_ci_high=[0.4, 0.3, np.nan, np.nan]
    )
    low, high = error_bar(with_ci)
    np.testing.assert_array_equal(low, [0.3, 0.15, np.nan, table["critical_lo"].iloc[3]])
    np.testing.assert_array_equal(high, [0.4, 0.3, np.nan, table["critical_hi"].iloc[3]])
    fig_ci = margin_figure(with_ci, "delay.input", lo=0.0, hi=0.4)
    assert fig_ci.x == "mfsmc.lam"  # the interval columns are results, not grid axes
    # No other axes: one point per law.
    solo = table.drop(columns=["mfsmc.lam"]).iloc[[0, 1]]
    fig2 = margin_figure(solo, "delay.input", lo=0.0, hi=0.4)
    assert fig2.x == "controller"
    # The attitude prediction dashed, the altitude stand-in dotted and labelled as such.
    both = table.assign(lin_critical_z_stand_in=table["critical"] + 0.05, lin_crossing_z_stand_in="found")
    fig3 = margin_figure(both, "delay.input", lo=0.0, hi=0.4)
    legend = {
        t.get_text(): h for leg in fig3.figure.legends for t, h in zip(leg.get_texts(), leg.legend_handles)
    }
    att = "linear prediction (attitude, lin_growth_att = 0)"
    z = "altitude: describing-function stand-in (lin_growth_z = 0)"
    assert att in legend and z in legend
    assert legend[att].get_linestyle() == "--" and legend[z].get_linestyle() == ":"
    plain = {t.get_text() for leg in fig.figure.legends for t in leg.get_texts()}
    assert att in plain and z not in plain  # no stand-in column: no stand-in entry


# --------------------------------------------------------------------------------------------
# Mistakes on the command line: exit 2, one error line, nothing written


def _margin_args(config: Path, out: Path, *extra: str, axis: str = "delay.input", lo="0", hi="0.1"):
    return ["margin", str(config), "--axis", axis, "--lo", lo, "--hi", hi, "--out", str(out), *extra]


BAD = {
    "unknown path": (dict(axis="delay.inptu"), ["delay.inptu", "input"]),
    "a group": (dict(axis="plant"), ["plant", "group"]),
    "a static setting": (dict(axis="duration"), ["duration", "static setting"]),
    "lo not below hi": (dict(lo="0.1", hi="0.1"), ["--lo 0.1", "--hi 0.1", "below"]),
    "lo out of range": (dict(lo="-0.01"), ["--lo", "delay.input = -0.01", "out of range", "[0, inf)"]),
    "hi NaN": (dict(hi="nan"), ["--hi", "delay.input = nan", "allowed"]),
    "tol zero": (dict(extra=("--tol", "0")), ["--tol 0", "(0, 0.1)"]),
    "tol too wide": (dict(extra=("--tol", "0.1")), ["--tol 0.1", "(0, 0.1)"]),
    "axis read by no law": (
        dict(axis="mfsmc.lam", lo="0.5", hi="2"),
        ["mfsmc.lam", "none of the controllers", "pid"],
    ),
    "unknown option": (dict(extra=("--resume",)), ["--resume"]),
}


@pytest.mark.parametrize("case, words", BAD.values(), ids=BAD.keys())
def test_bad_inputs_exit_2_with_one_line(case, words, real_config, tmp_path, capsys):
    out = tmp_path / "out"
    case = dict(case)
    extra = case.pop("extra", ())
    status = cli.main(_margin_args(real_config, out, *extra, **case))
    captured = capsys.readouterr()
    lines = captured.err.splitlines()
    assert status == 2 and captured.out == ""
    assert len(lines) == 1 and lines[0].startswith("error: "), captured.err
    for w in words:
        assert w in lines[0], lines[0]
    assert not out.exists()


def test_non_empty_out_dir_is_refused_and_left_alone(real_config, tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("x")
    assert cli.main(_margin_args(real_config, out)) == 2
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 1 and f"--out {out}" in lines[0] and "not an empty folder" in lines[0]
    assert [p.name for p in out.iterdir()] == ["keep.txt"]


def test_random_search_axis_is_refused(tmp_path):
    path = tmp_path / "r.toml"
    path.write_text(
        '[sweep]\ncontrollers = ["pid"]\n[sweep.random]\n"plant.mass_scale" = { uniform = [0.9, 1.1] }\n'
    )
    with pytest.raises(ConfigError, match="random axis"):
        margin.load(path, "plant.mass_scale", 0.8, 1.2)


def test_search_axis_in_the_grid_is_dropped_and_delay_limit_checked(tmp_path):
    path = tmp_path / "g.toml"
    path.write_text(
        '[sweep]\ncontrollers = ["pid"]\nseeds = 2\n[sweep.grid]\n'
        '"delay.input" = [0.0, 0.01]\n"sensors.noise_scale" = [0.0, 1.0]\n'
    )
    s = margin.load(path, "delay.input", 0.0, 0.02)
    assert s.other_axes == ("sensors.noise_scale",) and s.n_points == 2
    assert any("dropped from the grid" in n for n in s.notes)
    assert not any("max_delay" in n for n in s.notes)  # 0.02 is the default max_delay
    assert s.plans[0].sweep.config.max_delay == 0.02
