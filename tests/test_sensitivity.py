"""``mfsmc-jax sensitivity``: the Saltelli design, scipy's Sobol' estimator on it, and the command.

* The design and the estimator against the Ishigami function's analytic indices (the path the
  flights take: :func:`design_table` then :func:`sobol_indices`).
* On the simulator (PID, 2 s flights, 32 rows): a parameter the PID does not read
  (``estimator.angacc_tau``: only the sliding-mode laws use the filtered angular accelerations)
  gets ST = 0 exactly (its flights share their noise keys with A's), and the mass, which sets the
  PID's altitude offset against its nominal-mass feed-forward, the largest ST of the altitude RMS.
* Resume: a run stopped after one chunk and continued equals one run straight through (bit for bit).
* Bad input: one ``error:`` line, exit 2, before anything flies.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from mfsmc_jax.cli import main
from mfsmc_jax.config.sensitivity import MIN_ROWS, load_sensitivity, rows_for_budget
from mfsmc_jax.config.sweep import Axis
from mfsmc_jax.engine import sensitivity as es
from mfsmc_jax.plotting.sensitivity import sobol_bars

# Ishigami, a = 7, b = 0.1, inputs uniform on [-pi, pi]: the analytic indices (Saltelli et al.,
# Global Sensitivity Analysis: The Primer, 2008; Ishigami & Homma 1990).
ISHIGAMI_S1 = (0.3139, 0.4424, 0.0)
ISHIGAMI_ST = (0.5576, 0.4424, 0.2437)
ISHIGAMI_ROWS = 4096
ISHIGAMI_TOL = 0.03  # fixed before the first run


def test_ishigami_indices_match_the_analytic_ones():
    axes = [
        Axis(f"x{i}", "random", dist="uniform", args=(-math.pi, math.pi), lo=-math.pi, hi=math.pi)
        for i in (1, 2, 3)
    ]
    design = es.design_table(axes, ISHIGAMI_ROWS, seed=11)
    x1, x2, x3 = (design[a.path].to_numpy() for a in axes)
    y = np.sin(x1) + 7.0 * np.sin(x2) ** 2 + 0.1 * x3**4 * np.sin(x1)
    got = es.sobol_indices(design, {"y": y}, ("x1", "x2", "x3", es.NOISE_INPUT), seed=11).table
    rows = got.set_index("parameter")
    for name, s1, st in zip(("x1", "x2", "x3"), ISHIGAMI_S1, ISHIGAMI_ST):
        r = rows.loc[name]
        assert abs(r["S1"] - s1) < ISHIGAMI_TOL and abs(r["ST"] - st) < ISHIGAMI_TOL, (name, r.to_dict())
        assert r["S1_lo"] <= s1 <= r["S1_hi"] and r["ST_lo"] <= st <= r["ST_hi"], (name, r.to_dict())
    # a deterministic function: swapping the noise key changes nothing
    noise = rows.loc[es.NOISE_INPUT]
    assert noise["S1"] == 0.0 and noise["ST"] == 0.0 and noise["ST_lo"] == noise["ST_hi"] == 0.0


def test_the_design_swaps_one_input_at_a_time():
    axes = [
        Axis("a", "random", dist="normal", args=(1.0, 0.1), lo=0.9, hi=1.3),
        Axis("b", "random", dist="lognormal", args=(-1.0, 0.5)),
    ]
    n = 64
    t = es.design_table(axes, n, seed=4)
    assert len(t) == n * (len(axes) + 3) and list(t["flight"]) == list(range(len(t)))
    block = lambda b, i="": t[(t["block"] == b) & (t["input"] == i)].reset_index(drop=True)  # noqa: E731
    A, B = block("A"), block("B")
    assert (A["noise_id"] == np.arange(n)).all() and (B["noise_id"] == n + np.arange(n)).all()
    for ax in axes:
        ab = block("AB", ax.path)
        assert (ab[ax.path] == B[ax.path]).all() and (ab["noise_id"] == A["noise_id"]).all()
        other = [o.path for o in axes if o is not ax]
        assert (ab[other] == A[other]).all().all()
    ab = block("AB", es.NOISE_INPUT)
    assert (ab[["a", "b"]] == A[["a", "b"]]).all().all() and (ab["noise_id"] == B["noise_id"]).all()
    assert t["a"].between(0.9, 1.3).all() and (t["b"] > 0).all()  # truncation holds
    again, other = es.design_table(axes, n, seed=4), es.design_table(axes, n, seed=5)
    pd.testing.assert_frame_equal(t, again, check_exact=True)
    assert not np.array_equal(t["a"], other["a"])


def test_a_metric_without_variance_gets_no_indices():
    axes = [Axis("a", "random", dist="uniform", args=(0.0, 1.0), lo=0.0, hi=1.0)] * 1
    t = es.design_table(axes, 16, seed=0)
    got = es.sobol_indices(t, {"flat": np.ones(len(t))}, ("a", es.NOISE_INPUT), seed=0)
    assert got.table["ST"].isna().all() and "no variance" in got.notes["flat"]


def test_a_diverged_flight_counts_at_least_as_bad_as_the_worst_that_held():
    rows = pd.DataFrame(
        {"rms_z": [0.1, 0.4, 0.02, 9.0], "diverged": [False, False, True, True], "status": ["stable"] * 4}
    )
    v, note = es.metric_values(rows, "rms_z")
    assert list(v) == [0.1, 0.4, 0.4, 9.0] and "2 diverged" in note


@pytest.mark.parametrize("budget, d, rows", [(80, 2, 16), (159, 2, 16), (160, 2, 32), (10_000, 7, 512)])
def test_the_design_is_the_largest_power_of_two_in_the_budget(budget, d, rows):
    assert rows_for_budget(budget, d) == rows


CONFIG = """
[scenario]
duration = 2.0
[sweep]
seed = 3
chunk_size = 64
[sweep.random]
"plant.mass_scale" = { uniform = [0.8, 1.2] }
"estimator.angacc_tau" = { uniform = [0.05, 0.2] }
"""


@pytest.mark.parametrize(
    "args, says",
    [
        (["--metric", "rms_q"], "--metric rms_q: unknown metric"),
        (["--budget", "79"], "--budget = 79: less than the smallest design"),
        (["--set", "sweep.random.plant.mass_scale=1.0"], "sweep.random.'plant.mass_scale' = 1.0"),
        (["--set", "sweep.grid.delay.input=[0.0, 0.01]"], "a sensitivity run has no grid"),
        (["--controller", "lqr"], "--controller"),
        (["--set", "estimate.batch=64"], "a sensitivity run does not read [estimate]"),
    ],
)
def test_bad_input_is_one_error_line(tmp_path, capsys, args, says):
    config = tmp_path / "s.toml"
    config.write_text(CONFIG)
    argv = ["sensitivity", str(config), "--controller", "pid", "--out", str(tmp_path / "o"), *args]
    if "--controller" in args:
        argv = ["sensitivity", str(config), "--out", str(tmp_path / "o"), *args]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and says in err[0], err
    assert not (tmp_path / "o").exists()


def test_an_estimate_config_serves_both_commands():
    """sensitivity reads estimate's config (its [estimate] table left alone): the same distribution."""
    from mfsmc_jax.config.estimate import load_estimate

    path = Path(__file__).resolve().parents[1] / "sweeps" / "estimate_mass.toml"
    sens, job = load_sensitivity(path, "pid"), load_estimate(path, "pid")
    assert sens.parameters == job.paths and sens.sweep.random == job.sweep.random
    assert sens.sweep.config_for("pid") == job.sweep.config_for("pid")


def test_a_config_without_random_axes_is_refused(tmp_path, capsys):
    config = tmp_path / "s.toml"
    config.write_text("[scenario]\nduration = 2.0\n[sweep]\nseeds = 4\n")
    assert main(["sensitivity", str(config), "--controller", "pid", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "sweep.random: no uncertain parameters" in err[0], err


@pytest.fixture(scope="module")
def flown(tmp_path_factory):
    """The PID design flown twice: stopped after one chunk then resumed by the command line, and
    straight through (same kernel: chunks of 64 flights, the last one padded)."""
    from mfsmc_jax.engine import parallel

    folder = tmp_path_factory.mktemp("sens")
    config = folder / "s.toml"
    config.write_text(CONFIG)
    sens = load_sensitivity(config, "pid", budget=160)
    part = es.run(sens, folder / "resumed", progress=False, max_chunks=1)
    argv = [
        "sensitivity",
        str(config),
        "--controller",
        "pid",
        "--budget",
        "160",
        "--out",
        str(folder / "resumed"),
    ]
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(parallel, "use_cpu_devices", lambda n=None: None)  # the backend is up already
        code = main([*argv, "--resume", "--quiet", "--devices", "1"])
    whole = es.run(sens, folder / "whole", progress=False)
    return part, code, folder / "resumed", whole


def test_the_command_writes_its_folder_and_resumes_to_the_same_flights(flown):
    part, code, out, whole = flown
    assert not part.complete and len(part.flights) == 64 and code == 0
    flights = pd.read_parquet(out / "flights.parquet")
    pd.testing.assert_frame_equal(flights, whole.flights, check_exact=True)
    sobol = pd.read_parquet(out / "sobol.parquet")
    assert tuple(sobol.columns) == es.SOBOL_COLUMNS
    pd.testing.assert_frame_equal(sobol, whole.sobol.table, check_exact=True)
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["finished"] and manifest["n_flights"] == 160 and manifest["rows"] == 32
    assert manifest["build"]["versions"]["mfsmc-jax"] and (out / "sobol.png").is_file()
    assert sum(manifest["counts"].values()) == 160


def test_an_unread_parameter_has_no_effect_and_the_mass_drives_the_altitude(flown):
    sobol = flown[3].sobol.table.set_index(["metric", "parameter"])
    for metric in ("rms_z", "rms_phi", "rms_theta", "rms_psi"):
        unread = sobol.loc[(metric, "estimator.angacc_tau")]
        assert unread["ST"] == 0.0 and unread["S1"] == 0.0, (metric, unread.to_dict())
    z = sobol.loc["rms_z"]
    assert z["ST"].idxmax() == "plant.mass_scale" and z.loc["plant.mass_scale", "ST_lo"] > 0.5


def test_the_bars_draw_every_metric(flown):
    bars = sobol_bars(flown[3].sobol.table)
    assert bars.metrics == ("rms_z", "rms_phi", "rms_theta", "rms_psi", "unstable")
    assert len(bars.figure.axes) == 5 and len(bars.table) == 5 * 3


def test_resume_refuses_another_design(flown, tmp_path, capsys, monkeypatch):
    from mfsmc_jax.engine import parallel

    monkeypatch.setattr(parallel, "use_cpu_devices", lambda n=None: None)
    out = flown[2]
    config = tmp_path / "s.toml"
    config.write_text(CONFIG)
    argv = ["sensitivity", str(config), "--controller", "pid", "--out", str(out), "--resume"]
    assert main([*argv, "--budget", "320"]) == 2
    assert "the design size (--budget) differs" in capsys.readouterr().err
    assert main(["sensitivity", str(config), "--controller", "pid", "--out", str(out)]) == 2
    assert "not an empty folder" in capsys.readouterr().err
    assert MIN_ROWS == 16


def test_ctrl_c_keeps_the_finished_chunks(tmp_path, monkeypatch):
    """fly_table under the Ctrl-C protocol, with a stand-in for the flights: a first Ctrl-C lets
    the chunk in flight finish and be saved; a second (the chunk given up) keeps the earlier ones."""
    from mfsmc_jax.engine import design
    from mfsmc_jax.runtime import Interrupted

    table = pd.DataFrame({"flight": np.arange(10), "noise_id": np.arange(10), "x": np.linspace(0, 1, 10)})
    fake = lambda sweep, law, part, paths, stream, n: part.assign(rms_z=part["x"] ** 2)  # noqa: E731
    monkeypatch.setattr(design, "fly_points", fake)
    for stop_at, finished, kept in ((1, True, 8), (1, False, 4)):
        calls = []

        def run(fn, describe, log, stop_at=stop_at, finished=finished, calls=calls):
            calls.append(1)
            if len(calls) - 1 == stop_at:
                raise Interrupted(finished, fn() if finished else None)
            return fn()

        monkeypatch.setattr(design, "run_interruptibly", run)
        out = tmp_path / f"f{finished}"
        got = design.fly_table(None, "pid", table, ["x"], None, out, 4)  # type: ignore[arg-type]
        assert got.interrupted and got.abandoned is not finished and not got.complete
        assert list(got.rows["flight"]) == list(range(kept))
        again = design.fly_table(None, "pid", table, ["x"], None, out, 4)  # type: ignore[arg-type]
        assert again.complete and again.flown_now == 10 - kept
        assert np.array_equal(again.rows["rms_z"], table["x"] ** 2)


@pytest.mark.xfail(
    strict=True,
    reason="stale record: benchmarks/sobol_ci_coverage.json carries no build digest (made before "
    "issue 32); re-run benchmarks/sobol_ci_coverage.py --json benchmarks/sobol_ci_coverage.json",
)
def test_the_stored_interval_coverage_is_of_this_build():
    from mfsmc_jax import runtime

    stored = json.loads((Path(__file__).parents[1] / "benchmarks" / "sobol_ci_coverage.json").read_text())
    stamp = stored.get("build")
    modules, files = ("mfsmc_jax.engine.sensitivity",), ("benchmarks/sobol_ci_coverage.py",)
    assert stamp is not None and stamp["digest"] == runtime.build_digest(modules, files)


def test_the_stored_interval_coverage_passes_its_rule():
    """benchmarks/sobol_ci_coverage.json (100 designs per size, Ishigami): every index's 95%
    interval covered the analytic value at least as often as the floor fixed before the run,
    0.95 - 3 binomial standard errors."""
    from pathlib import Path

    stored = json.loads((Path(__file__).parents[1] / "benchmarks" / "sobol_ci_coverage.json").read_text())
    rows = stored["rows"]
    assert {r["rows"] for r in rows} == {256, 1024} and len(rows) == 12
    for r in rows:
        assert r["floor"] == pytest.approx(0.95 - 3 * math.sqrt(0.95 * 0.05 / r["reps"]))
        assert r["coverage"] >= r["floor"] and r["passes"], r
