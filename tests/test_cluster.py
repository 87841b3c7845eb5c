"""Sweeps on a Dask cluster (mfsmc_jax.engine.cluster): the same table as the local engine.

One module-scoped local cluster of 2 real worker processes serves every test; its workers share a
temporary compilation cache. The teardown checks that the cluster is closed and that none of the
processes it started is left.
"""

from __future__ import annotations

import os
import signal
import socket
import time
from pathlib import Path

import pandas as pd
import pytest

from mfsmc_jax import cli
from mfsmc_jax.engine import sweep
from mfsmc_jax.engine.cluster import DaskEngine
from mfsmc_jax.engine.results import load_manifest, load_results

pytestmark = pytest.mark.slow

# 24 flights of one law in chunks of 4: six tasks, one compiled kernel per process; 5 s, long
# enough for a last-bit difference between engines to grow (the tables are compared exactly).
TINY = """
[scenario]
duration = 5.0
[sweep]
controllers = ["pid"]
seeds = 8
seed = 5
[sweep.grid]
"delay.input" = [0.0, 0.004, 0.008]
[sweep.random]
"plant.mass_scale" = { uniform = [0.9, 1.1] }
"""
CHUNK = 4


@pytest.fixture(scope="module")
def cache_env(tmp_path_factory):
    """MFSMC_JAX_CACHE in a temporary folder for this process and the workers it starts."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("MFSMC_JAX_CACHE", str(tmp_path_factory.mktemp("jax_cache")))
        yield


@pytest.fixture(scope="module")
def config(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("cluster") / "tiny.toml"
    path.write_text(TINY)
    return path


@pytest.fixture(scope="module")
def tiny(config) -> sweep.Sweep:
    return sweep.load_sweep(config)


@pytest.fixture(scope="module")
def reference(tiny, cache_env, tmp_path_factory) -> pd.DataFrame:
    """The local engine's table (this process, one device)."""
    return sweep.run_sweep(tiny, tmp_path_factory.mktemp("local"), chunk_size=CHUNK, progress=False)


@pytest.fixture(scope="module")
def engine(cache_env):
    """A DaskEngine on a local cluster of 2 worker processes that it starts and, at the end, closes."""
    import psutil
    from distributed.core import Status

    me = psutil.Process()
    before = {p.pid for p in me.children(recursive=True)}
    eng = DaskEngine(workers=2)
    try:
        assert eng.n_workers() == 2
        yield eng
    finally:
        eng.close()
    assert eng.cluster is not None and eng.cluster.status == Status.closed
    # multiprocessing's resource tracker lives as long as this process, by design
    started = [
        p
        for p in me.children(recursive=True)
        if p.pid not in before and "resource_tracker" not in " ".join(p.cmdline())
    ]
    _, alive = psutil.wait_procs(started, timeout=10)
    assert not alive, f"processes left behind: {[(p.pid, p.cmdline()) for p in alive]}"


def _slow_chunks(seconds: float):
    """A function for ``client.run``: make every chunk on a worker take ``seconds`` longer (0: undo).

    It replaces ``run_chunk`` in the worker's ``mfsmc_jax.engine.sweep``, which ``compute_chunk``
    looks up on every call; the kill test needs tasks still running when it kills a worker.
    """

    def patch():
        import time

        from mfsmc_jax.engine import sweep as module

        original = getattr(module, "_run_chunk_unpatched", module.run_chunk)

        def slow(*args, **kwargs):
            time.sleep(seconds)
            return original(*args, **kwargs)

        module._run_chunk_unpatched = original  # type: ignore[attr-defined]
        module.run_chunk = slow if seconds else original

    return patch


class KillAWorkerAfterTheFirstChunk:
    """A ChunkEngine around a DaskEngine: once the first chunk is written, SIGKILL one worker
    process that is running chunks (its nanny starts a fresh one)."""

    def __init__(self, engine: DaskEngine):
        self.engine = engine
        self.killed: tuple[str, int, list] | None = None

    def describe(self) -> str:
        return self.engine.describe()

    def run(self, sweep, todo, chunk_size, log, bar):
        client = self.engine.client
        for i, item in enumerate(self.engine.run(sweep, todo, chunk_size, log, bar)):
            yield item
            if i == 0:  # run_sweep has written the first chunk
                busy = {w: list(keys) for w, keys in client.processing().items() if keys}
                assert busy, "no worker was running a chunk"
                victim = next(iter(busy))
                pid = client.run(os.getpid, workers=[victim])[victim]
                os.kill(pid, signal.SIGKILL)
                self.killed = (victim, pid, busy[victim])


def test_table_equals_the_local_engine(tiny, reference, engine, tmp_path):
    out = tmp_path / "dask"
    table = sweep.run_sweep(tiny, out, chunk_size=CHUNK, progress=False, engine=engine)
    pd.testing.assert_frame_equal(reference, table, check_exact=True)
    pd.testing.assert_frame_equal(reference, load_results(out), check_exact=True)
    assert len(list((out / "chunks" / "pid").glob("*.parquet"))) == 6
    assert load_manifest(out)["finished"] is True


def test_one_worker_two_workers_and_the_local_engine_give_one_table(tiny, reference, engine, tmp_path):
    """A cluster of 1 worker, one of 2 workers (chunks of 3 here: other tasks, other padding) and
    this process (the reference: chunks of 4, one device): the same table, bit for bit."""
    with DaskEngine(workers=1) as one:
        assert one.n_workers() == 1
        alone = sweep.run_sweep(tiny, tmp_path / "one", chunk_size=CHUNK, progress=False, engine=one)
    pd.testing.assert_frame_equal(reference, alone, check_exact=True)
    two = sweep.run_sweep(tiny, tmp_path / "two", chunk_size=3, progress=False, engine=engine)
    pd.testing.assert_frame_equal(reference, two, check_exact=True)


def test_a_worker_killed_mid_sweep_costs_only_its_chunks(tiny, reference, engine, tmp_path):
    client = engine.client
    pids = set(client.run(os.getpid).values())
    client.run(_slow_chunks(0.5))
    try:
        killer = KillAWorkerAfterTheFirstChunk(engine)
        table = sweep.run_sweep(tiny, tmp_path / "killed", chunk_size=CHUNK, progress=False, engine=killer)
    finally:
        client.run(_slow_chunks(0))
    assert killer.killed is not None
    _, pid, in_flight = killer.killed
    assert pid in pids and in_flight  # it died with chunks unfinished
    pd.testing.assert_frame_equal(reference, table, check_exact=True)
    client.wait_for_workers(2, timeout=60)  # the nanny restarted it
    assert pid not in set(client.run(os.getpid).values())


def test_resume_across_engines(tiny, reference, engine, tmp_path):
    """Start locally, finish on the cluster; and start on the cluster, finish locally."""
    out = tmp_path / "local_then_dask"
    part = sweep.run_sweep(tiny, out, chunk_size=CHUNK, progress=False, max_chunks=2)
    assert len(part) == 8 and not (out / "results.parquet").exists()
    with DaskEngine(client=engine.client) as joined:  # an existing client, as with dask-jobqueue
        full = sweep.run_sweep(tiny, out, resume=True, progress=False, engine=joined)
    assert engine.client.status == "running"  # a client it was given, it leaves open
    pd.testing.assert_frame_equal(reference, full, check_exact=True)

    out = tmp_path / "dask_then_local"
    part = sweep.run_sweep(tiny, out, chunk_size=CHUNK, progress=False, max_chunks=3, engine=engine)
    assert len(part) == 12 and not (out / "results.parquet").exists()
    full = sweep.run_sweep(tiny, out, resume=True, progress=False)
    pd.testing.assert_frame_equal(reference, full, check_exact=True)


def test_margin_search_on_the_cluster_equals_the_local_one(config, engine):
    """Each bisection step's batches as tasks: the same margins and flights as on this process."""
    from mfsmc_jax.config import margin as margin_config
    from mfsmc_jax.engine import margin

    search = margin_config.load(config, "actuator.tau", 0.05, 0.6, 0.1)
    local = margin.run(search, 1)
    remote = margin.run(search, 1, engine=engine)
    pd.testing.assert_frame_equal(local.table, remote.table, check_exact=True)
    pd.testing.assert_frame_equal(local.flights, remote.flights, check_exact=True)
    assert remote.kernel_calls == local.kernel_calls >= 2  # batches, each one task


def test_tuning_on_the_cluster_equals_the_local_one(config, engine, tmp_path):
    """Each generation split into one task per worker: the same history and best gains."""
    from mfsmc_jax.config import tune as tune_config
    from mfsmc_jax.engine import tune

    path = tmp_path / "tune.toml"
    path.write_text(config.read_text() + '\n[tune]\ngains = ["pid.phi.kp", "pid.phi.kd"]\npopulation = 4\n')
    t = tune_config.load_tune(path, "pid", 2 * 4 * 24, 0, [])
    local = tune.run(t)
    remote = tune.run(t, engine=engine)
    pd.testing.assert_frame_equal(local.result.history, remote.result.history, check_exact=True)
    assert local.result.generations == remote.result.generations == 2


def test_cli_joins_a_running_cluster(config, reference, engine, tmp_path, capsys):
    out = tmp_path / "cli"
    argv = ["sweep", str(config), "--out", str(out), "--chunk-size", str(CHUNK), "--quiet"]
    assert cli.main(argv + ["--engine", "dask", "--scheduler", engine.scheduler_address]) == 0
    assert "2 workers" in capsys.readouterr().out
    pd.testing.assert_frame_equal(reference, load_results(out), check_exact=True)


def test_a_scheduler_that_does_not_answer_is_one_error_and_nothing_written(config, tmp_path, capsys):
    with socket.socket() as s:  # a port that nothing listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    out = tmp_path / "never"
    address = f"tcp://127.0.0.1:{port}"
    t0 = time.perf_counter()
    rc = cli.main(["sweep", str(config), "--out", str(out), "--engine", "dask", "--scheduler", address])
    assert time.perf_counter() - t0 < 30
    assert rc == 2
    err = capsys.readouterr().err
    errors = [line for line in err.splitlines() if line.startswith("error:")]
    assert len(errors) == 1 and f"--scheduler {address}" in errors[0] and "Traceback" not in err
    assert not out.exists()


def test_a_malformed_scheduler_address_exits_at_once(config, tmp_path):
    """In a fresh process: one error line, and no 20 s wait at exit for the half-made client."""
    import subprocess
    import sys

    out = tmp_path / "never"
    t0 = time.perf_counter()
    r = subprocess.run(
        [sys.executable, "-m", "mfsmc_jax.cli", "sweep", str(config), "--out", str(out)]
        + ["--engine", "dask", "--scheduler", "localhost"],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=Path(__file__).resolve().parents[1],
    )
    assert time.perf_counter() - t0 < 15
    assert r.returncode == 2
    # the 5 s scenario's reference still moves in its final window: that warning line comes first
    lines = [line for line in r.stderr.strip().splitlines() if not line.startswith("warning: the reference")]
    assert len(lines) == 1 and lines[0].startswith("error: --scheduler localhost:"), r.stderr
    assert not out.exists()


@pytest.mark.parametrize(
    "options, words",
    [
        (["--scheduler", "tcp://127.0.0.1:8786"], ["--scheduler", "--engine dask"]),
        (["--workers", "2"], ["--workers 2", "--engine dask"]),
        (
            ["--engine", "dask", "--workers", "2", "--scheduler", "tcp://127.0.0.1:8786"],
            ["--scheduler", "--workers 2", "one of them"],
        ),
        (["--engine", "dask", "--devices", "2"], ["--devices 2", "--engine local"]),
        (["--engine", "spark"], ["--engine", "spark", "local", "dask"]),
    ],
)
def test_engine_options_that_do_not_fit_are_usage_errors(config, tmp_path, capsys, options, words):
    out = tmp_path / "o"
    assert cli.main(["sweep", str(config), "--out", str(out)] + options) == 2
    err = capsys.readouterr().err
    assert err.startswith("error:") and len(err.strip().splitlines()) == 1, err
    for w in words:
        assert w in err, err
    assert not out.exists()
