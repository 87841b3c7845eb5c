"""The command line as a shell runs it: output piped into a reader that goes away, and Ctrl-C
during the last chunk of a sweep. Real processes, sharing one compile cache; half-second flights."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CLI = [sys.executable, "-m", "mfsmc_jax.cli"]

TINY = """
[scenario]
duration = {duration}
[sweep]
controllers = ["pid"]
seeds = 2
seed = 5
chunk_size = 4
[sweep.grid]
"delay.input" = [0.0, 0.003]
"""


@pytest.fixture(scope="module")
def env(tmp_path_factory):
    cache = tmp_path_factory.mktemp("cache")
    return {**os.environ, "MFSMC_JAX_CACHE": str(cache), "PYTHONPATH": str(ROOT)}


def _tiny(folder: Path, duration: float) -> Path:
    path = folder / f"tiny_{duration:g}.toml"
    path.write_text(TINY.format(duration=duration))
    return path


def test_a_closed_pipe_is_written_to_dev_null(tmp_path):
    """`mfsmc-jax simulate ... | head -2`: once the reader has gone, the stream swallows what
    follows (no BrokenPipeError), so the command goes on to write its files."""
    from mfsmc_jax.cli.options import PipeSafe

    read, write = os.pipe()
    stream = os.fdopen(write, "w", buffering=1)
    os.close(read)  # the reader leaves
    safe = PipeSafe(stream)
    safe.write("controller pid | ...\n")  # a line-buffered write: EPIPE at once
    safe.write("x" * 100_000)
    safe.flush()
    assert safe.write("wrote out/metrics.json\n") == 23
    safe.flush()
    stream.close()


@pytest.mark.slow
def test_ctrl_c_in_the_last_chunk_into_a_closed_pipe(env, tmp_path):
    """`mfsmc-jax sweep ... 2>&1 | head`, and Ctrl-C while the only (so the last) chunk flies:
    the reader leaves after the "stopping" line; the chunk is saved, the table written and the
    run ends as finished (exit 0, no traceback), although every later line goes to a closed pipe."""
    out = tmp_path / "last"
    argv = [*CLI, "sweep", str(_tiny(tmp_path, 0.5)), "--out", str(out)]
    proc = subprocess.Popen(
        argv,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        cwd=tmp_path,
        env=env,
        text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),  # a background job ignores it
    )
    assert proc.stdout is not None
    seen = []
    try:
        for line in proc.stdout:
            seen.append(line)
            if line.startswith("compiling the pid kernel"):
                time.sleep(0.5)
                proc.send_signal(signal.SIGINT)
            if "stopping: waiting for the chunk in flight" in line:  # the Ctrl-C came during the chunk
                break
        proc.stdout.close()  # the reader leaves before the run's last lines
        assert proc.wait(timeout=300) == 0, "".join(seen)
    finally:
        proc.kill()
    assert "stopping: waiting for the chunk in flight" in seen[-1], "".join(seen)
    assert (out / "results.parquet").is_file()
    assert len(list((out / "chunks").glob("*/*.parquet"))) == 1
    assert json.loads((out / "manifest.json").read_text())["finished"] is True


@pytest.mark.slow
def test_a_kernel_loaded_from_the_cache_is_recorded_as_a_load(env, tmp_path, monkeypatch):
    """Two runs of one sweep: the second loads its kernel from the compile cache. rates.json
    keeps the compile and the load apart and knows the kernel is cached, so --dry-run charges a
    load for it and a compile for a kernel of another duration (issue 25: a load had been
    recorded as the compile, and estimates for uncached kernels were 5x short)."""
    from mfsmc_jax.engine import sweep, timing

    path = _tiny(tmp_path, 0.5)  # the Ctrl-C test's sweep: cached, unless this test runs alone
    for name in ("one", "two"):
        r = subprocess.run(
            [*CLI, "sweep", str(path), "--out", str(tmp_path / name)],
            capture_output=True,
            text=True,
            cwd=tmp_path,
            env=env,
            timeout=300,
        )
        assert r.returncode == 0, r.stderr
        if "loaded the pid kernel" in r.stderr:
            break
    assert "loaded the pid kernel from the compile cache" in r.stderr
    monkeypatch.setenv("MFSMC_JAX_CACHE", env["MFSMC_JAX_CACHE"])
    devices = os.cpu_count() or 1
    rate = timing.lookup("pid", 4)
    assert rate is not None and rate.load_s is not None and rate.compile_s is not None
    assert rate.load_s < rate.compile_s
    cached = sweep.dry_run_summary(sweep.load_sweep(path), 4, devices)
    assert "kernels     : in the compile cache: pid" in cached
    other = sweep.dry_run_summary(sweep.load_sweep(_tiny(tmp_path, 0.6)), 4, devices)
    assert "none is in the compile cache" in other

    def seconds(text: str) -> float:
        line = next(ln for ln in text.splitlines() if ln.startswith("estimate"))
        return float(line.split("about ")[1].split(" s")[0])

    assert seconds(other) - seconds(cached) == pytest.approx(rate.compile_s - rate.load_s, abs=1.5)
