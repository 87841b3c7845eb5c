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
        argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, cwd=tmp_path, env=env, text=True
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
