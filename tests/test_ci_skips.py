"""The hooks of ``tests/ci_skips.py``: under ``CI=true`` a skipped test and a module skipped at
import fail the run; elsewhere they stay skips. A two-file suite in a fresh pytest process
(about a second: it imports neither JAX nor the package)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent


@pytest.mark.parametrize("ci", ["true", ""])
def test_a_skip_fails_the_run_under_ci(tmp_path, ci):
    (tmp_path / "conftest.py").write_text(
        f"import sys\nsys.path.insert(0, {str(HERE)!r})\n"
        "from ci_skips import pytest_make_collect_report, pytest_runtest_makereport  # noqa: F401\n"
    )
    (tmp_path / "test_a.py").write_text(
        "import pytest\n\ndef test_runs():\n    pass\n\ndef test_skips():\n    pytest.skip('no browser')\n"
    )
    (tmp_path / "test_b.py").write_text("import pytest\n\npytest.importorskip('no_such_module_mfsmc')\n")
    env = {**os.environ, "CI": ci}
    command = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-p", "no:xdist", "-rfEs"]
    command += ["--continue-on-collection-errors", "."]
    done = subprocess.run(command, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=60)
    out = done.stdout
    if ci:
        assert done.returncode != 0, out
        assert "FAILED test_a.py::test_skips - skipped under CI=true" in out
        assert "ERROR test_b.py - skipped under CI=true" in out and "no_such_module_mfsmc" in out
    else:
        assert done.returncode == 0, out
        assert "1 passed, 2 skipped" in out
