"""Sweep engine: reproducibility across chunking, devices and interruption; validation; classes."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from mfsmc_jax.analysis import stability
from mfsmc_jax.config import ConfigError
from mfsmc_jax.engine import sweep
from mfsmc_jax.engine.results import load_manifest, load_results

ROOT = Path(__file__).resolve().parents[1]

# 5 s flights: long enough for a last-bit difference between two runs to grow into the metrics
# (the table-equality tests compare exactly).
SMALL = """
[scenario]
duration = 5.0
[sweep]
controllers = ["pid", "mfsmc_state"]
seeds = 3
seed = 11
[sweep.grid]
"delay.input" = [0.0, 0.0071]
[sweep.random]
"plant.mass_scale" = { uniform = [0.9, 1.1] }
"""


@pytest.fixture(scope="module")
def small(tmp_path_factory) -> tuple[sweep.Sweep, Path]:
    d = tmp_path_factory.mktemp("sweep")
    path = d / "small.toml"
    path.write_text(SMALL)
    return sweep.load_sweep(path), path


@pytest.fixture(scope="module")
def reference_run(small, tmp_path_factory) -> pd.DataFrame:
    sw, _ = small
    return sweep.run_sweep(sw, tmp_path_factory.mktemp("ref"), chunk_size=4, progress=False)


def test_table_shape_and_columns(small, reference_run):
    sw, _ = small
    t = reference_run
    assert len(t) == sw.n_flights == 2 * 2 * 3
    for col in [
        "controller",
        "seed",
        "delay.input",
        "plant.mass_scale",
        "status",
        "t_fail",
        "rms_z",
        "rms_phi",
        "rms_theta",
        "rms_psi",
        "chatter_U2",
        "osc_phi",
    ]:
        assert col in t.columns
    assert set(t["status"]) <= set(sweep.STATUSES)
    # Flight i is grid point i // seeds and seed i % seeds, for every law alike.
    pid = t[t.controller == "pid"].reset_index(drop=True)
    smc = t[t.controller == "mfsmc_state"].reset_index(drop=True)
    assert list(pid["seed"]) == [0, 1, 2] * 2
    assert list(pid["delay.input"]) == [0.0] * 3 + [0.0071] * 3
    np.testing.assert_array_equal(pid["plant.mass_scale"], smc["plant.mass_scale"])
    assert pid["plant.mass_scale"].between(0.9, 1.1).all()
    assert pid["plant.mass_scale"].nunique() == 6  # a fresh draw per flight


def test_same_table_for_other_chunk_size(small, reference_run, tmp_path):
    sw, _ = small
    other = sweep.run_sweep(sw, tmp_path / "c5", chunk_size=5, progress=False)
    pd.testing.assert_frame_equal(reference_run, other, check_exact=True)


def test_same_table_for_a_kernel_wider_than_the_vector_width(small, tmp_path):
    """18 flights in one kernel call against calls of 4 (the reference run's kernel, reused): a
    width past the CPU's 8 or 16 float32 lanes, so vectorised loops meet their scalar remainder."""
    _, path = small
    sw = sweep.load_sweep(path, ("sweep.seeds=9", 'sweep.controllers=["pid"]'))
    narrow = sweep.run_sweep(sw, tmp_path / "c4", chunk_size=4, progress=False)
    wide = sweep.run_sweep(sw, tmp_path / "c18", chunk_size=18, progress=False)
    assert len(wide) == 18
    pd.testing.assert_frame_equal(narrow, wide, check_exact=True)


def test_same_table_when_a_batch_runs_as_several_kernel_calls(small, reference_run, tmp_path, monkeypatch):
    """A chunk wider than parallel.sub_batch runs as several calls of one smaller kernel (the
    last padded): 6 flights per law in one chunk, calls of 4 -> 4 + 2 (padded to 4; the
    reference run's chunk size, so its kernels are reused: no compile here)."""
    from mfsmc_jax.engine import parallel

    sw, _ = small
    monkeypatch.setattr(parallel, "sub_batch", lambda params, config: 4)
    monkeypatch.setattr(parallel, "MIN_SUB_BATCH", 2)  # else batches this small are never split
    calls = []
    compiled = parallel._COMPILED

    class Counting(dict):
        def __getitem__(self, key):
            calls.append(key[2])
            return compiled[key]

        def __contains__(self, key):
            return key in compiled

        def __setitem__(self, key, value):
            compiled[key] = value

    monkeypatch.setattr(parallel, "_COMPILED", Counting())
    other = sweep.run_sweep(sw, tmp_path / "split", chunk_size=12, progress=False)
    pd.testing.assert_frame_equal(reference_run, other, check_exact=True)
    assert calls == [4, 4] * 2  # two calls of the 4-flight kernel per law


def test_sub_batch_fits_the_cache():
    from mfsmc_jax import default_params
    from mfsmc_jax.engine import parallel
    from mfsmc_jax.params import SimConfig

    p = default_params()
    n = parallel.sub_batch(p, SimConfig())
    nbytes = parallel.flight_bytes(p, SimConfig())
    assert 1000 < nbytes < 2000  # the pid flight's carry and parameters, float32
    assert n & (n - 1) == 0 and 512 <= n <= 16384
    assert n == 512 or n * nbytes <= parallel.cache_bytes() < 2 * n * nbytes


def test_a_smaller_batch_runs_on_a_wider_kernel_compiled_already(small, reference_run, tmp_path, monkeypatch):
    """Chunks of 2 flights after the reference run's chunks of 4 run on its 4-flight kernels
    (4 <= 2 x 2 + 96 flights), padded: no compile, and the same table exactly; a window that
    leaves the wider kernel out (FIXED_COST_FLIGHTS = -1: at most 3 flights) compiles."""
    from mfsmc_jax.engine import parallel

    sw, _ = small
    before = set(parallel._COMPILED)
    other = sweep.run_sweep(sw, tmp_path / "c2", chunk_size=2, progress=False)
    pd.testing.assert_frame_equal(reference_run, other, check_exact=True)
    assert set(parallel._COMPILED) == before
    config, n_devices, _, structure = next(k for k in before if k[2] == 4)
    assert parallel._reusable_size(config, n_devices, structure, 2) == 4
    assert parallel._reusable_size(config, n_devices + 1, structure, 2) == 2  # another device count
    monkeypatch.setattr(parallel, "FIXED_COST_FLIGHTS", -1)
    assert parallel._reusable_size(config, n_devices, structure, 2) == 2


def test_interrupted_then_resumed_equals_uninterrupted(small, reference_run, tmp_path):
    sw, _ = small
    out = tmp_path / "resumed"
    part = sweep.run_sweep(sw, out, chunk_size=4, progress=False, max_chunks=2)
    assert len(part) == 6 and not (out / "results.parquet").exists()  # pid 0-3 and 4-5
    assert load_manifest(out)["finished"] is False
    with pytest.raises(ConfigError, match="not empty"):
        sweep.run_sweep(sw, out, chunk_size=4, progress=False)
    with pytest.raises(ConfigError, match="chunk-size"):
        sweep.run_sweep(sw, out, resume=True, chunk_size=3, progress=False)
    done = sorted((out / "chunks").glob("*/*.parquet"))
    stamps = {f: f.stat().st_mtime_ns for f in done}
    full = sweep.run_sweep(sw, out, resume=True, chunk_size=4, progress=False)
    assert all(f.stat().st_mtime_ns == s for f, s in stamps.items())  # finished chunks kept
    pd.testing.assert_frame_equal(reference_run, full, check_exact=True)
    pd.testing.assert_frame_equal(reference_run, load_results(out), check_exact=True)
    m = load_manifest(out)
    assert m["finished"] is True and sum(m["counts"].values()) == len(full)


@pytest.mark.slow
def test_ctrl_c_on_two_devices_then_resume_from_the_manifest_alone(small, reference_run, tmp_path):
    """A fresh process on 2 CPU devices, Ctrl-C while its first kernel compiles: it says what it
    waits for, saves that chunk and exits 130 with the resume command; ``sweep --resume --out DIR``
    (no config, no chunk size) finishes the same table as one device here with other chunks."""
    import os
    import signal
    import time

    _, path = small
    out = tmp_path / "two"
    env = {**os.environ, "MFSMC_JAX_CACHE": str(tmp_path / "cache")}
    start = [sys.executable, "-m", "mfsmc_jax.cli", "sweep", str(path), "--out", str(out)]
    proc = subprocess.Popen(
        start + ["--devices", "2", "--chunk-size", "2"],
        stderr=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
        cwd=ROOT,
        env=env,
    )
    try:
        for line in proc.stderr:  # wait for the first compile to be announced
            if line.startswith("compiling the pid kernel"):
                break
        time.sleep(0.5)
        proc.send_signal(signal.SIGINT)
        t0 = time.perf_counter()
        _, err = proc.communicate(timeout=300)
    finally:
        proc.kill()
    assert proc.returncode == 130, err
    assert "stopping: waiting for the chunk in flight (pid flights 0..1" in err
    assert f"continue with: mfsmc-jax sweep --resume --out {out}" in err
    assert time.perf_counter() - t0 < 120  # the compile and one tiny chunk, not the whole sweep
    saved = sorted((out / "chunks").glob("*/*.parquet"))
    assert [f.name for f in saved] == ["000000000-000000002.parquet"]  # the chunk in flight, kept
    assert not (out / "results.parquet").exists()

    r = subprocess.run(
        [sys.executable, "-m", "mfsmc_jax.cli", "sweep", "--resume", "--out", str(out), "--devices", "2"],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env=env,
        timeout=600,
    )
    assert r.returncode == 0, r.stderr
    assert f"resuming {out}: 2 of 12 flights already done, 10 to fly" in r.stderr
    m = load_manifest(out)
    assert "2 x" in m["device"] and m["chunk_size"] == 2
    pd.testing.assert_frame_equal(reference_run, load_results(out), check_exact=True)


def test_a_sweep_records_the_speed_it_measured(reference_run):
    """The reference run (chunks of 4) left its compile time and rate for --dry-run estimates."""
    from mfsmc_jax.engine import timing

    for law in ("pid", "mfsmc_state"):
        rate = timing.lookup(law, 4)
        assert rate is not None and rate.chunk_size == 4 and rate.ticks_per_s > 0
        assert rate.compile_s > 0.1  # a compile, timed apart from the flights


def test_resume_takes_the_chunk_size_from_the_manifest(small, tmp_path):
    sw, _ = small
    out = tmp_path / "part"
    sweep.run_sweep(sw, out, chunk_size=4, progress=False, max_chunks=1)
    part = sweep.run_sweep(sw, out, resume=True, progress=False, max_chunks=1)  # no chunk size
    assert load_manifest(out)["chunk_size"] == 4 and len(part) == 6  # pid 0-3, then pid 4-5
    with pytest.raises(ConfigError, match="leave --chunk-size out"):
        sweep.run_sweep(sw, out, resume=True, chunk_size=3, progress=False)


@pytest.mark.slow
def test_two_local_devices_give_the_table_of_one(small, reference_run, tmp_path):
    """``--devices 2`` (a fresh process, each device running its own compiled copy of the
    one-device kernel on half of every chunk of 3 -> padded to 4) gives the one-device table with
    chunks of 4 of this process, bit for bit."""
    import os

    _, path = small
    out = tmp_path / "two"
    env = {**os.environ, "MFSMC_JAX_CACHE": str(tmp_path / "cache")}
    argv = ["sweep", str(path), "--out", str(out), "--devices", "2", "--chunk-size", "3", "--quiet"]
    r = subprocess.run(
        [sys.executable, "-m", "mfsmc_jax.cli", *argv],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env=env,
        timeout=600,
    )
    assert r.returncode == 0, r.stderr
    assert "2 x" in load_manifest(out)["device"]
    pd.testing.assert_frame_equal(reference_run, load_results(out), check_exact=True)


def _started(sw, out):
    """A sweep in ``out`` with its first chunk of 4 done (the reference run's kernels: no compile)."""
    sweep.run_sweep(sw, out, chunk_size=4, progress=False, max_chunks=1)
    return load_manifest(out)


def _edit_manifest(out, edit):
    import json

    m = load_manifest(out)
    edit(m)
    (out / "manifest.json").write_text(json.dumps(m))


def test_resume_refuses_a_folder_of_another_build(small, reference_run, tmp_path):
    """The manifest records the versions of mfsmc-jax, jax and jaxlib and the resolved values
    the flights read; a folder whose record differs is refused, naming what changed (old -> new)
    and how to start anew; an unchanged one resumes."""
    import dataclasses

    import jax
    import jaxlib
    import scipy

    from mfsmc_jax import __version__
    from mfsmc_jax.analysis.stability import Classify
    from mfsmc_jax.params import get_path, replace_path

    sw, _ = small
    out = tmp_path / "versions"
    m = _started(sw, out)
    assert m["build"]["versions"] == {
        "mfsmc-jax": __version__,
        "jax": jax.__version__,
        "jaxlib": jaxlib.version.__version__,
        "numpy": np.__version__,
        "scipy": scipy.__version__,
    }
    assert m["build"]["resolved"]["params"]["pid.phi.kp"] == float(
        np.float32(get_path(sw.params, "pid.phi.kp"))
    )
    assert m["build"]["resolved"]["config"]["mfsmc_state"]["duration"] == 5.0

    def older_jax(m):
        m["build"]["versions"]["jax"] = "0.4.30"

    _edit_manifest(out, older_jax)
    with pytest.raises(ConfigError) as e:
        sweep.run_sweep(sw, out, resume=True, progress=False)
    msg = str(e.value)
    assert f"jax 0.4.30 -> {jax.__version__}" in msg and "--out NEW_DIR" in msg
    assert "mfsmc-jax" not in msg.split("(")[1].split(")")[0]  # only what changed is named

    # A default changed in the code (the config text, and so its hash, the same): the flights
    # would read another pid.phi.kp.
    out = tmp_path / "defaults"
    _started(sw, out)
    kp = float(get_path(sw.params, "pid.phi.kp"))
    other = dataclasses.replace(sw, params=replace_path(sw.params, "pid.phi.kp", 2 * kp))
    assert other.digest() == sw.digest() and other.resolved_digest() != sw.resolved_digest()
    with pytest.raises(ConfigError, match=r"pid\.phi\.kp .* -> .*--out NEW_DIR") as e:
        sweep.run_sweep(other, out, resume=True, progress=False)
    assert f"pid.phi.kp {float(np.float32(kp))} -> {float(np.float32(2 * kp))}" in str(e.value)

    # A stability threshold's default changed in the code: the statuses would mix two rules.
    out = tmp_path / "rules"
    _started(sw, out)
    stricter = dataclasses.replace(sw, classify=Classify(growth_rate=0.04))
    with pytest.raises(ConfigError, match="stability thresholds"):
        sweep.run_sweep(stricter, out, resume=True, progress=False)

    # A folder with chunks but no manifest: nothing says what made them.
    out = tmp_path / "no_manifest"
    _started(sw, out)
    (out / "manifest.json").unlink()
    with pytest.raises(ConfigError, match="no manifest.json"):
        sweep.run_sweep(sw, out, resume=True, progress=False)

    # A manifest that records no build (an older package's): refused too.
    out = tmp_path / "no_record"
    _started(sw, out)
    _edit_manifest(out, lambda m: m.pop("build"))
    with pytest.raises(ConfigError, match="records no build"):
        sweep.run_sweep(sw, out, resume=True, progress=False)

    # Unchanged: resumes, and the table is the uninterrupted one.
    out = tmp_path / "same"
    _started(sw, out)
    full = sweep.run_sweep(sw, out, resume=True, progress=False)
    pd.testing.assert_frame_equal(reference_run, full, check_exact=True)


def test_a_folder_of_the_previous_release_resumes_and_a_changed_setting_is_named(
    small, reference_run, tmp_path
):
    """A manifest without ``kind`` (the previous release wrote none) is still a sweep's: it resumes
    to the uninterrupted table under the same config hash, and the manifest then records its
    kind. A resume without the ``--set`` that started the folder is refused, naming the setting
    with its value in the folder and now."""
    import numpy as np

    from mfsmc_jax.engine import folders

    sw, path = small
    out = tmp_path / "old"
    started = _started(sw, out)
    assert started["kind"] == "sweep"
    _edit_manifest(out, lambda m: m.pop("kind"))
    assert "kind" not in load_manifest(out) and folders.folder_kind(out) == "sweep"
    full = sweep.run_sweep(sw, out, resume=True, progress=False)
    pd.testing.assert_frame_equal(reference_run, full, check_exact=True)
    after = load_manifest(out)
    assert after["config_hash"] == started["config_hash"] == sw.digest() and after["kind"] == "sweep"

    out = tmp_path / "set"
    changed = sweep.load_sweep(path, ("pid.phi.kp=0.006",))
    _started(changed, out)
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    with pytest.raises(ConfigError) as e:
        sweep.run_sweep(sw, out, resume=True, progress=False)
    default = str(np.float32(sw.resolved()["params"]["pid.phi.kp"]))
    assert f"pid.phi.kp differs (0.006 in the folder, {default} now)" in str(e.value)
    assert "(it was started with --set pid.phi.kp=0.006)" in str(e.value)
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} == before


def test_cli_resume_of_another_build_is_one_error_line(small, reference_run, tmp_path, capsys):
    from mfsmc_jax import cli

    sw, _ = small
    out = tmp_path / "cli"
    _started(sw, out)

    def older(m):
        m["build"]["versions"]["mfsmc-jax"] = "0.0.1"

    _edit_manifest(out, older)
    before = sorted(p.name for p in out.rglob("*"))
    from mfsmc_jax.cli import sweep as sweep_command
    from mfsmc_jax.engine import parallel

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(parallel, "use_cpu_devices", lambda n=None: None)  # the backend is up already
        mp.setattr(sweep_command, "enable_compilation_cache", lambda: None)
        status = cli.main(["sweep", "--resume", "--out", str(out), "--quiet"])
    assert status == 2
    stderr = capsys.readouterr().err
    err = [line for line in stderr.splitlines() if not line.startswith("warning:")]  # final window
    assert "Traceback" not in stderr and len(err) == 1
    assert err[0].startswith(f"error: --resume {out}: its flights were made by another build")
    assert "mfsmc-jax 0.0.1 -> " in err[0] and "--out NEW_DIR" in err[0] and "Traceback" not in err[0]
    assert (
        sorted(p.name for p in out.rglob("*")) == before
        and load_manifest(out)["build"]["versions"]["mfsmc-jax"] == "0.0.1"
    )


def test_set_changes_sweep_keys(small):
    """``--set sweep.*`` shrinks or reshapes a sweep like a [scenario] key; the result is the
    sweep that config would give, and a manifest (raw + overrides) rebuilds it."""
    from mfsmc_jax.config.sweep import load_sweep, sweep_from_table

    _, path = small
    over = (
        "sweep.seeds=2",
        'sweep.controllers=["pid"]',
        "sweep.grid.delay.input=[0.0, 0.002, 0.004]",
        "sweep.classify.osc_att=0.2",
        "duration=0.25",
    )
    sw = load_sweep(path, over)
    assert (sw.seeds, sw.controllers, sw.grid[0].values) == (2, ("pid",), (0.0, 0.002, 0.004))
    assert sw.classify.osc_att == 0.2 and sw.config.duration == 0.25
    assert sw.n_flights == 6
    again = sweep_from_table(sw.raw, sw.overrides)
    assert again.digest() == sw.digest() and again.n_flights == 6
    with pytest.raises(ConfigError, match="unknown sweep key 'sedes'"):
        load_sweep(path, ("sweep.sedes=2",))
    with pytest.raises(ConfigError, match="sweep.seeds = 0"):
        load_sweep(path, ("sweep.seeds=0",))


def test_wrong_kind_of_file_says_what_it_is(small):
    from mfsmc_jax.config import load_scenario
    from mfsmc_jax.config.sweep import load_sweep

    _, sweep_path = small
    with pytest.raises(ConfigError, match="this is a scenario file.*mfsmc-jax simulate"):
        load_sweep(ROOT / "sweeps" / "default.toml")
    with pytest.raises(ConfigError, match="this is a sweep config.*mfsmc-jax sweep"):
        load_scenario(sweep_path)


# --------------------------------------------------------------------------------------------
# Classification


def _table(**cols):
    base = dict(diverged=False, osc_z=0.0, osc_phi=0.0, osc_theta=0.0, osc_psi=0.0)
    n = max(len(v) for v in cols.values())
    return pd.DataFrame({k: cols.get(k, [v] * n) for k, v in base.items()})


def test_classify_constructed_flights():
    c = stability.Classify(osc_att=0.04, osc_z=0.05)
    t = _table(
        diverged=[False, False, False, True, False, True],
        osc_phi=[0.01, 0.05, 0.0, 0.0, 0.039, 0.9],
        osc_z=[0.0, 0.0, 0.06, 0.0, 0.049, 0.0],
    )
    got = list(stability.classify(t, c))
    assert got == ["stable", "marginal", "marginal", "unstable", "stable", "unstable"]


def test_terminal_summary_names_its_rms_population():
    """The sweep's summary: medians over the flights that did not diverge, counted and said."""
    rms = {d: [0.1, 9.0, 0.3, 0.2, 0.4] for d in ("rms_z", "rms_phi", "rms_theta", "rms_psi")}
    t = pd.DataFrame(
        dict(
            controller=["pid", "pid", "pid", "smc", "smc"],
            status=["stable", "unstable", "marginal", "stable", "unstable"],
            diverged=[False, True, False, False, False],  # smc's unstable one grows, not diverged
            **rms,
        )
    )
    out = sweep.summary(t)
    assert out.loc["pid", "median rms_z"] == pytest.approx(0.2)  # 0.1 and 0.3: not the diverged 9.0
    assert out.loc["smc", "median rms_z"] == pytest.approx(0.3)  # both, the unstable one included
    assert out.loc["pid", "RMS over"] == "2 of 3 flights (not diverged; 1 diverged)"
    assert out.loc["smc", "RMS over"] == "2 of 2 flights (not diverged; 0 diverged)"
    assert out.loc["pid", "diverged"] == 1 and out.loc["pid", "marginal"] == 1


def test_classify_real_flights_of_each_class():
    """A healthy PID hover, HOSM ringing under the paper's conditions, a flight that flips.

    HOSM's class varies with the noise: over seeds 0..15 most of its flights are marginal and none
    is stable (measured 11 and 10 of 16 marginal with two noise generators; the test asked for
    seed 0 alone to be marginal until the generator changed and seed 0 became unstable)."""
    import jax

    import mfsmc_jax as mj
    from mfsmc_jax.flight.metrics import FlightMetrics

    base = mj.default_params()
    flights = {
        "stable": (base._replace(trajectory=mj.hover_trajectory()), "pid", 1),
        "marginal": (base, "hosm", 16),
        "unstable": (base._replace(initial=base.initial._replace(phi=1.5)), "pid", 1),
    }
    for expected, (p, law, n) in flights.items():
        cfg = mj.SimConfig(controller=law, duration=4.0)
        batch = jax.tree.map(lambda x, n=n: np.full((n,), x, np.float32), p)
        m = mj.simulate_batch(batch, jax.vmap(jax.random.key)(np.arange(n)), cfg)
        rows = pd.DataFrame({f: np.asarray(getattr(m, f), float) for f in FlightMetrics._fields})
        classes = stability.classify(rows, stability.Classify())
        assert classes.value_counts().idxmax() == expected, (law, classes.value_counts(), rows.T)
        if expected == "marginal":
            assert "stable" not in set(classes)
        if expected == "unstable":
            assert math.isfinite(rows["t_fail"].iloc[0])


# --------------------------------------------------------------------------------------------
# Validation


def _error(text: str) -> str:
    import tomllib

    with pytest.raises(ConfigError) as e:
        sweep.sweep_from_table(tomllib.loads(text))
    return str(e.value)


@pytest.mark.parametrize(
    "body, words",
    [
        ('[sweep]\ncontrollers=["pid"]\n[sweep.grid]\n"plant.mas" = [1.0]', ["plant.mas", "mass"]),
        ('[sweep]\ncontrollers=["pid"]\n[sweep.grid]\n"delay.input" = ["a"]', ["delay.input", '"a"']),
        ('[sweep]\ncontrollers=["pid"]\n[sweep.grid]\n"delay.input" = []', ["delay.input", "non-empty"]),
        ('[sweep]\ncontrollers=["pid"]\n[sweep.grid]\n"delay.input" = [-0.001]', ["delay.input", "-0.001"]),
        ('[sweep]\ncontrollers=["pid"]\n[sweep.grid]\n"delay.input" = [0.5]', ["max_delay", "0.5"]),
        ('[sweep]\ncontrollers=["pid"]\n[sweep.grid]\n"actuator.tau" = [nan]', ["actuator.tau", "nan"]),
        ('[sweep]\ncontrollers=["pdi"]', ["pdi", "mfsmc_state"]),
        ('[sweep]\ncontrollers=["pid"]\n[sweep.grid]\n"mfsmc.lam" = [1.0, 2.0]', ["mfsmc.lam", "pid"]),
        ('[sweep]\ncontrollers=["pid"]\nseeds = 0', ["sweep.seeds", "integer >= 1"]),
        (
            '[sweep]\ncontrollers=["pid"]\n[sweep.grid]\n"delay.input" = { linspace = [0, 1] }',
            ["linspace", "count"],
        ),
        (
            '[sweep]\ncontrollers=["pid"]\n[sweep.random]\n"plant.kt" = { uniform = [1, 0] }',
            ["plant.kt", "lo < hi"],
        ),
        (
            '[sweep]\ncontrollers=["pid"]\n[sweep.random]\n"actuator.tau" = { normal = [0.25, 0.1] }',
            ["actuator.tau", "min/max"],
        ),
        ('[scenario]\ndelay.inptu = 0.1\n[sweep]\ncontrollers=["pid"]', ["inptu", "input"]),
        ('[sweep]\ncontrollers=["pid"]\nbogus = 1', ["bogus", "seeds"]),
        ('[sweep]\ncontrollers=["pid"]\n[sweep.grid]\n"duration" = [1.0]', ["duration", "static"]),
        ('[sweep]\ncontrollers=["pid", "hosm"]\nlinear = true', ["sweep.linear", "hosm", "mfsmc_state"]),
        ('[sweep]\ncontrollers=["pid"]\nlinear = 1', ["sweep.linear", "true or false"]),
        (
            '[scenario]\nmodel.delay = 0.05\n[sweep]\ncontrollers=["mfsmc_state"]',
            ["model.delay", "max_delay"],
        ),
    ],
)
def test_bad_sweep_configs_name_key_value_and_allowed(body, words):
    message = _error(body)
    for w in words:
        assert w in message, message


def test_bad_sweep_config_cli_exit_code_2(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('[sweep]\ncontrollers=["pid"]\n[sweep.grid]\n"delay.input" = [-1.0]\n')
    r = subprocess.run(
        [sys.executable, "-m", "mfsmc_jax.cli", "sweep", str(bad), "--out", str(tmp_path / "o")],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert r.returncode == 2
    assert "delay.input" in r.stderr and "Traceback" not in r.stderr


# margins.toml is a margin-search config (mfsmc-jax margin treats its mfsmc.lam grid as a no-op
# for pid, which a sweep refuses); tests/test_margin.py validates it.
SHIPPED = [
    p
    for p in sorted((ROOT / "sweeps").glob("*.toml"))
    if p.name not in ("default.toml", "margins.toml")
    and not p.name.startswith(("tune_", "falsify_", "estimate_"))  # own tests
]


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.name)
def test_shipped_sweeps_dry_run(path):
    r = subprocess.run(
        [sys.executable, "-m", "mfsmc_jax.cli", "sweep", str(path), "--dry-run"],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=120,
    )
    assert r.returncode == 0, r.stderr
    assert "flights" in r.stdout and "compiled kernels" in r.stdout


def test_a_row_of_the_table_as_a_scenario_file(small, tmp_path):
    """`plot --flights LAW:ID` writes flight-LAW-ID.toml: read back as a scenario, with its
    [noise] table, it is the flight's own setup (parameters, settings and noise key)."""
    import jax

    from mfsmc_jax.config import load_scenario
    from mfsmc_jax.config.scenario import scenario_noise
    from mfsmc_jax.engine.flights import flight_toml
    from mfsmc_jax.streams import flight_key

    sw, _ = small
    out = tmp_path / "part"
    sweep.run_sweep(sw, out, chunk_size=4, progress=False, max_chunks=0)  # the manifest only
    path = tmp_path / "flight-mfsmc_state-4.toml"
    path.write_text(flight_toml(out, "mfsmc_state", 4))
    params, config = load_scenario(path)
    noise = scenario_noise(path)
    want_params, want_config, want_key = sweep.flight_setup(sw, "mfsmc_state", 4)
    assert config == want_config and noise == (11, 4)
    assert jax.tree.all(jax.tree.map(lambda a, b: float(a) == float(b), params, want_params))
    assert float(params.delay.input) == np.float32(0.0071)  # grid point 1 of flight 4
    key = flight_key(noise.seed, noise.flight)
    assert (jax.random.key_data(key) == jax.random.key_data(want_key)).all()
